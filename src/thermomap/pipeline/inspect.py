"""What a file holds, in a few lines: a bag, a dataset folder, a cloud, an image, a calibration, camera_info or
target file.

:func:`describe_file` is what ``thermomap inspect`` prints: a quick way to check that a file is what it
should be; a bad file raises :class:`~thermomap.errors.InputError` naming it.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import yaml

from thermomap.acquisition.dataset import MANIFEST, read_dataset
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
        A ``.bag`` file or ROS 2 bag folder (its topics, the first image and cloud), a dataset folder that
        ``thermomap acquire`` wrote (its calibration pairs, target, camera and source; or the ``--out``
        folder holding it), a ``.pcd``/``.ply`` cloud, an image, or a ``.yml`` calibration, camera_info or
        target file.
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
    if p.is_dir():
        if not any((d / MANIFEST).is_file() for d in (p, *(c for c in p.iterdir() if c.is_dir()))):
            raise InputError(
                f"a folder that is neither a ROS 2 bag nor a dataset folder (no {MANIFEST}; "
                "thermomap acquire writes one)",
                p,
            )
        return _summarise_dataset(p)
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


def _summarise_dataset(path: Path) -> list[str]:
    dataset = read_dataset(path)
    lines = [] if dataset.root == path else [f"dataset {dataset.root}"]
    rejected = len(dataset.pairs) - len(dataset.usable_pairs)
    lines.append(
        f"{len(dataset.pairs)} calibration pairs, {rejected} rejected in review, "
        f"{len(dataset.usable_pairs)} used by thermomap calibrate"
    )
    summary = dataset.summary
    if "synchronised_pairs" in summary:
        lines.append(
            f"acquired from {summary['synchronised_pairs']} synchronised pairs, "
            f"{summary.get('valid_pairs', '?')} valid; left out: {dataset.rejection_summary()}"
        )
    kind = dataset.manifest.get("target", {}).get("type", "?")
    lines.append(f"target: {kind}, {dataset.target!r}")
    intr = dataset.intrinsics
    lines.append(
        f"intrinsics: {intr.model} {intr.width}x{intr.height}, fx {intr.fx:.2f} fy {intr.fy:.2f} "
        f"cx {intr.cx:.2f} cy {intr.cy:.2f}"
    )
    source = dataset.manifest.get("source")
    if isinstance(source, dict):
        where = source.get("path", "?")
        kind = source.get("kind", "recording")
        topics = ", ".join(str(source[k]) for k in ("image_topic", "cloud_topic") if source.get(k))
        lines.append(f"source: {kind} {where}" + (f" ({topics})" if topics else ""))
    elif source is not None:
        lines.append(f"source: {source}")
    created = dataset.manifest.get("created")
    if created:
        lines.append(f"created {created} by {dataset.manifest.get('generator', 'thermomap')}")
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
