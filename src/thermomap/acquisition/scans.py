"""The working records of one acquisition: a scan on its way through the steps, the images' times, a track.

A :class:`Scan` keeps the reason of the furthest :class:`Stage` at which it was rejected (the report's
``category: details``); :class:`ImageTimes` says when the images were taken; a :class:`Track` is one
surface seen unmoved in consecutive scans.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import IntEnum

import numpy as np
import numpy.typing as npt

from thermomap.acquisition.candidates import CloudCandidate, CloudSearch
from thermomap.acquisition.options import AcquireOptions
from thermomap.acquisition.pattern import Agreement, PatternView
from thermomap.acquisition.sync import median_period_ns

__all__ = ["ImageTimes", "Scan", "Stage", "Track", "reject_interior"]

IntArray = npt.NDArray[np.int64]


class Stage(IntEnum):
    """The steps a scan passes, in order; a rejected scan reports the reason of the furthest one it reached.

    A candidate the camera rules out (``NOT_TARGET``) ranks below the others' reasons: the scan's other
    candidates tell more about it.
    """

    SEGMENT = 0
    SYNC = 1
    NOT_TARGET = 2
    STILL_LIDAR = 3
    VIEW = 4
    OVERLAP = 5
    STILL_CAMERA = 6
    PAIR = 7


@dataclass
class Scan:
    """One cloud of the recording and what has become of it so far.

    Attributes
    ----------
    index
        The cloud's number in the recording.
    stamp_ns
        Its header stamp, nanoseconds.
    sweep_ns
        First and last time of the sweep, nanoseconds (absolute).
    search
        The target-like surfaces found in it.
    image_index, dt_ns
        The synchronised image and ``image - cloud`` stamp difference, nanoseconds; None without one.
    stage, reason
        The furthest stage at which it was rejected (-1: none yet) and why.
    pair_id
        The calibration pair it went into, if any.
    key
        The file stem, for a folder.
    """

    index: int
    stamp_ns: int
    sweep_ns: tuple[int, int]
    search: CloudSearch
    image_index: int | None = None
    dt_ns: int | None = None
    stage: int = -1
    reason: str = ""
    pair_id: str | None = None
    key: str | None = None

    def reject(self, stage: Stage, reason: str) -> None:
        """Record ``reason`` unless an earlier rejection came from a later stage."""
        if stage >= self.stage:
            self.stage, self.reason = stage, reason


@dataclass(frozen=True)
class ImageTimes:
    """When the recording's images were taken, and how long before and after a sweep they must be still.

    Attributes
    ----------
    indices
        (M,) every image's number, ascending.
    stamps_ns
        (M,) its stamp, nanoseconds.
    margin_ns
        Images this long before and after a sweep must show the target still, nanoseconds.
    """

    indices: IntArray
    stamps_ns: IntArray
    margin_ns: int

    @classmethod
    def from_stamps(cls, stamps_ns: dict[int, int], options: AcquireOptions) -> ImageTimes:
        """The images' times from their stamps by number; the margin from ``options.motion_margin_ns``, or
        1.5 image periods or ``options.max_dt_ns``, whichever is longer."""
        indices = np.array(sorted(stamps_ns), dtype=np.int64)
        stamps = np.array([stamps_ns[int(i)] for i in indices], dtype=np.int64)
        margin_ns = (
            options.motion_margin_ns
            if options.motion_margin_ns is not None
            else max(options.max_dt_ns, int(1.5 * median_period_ns(stamps, 40_000_000)))
        )
        return cls(indices, stamps, margin_ns)


@dataclass
class Track:
    """One surface seen unmoved in consecutive scans; candidates aligned to the first one's plane order.

    Attributes
    ----------
    positions
        The scans' positions in the time-ordered list of scans.
    candidates
        The surface in each of them, planes in the order of the first.
    cost
        The camera–LiDAR agreement cost, once the camera's view agrees with the track.
    view, agreement
        The camera's view of the target at the track's middle and its agreement with the track.
    reference_image
        The image the view was detected in (paired with the track's middle scan).
    reason
        Why the camera ruled the track out.
    """

    positions: list[int]
    candidates: list[CloudCandidate]
    cost: float = math.inf
    view: PatternView | None = None
    agreement: Agreement | None = None
    reference_image: int | None = None
    reason: str = ""

    @property
    def interior(self) -> list[int]:
        """Indices into ``positions`` of the scans with a linked scan before and after."""
        return list(range(1, len(self.positions) - 1))


def reject_interior(track: Track, scans: list[Scan], stage: Stage, reason: str) -> None:
    """Reject every interior scan of the track at ``stage`` with ``reason``."""
    for k in track.interior:
        scans[track.positions[k]].reject(stage, reason)
