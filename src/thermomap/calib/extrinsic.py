"""LiDAR→camera extrinsic calibration from plane correspondences (seed eqs. 1, 2 and B.5).

Every calibration pair ``i`` contributes one plane (plate) or three planes (trihedron) ``j``. For each
plane the camera gives its Hesse form ``(n_c, d_c)`` in the camera frame and the LiDAR gives the points
``p_l`` on it.
:func:`refine_extrinsic` finds ``T_cam_lidar = (R, t)`` minimising

    Σ_ij w_ij Σ_k ρ((n_c · (R p_l + t) − d_c)²)

with a Levenberg–Marquardt solver of its own over a left perturbation ``T ← exp(δ) T``, ``δ = (ρ, φ)``
in the camera frame, so that the rotation stays a rotation.

Weighting
---------
``weighting="gls"`` (the default) is the estimator weighted by the actual uncertainty of every plane: the
LiDAR's range noise along each ray and each camera plane's own error (its PnP covariance plus a level
estimated from the residuals), see :mod:`thermomap.calib.gls`. It starts from the per-point solve and
re-weights twice, re-estimating the noise levels each time. ``"planes"`` gives every point of plane ``j``
the weight ``w_j = N / (G K_j)`` (``N`` points, ``G`` planes, ``K_j`` points on plane ``j``): every plane
the same total weight, whatever its number of points, which discards the information of planes with many
points when the camera planes are good; ``"points"`` counts every point once (plain robust least squares).
"""

from __future__ import annotations

import logging
from collections.abc import Iterator, Sequence
from dataclasses import KW_ONLY, dataclass, field
from functools import cached_property
from typing import Literal

import numpy as np
import numpy.typing as npt

from thermomap.calib._lm import damped_step
from thermomap.calib.gls import RayGeometry, ray_geometry, solve_gls, unit_rays_3n
from thermomap.calib.initial import initial_from_planes, initial_from_trihedron
from thermomap.calib.uncertainty import (
    NoiseModel,
    check_observability,
    translation_covariance,
    two_level_covariance,
)
from thermomap.geometry import Plane, Transform
from thermomap.geometry.checks import check_array, check_points

__all__ = [
    "ExtrinsicProblem",
    "ExtrinsicResult",
    "LossName",
    "PlaneObservation",
    "WeightingName",
    "point_to_plane_jacobian",
    "point_to_plane_residuals",
    "refine_extrinsic",
]

logger = logging.getLogger(__name__)

Array = npt.NDArray[np.float64]
LossName = Literal["huber", "cauchy", "linear"]
WeightingName = Literal["gls", "planes", "points"]

# Huber's and Cauchy's 95 %-efficiency tuning constants, in units of the residuals' robust sigma.
_AUTO_SCALE_FACTOR = {"huber": 1.345, "cauchy": 2.385, "linear": 1.0}
# Points farther than this many robust sigmas (1.4826 MAD, per plane) from their plane's median residual are
# outliers; the band is never narrower than _MIN_INLIER_BAND_M (noise-free data).
_INLIER_SIGMAS = 3.0
_MIN_INLIER_BAND_M = 1e-4
_REJECTION_ROUNDS = 3
_MAD_TO_SIGMA = 1.4826
# Trimmed refits of a LiDAR plane fitted from the points: drop points beyond this many robust sigmas.
_LIDAR_FIT_SIGMAS = 3.0
# Re-weighting rounds of the GLS solve (noise levels re-estimated at each): the second changes the result by
# a few thousandths of a degree, a third by nothing measurable.
_GLS_ROUNDS = 2


def check_unit_plane(normal: npt.ArrayLike, distance: float, name: str) -> tuple[Array, float]:
    """Return ``(n, d)`` scaled so that ``|n| = 1`` and sign-canonical (``d >= 0``).

    ``n · p = d`` is homogeneous, so any non-zero normal is accepted and both are divided by its norm.

    Raises
    ------
    ValueError
        If the normal is not a finite (3,) non-zero vector or the distance is not finite.
    """
    plane = Plane(check_array(normal, (3,), f"{name} normal"), float(distance))
    return np.array(plane.normal), float(plane.distance)


@dataclass(frozen=True, eq=False)
class PlaneObservation:
    """One plane of one calibration pair, seen by both sensors.

    Attributes
    ----------
    normal_cam
        (3,) unit normal of the plane in the camera optical frame (from the pattern and PnP).
    distance_cam_m
        Its Hesse distance ``n_c · p = d_c`` in the camera frame, metres. ``(n_c, d_c)`` are rescaled to a
        unit normal and made sign-canonical (``d_c >= 0``) on construction.
    points_lidar
        (K, 3) LiDAR points on the plane, LiDAR frame, metres, K >= 3.
    normal_lidar, distance_lidar_m
        The plane fitted in the LiDAR frame; when not given it is fitted from ``points_lidar`` by least
        squares with two trimmed refits (points beyond 3 robust sigmas dropped). Used by the initial guess.
    pair_id
        Identifier of the calibration pair (keyword only); planes with the same ``pair_id`` were seen
        together.
    plane_id
        Index of the plane within the pair (trihedron face 0, 1, 2; 0 for a plate), keyword only.
    sigma_cam_m
        Standard deviation of the camera plane's offset along its normal at the target (metres), when
        known; otherwise :mod:`thermomap.calib.uncertainty` estimates it from the data.
    sigma_cam_rad
        Standard deviation of the camera plane's tilt about each in-plane axis (radians), when known.
    """

    normal_cam: Array
    distance_cam_m: float
    points_lidar: Array
    normal_lidar: Array | None = None
    distance_lidar_m: float | None = None
    _: KW_ONLY
    pair_id: str
    plane_id: int = 0
    sigma_cam_m: float | None = None
    sigma_cam_rad: float | None = None

    def __post_init__(self) -> None:
        n_c, d_c = check_unit_plane(self.normal_cam, self.distance_cam_m, "camera plane")
        points = check_points(self.points_lidar, "points_lidar", min_count=3).copy()
        if (self.normal_lidar is None) != (self.distance_lidar_m is None):
            raise ValueError("give both normal_lidar and distance_lidar_m, or neither")
        if self.normal_lidar is None or self.distance_lidar_m is None:
            n_l, d_l = _fit_lidar_plane(points)
        else:
            n_l, d_l = check_unit_plane(self.normal_lidar, self.distance_lidar_m, "LiDAR plane")
        for name in ("sigma_cam_m", "sigma_cam_rad"):
            value = getattr(self, name)
            if value is not None and not (np.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be a positive finite number or None, got {value}")
        for array in (n_c, points, n_l):
            array.setflags(write=False)
        object.__setattr__(self, "normal_cam", n_c)
        object.__setattr__(self, "distance_cam_m", d_c)
        object.__setattr__(self, "points_lidar", points)
        object.__setattr__(self, "normal_lidar", n_l)
        object.__setattr__(self, "distance_lidar_m", d_l)
        object.__setattr__(self, "pair_id", str(self.pair_id))
        object.__setattr__(self, "plane_id", int(self.plane_id))

    @property
    def num_points(self) -> int:
        return int(self.points_lidar.shape[0])

    @property
    def plane_lidar(self) -> Plane:
        """The LiDAR-frame plane (given or fitted)."""
        assert self.normal_lidar is not None and self.distance_lidar_m is not None
        return Plane(self.normal_lidar, self.distance_lidar_m)

    @property
    def plane_cam(self) -> Plane:
        """The camera-frame plane."""
        return Plane(self.normal_cam, self.distance_cam_m)

    @property
    def centroid_lidar(self) -> Array:
        """(3,) mean of the LiDAR points, metres."""
        centroid: Array = self.points_lidar.mean(axis=0)
        return centroid


def _fit_lidar_plane(points: Array) -> tuple[Array, float]:
    plane = Plane.from_points(points)
    for _ in range(2):
        dist = np.abs(plane.signed_distance(points))
        sigma = _MAD_TO_SIGMA * float(np.median(dist))
        keep = dist <= max(_LIDAR_FIT_SIGMAS * sigma, 1e-9)
        if keep.sum() < 3 or keep.all():
            break
        plane = Plane.from_points(points[keep])
    return np.array(plane.normal), float(plane.distance)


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

    def residuals_3n(self, q: Array) -> Array:
        """(N,) residuals of (3, N) camera-frame points."""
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

    def jacobian_6n(self, q: Array) -> Array:
        """(6, N) Jacobian of (3, N) camera-frame points."""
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


def robust_weights(residuals_m: Array, loss: LossName, scale_m: float) -> Array:
    """IRLS weights ``ρ'(r²)`` of the robust loss, in (0, 1]."""
    if loss == "linear":
        return np.ones_like(residuals_m)
    z = np.abs(residuals_m) / scale_m
    if loss == "huber":
        out: Array = 1.0 / np.maximum(z, 1.0)
        return out
    out = 1.0 / (1.0 + z * z)
    return out


def robust_cost(residuals_m: Array, weights: Array, loss: LossName, scale_m: float) -> float:
    """``Σ w ρ(r²)`` in m² (``ρ(z) = z`` for the linear loss)."""
    z = residuals_m * residuals_m
    if loss == "linear":
        rho = z
    elif loss == "huber":
        a = np.abs(residuals_m)
        rho = np.where(a <= scale_m, z, 2.0 * scale_m * a - scale_m * scale_m)
    else:
        rho = scale_m * scale_m * np.log1p(z / (scale_m * scale_m))
    return float(weights @ rho)


def _robust_sigma(residuals_m: Array) -> float:
    return _MAD_TO_SIGMA * float(np.median(np.abs(residuals_m - np.median(residuals_m))))


@dataclass(frozen=True, eq=False)
class ExtrinsicResult:
    """A refined LiDAR→camera calibration and its quality.

    Attributes
    ----------
    T_cam_lidar
        The estimate: ``p_cam = R p_lidar + t``.
    covariance
        (6, 6) covariance of the left perturbation ``δ = (ρ, φ)`` at the solution (``T_true ≈ exp(δ) T``),
        camera frame, SI units (m², m·rad, rad²), from the two-level noise model of
        :func:`thermomap.calib.uncertainty.two_level_covariance`.
    std_rotation_deg
        (3,) standard deviations of the rotation error about the camera's x, y, z axes, degrees.
    std_translation_m
        (3,) standard deviations of the components of ``t``, metres.
    rms_m
        Unweighted point-to-plane RMS over the inliers, metres.
    residuals_m
        (N,) signed point-to-plane residuals at the solution, metres (problem order).
    inliers
        (N,) points within 3 robust sigmas (per plane) of their plane's median residual.
    per_plane_rms_m
        (G,) inlier RMS of every plane, metres, in the order of ``plane_keys``.
    plane_keys
        ``(pair_id, plane_id)`` of every plane.
    iterations
        Levenberg–Marquardt iterations (accepted or rejected steps).
    converged
        Whether the relative cost change or the step fell below tolerance.
    cost_history
        Robust cost after every accepted step, m², concatenated over the solves (the first, the re-solve
        with an automatic loss scale, the outlier-rejection rounds), each starting with its initial cost.
    noise
        The noise model behind ``covariance``.
    loss, loss_scale_m
        The robust loss and its scale used.
    observability_ratio
        ``sqrt(λ_min / λ_max)`` of the scaled information matrix (see
        :func:`thermomap.calib.uncertainty.check_observability`).
    problem
        The observations the result was computed from.
    """

    T_cam_lidar: Transform
    covariance: Array
    std_rotation_deg: Array
    std_translation_m: Array
    rms_m: float
    residuals_m: Array
    inliers: npt.NDArray[np.bool_]
    per_plane_rms_m: Array
    plane_keys: tuple[tuple[str, int], ...]
    iterations: int
    converged: bool
    cost_history: Array
    noise: NoiseModel
    loss: LossName
    loss_scale_m: float
    observability_ratio: float
    problem: ExtrinsicProblem = field(repr=False)

    @classmethod
    def from_estimate(
        cls,
        observations: Observations,
        initial: Transform | None = None,
        *,
        loss: LossName = "huber",
        loss_scale_m: float | Literal["auto"] = 0.02,
        pair_weighting: bool | None = None,
        max_iterations: int = 100,
        reject_outliers: bool = True,
        require_observable: bool = True,
        weighting: WeightingName = "gls",
        extra_camera_noise: bool = True,
    ) -> ExtrinsicResult:
        """Estimate ``T_cam_lidar`` from scratch: closed-form initial guess, then :func:`refine_extrinsic`.

        Parameters
        ----------
        observations
            The plane observations.
        initial
            Starting transform; by default :func:`~thermomap.calib.initial.initial_from_trihedron` when
            every pair has three planes, else :func:`~thermomap.calib.initial.initial_from_planes`.
        loss, loss_scale_m, pair_weighting, max_iterations, reject_outliers, require_observable, weighting,
        extra_camera_noise
            As for :func:`refine_extrinsic`.

        Raises
        ------
        DegenerateError
            When the poses do not constrain every degree of freedom (the message names the weak direction).
        CalibrationError
            When the solver fails.
        """
        problem = ExtrinsicProblem.of(observations)
        if initial is None:
            initial = (
                initial_from_trihedron(problem.observations)
                if problem.planes_per_pair == 3
                else initial_from_planes(problem.observations)
            )
        return refine_extrinsic(
            problem,
            initial,
            loss=loss,
            loss_scale_m=loss_scale_m,
            pair_weighting=pair_weighting,
            max_iterations=max_iterations,
            reject_outliers=reject_outliers,
            require_observable=require_observable,
            weighting=weighting,
            extra_camera_noise=extra_camera_noise,
        )

    @property
    def std_rotation_total_deg(self) -> float:
        """Total rotation uncertainty ``sqrt(Σ σ_φ²)`` (the RMS rotation angle error), degrees."""
        return float(np.sqrt(np.sum(self.std_rotation_deg**2)))


def refine_extrinsic(
    observations: Observations,
    initial: Transform,
    *,
    loss: LossName = "huber",
    loss_scale_m: float | Literal["auto"] = 0.02,
    pair_weighting: bool | None = None,
    max_iterations: int = 100,
    require_observable: bool = True,
    reject_outliers: bool = True,
    ftol: float = 1e-10,
    xtol: float = 1e-10,
    weighting: WeightingName = "gls",
    extra_camera_noise: bool = True,
) -> ExtrinsicResult:
    """Refine ``T_cam_lidar`` by robust Levenberg–Marquardt on the point-to-plane residuals.

    Parameters
    ----------
    observations
        The plane observations (or an :class:`ExtrinsicProblem`).
    initial
        Starting transform, e.g. from :mod:`thermomap.calib.initial`.
    loss
        ``"huber"``, ``"cauchy"`` (robust, by iteratively re-weighted least squares) or ``"linear"``.
    loss_scale_m
        Residual (metres) where the robust loss departs from the square; ``"auto"``: Huber's/Cauchy's 95 %
        efficiency constant times the robust sigma (1.4826 MAD) of the initial residuals, re-estimated once
        from the converged residuals followed by a second (short) solve.
    pair_weighting
        Shorthand kept for callers of the first version: ``True`` is ``weighting="planes"``, ``False``
        ``weighting="points"``; None (default) leaves ``weighting`` alone.
    max_iterations
        Maximum number of Levenberg–Marquardt steps (accepted or rejected) per solve.
    require_observable
        Check at the start that the data constrain all six degrees of freedom
        (:func:`~thermomap.calib.uncertainty.check_observability`).
    reject_outliers
        After the robust solve, drop the points more than 3 robust sigmas (per plane) from their plane and
        re-solve, until the inlier set stops changing (at most 3 rounds). A bounded-influence loss (Huber)
        still lets one-sided stray points (mixed returns from the background) pull every plane by a fraction
        of the loss scale; this removes that bias. ``False`` gives the pure M-estimator.
    ftol, xtol
        Convergence on the relative cost decrease and on the step (translation scaled by the typical range).
    weighting
        ``"gls"``, ``"planes"`` or ``"points"`` (module docstring).
    extra_camera_noise
        Estimate a camera-plane error level common to all planes on top of their given ``sigma_cam_*``
        (e.g. the intrinsics' error, which PnP does not see); ``False`` trusts the given values where given.

    Returns
    -------
    ExtrinsicResult

    Raises
    ------
    DegenerateError
        When ``require_observable`` and the data leave a direction unconstrained.
    CalibrationError
        When the solver produces non-finite values.
    ValueError
        On bad arguments.
    """
    if loss not in _AUTO_SCALE_FACTOR:
        raise ValueError(f"loss must be one of {sorted(_AUTO_SCALE_FACTOR)}, got {loss!r}")
    if pair_weighting is not None:
        weighting = "planes" if pair_weighting else "points"
    if weighting not in ("gls", "planes", "points"):
        raise ValueError(f"weighting must be 'gls', 'planes' or 'points', got {weighting!r}")
    pair_weighting = weighting == "planes"
    if max_iterations < 1:
        raise ValueError(f"max_iterations must be >= 1, got {max_iterations}")
    if not isinstance(initial, Transform):
        raise ValueError(f"initial must be a Transform, got {type(initial).__name__}")
    auto = loss_scale_m == "auto"
    if not auto:
        scale_m = float(loss_scale_m)
        if not (np.isfinite(scale_m) and scale_m > 0):
            raise ValueError(f"loss_scale_m must be positive or 'auto', got {loss_scale_m!r}")
    problem = ExtrinsicProblem.of(observations)
    stacked = problem.stacked
    w_pair = stacked.pair_weights() if pair_weighting else np.ones(stacked.num_points)

    q0 = stacked.transformed(initial)
    range_m = float(np.sqrt(np.mean(np.sum(q0 * q0, axis=1))))
    # Every plane counts once in the check, whatever the weighting: it asks about the poses' geometry (the
    # thresholds were measured so), not about which plane has the most points.
    observability = check_observability(
        stacked.jacobian(q0),
        stacked.pair_weights(),
        characteristic_range_m=range_m,
        R_cam_lidar=initial.R,
        raise_on_degenerate=require_observable,
    )
    if auto:
        scale_m = _auto_scale(stacked.residuals(q0), loss)

    def solve(T0: Transform, mask: npt.NDArray[np.bool_] | None) -> tuple[Transform, int, bool, Array]:
        w = w_pair if mask is None else _weights(stacked, pair_weighting, mask)
        return _levenberg_marquardt(stacked, T0, w, loss, scale_m, max_iterations, ftol, xtol, range_m)

    T, iterations, converged, history = solve(initial, None)
    histories = [history]
    if auto and loss != "linear":
        scale_m = _auto_scale(stacked.residuals(stacked.transformed(T)), loss)
        T, more, converged, history = solve(T, None)
        iterations += more
        histories.append(history)
    mask = None
    if reject_outliers:
        for _ in range(_REJECTION_ROUNDS):
            new_mask = inlier_mask(stacked, stacked.residuals(stacked.transformed(T)))
            if mask is not None and np.array_equal(new_mask, mask):
                break
            mask = new_mask
            T, more, converged, history = solve(T, mask)
            iterations += more
            histories.append(history)
    gls_noise: NoiseModel | None = None
    if weighting == "gls":
        mask = np.ones(stacked.num_points, dtype=bool) if mask is None else mask
        rays = unit_rays_3n(stacked.points_lidar_3n)
        for _ in range(_GLS_ROUNDS):
            geo = ray_geometry(
                stacked.points_lidar_3n, rays, stacked.normals_cam_3n, stacked.distances_cam_m, T
            )
            _, noise = _ray_covariance(stacked, geo, mask, loss, scale_m, gls_noise, extra_camera_noise)
            T, more, converged, history = solve_gls(
                stacked.points_lidar_3n,
                stacked.normals_cam_3n,
                stacked.distances_cam_m,
                stacked.plane_normals_cam,
                stacked.starts,
                T,
                mask,
                noise,
                lambda r: robust_weights(r, loss, scale_m),
                max_iterations=max_iterations,
                ftol=ftol,
                xtol=xtol,
                range_m=range_m,
            )
            iterations += more
            histories.append(history)
            gls_noise = noise
            if reject_outliers:
                mask = inlier_mask(stacked, stacked.residuals(stacked.transformed(T)))
    weights = w_pair if mask is None else _weights(stacked, pair_weighting, mask)
    return _result(
        problem,
        T,
        weights,
        loss,
        scale_m,
        iterations,
        converged,
        np.concatenate(histories),
        observability.ratio,
        gls_noise,
        extra_camera_noise,
    )


def _ray_covariance(
    stacked: StackedPlanes,
    geo: RayGeometry,
    mask: npt.NDArray[np.bool_],
    loss: LossName,
    scale_m: float,
    estimator_noise: NoiseModel | None,
    extra_camera_noise: bool,
) -> tuple[Array, NoiseModel]:
    """The two-level covariance and noise levels with range noise along the rays (:mod:`~thermomap.calib.gls`)."""
    w = mask * robust_weights(geo.residuals_m, loss, scale_m) / (geo.cosines * geo.cosines)
    return two_level_covariance(
        geo.on_plane_3n.T,
        stacked.plane_normals_cam,
        geo.residuals_m,
        w,
        stacked.starts,
        inliers=inlier_mask(stacked, geo.residuals_m) & mask,
        sigma_cam_m=stacked.sigma_cam_m,
        sigma_cam_rad=stacked.sigma_cam_rad,
        estimator_noise=estimator_noise,
        extra_camera_noise=extra_camera_noise,
        point_noise_scale=geo.cosines,
    )


def _weights(stacked: StackedPlanes, pair_weighting: bool, mask: npt.NDArray[np.bool_]) -> Array:
    if not pair_weighting:
        return mask.astype(np.float64)
    return stacked.pair_weights(mask)


def inlier_mask(stacked: StackedPlanes, residuals_m: Array) -> npt.NDArray[np.bool_]:
    """Points within 3 robust sigmas of their plane's median residual (sigma per plane: 1.4826 MAD)."""
    median = stacked.segment_median(residuals_m)
    dev = np.abs(residuals_m - median[stacked.plane_index])
    sigma = _MAD_TO_SIGMA * stacked.segment_median(dev)
    band = np.maximum(_INLIER_SIGMAS * sigma, _MIN_INLIER_BAND_M)
    out: npt.NDArray[np.bool_] = dev <= band[stacked.plane_index]
    return out


def _auto_scale(residuals_m: Array, loss: LossName) -> float:
    sigma = _robust_sigma(residuals_m)
    return max(_AUTO_SCALE_FACTOR[loss] * sigma, 1e-6)


def _levenberg_marquardt(
    stacked: StackedPlanes,
    initial: Transform,
    w_pair: Array,
    loss: LossName,
    scale_m: float,
    max_iterations: int,
    ftol: float,
    xtol: float,
    range_m: float,
) -> tuple[Transform, int, bool, Array]:
    """Damped Gauss–Newton with Marquardt's diagonal scaling; the robust loss by IRLS weights.

    Each step solves ``(H + λ diag(H)) δ = −g`` with ``H = Jᵀ W J`` and ``g = Jᵀ W r``, ``W`` the pair weights
    times ``ρ'(r²)`` (so ``2g`` is the exact gradient of the robust cost); a step is accepted when the robust
    cost decreases (λ ÷ 10), rejected otherwise (λ × 10).
    """
    T = initial
    q = stacked.transformed_3n(T)
    r = stacked.residuals_3n(q)
    cost = robust_cost(r, w_pair, loss, scale_m)
    history = [cost]
    lam = 1e-3
    step_scale = np.array([1.0 / range_m] * 3 + [1.0] * 3)
    converged = False
    iterations = 0
    need_linearisation = True
    H = np.zeros((6, 6))
    g = np.zeros(6)
    while iterations < max_iterations:
        if need_linearisation:
            w = w_pair * robust_weights(r, loss, scale_m)
            J = stacked.jacobian_6n(q)
            Jw = J * w
            H = Jw @ J.T
            g = Jw @ r
            need_linearisation = False
        iterations += 1
        delta = damped_step(H, g, lam, "extrinsic refinement")
        if delta is None:
            lam *= 10.0
            continue
        T_new = Transform.exp(delta) @ T
        q_new = stacked.transformed_3n(T_new)
        r_new = stacked.residuals_3n(q_new)
        cost_new = robust_cost(r_new, w_pair, loss, scale_m)
        step = float(np.linalg.norm(delta * step_scale))
        if cost_new < cost:
            decrease = cost - cost_new
            T, q, r, cost = T_new, q_new, r_new, cost_new
            history.append(cost)
            lam = max(lam / 10.0, 1e-12)
            need_linearisation = True
            if decrease <= ftol * max(cost, 1e-300) or step <= xtol:
                converged = True
                break
        else:
            if step <= xtol or cost - cost_new == 0.0:
                converged = True
                break
            lam *= 10.0
            if lam > 1e12:
                logger.debug("extrinsic LM: damping exceeded 1e12 without decrease; at a minimum")
                converged = True
                break
    if not converged:
        logger.warning("extrinsic refinement did not converge in %d iterations", max_iterations)
    return T, iterations, converged, np.array(history)


def _result(
    problem: ExtrinsicProblem,
    T: Transform,
    w_pair: Array,
    loss: LossName,
    scale_m: float,
    iterations: int,
    converged: bool,
    history: Array,
    observability_ratio: float,
    gls_noise: NoiseModel | None = None,
    extra_camera_noise: bool = False,
) -> ExtrinsicResult:
    stacked = problem.stacked
    q = stacked.transformed(T)
    r = stacked.residuals(q)
    inliers = inlier_mask(stacked, r)
    n_in = stacked.segment_sum(inliers.astype(np.float64))
    ss_in = stacked.segment_sum(np.where(inliers, r * r, 0.0))
    per_plane = np.sqrt(ss_in / np.maximum(n_in, 1.0))
    per_plane[n_in == 0] = np.nan
    rms = float(np.sqrt(np.mean(r[inliers] ** 2))) if inliers.any() else float("nan")

    if gls_noise is not None:
        geo = ray_geometry(
            stacked.points_lidar_3n,
            unit_rays_3n(stacked.points_lidar_3n),
            stacked.normals_cam_3n,
            stacked.distances_cam_m,
            T,
        )
        covariance, noise = _ray_covariance(
            stacked, geo, w_pair > 0, loss, scale_m, gls_noise, extra_camera_noise
        )
    else:
        w = w_pair * robust_weights(r, loss, scale_m)
        covariance, noise = two_level_covariance(
            q,
            stacked.plane_normals_cam,
            r,
            w,
            stacked.starts,
            inliers=inliers,
            sigma_cam_m=stacked.sigma_cam_m,
            sigma_cam_rad=stacked.sigma_cam_rad,
            extra_camera_noise=extra_camera_noise,
        )
    cov_t = translation_covariance(covariance, T.t)
    std_rot = np.degrees(np.sqrt(np.clip(np.diag(covariance)[3:], 0.0, None)))
    std_t = np.sqrt(np.clip(np.diag(cov_t), 0.0, None))
    for a in (covariance, std_rot, std_t, r, inliers, per_plane, history):
        a.setflags(write=False)
    return ExtrinsicResult(
        T_cam_lidar=T,
        covariance=covariance,
        std_rotation_deg=std_rot,
        std_translation_m=std_t,
        rms_m=rms,
        residuals_m=r,
        inliers=inliers,
        per_plane_rms_m=per_plane,
        plane_keys=tuple((o.pair_id, o.plane_id) for o in problem.observations),
        iterations=iterations,
        converged=converged,
        cost_history=history,
        noise=noise,
        loss=loss,
        loss_scale_m=scale_m,
        observability_ratio=observability_ratio,
        problem=problem,
    )
