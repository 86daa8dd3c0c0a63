"""What a file holds, in a few lines: a bag, a cloud, an image, a calibration, camera_info or target file.

:func:`describe_file` is what ``thermomap inspect`` prints: a quick way to check that a file is what it
should be; a bad file raises :class:`~thermomap.errors.InputError` naming it.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import yaml

from thermomap.errors import InputError
from thermomap.io.bags import BagReader, is_bag
from thermomap.io.calibration_file import read_calibration
from thermomap.io.camera_info import read_camera_info
from thermomap.io.clouds import read_cloud
from thermomap.io.images import read_image
from thermomap.targets import load_target
from thermomap.topics import DEFAULT_CLOUD_TOPIC, DEFAULT_IMAGE_TOPIC

__all__ = ["describe_file"]

_CLOUD = {".pcd", ".ply"}
_IMAGE = {".png", ".tif", ".tiff", ".jpg", ".jpeg"}
_YAML = {".yml", ".yaml"}


def describe_file(
    path: str | os.PathLike[str], *, image_topic: str | None = None, cloud_topic: str | None = None
) -> list[str]:
    """A few lines on what ``path`` holds.

    Parameters
    ----------
    path
        A ``.bag`` file or ROS 2 bag folder (its topics, the first image and cloud), a ``.pcd``/``.ply`` cloud,
        an image, or a ``.yml`` calibration, camera_info or target file.
    image_topic, cloud_topic
        Bags: the topics to decode the first message of (default: the seed's topics when present); a topic
        asked for must exist.

    Raises
    ------
    InputError
        Missing, unknown or malformed file.
    """
    p = Path(path)
    if not p.exists():
        raise InputError("no such file or folder", p)
    suffix = p.suffix.lower()
    if is_bag(p):
        return _summarise_bag(p, image_topic, cloud_topic)
    if suffix in _CLOUD:
        return _summarise_cloud(p)
    if suffix in _IMAGE:
        return _summarise_image(p)
    if suffix in _YAML:
        return _summarise_yaml(p)
    raise InputError("unknown kind of file (expected .bag, a ROS 2 bag folder, .pcd, .ply, image or .yml)", p)


def _summarise_bag(path: Path, image_topic: str | None, cloud_topic: str | None) -> list[str]:
    lines = []
    with BagReader(path) as bag:
        topics = bag.topics()
        for topic, msgtype in sorted(topics.items()):
            lines.append(f"{topic}: {msgtype}, {bag.message_count(topic)} messages")
        # An explicitly requested topic must exist (the reader names the topics there are).
        image_topic = image_topic or (DEFAULT_IMAGE_TOPIC if DEFAULT_IMAGE_TOPIC in topics else None)
        cloud_topic = cloud_topic or (DEFAULT_CLOUD_TOPIC if DEFAULT_CLOUD_TOPIC in topics else None)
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
    cloud = read_cloud(path)
    lo, hi = (
        (cloud.points.min(axis=0), cloud.points.max(axis=0)) if len(cloud) else (np.zeros(3), np.zeros(3))
    )
    return [
        f"{len(cloud)} points, fields {sorted(cloud.fields)}",
        f"bounds x {lo[0]:.3f}..{hi[0]:.3f}  y {lo[1]:.3f}..{hi[1]:.3f}  z {lo[2]:.3f}..{hi[2]:.3f} m",
    ]


def _summarise_image(path: Path) -> list[str]:
    frame = read_image(path)
    lines = [f"{frame.width}x{frame.height} {frame.encoding} ({frame.image.dtype})"]
    if frame.is_radiometric:
        kelvin = frame.temperature_k()
        lines.append(f"temperature {np.nanmin(kelvin):.2f} .. {np.nanmax(kelvin):.2f} K")
    return lines


def _summarise_yaml(path: Path) -> list[str]:
    text = path.read_text(encoding="utf-8", errors="replace")
    if text.lstrip().startswith("%YAML"):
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
        return [repr(load_target(path))]
    if "camera_matrix" in content or {"K", "D"} <= content.keys():
        intr = read_camera_info(path)
        return [
            f"{intr.model} camera {intr.width}x{intr.height}: K {intr.K.tolist()}, dist {intr.dist.tolist()}"
        ]
    raise InputError("not a calibration, camera_info or target file", path)
