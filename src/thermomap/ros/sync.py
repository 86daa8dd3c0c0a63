"""Approximate time pairing of thermal images with LiDAR clouds (the nodes' synchroniser).

A cloud is paired with the image whose header stamp is nearest to its own, if that is within
``slop_ns``. The decision for a cloud waits until it is final: an image stamped at or after the
cloud has arrived (a later image can only be farther away, images arriving in stamp order). Clouds never paired are dropped and counted.
Images may serve several clouds. No ROS import; the nodes feed it from their callbacks.
"""

from __future__ import annotations

import threading
from collections import deque
from dataclasses import dataclass, field
from typing import Generic, TypeVar

__all__ = ["ApproximatePairer", "Pair"]

ImageT = TypeVar("ImageT")
CloudT = TypeVar("CloudT")


@dataclass(frozen=True)
class Pair(Generic[ImageT, CloudT]):
    """An image and a cloud whose stamps differ by at most the pairer's slop (ns)."""

    image: ImageT
    image_stamp_ns: int
    cloud: CloudT
    cloud_stamp_ns: int


@dataclass
class ApproximatePairer(Generic[ImageT, CloudT]):
    """Thread-safe nearest-stamp pairing of images and clouds.

    Parameters
    ----------
    slop_ns
        Largest accepted stamp difference, integer nanoseconds (> 0).
    queue_size
        Images and pending clouds kept (the oldest are forgotten first).

    Attributes
    ----------
    dropped
        Clouds that found no image within ``slop_ns`` (or were pushed out of the queue).
    """

    slop_ns: int
    queue_size: int = 10
    dropped: int = 0
    _images: deque[tuple[int, ImageT]] = field(init=False, repr=False)
    _clouds: deque[tuple[int, CloudT]] = field(init=False, repr=False)
    _lock: threading.Lock = field(init=False, repr=False, default_factory=threading.Lock)

    def __post_init__(self) -> None:
        if int(self.slop_ns) <= 0:
            raise ValueError(f"slop_ns must be a positive integer, got {self.slop_ns!r}")
        if int(self.queue_size) < 1:
            raise ValueError(f"queue_size must be at least 1, got {self.queue_size!r}")
        self._images = deque(maxlen=int(self.queue_size))
        self._clouds = deque()

    def add_image(self, image: ImageT, stamp_ns: int) -> list[Pair[ImageT, CloudT]]:
        """Add an image; return the pairs that became final (oldest cloud first)."""
        with self._lock:
            stamp_ns = int(stamp_ns)
            out_of_order = bool(self._images) and self._images[-1][0] > stamp_ns
            self._images.append((stamp_ns, image))
            if out_of_order:
                self._images = deque(sorted(self._images, key=lambda item: item[0]), maxlen=self.queue_size)
            return self._settle()

    def add_cloud(self, cloud: CloudT, stamp_ns: int) -> list[Pair[ImageT, CloudT]]:
        """Add a cloud; return the pairs that became final (oldest cloud first)."""
        with self._lock:
            self._clouds.append((int(stamp_ns), cloud))
            while len(self._clouds) > self.queue_size:
                self._clouds.popleft()
                self.dropped += 1
            return self._settle()

    def _settle(self) -> list[Pair[ImageT, CloudT]]:
        pairs: list[Pair[ImageT, CloudT]] = []
        if not self._images:
            return pairs
        newest = self._images[-1][0]
        while self._clouds:
            cloud_ns, cloud = self._clouds[0]
            if newest < cloud_ns:
                break  # a nearer image may still come
            self._clouds.popleft()
            image_ns, image = min(self._images, key=lambda item: abs(item[0] - cloud_ns))
            if abs(image_ns - cloud_ns) <= self.slop_ns:
                pairs.append(Pair(image, image_ns, cloud, cloud_ns))
            else:
                self.dropped += 1
        return pairs
