"""``thermomap map INPUT --calibration calibration_file.yml --out OUT``: temperatures for every LiDAR point."""

from __future__ import annotations

import argparse
from pathlib import Path

from thermomap.cli.options import (
    add_cloud_suffix,
    add_flir_settings,
    add_kelvin_per_count,
    add_topic_arguments,
)

__all__ = ["add_arguments", "run"]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "input",
        type=Path,
        help="a ROS 1/2 bag, or a folder of images (FLIR radiometric JPEGs and FFF too) and clouds paired by stem",
    )
    parser.add_argument(
        "--calibration", type=Path, required=True, help="calibration_file.yml (intrinsics + extrinsic)"
    )
    parser.add_argument("--out", type=Path, required=True, help="output folder (must not exist)")
    add_topic_arguments(parser)
    parser.add_argument(
        "--max-dt-ms",
        type=float,
        default=30.0,
        help="largest image-cloud time difference, milliseconds (default: %(default)g)",
    )
    parser.add_argument(
        "--range",
        nargs=2,
        type=float,
        metavar=("LO_K", "HI_K"),
        help="fixed colour range, kelvin (default: the 1st-99th percentiles of the first 10 frames)",
    )
    parser.add_argument(
        "--format",
        choices=("pcd", "ply", "bag"),
        default="pcd",
        help="per-frame output (default: %(default)s)",
    )
    parser.add_argument("--no-occlusion", action="store_true", help="naive projection (no depth test)")
    parser.add_argument("--fuse", action="store_true", help="also fuse all frames into one voxel map")
    parser.add_argument(
        "--poses", default=None, help="'tf' (the bag's /tf, default) or a TUM trajectory file"
    )
    parser.add_argument(
        "--deskew",
        choices=("auto", "on", "off"),
        default="auto",
        help="motion compensation: every point moved from its own capture time to the image's exposure, "
        "images paired by when the camera's view was scanned; auto = when the clouds carry per-point "
        "times (default: %(default)s)",
    )
    parser.add_argument(
        "--trajectory",
        default="auto",
        help="the LiDAR's path for --deskew: 'tf' (the bag's /tf, fixed frame -> cloud frame), 'odometry' "
        "(estimated from the clouds, KISS-ICP), a TUM file, or 'auto' = tf if present, else odometry "
        "(default: %(default)s)",
    )
    parser.add_argument(
        "--stamp-at",
        choices=("start", "end"),
        default="start",
        help="what the clouds' relative per-point times (Velodyne time, Ouster t, Livox offset_time) are "
        "relative to: the stamp is the sweep's start, or the time of its last point (default: %(default)s)",
    )
    parser.add_argument(
        "--voxel-m",
        type=float,
        default=0.05,
        help="voxel size of the fused map, metres, 0.001-100 (default: %(default)g)",
    )
    add_kelvin_per_count(parser)
    add_flir_settings(parser)
    add_cloud_suffix(parser)


def run(args: argparse.Namespace) -> int:
    from thermomap.errors import InputError

    # Refuse at once, before the slow imports of the pipeline (map_recording checks them again).
    from thermomap.limits import MAX_KELVIN, MAX_VOXEL_M, MIN_VOXEL_M, check_number, check_output_path

    if check_output_path(args.out).exists():
        raise InputError("exists already (choose another --out)", args.out)
    check_number("--max-dt-ms", args.max_dt_ms, 0.0, 1000.0, unit="ms")
    check_number("--voxel-m", args.voxel_m, MIN_VOXEL_M, MAX_VOXEL_M, lo_open=False, unit="m")
    check_number("--kelvin-per-count", args.kelvin_per_count, 0.0, 1000.0, unit="K/count")
    if args.range is not None:
        check_number("--range LO", args.range[0], 0.0, MAX_KELVIN, unit="K")
        check_number("--range HI", args.range[1], args.range[0], MAX_KELVIN, unit="K")
    if not args.calibration.exists():
        raise InputError("no such file", args.calibration)
    from thermomap.cli.progress import bar
    from thermomap.pipeline.mapping import MapRunOptions, map_recording

    options = MapRunOptions(
        image_topic=args.image_topic,
        cloud_topic=args.cloud_topic,
        max_dt_ns=round(args.max_dt_ms * 1e6),
        occlusion=not args.no_occlusion,
        range_k=tuple(args.range) if args.range else None,
        cloud_format=args.format,
        fuse=args.fuse,
        poses=args.poses,
        voxel_m=args.voxel_m,
        kelvin_per_count=args.kelvin_per_count,
        cloud_suffix=args.cloud_suffix,
        flir_settings=args.flir_settings,
        deskew=args.deskew,
        trajectory=args.trajectory,
        stamp_at=args.stamp_at,
    )
    with bar("map", unit="frame") as tick:
        result = map_recording(args.input, args.calibration, args.out, options, tick)
    c = result.counts
    lo, hi = result.range_k or (float("nan"), float("nan"))
    print(f"{result.out_dir}: {result.frames} frames mapped, colour range {lo:.2f}-{hi:.2f} K")
    print("  points: " + ", ".join(f"{k} {v}" for k, v in c.items()))
    if result.trajectory:
        print(f"  motion compensated with the trajectory from {result.trajectory}")
    if result.ring_offsets_applied:
        print(f"  per-laser range offsets of the calibration applied on {result.ring_offsets_applied} rings")
    if options.fuse:
        print(
            f"  fused map: {result.fused_voxels} voxels of {options.voxel_m:g} m -> {result.out_dir / 'fused_map.ply'}"
        )
    for p in result.pictures:
        print(f"  picture: {p}")
    return 0
