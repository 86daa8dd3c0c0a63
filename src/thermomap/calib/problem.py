"""The extrinsic problem: the plane observations grouped by pair, stacked into flat arrays, and the
point-to-plane residuals and their Jacobian.

The residual of LiDAR point ``p`` on plane ``j`` is ``n_c · (R p + t) − d_c``, metres; its Jacobian is taken
for a left perturbation ``T ← exp(δ) T``, ``δ = (ρ, φ)`` in the camera frame.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from functools import cached_property

import numpy as np
import numpy.typing as npt

from thermomap.calib.observation import PlaneObservation
from thermomap.geometry import Transform

__all__ = [
    "ExtrinsicProblem",
    "Observations",
    "StackedPlanes",
    "point_to_plane_jacobian",
    "point_to_plane_residuals",
]

Array = npt.NDArray[np.float64]


@dataclass(frozen=True, eq=False)
class ExtrinsicProblem:
    """The observations of a calibration, grouped by pair.

    Attributes
    ----------
    observations
        The planes in a fixed order: pairs in order of first appearance, planes by ``plane_id`` within a pair.
        ``(pair_id, plane_id)`` must be unique.
    """

    observations: tuple[PlaneObservation, ...]

    def __post_init__(self) -> None:
        obs = tuple(self.observations)
        if not obs:
            raise ValueError("an extrinsic problem needs at least one plane observation, got 0")
        for o in obs:
            if not isinstance(o, PlaneObservation):
                raise ValueError(f"observations must be PlaneObservation, got {type(o).__name__}")
        order = {pid: i for i, pid in reversed(list(enumerate(o.pair_id for o in obs)))}
        obs = tuple(sorted(obs, key=lambda o: (order[o.pair_id], o.plane_id)))
        keys = [(o.pair_id, o.plane_id) for o in obs]
        if len(set(keys)) != len(keys):
            dup = next(k for k in keys if keys.count(k) > 1)
            raise ValueError(f"(pair_id, plane_id) must be unique, {dup} appears more than once")
        object.__setattr__(self, "observations", obs)

    @classmethod
    def of(cls, observations: Observations) -> ExtrinsicProblem:
        """Return ``observations`` as a problem (unchanged if it already is one)."""
        if isinstance(observations, ExtrinsicProblem):
            return observations
        return cls(tuple(observations))

    def __len__(self) -> int:
        return len(self.observations)

    def __iter__(self) -> Iterator[PlaneObservation]:
        return iter(self.observations)

    @cached_property
    def pairs(self) -> dict[str, tuple[PlaneObservation, ...]]:
        """The planes of every pair, by ``pair_id`` in order of appearance."""
        out: dict[str, list[PlaneObservation]] = {}
        for o in self.observations:
            out.setdefault(o.pair_id, []).append(o)
        return {k: tuple(v) for k, v in out.items()}

    @property
    def pair_ids(self) -> tuple[str, ...]:
        return tuple(self.pairs)

    @property
    def planes_per_pair(self) -> int | None:
        """The common number of planes per pair, or None when pairs differ."""
        counts = {len(v) for v in self.pairs.values()}
        return counts.pop() if len(counts) == 1 else None

    def without_pair(self, pair_id: str) -> ExtrinsicProblem:
        """The problem with every plane of one pair left out."""
        if pair_id not in self.pairs:
            raise ValueError(f"unknown pair_id {pair_id!r}")
        return ExtrinsicProblem(tuple(o for o in self.observations if o.pair_id != pair_id))

    @cached_property
    def stacked(self) -> StackedPlanes:
        """All points of all planes concatenated once into flat arrays."""
        return StackedPlanes.from_observations(self.observations)


Observations = Sequence[PlaneObservation] | ExtrinsicProblem


@dataclass(frozen=True, eq=False)
class StackedPlanes:
    """Flat arrays over every point of every plane (planes contiguous, in problem order).

    Coordinates are stored as contiguous (3, N) rows, which makes ``R @ P`` and the per-point products
    several times faster than on (N, 3) arrays; the (N, 3) properties are transposed views.

    Attributes
    ----------
    points_lidar_3n
        (3, N) points, LiDAR frame, metres.
    normals_cam_3n, distances_cam_m
        (3, N), (N,) the camera plane of each point's plane, repeated per point.
    plane_normals_cam
        (G, 3) the camera normal of every plane.
    plane_index
        (N,) index of each point's plane in ``0 .. G-1``.
    starts, counts
        (G,) first point and number of points of every plane.
    sigma_cam_m, sigma_cam_rad
        (G,) known camera-plane errors, NaN where unknown.
    """

    points_lidar_3n: Array
    normals_cam_3n: Array
    distances_cam_m: Array
    plane_normals_cam: Array
    plane_index: npt.NDArray[np.intp]
    starts: npt.NDArray[np.intp]
    counts: npt.NDArray[np.intp]
    sigma_cam_m: Array
    sigma_cam_rad: Array

    @classmethod
    def from_observations(cls, observations: Sequence[PlaneObservation]) -> StackedPlanes:
        counts = np.array([o.num_points for o in observations], dtype=np.intp)
        starts = np.concatenate([[0], np.cumsum(counts)[:-1]]).astype(np.intp)
        plane_index = np.repeat(np.arange(len(observations), dtype=np.intp), counts)
        normals = np.array([o.normal_cam for o in observations])
        distances = np.array([o.distance_cam_m for o in observations])
        nan = float("nan")
        return cls(
            points_lidar_3n=np.ascontiguousarray(np.concatenate([o.points_lidar for o in observations]).T),
            normals_cam_3n=np.ascontiguousarray(normals[plane_index].T),
            distances_cam_m=distances[plane_index],
            plane_normals_cam=normals,
            plane_index=plane_index,
            starts=starts,
            counts=counts,
            sigma_cam_m=np.array([nan if o.sigma_cam_m is None else o.sigma_cam_m for o in observations]),
            sigma_cam_rad=np.array(
                [nan if o.sigma_cam_rad is None else o.sigma_cam_rad for o in observations]
            ),
        )

    @property
    def num_planes(self) -> int:
        return int(self.counts.shape[0])

    @property
    def num_points(self) -> int:
        return int(self.points_lidar_3n.shape[1])

    @property
    def points_lidar(self) -> Array:
        """(N, 3) view of the points, LiDAR frame, metres."""
        out: Array = self.points_lidar_3n.T
        return out

    @property
    def normals_cam(self) -> Array:
        """(N, 3) view of the camera normal of each point's plane."""
        out: Array = self.normals_cam_3n.T
        return out

    def pair_weights(self, mask: npt.NDArray[np.bool_] | None = None) -> Array:
        """(N,) per-point weights ``N / (G K_j)``: equal total weight per plane, mean one.

        With a mask, only the masked points count (``K_j`` their number per plane), the others get zero.
        """
        if mask is None:
            per_plane = self.num_points / (self.num_planes * self.counts.astype(np.float64))
            out: Array = per_plane[self.plane_index]
            return out
        k = self.segment_sum(mask.astype(np.float64))
        used = k > 0
        per_plane = np.where(used, float(k.sum()) / (max(int(used.sum()), 1) * np.maximum(k, 1.0)), 0.0)
        out = np.where(mask, per_plane[self.plane_index], 0.0)
        return out

    def segment_median(self, values: Array) -> Array:
        """(G,) median of per-point values over each plane's points (vectorised: one sort).

        Offsetting every plane's values by a multiple of their range keeps the planes apart in one sort.
        """
        span = 2.0 * float(np.max(np.abs(values))) + 1.0
        offset = span * self.plane_index
        ordered = np.sort(values + offset) - offset
        lo = self.starts + (self.counts - 1) // 2
        hi = self.starts + self.counts // 2
        out: Array = 0.5 * (ordered[lo] + ordered[hi])
        return out

    def transformed_3n(self, T_cam_lidar: Transform) -> Array:
        """(3, N) the points in the camera frame."""
        out: Array = T_cam_lidar.R @ self.points_lidar_3n + T_cam_lidar.t[:, None]
        return out

    def transformed(self, T_cam_lidar: Transform) -> Array:
        """(N, 3) the points in the camera frame (a transposed view)."""
        out: Array = self.transformed_3n(T_cam_lidar).T
        return out

    def residuals(self, points_cam: Array) -> Array:
        """(N,) signed point-to-plane distances ``n_c · q − d_c`` of (N, 3) camera-frame points, metres."""
        return self.residuals_3n(points_cam.T)

    def residuals_3n(self, points_cam_3n: Array) -> Array:
        """(N,) residuals of (3, N) camera-frame points."""
        q = points_cam_3n
        n = self.normals_cam_3n
        out: Array = n[0] * q[0] + n[1] * q[1] + n[2] * q[2] - self.distances_cam_m
        return out

    def jacobian(self, points_cam: Array) -> Array:
        """(N, 6) derivative of the residuals with respect to a left perturbation ``δ = (ρ, φ)``.

        ``exp(δ) T`` moves a camera-frame point ``q`` to ``q + ρ + φ × q`` to first order, so
        ``∂r/∂ρ = n_c`` and ``∂r/∂φ = q × n_c``. Returned as a transposed view of a (6, N) array.
        """
        out: Array = self.jacobian_6n(points_cam.T).T
        return out

    def jacobian_6n(self, points_cam_3n: Array) -> Array:
        """(6, N) Jacobian of (3, N) camera-frame points."""
        q = points_cam_3n
        n = self.normals_cam_3n
        J = np.empty((6, q.shape[1]))
        J[:3] = n
        J[3] = q[1] * n[2] - q[2] * n[1]
        J[4] = q[2] * n[0] - q[0] * n[2]
        J[5] = q[0] * n[1] - q[1] * n[0]
        return J

    def segment_sum(self, values: npt.NDArray[np.float64]) -> Array:
        """Sum per-point values (N, ...) over each plane's points, giving (G, ...)."""
        out: Array = np.add.reduceat(values, self.starts, axis=0)
        return out


def point_to_plane_residuals(observations: Observations, T_cam_lidar: Transform) -> Array:
    """Signed distances of every LiDAR point, mapped into the camera frame, from its camera plane.

    Parameters
    ----------
    observations
        The plane observations (or an :class:`ExtrinsicProblem`).
    T_cam_lidar
        The LiDAR→camera transform.

    Returns
    -------
    (N,) residuals ``n_c · (R p + t) − d_c`` in metres, points in :class:`ExtrinsicProblem` order.
    """
    stacked = ExtrinsicProblem.of(observations).stacked
    return stacked.residuals(stacked.transformed(T_cam_lidar))


def point_to_plane_jacobian(observations: Observations, T_cam_lidar: Transform) -> Array:
    """Jacobian of :func:`point_to_plane_residuals` for ``T ← exp(δ) T``, ``δ = (ρ, φ)`` (camera frame).

    Returns
    -------
    (N, 6) rows ``[n_cᵀ, (q × n_c)ᵀ]`` with ``q = R p + t``; columns ρ in metres, φ in radians.
    """
    stacked = ExtrinsicProblem.of(observations).stacked
    return stacked.jacobian(stacked.transformed(T_cam_lidar))
