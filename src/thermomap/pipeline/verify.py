"""The verification stage: automatic checks of a dataset's calibration pairs, a report page, a human review.

:func:`verify` runs the per-pair checks (plane fit, rings, reprojection, leave-one-out consistency,
duplicates) on a dataset folder; :func:`write_verify_report` writes the self-contained ``verify.html``
into it; :func:`serve_review` serves that page on 127.0.0.1 with accept/reject buttons that write the
decisions into ``dataset.yml`` (which :func:`thermomap.calibrate` then respects).
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from thermomap.acquisition.dataset import Dataset, read_dataset
from thermomap.errors import InputError
from thermomap.limits import MAX_SERVE_SECONDS, check_number
from thermomap.report.review_server import ReviewServer
from thermomap.report.review_server import serve_review as _serve
from thermomap.report.verify_html import write_verify_html
from thermomap.verification import VerifyResult, read_patterns, verify_dataset

__all__ = ["Verification", "check_serve_options", "serve_review", "verify", "write_verify_report"]


@dataclass(frozen=True, eq=False)
class Verification:
    """A dataset and the outcome of its checks.

    Attributes
    ----------
    dataset
        The dataset folder read back.
    patterns
        Per pair, its ``pattern_points`` mapping (None when unreadable).
    result
        Every pair's checks, flags and status.
    """

    dataset: Dataset
    patterns: list[dict[str, Any] | None]
    result: VerifyResult

    def table_lines(self) -> list[str]:
        """One line per pair: status, plane RMS, rings, reprojection RMS, held-out RMS and flags."""
        lines = [
            f"{'pair':<14} {'status':<9} {'plane mm':>9} {'rings':>6} {'reproj px':>9} {'held-out mm':>11}  flags"
        ]
        for c in self.result.checks:
            held = f"{1000 * c.heldout_rms_m:.1f}" if not math.isnan(c.heldout_rms_m) else "-"
            reproj = f"{c.reprojection_rms_px:.3f}" if not math.isnan(c.reprojection_rms_px) else "-"
            lines.append(
                f"{c.pair_id:<14} {c.status:<9} {1000 * max(c.plane_rms_m):>9.1f} {min(c.rings):>6d} {reproj:>9} "
                f"{held:>11}  {', '.join(c.flags) or '-'}"
            )
        return lines


def verify(dataset: Dataset | str | os.PathLike[str], *, leave_one_out: bool = True) -> Verification:
    """Check every calibration pair of a dataset folder.

    Parameters
    ----------
    dataset
        The folder ``thermomap acquire`` wrote (or its parent), or the dataset read back.
    leave_one_out
        Also solve with each pair held out (slower, the stronger outlier test).

    Raises
    ------
    InputError
        Not a dataset folder, a dataset without pairs, or a file its manifest lists is missing or malformed.
    """
    ds = dataset if isinstance(dataset, Dataset) else read_dataset(dataset)
    if not ds.pairs:
        raise InputError(
            f"the dataset holds no calibration pairs (rejected: {ds.rejection_summary()})", ds.root
        )
    patterns = read_patterns(ds)
    return Verification(ds, patterns, verify_dataset(ds, patterns, with_leave_one_out=leave_one_out))


def write_verify_report(verification: Verification) -> Path:
    """Write ``<dataset>/verify.html`` (self-contained: pictures and 3D views inline); return its path."""
    return write_verify_html(verification.dataset, verification.patterns, verification.result)


def check_serve_options(port: int, max_seconds: float | None) -> None:
    """Raise :class:`InputError` for a port outside 0..65535 or a time limit outside (0 s, one week]."""
    if max_seconds is not None:
        check_number("--max-seconds", max_seconds, 0.0, MAX_SERVE_SECONDS, unit="s")
    if not 0 <= port <= 65535:
        raise InputError(f"--port must be in 0..65535, got {port}")


def serve_review(
    verification: Verification,
    *,
    port: int = 0,
    max_seconds: float | None = None,
    on_ready: Callable[[str], None] | None = None,
) -> int:
    """Serve the review page on 127.0.0.1 until Ctrl-C or ``max_seconds``; return the decisions recorded.

    Raises
    ------
    InputError
        A bad port or time limit, or the port cannot be bound.
    """
    check_serve_options(port, max_seconds)
    try:
        server = ReviewServer(verification.dataset, verification.patterns, verification.result, port)
    except OSError as err:
        raise InputError(f"cannot listen on 127.0.0.1:{port}: {err.strerror}") from err
    return _serve(server, max_seconds=max_seconds, on_ready=on_ready)
