"""``thermomap demo [--out DIR]``: the whole chain on simulated data, with a table of results vs truth."""

from __future__ import annotations

import argparse
from pathlib import Path

__all__ = ["add_arguments", "run"]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--out",
        type=Path,
        default=Path("out/demo"),
        help="output folder, replaced if it exists (default: %(default)s)",
    )
    parser.add_argument("--seed", type=int, default=0, help="simulation seed (default: %(default)s)")


def run(args: argparse.Namespace) -> int:
    from thermomap.pipeline.demo import run_demo

    report = run_demo(args.out, seed=args.seed)
    print()
    print(report.table())
    print(f"\noutputs and pictures: {report.out_dir}")
    return 0
