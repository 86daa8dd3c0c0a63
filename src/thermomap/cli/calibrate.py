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
from typing import Any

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
        "--parent-frame", default=None, help="LiDAR frame id (default: the recording's, or velodyne)"
    )
    parser.add_argument(
        "--child-frame", default=None, help="camera frame id (default: the recording's, or thermal_camera)"
    )


def _spread(count: int, n: int) -> list[int]:
    """``n`` indices spread evenly over ``range(count)``."""
    if n <= 0 or count == 0:
        return []
    if n >= count:
        return list(range(count))
    return sorted({round(i * (count - 1) / (n - 1)) for i in range(n)}) if n > 1 else [count // 2]


def run(args: argparse.Namespace) -> int:
    import logging

    import numpy as np

    from thermomap.acquisition.dataset import read_dataset
    from thermomap.calib.dataset_solve import StaticTransform, calibrate_pairs, covariance_rotvec_translation
    from thermomap.errors import InputError
    from thermomap.io.atomic import atomic_write_text
    from thermomap.io.calibration_file import CalibrationFile, RingRangeOffsets, write_calibration
    from thermomap.pipeline.lidar_corrections import ring_offset_corrector
    from thermomap.report.overlay import overlay_points, write_overlay
    from thermomap.types import PointCloud

    if args.overlays < 0:
        raise InputError(f"--overlays must be >= 0, got {args.overlays}")
    if args.out.suffix.lower() not in (".yml", ".yaml"):
        raise InputError("--out must be a .yml file (calibration_file.yml)", args.out)
    if args.out.is_dir():
        raise InputError("is a folder; give the calibration file's name (calibration_file.yml)", args.out)
    dataset = read_dataset(args.dataset)
    if not dataset.pairs:
        raise InputError(
            f"the dataset holds no calibration pairs (rejected: {dataset.rejection_summary()})", dataset.root
        )
    pairs = dataset.usable_pairs
    skipped = [p.pair_id for p in dataset.pairs if p.status == "rejected"]
    if not pairs:
        raise InputError(
            f"every calibration pair was rejected in review ({', '.join(skipped)})", dataset.root
        )
    calibration = calibrate_pairs(
        [p.planes for p in pairs],
        with_leave_one_out=args.leave_one_out,
        use_camera_sigmas=args.camera_sigmas,
        ring_offsets=args.ring_offsets,
    )
    result = calibration.result
    source = dataset.manifest.get("source") or {}
    parent = args.parent_frame or str(source.get("cloud_frame_id") or "velodyne")
    child = args.child_frame or str(source.get("image_frame_id") or "thermal_camera")
    extra: dict[str, object] = {
        "pointToPlaneRmsM": float(result.rms_m),
        "stdRotationDeg": [float(v) for v in result.std_rotation_deg],
        "stdTranslationM": [float(v) for v in result.std_translation_m],
        "covarianceConvention": "(wx, wy, wz, tx, ty, tz): R_true = exp(w) R (camera frame), t in translationUnit",
        "pairs": len(pairs),
        "dataset": str(dataset.root),
        "parentFrame": parent,
        "childFrame": child,
    }
    if calibration.loo is not None:
        extra["leaveOneOutStdRotationDeg"] = [float(v) for v in calibration.loo.std_rotation_deg]
        extra["leaveOneOutStdTranslationM"] = [float(v) for v in calibration.loo.std_translation_m]
    rings = None
    if calibration.ring_offsets is not None:
        solved = calibration.ring_offsets
        offsets = solved.offsets
        rings = RingRangeOffsets(
            offsets.elevations_deg, offsets.offsets_m, offsets.std_m, offsets.counts, offsets.gauge_text()
        )
        extra["pointToPlaneRmsWithoutRingOffsetsM"] = solved.rms_before_m
    write_calibration(
        args.out,
        CalibrationFile(
            intrinsics=dataset.intrinsics,
            T_cam_lidar=result.T_cam_lidar.matrix,
            covariance=covariance_rotvec_translation(result),
            extra=extra,
            ring_offsets=rings,
        ),
    )
    tf = StaticTransform.from_calibration(result.T_cam_lidar, parent, child)
    launch = args.out.with_suffix(".launch")
    atomic_write_text(launch, tf.launch_xml())
    overlays = []
    # The extrinsic holds for ring-offset-corrected points: the overlays show those.
    correct = ring_offset_corrector(rings if args.overlays else None)
    for k in _spread(len(pairs), args.overlays):
        pair = pairs[k]
        scan = pair.read_scan()
        if scan is None:
            ring_fields: dict[str, Any] = {}
            if pair.planes.rings is not None:
                ring_fields["ring"] = np.concatenate(pair.planes.rings)
            scan = PointCloud(np.vstack(pair.planes.points_lidar), ring_fields)
        image = pair.read_image()
        if image.width != dataset.intrinsics.width or image.height != dataset.intrinsics.height:
            continue
        try:
            points = correct(scan, pair.scan or dataset.root).points
        except InputError as err:  # the file is written already; an overlay is no reason to fail
            logging.getLogger(__name__).warning(
                "overlay of pair %s without ring offsets: %s", pair.pair_id, err
            )
            points = scan.points
        picture = overlay_points(image.image, points, result.T_cam_lidar, dataset.intrinsics)
        path = args.out.with_name(f"{args.out.stem}_overlay_{pair.pair_id}.png")
        write_overlay(path, picture)
        overlays.append(path)

    print(f"{args.out}: {len(pairs)} pairs from {dataset.root}")
    if skipped:
        print(f"  skipped {len(skipped)} pair(s) rejected in review: {', '.join(skipped)}")
    for line in calibration.summary_lines():
        print(f"  {line}")
    print(f"  {tf.explanation()}")
    print(f"  {tf.ros1_command()}")
    print(f"  {tf.ros2_command()}")
    print(f"  launch snippet: {launch}")
    if overlays:
        print(f"  overlays: {', '.join(str(p) for p in overlays)}")
    return 0
