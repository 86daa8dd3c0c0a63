"""Where acquisition reads from: a ROS bag (streamed, several passes) or a folder of image/cloud pairs.

Both sources number their images and clouds in the order they first yield them and can yield any subset
again by those numbers, so that acquisition never holds a whole recording in memory: a bag is read once
for the clouds and the image stamps, then again for just the images it needs.
"""

from __future__ import annotations

import os
from collections.abc import Collection, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

from thermomap.camera import Intrinsics
from thermomap.errors import InputError
from thermomap.io.bags import CLOUD_MSGTYPE, IMAGE_MSGTYPE, BagReader, is_bag
from thermomap.io.calibration_file import read_intrinsics
from thermomap.io.camera_info import read_camera_info
from thermomap.io.clouds import read_cloud
from thermomap.io.folders import FolderPair, pair_folder
from thermomap.io.images import read_image
from thermomap.topics import DEFAULT_CLOUD_TOPIC, DEFAULT_IMAGE_TOPIC
from thermomap.types import DEFAULT_KELVIN_PER_COUNT, PointCloud, ThermalFrame

__all__ = ["BagSource", "FolderSource", "RecordingSource", "StreamItem", "load_intrinsics", "open_source"]


@dataclass(frozen=True)
class StreamItem:
    """One message of the first pass: an image stamp (``frame`` is None) or a whole cloud."""

    kind: str  # "image" or "cloud"
    index: int
    stamp_ns: int
    cloud: PointCloud | None = None


class RecordingSource(Protocol):
    """What :func:`thermomap.acquisition.pipeline.acquire` reads."""

    @property
    def snapshots(self) -> bool:
        """True when the pairs are given (a folder paired by name): no timing, no neighbours."""
        ...

    def describe(self) -> dict[str, object]:
        """What to record about the source in ``dataset.yml``."""
        ...

    def stream(self) -> Iterator[StreamItem]:
        """First pass: every cloud (decoded) and every image stamp, in recording order."""
        ...

    def images_at(self, indices: Collection[int]) -> Iterator[tuple[int, ThermalFrame]]:
        """The images of the given numbers (in recording order)."""
        ...

    def clouds_at(self, indices: Collection[int]) -> Iterator[tuple[int, PointCloud]]:
        """The clouds of the given numbers (in recording order)."""
        ...

    def given_pairs(self) -> list[tuple[int, int, str]] | None:
        """Snapshots: ``(cloud index, image index, key)`` of every pair; else None."""
        ...


class BagSource:
    """A ROS 1 bag or ROS 2 bag folder with one image and one cloud topic.

    Parameters
    ----------
    path
        The bag.
    image_topic, cloud_topic
        ``sensor_msgs/Image`` and ``sensor_msgs/PointCloud2`` topics.
    kelvin_per_count
        Scale of ``mono16`` images.

    Raises
    ------
    InputError
        The bag cannot be read, or a topic is missing (the message lists the topics there are) or has the
        wrong type.
    """

    snapshots = False

    def __init__(
        self,
        path: str | os.PathLike[str],
        image_topic: str = DEFAULT_IMAGE_TOPIC,
        cloud_topic: str = DEFAULT_CLOUD_TOPIC,
        kelvin_per_count: float = DEFAULT_KELVIN_PER_COUNT,
    ) -> None:
        self.path = Path(path)
        self.image_topic = image_topic
        self.cloud_topic = cloud_topic
        self.kelvin_per_count = kelvin_per_count
        with BagReader(self.path) as bag:
            topics = bag.topics()
            for topic, msgtype, what in (
                (image_topic, IMAGE_MSGTYPE, "--image-topic"),
                (cloud_topic, CLOUD_MSGTYPE, "--cloud-topic"),
            ):
                if topic not in topics:
                    listing = ", ".join(f"{name} ({kind})" for name, kind in topics.items()) or "none"
                    raise InputError(
                        f"topic {topic} is not in the bag (choose one with {what}); topics: {listing}",
                        self.path,
                    )
                if topics[topic] != msgtype:
                    raise InputError(f"topic {topic} has type {topics[topic]}, expected {msgtype}", self.path)
            self.image_count = bag.message_count(image_topic)
            self.cloud_count = bag.message_count(cloud_topic)
            self.duration_ns = max(bag.end_ns - bag.start_ns, 0)

    def describe(self) -> dict[str, object]:
        return {
            "kind": "bag",
            "path": str(self.path),
            "image_topic": self.image_topic,
            "cloud_topic": self.cloud_topic,
            "images": self.image_count,
            "clouds": self.cloud_count,
            "kelvin_per_count": self.kelvin_per_count,
        }

    def stream(self) -> Iterator[StreamItem]:
        counts = {"image": 0, "cloud": 0}
        with BagReader(self.path) as bag:
            for msg in bag.messages(
                [self.image_topic, self.cloud_topic], kelvin_per_count=self.kelvin_per_count
            ):
                if isinstance(msg.message, PointCloud):
                    yield StreamItem("cloud", counts["cloud"], msg.stamp_ns, msg.message)
                    counts["cloud"] += 1
                elif isinstance(msg.message, ThermalFrame):
                    yield StreamItem("image", counts["image"], msg.stamp_ns)
                    counts["image"] += 1

    def images_at(self, indices: Collection[int]) -> Iterator[tuple[int, ThermalFrame]]:
        wanted = set(indices)
        if not wanted:
            return
        last = max(wanted)
        with BagReader(self.path) as bag:
            for index, frame in enumerate(bag.images(self.image_topic, self.kelvin_per_count)):
                if index in wanted:
                    yield index, frame
                if index >= last:
                    return

    def clouds_at(self, indices: Collection[int]) -> Iterator[tuple[int, PointCloud]]:
        wanted = set(indices)
        if not wanted:
            return
        last = max(wanted)
        with BagReader(self.path) as bag:
            for index, cloud in enumerate(bag.clouds(self.cloud_topic)):
                if index in wanted:
                    yield index, cloud
                if index >= last:
                    return

    def given_pairs(self) -> list[tuple[int, int, str]] | None:
        return None


class FolderSource:
    """A folder of images and clouds paired by name (``pose3.png`` with ``pose3_full.pcd``) or time stamp.

    Every pair is a snapshot: it is taken as it is, without motion checks (there are no neighbouring
    frames to compare with).

    Parameters
    ----------
    path
        The folder (searched recursively, see :func:`thermomap.io.folders.pair_folder`).
    cloud_suffix
        What cloud names add to the image name (``"_full"``); found automatically when unique.
    max_dt_ns
        For time-stamp names: the largest accepted time difference.
    kelvin_per_count
        Scale of 16-bit images.
    """

    snapshots = True

    def __init__(
        self,
        path: str | os.PathLike[str],
        cloud_suffix: str | None = None,
        max_dt_ns: int | None = None,
        kelvin_per_count: float = DEFAULT_KELVIN_PER_COUNT,
    ) -> None:
        self.path = Path(path)
        self.pairs: list[FolderPair] = pair_folder(self.path, cloud_suffix=cloud_suffix, max_dt_ns=max_dt_ns)
        self.kelvin_per_count = kelvin_per_count
        self.cloud_suffix = cloud_suffix

    def describe(self) -> dict[str, object]:
        return {
            "kind": "folder",
            "path": str(self.path),
            "pairs": len(self.pairs),
            "cloud_suffix": self.cloud_suffix,
            "kelvin_per_count": self.kelvin_per_count,
        }

    def _stamp(self, index: int) -> int:
        stamp = self.pairs[index].stamp_ns
        return int(stamp) if stamp is not None else index * 1_000_000_000

    def stream(self) -> Iterator[StreamItem]:
        for index, pair in enumerate(self.pairs):
            cloud = read_cloud(pair.cloud_path)
            stamp = self._stamp(index)
            yield StreamItem("image", index, stamp)
            yield StreamItem("cloud", index, stamp, cloud)

    def images_at(self, indices: Collection[int]) -> Iterator[tuple[int, ThermalFrame]]:
        for index in sorted(set(indices)):
            frame = read_image(self.pairs[index].image_path, self.kelvin_per_count)
            yield (
                index,
                ThermalFrame(
                    frame.image, frame.encoding, self._stamp(index), frame.frame_id, frame.kelvin_per_count
                ),
            )

    def clouds_at(self, indices: Collection[int]) -> Iterator[tuple[int, PointCloud]]:
        for index in sorted(set(indices)):
            yield index, read_cloud(self.pairs[index].cloud_path)

    def given_pairs(self) -> list[tuple[int, int, str]] | None:
        return [(i, i, pair.key) for i, pair in enumerate(self.pairs)]

    def image_path(self, index: int) -> Path:
        return self.pairs[index].image_path


def open_source(
    path: str | os.PathLike[str],
    *,
    image_topic: str = DEFAULT_IMAGE_TOPIC,
    cloud_topic: str = DEFAULT_CLOUD_TOPIC,
    cloud_suffix: str | None = None,
    max_dt_ns: int | None = None,
    kelvin_per_count: float = DEFAULT_KELVIN_PER_COUNT,
) -> BagSource | FolderSource:
    """A :class:`BagSource` for a ``.bag`` file or ROS 2 bag folder, else a :class:`FolderSource`.

    Raises
    ------
    InputError
        ``path`` does not exist, or is neither a bag nor a folder of pairs.
    """
    p = Path(path)
    if not p.exists():
        raise InputError("no such file or folder", p)
    if p.is_dir() and not is_bag(p):
        return FolderSource(p, cloud_suffix, max_dt_ns, kelvin_per_count)
    return BagSource(p, image_topic, cloud_topic, kelvin_per_count)


def load_intrinsics(path: str | os.PathLike[str]) -> Intrinsics:
    """Read camera intrinsics from our ``thermal_intrinsics.yml`` (OpenCV YAML) or a ROS camera_info YAML.

    Raises
    ------
    InputError
        The file is neither (the message gives both readers' complaints).
    """
    p = Path(path)
    if not p.is_file():
        raise InputError("no such intrinsics file" if not p.exists() else "not a file", p)
    try:
        return read_intrinsics(p)
    except InputError as opencv_error:
        try:
            return read_camera_info(p)
        except InputError as info_error:
            raise InputError(
                f"neither an OpenCV intrinsics file ({opencv_error.reason}) nor a camera_info YAML "
                f"({info_error.reason})",
                p,
            ) from info_error
