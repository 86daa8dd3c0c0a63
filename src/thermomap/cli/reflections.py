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
from typing import Any

from thermomap.topics import DEFAULT_CLOUD_TOPIC, DEFAULT_IMAGE_TOPIC

__all__ = ["add_arguments", "run"]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("input", type=Path, help="a .bag file or ROS 2 bag folder with thermal frames")
    parser.add_argument("--target", type=Path, required=True, help="target.yml of a marked_plate")
    parser.add_argument("--out", type=Path, required=True, help="output folder (must not exist)")
    parser.add_argument("--calibration", type=Path, default=None, help="intrinsics or calibration .yml")
    parser.add_argument("--method", choices=("envelope", "paper"), default="envelope", help="remover")
    parser.add_argument("--w-fast", type=float, default=None, help="paper: weight of I_avg1 (0.3)")
    parser.add_argument("--w-slow", type=float, default=None, help="paper: weight of I_avg2 (0.1)")
    parser.add_argument("--threshold-k", type=float, default=None, help="mask threshold, kelvin")
    parser.add_argument("--window", type=int, default=None, help="envelope: frames (24)")
    parser.add_argument(
        "--edge-px", type=float, default=None, help="registration tolerance at edges, reference px (0.5)"
    )
    parser.add_argument(
        "--registration",
        choices=("markers", "lidar"),
        default="markers",
        help="markers: find the plate's markers per frame; lidar: plate pose from the clouds (needs --calibration)",
    )
    parser.add_argument(
        "--refine",
        choices=("ecc", "none"),
        default="ecc",
        help="--registration lidar: refine by the plate's texture (ecc) or use the LiDAR pose as is (none)",
    )
    parser.add_argument("--image-topic", default=DEFAULT_IMAGE_TOPIC, help="image topic")
    parser.add_argument(
        "--cloud-topic", default=DEFAULT_CLOUD_TOPIC, help="cloud topic (--registration lidar)"
    )
    parser.add_argument("--bag", action="store_true", help="also write OUT/corrected.bag")


def run(args: argparse.Namespace) -> int:
    from thermomap.camera import camera_from_intrinsics
    from thermomap.errors import InputError
    from thermomap.io import BagReader, BagWriter, atomic_dir, read_calibration, write_png8
    from thermomap.reflection import ReflectionPipeline, TextureAligner, make_remover
    from thermomap.targets import MarkedPlateTarget, load_target

    if args.out.exists():
        raise InputError("exists already (choose another --out)", args.out)
    target = load_target(args.target)
    if not isinstance(target, MarkedPlateTarget):
        raise InputError(f"expected a marked_plate target, got {type(target).__name__}", args.target)
    camera = None
    calibration = None
    if args.calibration is not None:
        calibration = read_calibration(args.calibration)
        camera = camera_from_intrinsics(calibration.intrinsics)
    if args.registration == "lidar" and (calibration is None or calibration.T_cam_lidar is None):
        raise InputError("--registration lidar needs --calibration with extrinsicRotTrans", args.calibration)
    try:
        remover = make_remover(
            args.method,
            w_fast=args.w_fast,
            w_slow=args.w_slow,
            threshold_k=args.threshold_k,
            window=args.window,
            edge_px=args.edge_px,
        )
    except ValueError as err:
        raise InputError(str(err)) from err
    with BagReader(args.input) as bag:
        track = None
        m_per_px = None
        if args.registration == "lidar":
            assert calibration is not None and calibration.T_cam_lidar is not None
            track, m_per_px = _pose_track(bag, args.cloud_topic, target, calibration, args)
    aligner = TextureAligner() if track is not None and args.refine == "ecc" else None
    pipe = ReflectionPipeline(target, remover, camera=camera, m_per_px=m_per_px, aligner=aligner)
    with atomic_dir(args.out) as out, BagReader(args.input) as bag:
        (out / "corrected").mkdir()
        (out / "masks").mkdir()
        writer = BagWriter(out / "corrected.bag") if args.bag else None
        if writer is not None:
            writer.open()
        try:
            written, picture = _process(args, bag, pipe, out, writer, track)
        except BaseException:
            if writer is not None:
                writer.abort()
            raise
        if writer is not None:
            writer.close()
        if picture is not None:
            write_png8(out / "before_after.png", _before_after(*picture))
    why = "markers not found" if track is None else "no plate pose within 150 ms"
    refined = "" if aligner is None else f"; {aligner.failures} frame(s) not refined by the texture"
    print(
        f"{args.out}: {written} corrected frames, {pipe.rejected} rejected ({why}); "
        f"warm-up {remover.warmup_frames} frames{refined}"
    )
    return 0 if written else 1


def _pose_track(
    bag: Any, topic: str, target: Any, calibration: Any, args: argparse.Namespace
) -> tuple[Any, float]:
    """Plate poses from every scan of ``topic`` (corrected for the calibration's ring offsets, if it has
    any: its extrinsic holds for corrected points), and the reference pixel size of the first."""
    import numpy as np

    from thermomap.errors import InputError
    from thermomap.pipeline.lidar_corrections import ring_offset_corrector
    from thermomap.reflection import PoseTrack, plate_pose_from_cloud, reference_m_per_px

    correct = ring_offset_corrector(calibration.ring_offsets, args.calibration)
    rng = np.random.default_rng(0)
    track = PoseTrack()
    first = None
    for cloud in bag.clouds(topic):
        pose = plate_pose_from_cloud(correct(cloud, args.input), target, calibration.T_cam_lidar, rng=rng)
        if pose is not None:
            track.add(pose)
            first = pose if first is None or pose.stamp_ns < first.stamp_ns else first
    if first is None:
        raise InputError(f"no scan on {topic} shows the plate", None)
    focal_px = float(calibration.intrinsics.K[0, 0])
    return track, reference_m_per_px(first.T_cam_plate, focal_px, target.plate_size_m)


def _process(
    args: argparse.Namespace, bag: Any, pipe: Any, out: Path, writer: Any, track: Any
) -> tuple[int, Any]:
    import numpy as np

    from thermomap.cli.progress import bar
    from thermomap.errors import InputError
    from thermomap.io import write_image, write_png8
    from thermomap.reflection import homography_from_pose
    from thermomap.types import ThermalFrame

    written = 0
    picture = None
    warmup = pipe.remover.warmup_frames
    total = bag.message_count(args.image_topic)
    with bar("reflections", unit="frame") as tick:
        for i, frame in enumerate(bag.images(args.image_topic)):
            if not frame.is_radiometric:
                raise InputError(f"frames must be radiometric (mono16 or 32FC1), got {frame.encoding}")
            if track is None:
                res = pipe.process(frame.temperature_k())
            else:
                T_cam_plate = track.at(frame.stamp_ns)
                if T_cam_plate is None:
                    pipe.rejected += 1
                    res = None
                else:
                    res = pipe.process(frame.temperature_k(), homography_from_pose(T_cam_plate))
            tick(i + 1, total)
            if res is None:
                continue
            if frame.encoding == "mono16":
                counts = np.rint(res.corrected_k / frame.kelvin_per_count)
                image = np.clip(counts, 0, 65535).astype(np.uint16)
            else:
                image = res.corrected_k.astype(np.float32)
            corrected = ThermalFrame(
                image, frame.encoding, frame.stamp_ns, frame.frame_id, frame.kelvin_per_count
            )
            suffix = ".png" if frame.encoding == "mono16" else ".tiff"
            write_image(out / "corrected" / f"{frame.stamp_ns}{suffix}", corrected)
            write_png8(out / "masks" / f"{frame.stamp_ns}.png", res.mask.astype(np.uint8) * 255)
            if writer is not None:
                writer.write_image(args.image_topic, corrected)
            written += 1
            if picture is None or pipe.frames <= warmup + 1:
                picture = (frame.temperature_k(), res.corrected_k)
    return written, picture


def _before_after(before_k: Any, after_k: Any) -> Any:
    import cv2
    import numpy as np

    a, b = np.asarray(before_k, dtype=np.float32), np.asarray(after_k, dtype=np.float32)
    lo, hi = np.percentile(b, [1.0, 99.5])
    both = np.hstack([a, b])
    grey = np.clip((both - lo) / max(hi - lo, 1e-3) * 255, 0, 255).astype(np.uint8)
    return cv2.applyColorMap(grey, cv2.COLORMAP_INFERNO)
