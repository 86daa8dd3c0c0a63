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


def run(args: argparse.Namespace) -> int:
    from thermomap.pipeline.verify import check_serve_options, serve_review, verify, write_verify_report

    check_serve_options(args.port, args.max_seconds)
    verification = verify(args.dataset, leave_one_out=not args.no_leave_one_out)
    for line in verification.table_lines():
        print(line)
    print(verification.result.summary())
    print(f"report: {write_verify_report(verification)}")
    if args.serve:

        def ready(url: str) -> None:
            print(f"serving {url} (Ctrl-C to stop)", flush=True)

        n = serve_review(verification, port=args.port, max_seconds=args.max_seconds, on_ready=ready)
        print(f"{n} decision(s) recorded in {verification.dataset.root / 'dataset.yml'}")
    sys.stdout.flush()
    return 0
