"""``thermomap demo [--out DIR] [--keep-bags]``: the whole chain on simulated data, with a table of results
vs truth, saved with links to the key pictures as ``DIR/report.md``."""

from __future__ import annotations

import argparse
from pathlib import Path

__all__ = ["add_arguments", "run"]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--out",
        type=Path,
        default=Path("out/demo"),
        help="output folder; must not exist unless --overwrite (default: %(default)s)",
    )
    parser.add_argument(
        "--overwrite", action="store_true", help="replace an existing output folder (default: refuse it)"
    )
    parser.add_argument("--seed", type=int, default=0, help="simulation seed (default: %(default)s)")
    parser.add_argument(
        "--keep-bags",
        action="store_true",
        help="keep the simulated bags (about 800 MB); by default they are removed at the end",
    )


def run(args: argparse.Namespace) -> int:
    from thermomap.pipeline.demo import check_demo_out, run_demo

    check_demo_out(args.out, overwrite=args.overwrite)
    report = run_demo(args.out, seed=args.seed, keep_bags=args.keep_bags, overwrite=args.overwrite)
    print()
    print(report.table())
    print(
        f"\noutputs and pictures: {report.out_dir}; the table explained, with the key pictures: "
        f"{report.out_dir / 'report.md'}"
    )
    return 0
