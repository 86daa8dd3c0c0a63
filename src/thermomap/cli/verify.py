"""``thermomap verify DATASET [--serve]``: check the calibration pairs of a dataset before calibrating.

Prints one line per pair with its flags, writes ``DATASET/verify.html`` and, with ``--serve``, serves the
page on 127.0.0.1 with accept/reject buttons that write the decisions into ``dataset.yml``.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

__all__ = ["add_arguments", "run"]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("dataset", type=Path, help="a dataset folder written by thermomap acquire")
    parser.add_argument(
        "--serve", action="store_true", help="serve the page on 127.0.0.1 to accept/reject pairs"
    )
    parser.add_argument("--port", type=int, default=0, help="port for --serve (default 0: any free port)")
    parser.add_argument(
        "--max-seconds",
        type=float,
        default=None,
        help="stop serving after this many seconds (default: Ctrl-C)",
    )
    parser.add_argument(
        "--no-leave-one-out",
        action="store_true",
        help="skip the held-out solves (faster, weaker outlier test)",
    )


def _table(result: object) -> list[str]:
    from thermomap.verification import VerifyResult

    assert isinstance(result, VerifyResult)
    lines = [
        f"{'pair':<14} {'status':<9} {'plane mm':>9} {'rings':>6} {'reproj px':>9} {'held-out mm':>11}  flags"
    ]
    for c in result.checks:
        held = f"{1000 * c.heldout_rms_m:.1f}" if c.heldout_rms_m == c.heldout_rms_m else "-"
        reproj = f"{c.reprojection_rms_px:.3f}" if c.reprojection_rms_px == c.reprojection_rms_px else "-"
        lines.append(
            f"{c.pair_id:<14} {c.status:<9} {1000 * max(c.plane_rms_m):>9.1f} {min(c.rings):>6d} {reproj:>9} "
            f"{held:>11}  {', '.join(c.flags) or '-'}"
        )
    return lines


def run(args: argparse.Namespace) -> int:
    from thermomap.errors import InputError
    from thermomap.report.verify_html import write_verify_html
    from thermomap.verification import load_for_verify, verify_dataset

    if args.max_seconds is not None and args.max_seconds <= 0:
        raise InputError(f"--max-seconds must be > 0, got {args.max_seconds}")
    if not 0 <= args.port <= 65535:
        raise InputError(f"--port must be in 0..65535, got {args.port}")
    dataset, patterns = load_for_verify(args.dataset)
    result = verify_dataset(dataset, patterns, with_leave_one_out=not args.no_leave_one_out)
    for line in _table(result):
        print(line)
    print(result.summary())
    report = write_verify_html(dataset, patterns, result)
    print(f"report: {report}")
    if args.serve:
        from thermomap.verification.serve import ReviewServer, serve_review

        try:
            server = ReviewServer(dataset, patterns, result, args.port)
        except OSError as err:
            raise InputError(f"cannot listen on 127.0.0.1:{args.port}: {err.strerror}") from err

        def ready(url: str) -> None:
            print(f"serving {url} (Ctrl-C to stop)", flush=True)

        n = serve_review(server, max_seconds=args.max_seconds, on_ready=ready)
        print(f"{n} decision(s) recorded in {dataset.root / 'dataset.yml'}")
    sys.stdout.flush()
    return 0
