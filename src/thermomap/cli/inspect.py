"""``thermomap inspect PATH``: summarise a bag, cloud, image, calibration or target file.

A quick way to check that a file is what it should be; bad files give one line and exit 2.
"""

from __future__ import annotations

import argparse
from pathlib import Path

__all__ = ["add_arguments", "run"]

_CLOUD = {".pcd", ".ply"}
_IMAGE = {".png", ".tif", ".tiff", ".jpg", ".jpeg"}
_YAML = {".yml", ".yaml"}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("path", type=Path, help="a .bag file, a ROS 2 bag folder, .pcd/.ply, image, or .yml")
    parser.add_argument(
        "--image-topic",
        default=None,
        help="image topic to decode (bags; default /camnode/image_raw if present)",
    )
    parser.add_argument(
        "--cloud-topic",
        default=None,
        help="cloud topic to decode (bags; default /velodyne_points if present)",
    )


def _is_bag(path: Path) -> bool:
    return path.suffix == ".bag" or (path.is_dir() and (path / "metadata.yaml").exists())


def _summarise_bag(args: argparse.Namespace) -> list[str]:
    import numpy as np

    from thermomap.io.bags import BagReader

    lines = []
    with BagReader(args.path) as bag:
        topics = bag.topics()
        for topic, msgtype in sorted(topics.items()):
            lines.append(f"{topic}: {msgtype}, {bag.message_count(topic)} messages")
        # An explicitly requested topic must exist (the reader names the topics there are).
        image_topic = args.image_topic or ("/camnode/image_raw" if "/camnode/image_raw" in topics else None)
        cloud_topic = args.cloud_topic or ("/velodyne_points" if "/velodyne_points" in topics else None)
        if image_topic is not None:
            frame = next(iter(bag.images(image_topic)))
            lines.append(
                f"first image: {frame.width}x{frame.height} {frame.encoding}, stamp {frame.stamp_ns} ns"
            )
            if frame.is_radiometric:
                kelvin = frame.temperature_k()
                lines.append(f"  temperature {np.nanmin(kelvin):.2f} .. {np.nanmax(kelvin):.2f} K")
        if cloud_topic is not None:
            cloud = next(iter(bag.clouds(cloud_topic)))
            lines.append(
                f"first cloud: {len(cloud)} points, fields {sorted(cloud.fields)}, stamp {cloud.stamp_ns} ns"
            )
    return lines


def _summarise_cloud(path: Path) -> list[str]:
    import numpy as np

    from thermomap.io.clouds import read_cloud

    cloud = read_cloud(path)
    lo, hi = (
        (cloud.points.min(axis=0), cloud.points.max(axis=0)) if len(cloud) else (np.zeros(3), np.zeros(3))
    )
    return [
        f"{len(cloud)} points, fields {sorted(cloud.fields)}",
        f"bounds x {lo[0]:.3f}..{hi[0]:.3f}  y {lo[1]:.3f}..{hi[1]:.3f}  z {lo[2]:.3f}..{hi[2]:.3f} m",
    ]


def _summarise_image(path: Path) -> list[str]:
    import numpy as np

    from thermomap.io.images import read_image

    frame = read_image(path)
    lines = [f"{frame.width}x{frame.height} {frame.encoding} ({frame.image.dtype})"]
    if frame.is_radiometric:
        kelvin = frame.temperature_k()
        lines.append(f"temperature {np.nanmin(kelvin):.2f} .. {np.nanmax(kelvin):.2f} K")
    return lines


def _summarise_yaml(path: Path) -> list[str]:
    import yaml

    from thermomap.errors import InputError

    text = path.read_text(encoding="utf-8", errors="replace")
    if text.lstrip().startswith("%YAML"):
        from thermomap.io.calibration_file import read_calibration

        calib = read_calibration(path)
        intr = calib.intrinsics
        lines = [
            f"{intr.model} camera {intr.width}x{intr.height}: fx {intr.fx:.2f} fy {intr.fy:.2f} "
            f"cx {intr.cx:.2f} cy {intr.cy:.2f}, dist {[round(float(d), 5) for d in intr.dist]}"
        ]
        if calib.T_cam_lidar is not None:
            t = calib.T_cam_lidar[:3, 3]
            lines.append(f"T_cam_lidar translation ({t[0]:.4f}, {t[1]:.4f}, {t[2]:.4f}) m")
        return lines
    try:
        content = yaml.safe_load(text)
    except yaml.YAMLError as err:
        mark = getattr(err, "problem_mark", None)
        where = f" at line {mark.line + 1}" if mark is not None else ""
        raise InputError(f"malformed YAML{where}", path) from err
    if not isinstance(content, dict):
        raise InputError("expected a YAML mapping", path)
    if "type" in content:
        from thermomap.targets import load_target

        return [repr(load_target(path))]
    if "camera_matrix" in content or {"K", "D"} <= content.keys():
        from thermomap.io.camera_info import read_camera_info

        intr = read_camera_info(path)
        return [
            f"{intr.model} camera {intr.width}x{intr.height}: K {intr.K.tolist()}, dist {intr.dist.tolist()}"
        ]
    raise InputError("not a calibration, camera_info or target file", path)


def run(args: argparse.Namespace) -> int:
    from thermomap.errors import InputError

    path: Path = args.path
    if not path.exists():
        raise InputError("no such file or folder", path)
    suffix = path.suffix.lower()
    if _is_bag(path):
        lines = _summarise_bag(args)
    elif suffix in _CLOUD:
        lines = _summarise_cloud(path)
    elif suffix in _IMAGE:
        lines = _summarise_image(path)
    elif suffix in _YAML:
        lines = _summarise_yaml(path)
    else:
        raise InputError(
            "unknown kind of file (expected .bag, a ROS 2 bag folder, .pcd, .ply, image or .yml)", path
        )
    print(f"{path}:")
    for line in lines:
        print(f"  {line}")
    return 0
