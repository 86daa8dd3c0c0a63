"""``thermomap calibrate DATASET --out calibration_file.yml``: the LiDAR→camera extrinsic of a dataset.

Writes ``calibration_file.yml`` (contract format), a ROS launch snippet beside it
(``<name>.launch``: ``static_transform_publisher`` with the pose of the camera in the LiDAR frame) and
PNG overlays of LiDAR points over a few pairs' images (``<name>_overlay_<pair>.png``). A degenerate set
of poses is refused (exit 1) with the weak direction named.

``--ring-offsets`` also estimates one range offset per VLP-16 laser ring with the extrinsic
(:mod:`thermomap.calib.ring_offsets`; no common offset and no linear trend in elevation, those stay in
the extrinsic), prints them and writes them as ``lidarRingRangeOffsets``; the extrinsic then applies to
the corrected points, and the overlays show those. Points off every laser elevation, or too few rings with
enough points, are refused (exit 2).
"""

from __future__ import annotations

import argparse
from pathlib import Path

__all__ = ["add_arguments", "run"]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "dataset", type=Path, help="the dataset folder thermomap acquire wrote (or its --out folder)"
    )
    parser.add_argument("--out", type=Path, required=True, help="calibration_file.yml to write")
    parser.add_argument(
        "--leave-one-out", action="store_true", help="re-solve with each pair left out and report the spread"
    )
    parser.add_argument(
        "--overlays",
        type=int,
        default=3,
        help="number of pairs to draw LiDAR-over-image overlays of (default 3; 0: none)",
    )
    parser.add_argument(
        "--camera-sigmas",
        action="store_true",
        help="trust the camera planes' PnP standard deviations alone (default: they are per-plane floors, with a "
        "common camera-plane error estimated from the residuals on top, which also covers intrinsic errors)",
    )
    parser.add_argument(
        "--ring-offsets",
        action="store_true",
        help="also estimate one range offset per LiDAR laser ring with the extrinsic (VLP-16; rings from the "
        "points' elevations) and store them in the calibration file",
    )
    parser.add_argument(
        "--overwrite",
        action="store_true",
        help="replace an existing --out and the .launch beside it (default: refuse them)",
    )
    parser.add_argument(
        "--parent-frame", default=None, help="LiDAR frame id (default: the recording's, or velodyne)"
    )
    parser.add_argument(
        "--child-frame", default=None, help="camera frame id (default: the recording's, or thermal_camera)"
    )


def run(args: argparse.Namespace) -> int:
    from thermomap.acquisition.dataset import read_dataset
    from thermomap.errors import InputError
    from thermomap.pipeline.calibrate import calibrate, check_calibration_out, save_calibration

    if args.overlays < 0:
        raise InputError(f"--overlays must be >= 0, got {args.overlays}")
    check_calibration_out(args.out, args.overwrite)  # at once, before reading the dataset
    dataset = read_dataset(args.dataset)
    calibration = calibrate(
        dataset,
        ring_offsets=args.ring_offsets,
        leave_one_out=args.leave_one_out,
        camera_sigmas=args.camera_sigmas,
        parent_frame=args.parent_frame,
        child_frame=args.child_frame,
    )
    saved = save_calibration(calibration, args.out, dataset, overlays=args.overlays, overwrite=args.overwrite)
    skipped = [p.pair_id for p in dataset.pairs if p.status == "rejected"]
    tf = calibration.static_transform()
    print(f"{args.out}: {len(dataset.usable_pairs)} pairs from {dataset.root}")
    if skipped:
        print(f"  skipped {len(skipped)} pair(s) rejected in review: {', '.join(skipped)}")
    for line in calibration.summary_lines():
        print(f"  {line}")
    print(f"  {tf.explanation()}")
    print(f"  {tf.ros1_command()}")
    print(f"  {tf.ros2_command()}")
    print(f"  launch snippet: {saved.launch_file}")
    if saved.overlays:
        print(f"  overlays: {', '.join(str(p) for p in saved.overlays)}")
    return 0
