"""``thermomap acquire INPUT --target T --intrinsics I --out DIR``: valid calibration pairs from a recording.

INPUT is a ROS 1 bag, a ROS 2 bag folder, or a folder of image/cloud files paired by name or time stamp.
The dataset folder ``DIR/<YYYY-MM-DD_HH-MM-SS>/`` is what ``thermomap calibrate`` reads.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

from thermomap.cli.options import add_cloud_suffix, add_kelvin_per_count, add_topic_arguments

__all__ = ["add_arguments", "run"]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "input", type=Path, help="a .bag file, a ROS 2 bag folder, or a folder of image/cloud pairs"
    )
    parser.add_argument("--target", type=Path, required=True, help="target.yml (plate or trihedron)")
    parser.add_argument(
        "--intrinsics",
        type=Path,
        required=True,
        help="the camera: thermal_intrinsics.yml (OpenCV YAML) or a ROS camera_info YAML",
    )
    parser.add_argument("--out", type=Path, required=True, help="folder to create the dataset folder in")
    parser.add_argument(
        "--max-dt-ms",
        type=float,
        default=20.0,
        help="largest time difference between a cloud and its image, milliseconds (default: %(default)g)",
    )
    add_topic_arguments(parser)
    add_cloud_suffix(
        parser,
        "what cloud file names add to the image name (folders, e.g. _full; default: detected from the file names)",
    )
    parser.add_argument(
        "--per-scan",
        action="store_true",
        help="one pair per valid scan (default: one pair per static pose, all its scans and its mean image)",
    )
    parser.add_argument(
        "--plate-points",
        choices=("inner", "inliers"),
        default="inner",
        help="plate points kept: inner (away from mixed edge returns, default) or all inliers",
    )
    parser.add_argument(
        "--max-baseline-m",
        type=float,
        default=0.5,
        help="largest distance between the two sensors, metres (identifies the target; default: %(default)g)",
    )
    parser.add_argument(
        "--prior",
        type=Path,
        default=None,
        help="a rough calibration_file.yml: its rotation decides trihedron face correspondences (default: none)",
    )
    add_kelvin_per_count(parser)
    parser.add_argument(
        "--seed", type=int, default=0, help="random seed of the plane segmentation (default: %(default)s)"
    )


def run(args: argparse.Namespace) -> int:
    from thermomap.cli.progress import bar
    from thermomap.errors import InputError
    from thermomap.limits import check_output_path
    from thermomap.pipeline.acquire import acquire, save_dataset

    check_output_path(args.out)
    if not (math.isfinite(args.max_dt_ms) and args.max_dt_ms > 0):
        raise InputError(f"--max-dt-ms must be in (0, 1000] milliseconds, got {args.max_dt_ms:g}")
    with bar("acquire", unit="step") as tick:
        acquisition = acquire(
            args.input,
            args.target,
            args.intrinsics,
            max_dt_ns=round(args.max_dt_ms * 1e6),
            per_scan=args.per_scan,
            plate_points=args.plate_points,
            max_baseline_m=args.max_baseline_m,
            prior=args.prior,
            image_topic=args.image_topic,
            cloud_topic=args.cloud_topic,
            cloud_suffix=args.cloud_suffix,
            kelvin_per_count=args.kelvin_per_count,
            seed=args.seed,
            progress=tick,
        )
    folder = save_dataset(acquisition, args.out)
    print(f"{folder}: {acquisition.summary()}")
    timings = acquisition.timings_s
    if acquisition.duration_ns > 0:
        recording_s = acquisition.duration_ns / 1e9
        print(
            f"processed {recording_s:.1f} s of recording in {timings['total']:.1f} s "
            f"({recording_s / max(timings['total'], 1e-9):.2f}x real time; "
            f"{1000 * timings['segmentation_per_scan']:.0f} ms segmentation per scan)"
        )
    return 0
