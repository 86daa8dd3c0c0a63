"""Checking a dataset's calibration pairs before calibration: automatic checks, a report, human review."""

from __future__ import annotations

from thermomap.verification.checks import (
    PairCheck,
    VerifyResult,
    VerifyThresholds,
    check_pairs,
    verify_dataset,
)
from thermomap.verification.load import load_for_verify, read_patterns
from thermomap.verification.review import check_decision, record_decision

__all__ = [
    "PairCheck",
    "VerifyResult",
    "VerifyThresholds",
    "check_decision",
    "check_pairs",
    "load_for_verify",
    "read_patterns",
    "record_decision",
    "verify_dataset",
]
