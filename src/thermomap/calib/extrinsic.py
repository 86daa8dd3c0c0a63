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

The pieces: the observations and residuals are in :mod:`thermomap.calib.problem`, the robust solve in
:mod:`thermomap.calib.robust`, the GLS solve in :mod:`thermomap.calib.gls`, the covariance in
:mod:`thermomap.calib.uncertainty` and the degeneracy check in :mod:`thermomap.calib.observability`; this
module runs them in turn and gathers the :class:`ExtrinsicResult`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import numpy as np
import numpy.typing as npt

from thermomap.calib.gls import RayGeometry, ray_geometry, solve_gls, unit_rays_3n
from thermomap.calib.initial import initial_from_planes, initial_from_trihedron
from thermomap.calib.noise_model import NoiseModel
from thermomap.calib.observability import check_observability
from thermomap.calib.problem import ExtrinsicProblem, Observations, StackedPlanes
from thermomap.calib.robust import (
    LossName,
    auto_scale,
    check_loss,
    inlier_mask,
    robust_weights,
    solve_robust,
)
from thermomap.calib.uncertainty import translation_covariance, two_level_covariance
from thermomap.geometry import Transform

__all__ = ["ExtrinsicResult", "WeightingName", "refine_extrinsic"]

Array = npt.NDArray[np.float64]
WeightingName = Literal["gls", "planes", "points"]

# Outlier-rejection rounds at most (re-solving while the inlier set changes).
_REJECTION_ROUNDS = 3
# Re-weighting rounds of the GLS solve (noise levels re-estimated at each): the second changes the result by
# a few thousandths of a degree, a third by nothing measurable.
_GLS_ROUNDS = 2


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
        :func:`thermomap.calib.observability.check_observability`).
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
        (:func:`~thermomap.calib.observability.check_observability`).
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
    check_loss(loss)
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
        scale_m = auto_scale(stacked.residuals(q0), loss)

    def solve(start: Transform, mask: npt.NDArray[np.bool_] | None) -> tuple[Transform, int, bool, Array]:
        w = w_pair if mask is None else _weights(stacked, pair_weighting, mask)
        return solve_robust(stacked, start, w, loss, scale_m, max_iterations, ftol, xtol, range_m)

    T, iterations, converged, history = solve(initial, None)
    histories = [history]
    if auto and loss != "linear":
        scale_m = auto_scale(stacked.residuals(stacked.transformed(T)), loss)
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
            geometry = _ray_geometry(stacked, rays, T)
            _, noise = _ray_covariance(stacked, geometry, mask, loss, scale_m, gls_noise, extra_camera_noise)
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


def _ray_geometry(stacked: StackedPlanes, rays_3n: Array, T_cam_lidar: Transform) -> RayGeometry:
    """:func:`~thermomap.calib.gls.ray_geometry` of the problem's points along their (3, N) unit rays."""
    return ray_geometry(
        stacked.points_lidar_3n, rays_3n, stacked.normals_cam_3n, stacked.distances_cam_m, T_cam_lidar
    )


def _ray_covariance(
    stacked: StackedPlanes,
    geometry: RayGeometry,
    mask: npt.NDArray[np.bool_],
    loss: LossName,
    scale_m: float,
    estimator_noise: NoiseModel | None,
    extra_camera_noise: bool,
) -> tuple[Array, NoiseModel]:
    """The two-level covariance and noise levels with range noise along the rays (:mod:`~thermomap.calib.gls`)."""
    w = mask * robust_weights(geometry.residuals_m, loss, scale_m) / (geometry.cosines * geometry.cosines)
    return two_level_covariance(
        geometry.on_plane_3n.T,
        stacked.plane_normals_cam,
        geometry.residuals_m,
        w,
        stacked.starts,
        inliers=inlier_mask(stacked, geometry.residuals_m) & mask,
        sigma_cam_m=stacked.sigma_cam_m,
        sigma_cam_rad=stacked.sigma_cam_rad,
        estimator_noise=estimator_noise,
        extra_camera_noise=extra_camera_noise,
        point_noise_scale=geometry.cosines,
    )


def _weights(stacked: StackedPlanes, pair_weighting: bool, mask: npt.NDArray[np.bool_]) -> Array:
    if not pair_weighting:
        return mask.astype(np.float64)
    return stacked.pair_weights(mask)


def _result(
    problem: ExtrinsicProblem,
    T_cam_lidar: Transform,
    weights: Array,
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
    q = stacked.transformed(T_cam_lidar)
    r = stacked.residuals(q)
    inliers = inlier_mask(stacked, r)
    n_in = stacked.segment_sum(inliers.astype(np.float64))
    ss_in = stacked.segment_sum(np.where(inliers, r * r, 0.0))
    per_plane = np.sqrt(ss_in / np.maximum(n_in, 1.0))
    per_plane[n_in == 0] = np.nan
    rms = float(np.sqrt(np.mean(r[inliers] ** 2))) if inliers.any() else float("nan")

    if gls_noise is not None:
        geometry = _ray_geometry(stacked, unit_rays_3n(stacked.points_lidar_3n), T_cam_lidar)
        covariance, noise = _ray_covariance(
            stacked, geometry, weights > 0, loss, scale_m, gls_noise, extra_camera_noise
        )
    else:
        w = weights * robust_weights(r, loss, scale_m)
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
    cov_t = translation_covariance(covariance, T_cam_lidar.t)
    std_rot = np.degrees(np.sqrt(np.clip(np.diag(covariance)[3:], 0.0, None)))
    std_t = np.sqrt(np.clip(np.diag(cov_t), 0.0, None))
    for a in (covariance, std_rot, std_t, r, inliers, per_plane, history):
        a.setflags(write=False)
    return ExtrinsicResult(
        T_cam_lidar=T_cam_lidar,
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
