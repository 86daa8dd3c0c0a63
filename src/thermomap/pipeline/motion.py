"""Motion compensation for mapping from a moving robot: per-point times, the trajectory, capture-time pairing.

:class:`Motion` is what :func:`~thermomap.pipeline.mapping.map_frame` needs to deskew a cloud: the
sensor's trajectory and how to read the per-point times (:mod:`thermomap.io.point_times`).
:func:`trajectory_for` finds the trajectory of a recording: ``/tf`` (fixed frame → LiDAR frame), a TUM
file, or, when neither is there, LiDAR odometry on the clouds themselves (:mod:`thermomap.mapping.odometry`).
:func:`sector_time_ns` is the time a cloud is paired with an image by: the median capture time of its
points inside the camera's view (a spinning LiDAR scans the camera's sector at one moment of its sweep,
not at the cloud's stamp).
"""

from __future__ import annotations

import logging
import os
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import numpy.typing as npt

from thermomap.camera import CameraModel
from thermomap.errors import InputError
from thermomap.geometry import PoseTrack, Transform
from thermomap.io.bags import BagReader, is_bag
from thermomap.io.point_times import StampAt, point_times_ns, time_field
from thermomap.mapping.motion import Deskewed, check_coverage, deskew
from thermomap.pipeline.sources import load_tum
from thermomap.types import PointCloud

__all__ = [
    "DEFAULT_SWEEP_PERIOD_NS",
    "Motion",
    "compensate",
    "has_tf",
    "sector_time_ns",
    "trajectory_for",
]

log = logging.getLogger(__name__)

DEFAULT_SWEEP_PERIOD_NS = 100_000_000  # a 10 Hz spinning LiDAR


@dataclass(frozen=True, eq=False)
class Motion:
    """How to deskew the clouds of a recording.

    Attributes
    ----------
    track
        The LiDAR's trajectory ``T_world_lidar``.
    stamp_at
        The stamp convention of relative per-point times (:func:`~thermomap.io.point_times.point_times_ns`).
    sweep_period_ns
        The LiDAR's sweep period: the longest span of a cloud's times and the longest gap of the trajectory
        that is interpolated.
    source
        Where the trajectory comes from (``/tf``, a TUM file, ``odometry``), for messages.
    max_gap_ns
        The longest gap between trajectory samples that is interpolated; None: the sweep period (+5 % for
        clock jitter). Odometry has one sample per sweep and takes 1.5 sweeps.
    """

    track: PoseTrack
    stamp_at: StampAt = "start"
    sweep_period_ns: int = DEFAULT_SWEEP_PERIOD_NS
    source: str = "/tf"
    max_gap_ns: int | None = None

    @property
    def gap_limit_ns(self) -> int:
        """The longest interpolated gap of the trajectory, nanoseconds."""
        return self.max_gap_ns if self.max_gap_ns is not None else round(1.05 * self.sweep_period_ns)


def compensate(
    cloud: PointCloud, image_stamp_ns: int, motion: Motion, name: str | os.PathLike[str] | None = None
) -> Deskewed:
    """``cloud``'s points in the LiDAR frame at ``image_stamp_ns``, each deskewed from its own time.

    Raises
    ------
    InputError
        No or a bad per-point time field (:func:`~thermomap.io.point_times.point_times_ns`), or the
        trajectory does not cover the cloud's times and the image's, or has a gap longer than a sweep there.
    """
    times = point_times_ns(cloud, stamp_at=motion.stamp_at, sweep_period_ns=motion.sweep_period_ns, name=name)
    if times.size == 0:
        return deskew(cloud.points, times, motion.track, image_stamp_ns)
    lo = min(int(times.min()), int(image_stamp_ns))
    hi = max(int(times.max()), int(image_stamp_ns))
    try:
        check_coverage(motion.track, lo, hi, motion.gap_limit_ns, f"the trajectory from {motion.source}")
    except InputError as err:
        raise type(err)(err.reason, name) from err
    return deskew(cloud.points, times, motion.track, image_stamp_ns)


def sector_time_ns(
    cloud: PointCloud, camera: CameraModel, T_cam_lidar: Transform, stamp_at: StampAt = "start"
) -> int:
    """When the cloud's points inside the camera's view were captured (their median time).

    Falls back to the median time of all points (none in view), and to the stamp (no time field).
    """
    if time_field(cloud) is None or len(cloud) == 0:
        return int(cloud.stamp_ns)
    try:
        times = point_times_ns(cloud, stamp_at=stamp_at)
    except InputError:
        return int(cloud.stamp_ns)  # mapping the cloud raises the reason
    uv, valid = camera.project(T_cam_lidar.apply(cloud.points))
    if camera.width > 0 and camera.height > 0:
        valid = valid & camera.in_image(np.nan_to_num(uv, nan=-1.0))
    use = times[valid] if valid.any() else times
    return int(np.median(use))


def _sweep_period(stamps: npt.NDArray[np.int64]) -> int:
    if stamps.size < 2:
        return DEFAULT_SWEEP_PERIOD_NS
    return int(np.median(np.diff(np.sort(stamps)).astype(np.float64)))


def trajectory_for(
    source: Path,
    trajectory: str,
    child_frame: str,
    clouds: Iterator[PointCloud] | None = None,
    stamp_at: StampAt = "start",
) -> tuple[PoseTrack, str]:
    """The LiDAR's trajectory for ``source`` and where it comes from.

    ``trajectory``: ``auto`` (``/tf`` when the bag has transforms to ``child_frame``, else odometry on the
    clouds), ``tf``, ``odometry`` or the path of a TUM file (``timestamp tx ty tz qx qy qz qw``).

    Raises
    ------
    InputError
        ``tf`` asked and the bag has none to ``child_frame``; a missing or bad TUM file; odometry that fails.
    """
    if trajectory not in ("auto", "tf", "odometry"):
        path = Path(trajectory)
        if not path.exists():
            raise InputError("no such trajectory file", path)
        return load_tum(path), str(path)
    if trajectory in ("auto", "tf") and is_bag(source):
        track = _tf_track(source, child_frame)
        if track is not None:
            return track, "/tf"
    if trajectory == "tf":
        raise InputError(
            f"no /tf transform to frame {child_frame!r} for --trajectory tf; give a TUM file or 'odometry'",
            source,
        )
    if clouds is None:
        raise InputError("no clouds to estimate the trajectory from", source)
    from thermomap.mapping.odometry import estimate_trajectory

    log.info("no trajectory in %s: estimating it from the clouds (LiDAR odometry)", source)
    sweeps = ((c.points, point_times_ns(c, stamp_at=stamp_at, name=source)) for c in clouds)
    return estimate_trajectory(sweeps, name=source), "odometry"


def has_tf(source: Path, child_frame: str) -> bool:
    """Whether ``source`` is a bag whose ``/tf`` holds transforms to ``child_frame``."""
    return is_bag(source) and _tf_track(source, child_frame) is not None


def _tf_track(path: Path, child_frame: str) -> PoseTrack | None:
    with BagReader(path) as bag:
        if "/tf" not in bag.topics():
            return None
        records = [r for r in bag.transforms(("/tf",)) if r.child == child_frame]
    if not records:
        return None
    return PoseTrack.from_samples(
        [r.stamp_ns for r in records],
        [Transform.from_matrix(r.T) for r in records],
        frame_id=records[0].parent,
    )


def sweep_period_of(stamps: npt.ArrayLike) -> int:
    """The sweep period of a LiDAR from its clouds' stamps (their median spacing; 100 ms for one cloud)."""
    return _sweep_period(np.asarray(stamps, dtype=np.int64))
