"""``thermomap check INPUT --calibration calibration_file.yml``: is the calibration still right? (no target)"""

from __future__ import annotations

import argparse
from pathlib import Path

from thermomap.cli.options import add_cloud_suffix, add_kelvin_per_count, add_topic_arguments
from thermomap.limits import CHECK_TOLERANCE_DEG, CHECK_TOLERANCE_M

__all__ = ["add_arguments", "run"]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "input", type=Path, help="a ROS 1/2 bag, or a folder of images and clouds paired by stem"
    )
    parser.add_argument(
        "--calibration", type=Path, required=True, help="calibration_file.yml (intrinsics + extrinsic)"
    )
    parser.add_argument(
        "--picture", type=Path, default=None, help="also draw the edge alignment to this PNG (default: none)"
    )
    add_topic_arguments(parser)
    parser.add_argument(
        "--max-dt-ms",
        type=float,
        default=30.0,
        help="largest image-cloud time difference, milliseconds (default: %(default)g)",
    )
    parser.add_argument(
        "--max-frames",
        type=int,
        default=60,
        help="frames used, evenly spread over the recording, 7-10000 (default: %(default)d)",
    )
    parser.add_argument(
        "--tolerance-deg",
        type=float,
        default=CHECK_TOLERANCE_DEG,
        help="drifts below this rotation are not reported, degrees (default: %(default)g)",
    )
    parser.add_argument(
        "--tolerance-mm",
        type=float,
        default=1000.0 * CHECK_TOLERANCE_M,
        help="drifts below this translation are not reported, millimetres (default: %(default)g)",
    )
    add_kelvin_per_count(parser)
    add_cloud_suffix(parser)


def run(args: argparse.Namespace) -> int:
    """Exit 0 when the calibration is consistent with the recording, 1 when it has drifted."""
    from thermomap.errors import InputError
    from thermomap.limits import check_number

    check_number("--max-dt-ms", args.max_dt_ms, 0.0, 1000.0, unit="ms")
    check_number("--max-frames", args.max_frames, 7, 10000, lo_open=False)
    check_number("--tolerance-deg", args.tolerance_deg, 0.0, 10.0, unit="deg")
    check_number("--tolerance-mm", args.tolerance_mm, 0.0, 1000.0, unit="mm")
    check_number("--kelvin-per-count", args.kelvin_per_count, 0.0, 1000.0, unit="K/count")
    if not args.calibration.exists():
        raise InputError("no such file", args.calibration)
    if not args.input.exists():
        raise InputError("no such file or folder", args.input)
    from thermomap.pipeline.check import CheckOptions, check_recording

    options = CheckOptions(
        image_topic=args.image_topic,
        cloud_topic=args.cloud_topic,
        max_dt_ns=round(args.max_dt_ms * 1e6),
        cloud_suffix=args.cloud_suffix,
        kelvin_per_count=args.kelvin_per_count,
        max_frames=args.max_frames,
        tolerance_deg=args.tolerance_deg,
        tolerance_m=args.tolerance_mm / 1000.0,
    )
    result = check_recording(args.input, args.calibration, options, args.picture)
    for line in result.summary_lines():
        print(line)
    for p in result.pictures:
        print(f"picture: {p}")
    return 0 if result.health.consistent else 1
