"""Pictures and reports of the calibration and mapping stages."""

from __future__ import annotations

from thermomap.report.intrinsics_report import coverage_fraction, report_path_for, write_intrinsics_report

__all__ = ["coverage_fraction", "report_path_for", "write_intrinsics_report"]
