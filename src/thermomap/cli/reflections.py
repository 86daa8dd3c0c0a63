"""``thermomap reflections INPUT --target target.yml --out OUT``: remove moving thermal reflections.

INPUT is a bag (the image topic is read) with frames of a ``marked_plate`` target. Registration by
the plate's markers (default), or with ``--registration lidar`` by the 3D model: the plate's pose from
each LiDAR scan (``--cloud-topic``) and the LiDAR-camera calibration (``--calibration`` with
``extrinsicRotTrans``; scans corrected for its per-laser range offsets when it has them), interpolated to
each image's stamp, then refined per frame by aligning the
plate's own thermal texture to the first frame (``--refine ecc``, default; ``none``: LiDAR only); no
markers needed. Writes
``OUT/corrected/<stamp_ns>.png`` (16-bit, the input's encoding), ``OUT/masks/<stamp_ns>.png``,
``OUT/before_after.png`` and, with ``--bag``, ``OUT/corrected.bag`` with the corrected image topic.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from thermomap.cli.options import add_topic_arguments

__all__ = ["add_arguments", "run"]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("input", type=Path, help="a .bag file or ROS 2 bag folder with thermal frames")
    parser.add_argument("--target", type=Path, required=True, help="target.yml of a marked_plate")
    parser.add_argument("--out", type=Path, required=True, help="output folder (must not exist)")
    parser.add_argument(
        "--calibration",
        type=Path,
        default=None,
        help="intrinsics or calibration .yml (default: none, no lens distortion)",
    )
    parser.add_argument(
        "--method",
        choices=("envelope", "paper"),
        default="envelope",
        help="remover: envelope or the paper's two moving averages (default: %(default)s)",
    )
    parser.add_argument("--w-fast", type=float, default=None, help="paper: weight of I_avg1 (default: 0.3)")
    parser.add_argument("--w-slow", type=float, default=None, help="paper: weight of I_avg2 (default: 0.1)")
    parser.add_argument(
        "--threshold-k", type=float, default=None, help="mask threshold, kelvin (default: 0.15)"
    )
    parser.add_argument("--window", type=int, default=None, help="envelope: frames (default: 24)")
    parser.add_argument(
        "--edge-px",
        type=float,
        default=None,
        help="registration tolerance at edges, reference px (default: 0.5)",
    )
    parser.add_argument(
        "--tolerance-px",
        type=int,
        default=None,
        help="envelope: frame-to-frame registration error tolerated on the texture, reference px (default: 2)",
    )
    parser.add_argument(
        "--polarity",
        choices=("warm", "cold", "both"),
        default="warm",
        help="envelope: reflections to remove; both: warm and cold, each on a pixel for less than half "
        "the window (default: %(default)s)",
    )
    parser.add_argument(
        "--registration",
        choices=("markers", "lidar"),
        default="markers",
        help="markers: find the plate's markers per frame; lidar: plate pose from the clouds (needs --calibration; "
        "default: %(default)s)",
    )
    parser.add_argument(
        "--refine",
        choices=("ecc", "none"),
        default="ecc",
        help="--registration lidar: refine by the plate's texture (ecc) or use the LiDAR pose as is (none; "
        "default: %(default)s)",
    )
    add_topic_arguments(parser, where="the bag", cloud_use="--registration lidar")
    parser.add_argument("--bag", action="store_true", help="also write OUT/corrected.bag")


def run(args: argparse.Namespace) -> int:
    from thermomap.cli.progress import bar
    from thermomap.pipeline.reflections import remove_reflections

    with bar("reflections", unit="frame") as tick:
        run = remove_reflections(
            args.input,
            args.target,
            args.out,
            calibration=args.calibration,
            method=args.method,
            w_fast=args.w_fast,
            w_slow=args.w_slow,
            threshold_k=args.threshold_k,
            window=args.window,
            edge_px=args.edge_px,
            tolerance_px=args.tolerance_px,
            polarity=args.polarity,
            registration=args.registration,
            refine=args.refine,
            image_topic=args.image_topic,
            cloud_topic=args.cloud_topic,
            bag=args.bag,
            progress=tick,
        )
    print(run.summary())
    return 0 if run.written else 1
