"""Synchronised (image, cloud) pairs from a bag or a folder, and sensor poses from /tf or a TUM file."""

from __future__ import annotations

from collections import Counter, deque
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from thermomap.acquisition.sync import nearest_stamps
from thermomap.errors import InputError
from thermomap.geometry import PoseTrack, Transform, rotation_from_quat_xyzw
from thermomap.io.bags import BagReader, is_bag
from thermomap.io.clouds import read_cloud
from thermomap.io.folders import pair_folder
from thermomap.io.images import read_image
from thermomap.radiometry.flir import FlirSettings
from thermomap.topics import DEFAULT_CLOUD_TOPIC, DEFAULT_IMAGE_TOPIC
from thermomap.types import PointCloud, ThermalFrame, physical_kelvin

__all__ = ["SyncedPair", "load_tum", "poses_from_bag", "synced_pairs"]


@dataclass(frozen=True)
class SyncedPair:
    """A cloud and the image nearest to it in time; ``image_path`` and ``cloud_path``: their files (folders)."""

    index: int
    cloud: PointCloud
    frame: ThermalFrame
    dt_ns: int
    image_path: Path | None = None
    cloud_path: Path | None = None


def synced_pairs(
    source: Path,
    *,
    image_topic: str = DEFAULT_IMAGE_TOPIC,
    cloud_topic: str = DEFAULT_CLOUD_TOPIC,
    max_dt_ns: int = 30_000_000,
    cloud_suffix: str | None = None,
    kelvin_per_count: float = 0.01,
    flir_settings: FlirSettings | None = None,
    capture_ns: Callable[[PointCloud], int] | None = None,
) -> Iterator[SyncedPair]:
    """Pair each cloud with the nearest image within ``max_dt_ns`` (clouds without one are skipped).

    ``capture_ns`` gives the time a cloud is compared with the image stamps (for a moving sensor: when
    its points in the camera's view were captured); default its stamp. ``dt_ns`` is the image stamp
    minus that time.

    A bag is read twice: once for the stamps, then once in receive order, holding an image only
    until the last cloud paired with it is out (memory is bounded by the receive-order lag, not by
    the recording's length). A folder is paired by file stem; its FLIR radiometric files are converted with
    their own stored constants and settings, with ``flir_settings`` replacing some of them.
    """
    if not source.exists():
        raise InputError("no such file or folder", source)
    if source.is_dir() and not is_bag(source):
        for k, pair in enumerate(pair_folder(source, cloud_suffix=cloud_suffix)):
            cloud = read_cloud(pair.cloud_path)
            if len(cloud) == 0:
                raise InputError(
                    "holds no valid point (none, or every one NaN, infinite or at 0)", pair.cloud_path
                )
            frame = read_image(pair.image_path, kelvin_per_count, flir_settings=flir_settings)
            if frame.is_radiometric:
                physical_kelvin(frame.temperature_k(), pair.image_path)
            yield SyncedPair(k, cloud, frame, 0, pair.image_path, pair.cloud_path)
        return
    with BagReader(source) as bag:
        image_stamps = np.array([f.stamp_ns for f in bag.images(image_topic)], dtype=np.int64)
        stamps, captures = [], []
        for c in bag.clouds(cloud_topic):
            stamps.append(c.stamp_ns)
            captures.append(c.stamp_ns if capture_ns is None else capture_ns(c))
        cloud_stamps = np.array(stamps, dtype=np.int64)
        capture = dict(zip(stamps, captures, strict=True))
        match, _ = nearest_stamps(np.array(captures, dtype=np.int64), image_stamps, max_dt_ns)
        image_of_cloud = {
            int(c): int(image_stamps[j]) for c, j in zip(cloud_stamps, match, strict=True) if j >= 0
        }
        uses = Counter(image_of_cloud.values())
        # One pass in receive order: keep only the images some cloud needs, until their last cloud is out.
        frames: dict[int, ThermalFrame] = {}
        waiting: deque[PointCloud] = deque()
        k = 0
        for message in bag.messages([image_topic, cloud_topic], kelvin_per_count=kelvin_per_count):
            item = message.message
            if message.topic == image_topic and isinstance(item, ThermalFrame) and item.stamp_ns in uses:
                frames[item.stamp_ns] = item
            elif (
                message.topic == cloud_topic
                and isinstance(item, PointCloud)
                and item.stamp_ns in image_of_cloud
            ):
                waiting.append(item)
            while waiting and image_of_cloud[waiting[0].stamp_ns] in frames:
                cloud = waiting.popleft()
                t = image_of_cloud[cloud.stamp_ns]
                frame = frames[t]
                uses[t] -= 1
                if uses[t] == 0:
                    del frames[t]
                yield SyncedPair(k, cloud, frame, t - capture[cloud.stamp_ns])
                k += 1


def poses_from_bag(path: Path, child_frame: str) -> PoseTrack:
    """Poses of ``child_frame`` (e.g. ``velodyne``) from ``/tf`` of a bag (one parent)."""
    records = []
    with BagReader(path) as bag:
        if "/tf" not in bag.topics():
            raise InputError("no /tf topic for --poses tf; give a TUM trajectory file instead", path)
        records = [r for r in bag.transforms(("/tf",)) if r.child == child_frame]
    if not records:
        raise InputError(f"/tf has no transform to frame {child_frame!r}", path)
    records.sort(key=lambda r: r.stamp_ns)
    return PoseTrack.from_samples(
        [r.stamp_ns for r in records],
        [Transform.from_matrix(r.T) for r in records],
        frame_id=records[0].parent,
    )


def load_tum(path: Path) -> PoseTrack:
    """A TUM trajectory: ``timestamp tx ty tz qx qy qz qw`` per line (seconds, metres), ``#`` comments."""
    try:
        data = np.loadtxt(path, comments="#", ndmin=2)
    except (OSError, ValueError) as err:
        raise InputError(f"not a TUM trajectory ({err})", path) from err
    if data.shape[1] != 8 or data.shape[0] == 0:
        raise InputError(f"a TUM trajectory has 8 columns per line, got {data.shape[1]}", path)
    order = np.argsort(data[:, 0])
    data = data[order]
    try:
        poses = [Transform(rotation_from_quat_xyzw(row[4:8]), row[1:4]) for row in data]
    except ValueError as err:
        raise InputError(f"bad quaternion ({err})", path) from err
    return PoseTrack.from_samples(np.round(data[:, 0] * 1e9).astype(np.int64), poses)
