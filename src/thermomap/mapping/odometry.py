"""The LiDAR's trajectory estimated from its clouds alone (LiDAR odometry with KISS-ICP).

KISS-ICP (``kiss-icp`` on PyPI, MIT licence) registers every sweep against a local voxel map with
point-to-point ICP, an adaptive correspondence threshold and a constant-velocity motion model, deskewing
each sweep with its per-point times; it needs no IMU and no tuning per sensor. It is chosen over
``small_gicp`` (a registration library) because it is a whole odometry pipeline made for this: frame to
map registration, motion prediction and deskewing, kept by its authors with releases on PyPI.

KISS-ICP's pose of a sweep is the sensor's pose at the sweep's end (its deskewing moves every point to
the last point's time). Each estimate becomes one sample at that time; a sample before the first sweep's
start is extrapolated with the first sweep's velocity, so that the whole first sweep is covered.
"""

from __future__ import annotations

import os
from collections.abc import Iterable

import numpy as np
import numpy.typing as npt

from thermomap.errors import InputError
from thermomap.geometry import PoseTrack, Transform

__all__ = ["MIN_ODOMETRY_POINTS", "estimate_trajectory"]

MIN_ODOMETRY_POINTS = 500
"""Fewest points a sweep needs for registration."""


def estimate_trajectory(
    sweeps: Iterable[tuple[npt.ArrayLike, npt.ArrayLike]],
    *,
    name: str | os.PathLike[str] | None = None,
) -> PoseTrack:
    """``T_odom_lidar`` of the sweeps (in order), the first sweep's end being the origin.

    Parameters
    ----------
    sweeps
        Per sweep: (N, 3) points in the LiDAR frame at their capture times, metres, and (N,) capture times,
        nanoseconds.
    name
        Where the clouds come from, named in errors.

    The voxel size of the local map is 1 % of the first sweep's 95th-percentile range, within 0.1-1 m
    (KISS-ICP's own default, 1 % of the sensor's maximum range, is 1 m for a 100 m sensor: too coarse
    indoors).

    Raises
    ------
    InputError
        Fewer than two sweeps, or a sweep with fewer than :data:`MIN_ODOMETRY_POINTS` points.
    """
    from kiss_icp.config import KISSConfig
    from kiss_icp.kiss_icp import KissICP

    odometry: KissICP | None = None
    stamps: list[int] = []
    poses: list[Transform] = []
    start_ns = 0
    for k, (points, times_ns) in enumerate(sweeps):
        P = np.asarray(points, dtype=np.float64)
        t = np.asarray(times_ns, dtype=np.int64)
        finite = np.isfinite(P).all(axis=1)
        P, t = P[finite], t[finite]
        if P.shape[0] < MIN_ODOMETRY_POINTS:
            raise InputError(
                f"cloud {k} has {P.shape[0]} points; odometry needs at least {MIN_ODOMETRY_POINTS}", name
            )
        if odometry is None:
            reach = float(np.percentile(np.linalg.norm(P, axis=1), 95))
            config = KISSConfig()
            config.data.max_range = max(2.0 * reach, 5.0)
            config.data.min_range = 0.3
            config.mapping.voxel_size = float(np.clip(0.01 * reach, 0.1, 1.0))
            config.registration.max_num_threads = 1
            odometry = KissICP(config)
        t0, t1 = int(t.min()), int(t.max())
        odometry.register_frame(P, (t - t0).astype(np.float64) / max(t1 - t0, 1))
        if k == 0:
            start_ns = t0
        stamps.append(t1)
        poses.append(Transform.from_matrix(np.asarray(odometry.last_pose), atol=1e-6))
    if len(poses) < 2:
        raise InputError("odometry needs at least two clouds", name)
    # The first sweep's start, extrapolated with the velocity between the first two estimates.
    rate = (start_ns - stamps[0]) / (stamps[1] - stamps[0])
    first = poses[0] @ Transform.exp(rate * (poses[0].inverse() @ poses[1]).log())
    return PoseTrack.from_samples([start_ns, *stamps], [first, *poses], frame_id="odom")
