"""Motion compensation: every point of a sweep moved to where it lies at one chosen time (deskewing).

A spinning LiDAR on a moving robot fires each point from another pose: point ``i``, fired at ``t_i``, is
measured in the LiDAR frame at ``t_i``. Given the sensor's trajectory ``T_world_lidar(t)``
(:class:`~thermomap.geometry.PoseTrack`, SE(3)-interpolated between its samples), the point in the LiDAR
frame at the reference time ``t_ref`` (for mapping: the thermal image's exposure) is

    p_ref = T_world_lidar(t_ref)⁻¹ · T_world_lidar(t_i) · p_i

so that one extrinsic ``T_cam_lidar`` then projects every point into the image the camera took at
``t_ref``, and the depth test runs on the geometry the camera saw. Points of the same capture time share
one pose: times are grouped to :data:`TIME_QUANTUM_NS` (10 µs; at 1.5 m/s that is 15 µm), so a VLP-16
sweep costs ~1800 interpolations.

Without motion (all poses equal) the points are returned unchanged.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from thermomap.errors import InputError
from thermomap.geometry import PoseTrack, Transform

__all__ = ["TIME_QUANTUM_NS", "Deskewed", "NotCoveredError", "check_coverage", "deskew"]

FloatArray = npt.NDArray[np.float64]
TIME_QUANTUM_NS = 10_000
_NO_MOTION_M = 1e-9


class NotCoveredError(InputError):
    """The trajectory begins after, or ends before, the times a cloud needs."""


@dataclass(frozen=True, eq=False)
class Deskewed:
    """Points moved to the LiDAR frame at ``reference_ns``.

    Attributes
    ----------
    points
        (N, 3) float64, metres, in the LiDAR frame at ``reference_ns``.
    reference_ns
        The reference time.
    T_world_lidar
        The sensor's pose at ``reference_ns`` in the trajectory's frame.
    max_shift_m
        Largest distance a point was moved (0 without motion).
    """

    points: FloatArray
    reference_ns: int
    T_world_lidar: Transform
    max_shift_m: float


def check_coverage(
    track: PoseTrack, start_ns: int, end_ns: int, max_gap_ns: int, what: str = "the trajectory"
) -> None:
    """Raise :class:`InputError` unless ``track`` has samples around ``[start_ns, end_ns]`` no further apart
    than ``max_gap_ns`` (the sweep period: a longer gap is not interpolated); :class:`NotCoveredError` when the
    track begins after ``start_ns`` or ends before ``end_ns``."""
    stamps = track.stamps_ns
    if len(stamps) < 2 or start_ns < int(stamps[0]) or end_ns > int(stamps[-1]):
        have = f"{stamps[0] / 1e9:.3f}-{stamps[-1] / 1e9:.3f} s" if len(stamps) else "no samples"
        raise NotCoveredError(
            f"{what} ({have}) does not cover {start_ns / 1e9:.3f}-{end_ns / 1e9:.3f} s of the recording"
        )
    lo = max(int(np.searchsorted(stamps, start_ns, side="right")) - 1, 0)
    hi = min(int(np.searchsorted(stamps, end_ns, side="left")), len(stamps) - 1)
    gaps = np.diff(stamps[lo : hi + 1])
    if gaps.size and int(gaps.max()) > max_gap_ns:
        k = lo + int(np.argmax(gaps))
        raise InputError(
            f"{what} has a gap of {gaps.max() / 1e6:.1f} ms at {stamps[k] / 1e9:.3f} s, longer than a sweep "
            f"({max_gap_ns / 1e6:.1f} ms): the motion within it is unknown"
        )


def deskew(
    points: npt.ArrayLike,
    times_ns: npt.ArrayLike,
    track: PoseTrack,
    reference_ns: int,
) -> Deskewed:
    """Move every point, captured at its own time, into the LiDAR frame at ``reference_ns``.

    Parameters
    ----------
    points
        (N, 3) points, each in the LiDAR frame at its capture time, metres.
    times_ns
        (N,) capture times, nanoseconds on the trajectory's clock.
    track
        The trajectory ``T_world_lidar``; it must cover the times and ``reference_ns``
        (:func:`check_coverage`).
    reference_ns
        The time the points are moved to.

    Raises
    ------
    InputError
        The trajectory has no pose at one of the times.
    """
    P = np.asarray(points, dtype=np.float64)
    t = np.asarray(times_ns, dtype=np.int64).reshape(-1)
    if P.shape != (t.size, 3):
        raise ValueError(f"need (N, 3) points and (N,) times, got {P.shape} and {t.shape}")
    T_ref = track.at(int(reference_ns))
    if T_ref is None:
        raise InputError(f"the trajectory has no pose at the image time {reference_ns / 1e9:.3f} s")
    if t.size == 0:
        return Deskewed(P.copy(), int(reference_ns), T_ref, 0.0)
    quantum = (t + TIME_QUANTUM_NS // 2) // TIME_QUANTUM_NS
    keys, which = np.unique(quantum, return_inverse=True)
    # The group's time, kept within the points' own span (rounding must not step past the trajectory's end).
    poses = track.matrices_at(np.clip(keys * TIME_QUANTUM_NS, t.min(), t.max()))
    missing = ~np.isfinite(poses).all(axis=(1, 2))
    if missing.any():
        when = int(np.clip(int(keys[np.argmax(missing)]) * TIME_QUANTUM_NS, t.min(), t.max()))
        raise InputError(f"the trajectory has no pose at {when / 1e9:.3f} s")
    rel = T_ref.inverse().matrix @ poses
    R, tr = rel[:, :3, :3], rel[:, :3, 3]
    out = np.einsum("nij,nj->ni", R[which], P) + tr[which]
    finite = np.isfinite(P).all(axis=1)
    shift = float(np.max(np.linalg.norm(out[finite] - P[finite], axis=1))) if finite.any() else 0.0
    if shift < _NO_MOTION_M:  # standing still: the points themselves, bit for bit
        return Deskewed(P, int(reference_ns), T_ref, 0.0)
    return Deskewed(out, int(reference_ns), T_ref, shift)
