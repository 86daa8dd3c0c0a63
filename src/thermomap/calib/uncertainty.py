"""Uncertainty and observability of the LiDAR→camera extrinsic calibration.

Why not ``σ² (JᵀWJ)⁻¹``
-----------------------
The point residuals of one plane are not independent. The camera plane ``(n_c, d_c)`` of every plane comes
from one PnP solution, and its error is shared by all the plane's points: unlike the LiDAR noise it does not
average out over the ``K`` points. The naive covariance treats ``K`` points as ``K`` independent measurements;
on synthetic VLP-16 sets its sigmas are 3–5 times too small (:func:`iid_covariance`, kept for comparison).

The two-level model
-------------------
The residual of point ``k`` of plane ``j`` at the true transform is

    r_jk = e_j0 + e_j1 u_k1 + e_j2 u_k2 + ε_k,

with ``u_k`` the point's in-plane coordinates about the plane's inlier centroid (metres, along two orthonormal
in-plane axes of the camera plane), ``e_j0`` the camera plane's offset along its normal at the centroid
(variance ``σ_0²``), ``(e_j1, e_j2)`` its tilt (radians, variance ``σ_n²`` each) and ``ε_k`` the LiDAR noise
along the normal (variance ``σ_l,j²``, independent per point). :func:`two_level_covariance`

1. fits ``a + b·u`` to every plane's inlier residuals: the scatter about the fit gives ``σ_l,j²``
   (``K_j − 3`` degrees of freedom; the pooled value for planes with fewer than 8 inliers);
2. estimates ``σ_0²`` and ``σ_n²`` (unless given per plane) by the method of moments from the fitted
   ``(a_j, b_j)``, using their exact expectations under the linearised estimator, which accounts for the
   part of the camera errors that the six fitted parameters absorb and for the LiDAR noise in the fits;
   each estimate rests on ``ν`` plane moments (about ``G − 3`` offsets, ``2G − 3`` tilts);
3. propagates both levels through the estimator with the sandwich
   ``Σ = H⁻¹ (Σ_k w_k² σ_l² J_k J_kᵀ + Σ_j B_j S_j B_jᵀ) H⁻¹``, ``H = Jᵀ W J``, ``B_j = Σ_k w_k J_k a_kᵀ``,
   ``a_k = (1, u_k1, u_k2)``, ``S_j = diag(σ_0², σ_n², σ_n²)``;
4. scales every variance by ``ν / (ν − 2)``, ``ν`` its Welch–Satterthwaite degrees of freedom from those of
   the three noise levels: a variance estimated from few planes is itself uncertain, and errors divided by
   its square root spread like a Student t (without this, 8 plates give normalised RMS errors of 1.2–1.7).

A Monte-Carlo check (tests and ``bench/bench_extrinsic.py``) confirms that errors normalised by the reported
standard deviations have an RMS close to one. The model assumes one camera-plane error level for all planes
whose ``sigma_cam_*`` is unknown; PnP errors grow with the distance, so with a wide spread of distances the
reported standard deviations are an average.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Literal

import numpy as np
import numpy.typing as npt

from thermomap.errors import DegenerateError
from thermomap.geometry import Transform, hat
from thermomap.geometry.checks import check_array

if TYPE_CHECKING:
    from thermomap.calib.extrinsic import ExtrinsicProblem, ExtrinsicResult, PlaneObservation

__all__ = [
    "MIN_OBSERVABILITY_RATIO",
    "MIN_TILT_LEVER_M",
    "LeaveOneOut",
    "NoiseModel",
    "Observability",
    "WeakestCombination",
    "check_observability",
    "gls_influence",
    "iid_covariance",
    "leave_one_out",
    "name_direction",
    "normal_spread_advice",
    "translation_covariance",
    "two_level_covariance",
    "weakest_combination",
]

Array = npt.NDArray[np.float64]

# Degeneracy threshold on sqrt(λ_min / λ_max) of the information matrix, translations in units of the typical
# range and rotations in radians: the residual change caused by a unit step in the weakest direction relative
# to the strongest. Measured on synthetic VLP-16 sets: 15 plates tilted by up to ±35° give 0.045–0.09,
# 15 trihedra 0.12–0.15, the real acfr VLP-16 board set 0.064; plates all facing one way within ±2° give
# 0.002–0.005 (±10°: 0.017–0.026), plates turned left and right but never tilted 0.001–0.011. Below 0.02 the
# weakest direction is 50 times less constrained than the strongest and the noise decides it.
MIN_OBSERVABILITY_RATIO = 0.02
# Floor on the degrees of freedom of an estimated variance: caps the inflation ν / (ν − 2) at 3.
_MIN_DOF = 3.0
# Planes with fewer inliers than this use the pooled LiDAR noise.
_MIN_INLIERS_OWN_SIGMA = 8
# A plane's tilt about an in-plane axis enters the per-plane fits only when its points spread by at least this
# much (RMS, metres) across that axis: one VLP-16 ring spreads by its range noise only (≤ 1.5 cm).
MIN_TILT_LEVER_M = 0.025

# Normals whose RMS component along some direction is below this (sin 9°) lack variety along it.
_MIN_NORMAL_SPREAD = 0.15

Frame = Literal["camera", "lidar"]
_AXES: dict[str, tuple[tuple[str, str], ...]] = {
    "camera": (("x", "right"), ("y", "down"), ("z", "forward")),
    "lidar": (("x", "forward"), ("y", "left"), ("z", "up")),
}
_TURN = "add poses with the target turned to face left or right (rotated about its vertical axis)"
_TILT = "add poses with the target tilted up or down (rotated about its horizontal axis)"
_ADVICE: dict[str, dict[str, str]] = {
    "camera": {"x": _TURN, "y": _TILT, "z": "add poses with the target facing the camera squarely"},
    "lidar": {"y": _TURN, "z": _TILT, "x": "add poses with the target facing the sensors squarely"},
}
_GENERIC_ADVICE = "add poses at other distances and places in the field of view, tilted in several directions"


@dataclass(frozen=True, eq=False)
class NoiseModel:
    """The two-level noise model behind a covariance (all per plane, in problem order).

    Attributes
    ----------
    sigma_lidar_m
        (G,) LiDAR point noise along the plane normal, metres.
    sigma_cam_m
        (G,) camera-plane offset error at the plane's centroid, metres (given or estimated).
    sigma_cam_rad
        (G,) camera-plane tilt error about each in-plane axis, radians (given or estimated).
    """

    sigma_lidar_m: Array
    sigma_cam_m: Array
    sigma_cam_rad: Array


def _segments(starts: npt.NDArray[np.intp], n: int) -> tuple[npt.NDArray[np.intp], npt.NDArray[np.intp]]:
    counts = np.diff(np.append(starts, n)).astype(np.intp)
    return counts, np.repeat(np.arange(starts.shape[0], dtype=np.intp), counts)


def _in_plane_basis(normals: Array) -> tuple[Array, Array]:
    helper = np.where(np.abs(normals[:, :1]) < 0.9, [[1.0, 0.0, 0.0]], [[0.0, 1.0, 0.0]])
    e1 = np.cross(normals, helper)
    e1 /= np.linalg.norm(e1, axis=1, keepdims=True)
    return e1, np.cross(normals, e1)


def two_level_covariance(
    points_cam: npt.ArrayLike,
    plane_normals_cam: npt.ArrayLike,
    residuals_m: npt.ArrayLike,
    weights: npt.ArrayLike,
    starts: npt.ArrayLike,
    *,
    inliers: npt.ArrayLike | None = None,
    sigma_cam_m: npt.ArrayLike | None = None,
    sigma_cam_rad: npt.ArrayLike | None = None,
    estimator_noise: NoiseModel | None = None,
    extra_camera_noise: bool = False,
    point_noise_scale: npt.ArrayLike | None = None,
) -> tuple[Array, NoiseModel]:
    """Covariance of the weighted point-to-plane estimator under the two-level model (module docstring).

    Every per-point quantity involved (the residual Jacobian ``[n, q × n]`` and the affine basis
    ``(1, u1, u2)``) is an affine function of the camera-frame point ``q`` with per-plane coefficients, so
    all the per-plane sums reduce to weighted moments of ``(1, q)``: one pass over the points per weighting.

    Parameters
    ----------
    points_cam
        (N, 3) the points in the camera frame at the solution, metres.
    plane_normals_cam
        (G, 3) the camera normal of every plane.
    residuals_m
        (N,) residuals at the solution, metres.
    weights
        (N,) final weights of the estimator (pair weights times robust weights, zero for rejected points).
    starts
        (G,) index of the first point of every plane (points of a plane are contiguous).
    inliers
        (N,) points used to estimate the noise levels (default: all).
    sigma_cam_m, sigma_cam_rad
        (G,) known camera-plane offset (metres) and tilt (radians) errors; NaN (or None) where unknown.
    estimator_noise
        When the estimate is the generalised least-squares one of :func:`gls_influence` (``weights`` then
        being its per-point robust weights), the noise model its weights were built from; None: the plain
        weighted least squares with ``weights``.
    extra_camera_noise
        Estimate a camera-plane error common to every plane on top of the known ``sigma_cam_*`` (which then
        act as per-plane floors, e.g. the PnP covariance); otherwise only the planes without known values
        get the estimated level.
    point_noise_scale
        (N,) ``s_k``: the LiDAR noise of point ``k`` along the normal is ``σ_l,j s_k`` (e.g. the cosine between
        its ray and the normal, for range noise ``σ_l,j`` along the ray); default one. The per-plane fits
        are then weighted by ``1 / s_k²`` and the reported ``sigma_lidar_m`` is the noise before scaling.

    Returns
    -------
    covariance
        (6, 6) of ``δ = (ρ, φ)`` (left perturbation, camera frame), SI units.
    noise
        The noise levels used.
    """
    q = _as(points_cam, (None, 3), "points_cam")
    n = q.shape[0]
    normals = _as(plane_normals_cam, (None, 3), "plane_normals_cam")
    G = normals.shape[0]
    r = _as(residuals_m, (n,), "residuals_m")
    w = _as(weights, (n,), "weights")
    st = np.asarray(starts, dtype=np.intp)
    if st.shape != (G,) or st[0] != 0 or np.any(np.diff(st) <= 0) or st[-1] >= n:
        raise ValueError(f"starts must be {G} increasing plane offsets from 0 below N={n}, got {st}")
    m = np.ones(n) if inliers is None else np.asarray(inliers, dtype=bool).astype(np.float64)
    if m.shape != (n,):
        raise ValueError(f"inliers must have shape ({n},), got {m.shape}")
    s_pt = np.ones(n) if point_noise_scale is None else _as(point_noise_scale, (n,), "point_noise_scale")
    if not np.all(s_pt > 0):
        raise ValueError("point_noise_scale must be positive")
    known_off = _per_plane(sigma_cam_m, G, "sigma_cam_m")
    known_tilt = _per_plane(sigma_cam_rad, G, "sigma_cam_rad")
    _, index = _segments(st, n)

    # Products of X = (1, q): the 10 distinct entries of X Xᵀ, as (10, N) rows.
    q3 = np.ascontiguousarray(q.T)
    iu = np.triu_indices(4)
    X = np.vstack([np.ones(n), q3])
    products = X[iu[0]] * X[iu[1]]

    def moments(weight: Array) -> Array:
        """(G, 4, 4) per-plane Σ weight X Xᵀ."""
        upper = np.add.reduceat(products * weight, st, axis=1).T
        S = np.zeros((G, 4, 4))
        S[:, iu[0], iu[1]] = upper
        S[:, iu[1], iu[0]] = upper
        return S

    # Planes with fewer than 3 inliers use all their points.
    n_in = np.add.reduceat(m, st)
    use = np.where((n_in >= 3)[index], m, 1.0)
    n_use = np.add.reduceat(use, st)
    use = use / (s_pt * s_pt)  # the fits weight every point by its inverse noise variance
    S_use = moments(use)
    centroid = S_use[:, 0, 1:] / S_use[:, 0, 0:1]
    axes, lever_m = _principal_axes(normals, S_use, centroid)
    # The per-plane fit leaves out a tilt whose lever arm is too short to measure it (a plate crossed by one
    # ring): there the in-plane spread is the range noise itself, which the fit would absorb.
    fit = np.concatenate([np.ones((G, 1), dtype=bool), lever_m >= MIN_TILT_LEVER_M], axis=1)  # (G, 3)
    Mmap = _affine_maps(normals, centroid, axes)  # (G, 9, 4): x = (a, J) = M (1, q)

    def gram(S: Array) -> Array:
        out: Array = np.einsum("gik,gkl,gjl->gij", Mmap, S, Mmap)
        return out

    X_use, X_w, X_uw = gram(S_use), gram(moments(w)), gram(moments(use * w * s_pt * s_pt))
    X_w2 = gram(moments(w * w * s_pt * s_pt))
    outer = fit[:, :, None] & fit[:, None, :]
    Gm = np.where(outer, X_use[:, :3, :3], 0.0) + np.eye(3) * (~fit)[:, :, None]
    Ginv = np.asarray(np.linalg.pinv(Gm), dtype=np.float64)
    h = fit * np.einsum("gik,gk->gi", Mmap[:, :3], np.add.reduceat(X * (use * r), st, axis=1).T)
    z_hat = np.einsum("gij,gj->gi", Ginv, h)  # (G, 3) fitted offset and tilts per plane
    ss = np.add.reduceat(use * r * r, st) - np.einsum("gi,gi->g", h, z_hat)
    dof_l = np.clip(n_use - fit.sum(axis=1), 0.0, None)
    pooled = float(np.sum(np.clip(ss, 0, None)) / max(float(np.sum(dof_l)), 1.0))
    sigma_l2 = np.where(
        n_use >= _MIN_INLIERS_OWN_SIGMA, np.clip(ss, 0, None) / np.maximum(dof_l, 1.0), pooled
    )

    # The estimator's normal equations Σ_j C_j Σ_k w_k x_k r_k = 0, x = (a, J): C_j = [0, I] for weighted
    # least squares, the generalised least-squares maps otherwise.
    if estimator_noise is None:
        C = np.zeros((G, 6, 9))
        C[:, :, 3:] = np.eye(6)
    else:
        C = gls_influence(X_w, estimator_noise)
    H = np.einsum("gij,gjk->ik", C, X_w[:, :, 3:])
    H = 0.5 * (H + H.T)
    Hinv = _inverse(H)
    B = np.einsum("gij,gjk->gik", C, X_w[:, :, :3])  # (G, 6, 3): response to the camera-plane errors
    Bstack = B.transpose(1, 0, 2).reshape(6, 3 * G)
    meat_l = np.einsum("g,gij,gjk,glk->il", sigma_l2, C, X_w2, C)

    known_s = np.zeros((G, 3))
    known_s[:, 0] = np.nan_to_num(known_off) ** 2
    known_s[:, 1:] = (np.nan_to_num(known_tilt) ** 2)[:, None]
    unknown = np.zeros((G, 3, 2))
    unknown[:, 0, 0] = True if extra_camera_noise else np.isnan(known_off)
    unknown[:, 1:, 1] = True if extra_camera_noise else np.isnan(known_tilt)[:, None]
    if unknown.any():
        Z = (fit[:, :, None] * np.einsum("gij,gjk->gik", Ginv, X_use[:, :3, 3:])).reshape(3 * G, 6)
        X_lidar = (
            fit[:, :, None] * sigma_l2[:, None, None] * np.einsum("gij,gjk,glk->gil", Ginv, X_uw[:, :3, :], C)
        ).reshape(3 * G, 6)
        lidar_diag = (
            (fit * sigma_l2[:, None] * np.diagonal(Ginv, axis1=1, axis2=2)).reshape(-1)
            - 2.0 * np.sum((X_lidar @ Hinv) * Z, axis=1)
            + np.sum((Z @ Hinv @ meat_l @ Hinv) * Z, axis=1)
        )
        sigma0_2, sigman_2, nu0, nun = _moment_estimates(
            Z, Hinv, Bstack, lidar_diag, z_hat, known_s, unknown, fit
        )
    else:
        sigma0_2 = sigman_2 = 0.0
        nu0 = nun = np.inf
    S_known = known_s
    S_0 = unknown[..., 0] * sigma0_2
    S_n = unknown[..., 1] * sigman_2
    S = S_known + S_0 + S_n  # (G, 3)

    def sandwich(meat: Array) -> Array:
        out: Array = Hinv @ meat @ Hinv
        return out

    parts = [sandwich(meat_l), sandwich((Bstack * S_known.reshape(-1)) @ Bstack.T)]
    parts += [sandwich((Bstack * S_x.reshape(-1)) @ Bstack.T) for S_x in (S_0, S_n)]
    cov = sum(parts[1:], parts[0])
    # Welch–Satterthwaite: the effective degrees of freedom of every variance, then the Student-t factor
    # ν / (ν − 2), so that errors divided by the reported sigmas keep unit RMS when few planes estimate
    # the camera errors.
    v = np.array([np.diag(p) for p in parts])  # (4, 6)
    dof = np.array([max(float(np.sum(dof_l)), 1.0), np.inf, max(nu0, _MIN_DOF), max(nun, _MIN_DOF)])
    nu_eff = np.sum(v, axis=0) ** 2 / np.maximum(np.sum(v**2 / dof[:, None], axis=0), 1e-300)
    factor = np.sqrt(np.maximum(nu_eff, _MIN_DOF) / (np.maximum(nu_eff, _MIN_DOF) - 2.0))
    cov = factor[:, None] * cov * factor[None, :]
    cov = 0.5 * (cov + cov.T)
    noise = NoiseModel(
        sigma_lidar_m=np.sqrt(sigma_l2),
        sigma_cam_m=np.sqrt(S[:, 0]),
        sigma_cam_rad=np.sqrt(S[:, 1]),
    )
    return cov, noise


def _principal_axes(normals: Array, S: Array, centroid: Array) -> tuple[Array, Array]:
    """(G, 2, 3) in-plane principal axes of every plane's points (widest first) and (G, 2) their spreads (m).

    ``S`` are the per-plane moments ``Σ (1, q)(1, q)ᵀ`` (G, 4, 4).
    """
    second = S[:, 1:, 1:] / S[:, :1, :1] - centroid[:, :, None] * centroid[:, None, :]
    E = np.stack(_in_plane_basis(normals), axis=1)  # (G, 2, 3)
    C2 = np.einsum("gai,gij,gbj->gab", E, second, E)
    lam, vec = np.linalg.eigh(C2)  # ascending
    axes = np.einsum("gab,gai->gbi", vec[:, :, ::-1], E)
    return axes, np.sqrt(np.clip(lam[:, ::-1], 0.0, None))


def gls_influence(X_w: npt.ArrayLike, noise: NoiseModel) -> Array:
    """Per-plane maps ``C_j`` of the generalised least-squares (GLS) normal equations.

    Under the two-level model the residuals of plane ``j`` have the covariance
    ``σ_l² W⁻¹ + A S Aᵀ`` (``W`` the robust weights, ``A`` the rows ``a_k = (1, u_k1, u_k2)``,
    ``S = diag(σ_0², σ_n², σ_n²)``). Its inverse, by Woodbury, is
    ``σ_l⁻² (W − W A M⁻¹ Aᵀ W)``, ``M = σ_l² S⁻¹ + Aᵀ W A``: a plane's points count as independent LiDAR
    measurements except for the part the camera plane's own error explains, so a plane with many points
    is worth at most what its camera plane is. The normal equations ``Σ_j Jᵀ C⁻¹ r = 0`` read
    ``Σ_j C_j Σ_k w_k x_k r_k = 0`` with ``x = (a, J)`` and ``C_j = σ_l⁻² [−Jᵀ W A M⁻¹, I]`` (6 × 9).

    Parameters
    ----------
    X_w
        (G, 9, 9) per-plane ``Σ_k w_k x_k x_kᵀ``.
    noise
        The noise levels (per plane); zero camera errors give per-point weights ``σ_l⁻²``.

    Returns
    -------
    (G, 6, 9) the maps ``C_j``.
    """
    X = np.asarray(X_w, dtype=np.float64)
    G = X.shape[0]
    if X.shape != (G, 9, 9):
        raise ValueError(f"X_w must have shape (G, 9, 9), got {X.shape}")
    s2 = np.maximum(np.asarray(noise.sigma_lidar_m, dtype=np.float64) ** 2, 1e-12)
    root = np.stack(
        [noise.sigma_cam_m, noise.sigma_cam_rad, noise.sigma_cam_rad], axis=1
    )  # (G, 3) square roots of S
    if root.shape != (G, 3) or s2.shape != (G,):
        raise ValueError(f"noise must describe {G} planes")
    AWA = X[:, :3, :3]
    inner = root[:, :, None] * AWA * root[:, None, :] + s2[:, None, None] * np.eye(3)
    Minv = root[:, :, None] * np.linalg.inv(inner) * root[:, None, :]  # (σ² S⁻¹ + AᵀWA)⁻¹, S may be 0
    C = np.zeros((G, 6, 9))
    C[:, :, :3] = -np.einsum("gij,gjk->gik", X[:, 3:, :3], Minv)
    C[:, :, 3:] = np.eye(6)
    out: Array = C / s2[:, None, None]
    return out


def _affine_maps(normals: Array, centroid: Array, axes: Array | None = None) -> Array:
    """(G, 9, 4) maps from (1, q) to (a0, a1, a2, J_ρ, J_φ) for every plane.

    ``a = (1, e1·(q − c), e2·(q − c))`` with ``(e1, e2)`` in-plane axes (``axes`` (G, 2, 3), default any
    orthonormal pair); ``J_ρ = n``; ``J_φ = q × n = −[n]× q``.
    """
    G = normals.shape[0]
    e1, e2 = _in_plane_basis(normals) if axes is None else (axes[:, 0], axes[:, 1])
    M = np.zeros((G, 9, 4))
    M[:, 0, 0] = 1.0
    M[:, 1, 0] = -np.einsum("gi,gi->g", e1, centroid)
    M[:, 1, 1:] = e1
    M[:, 2, 0] = -np.einsum("gi,gi->g", e2, centroid)
    M[:, 2, 1:] = e2
    M[:, 3:6, 0] = normals
    M[:, 6:9, 1:] = -hat(normals)
    return M


def _moment_estimates(
    Z: Array,
    Hinv: Array,
    Bstack: Array,
    lidar_diag: Array,
    z_hat: Array,
    known_s: Array,
    unknown: Array,
    fit: npt.NDArray[np.bool_],
) -> tuple[float, float, float, float]:
    """Method-of-moments estimates of the unknown camera offset and tilt variances, and their dof.

    With ``r⁰`` the residuals at the truth, the fitted per-plane coefficients are
    ``ẑ = L r⁰ − Z H⁻¹ Jᵀ W r⁰`` (``L``: per-plane affine fit, ``Z = L J``); the camera part gives
    ``ẑ = (I − Z H⁻¹ B) e``, the LiDAR part has the expected squares ``lidar_diag``. Equating the sums of
    ``ẑ²`` over offsets and over tilts with their expectations gives two linear equations in the unknowns.
    """
    G = z_hat.shape[0]
    M = np.eye(3 * G) - Z @ Hinv @ Bstack
    M2 = M * M
    expected_known = M2 @ known_s.reshape(-1) + lidar_diag
    cols = M2 @ unknown.reshape(3 * G, 2)  # expected ẑ² per unit unknown variance
    observed = (z_hat * z_hat).reshape(-1)
    rows = np.zeros((2, 3 * G))
    rows[0, 0::3] = 1.0
    rows[1, 1::3] = rows[1, 2::3] = 1.0
    rows *= fit.reshape(-1)  # tilts the per-plane fits left out
    lhs = rows @ cols
    rhs = rows @ (observed - expected_known)
    active = [k for k in range(2) if unknown[..., k].any()]
    sol = np.zeros(2)
    while active:
        sub = np.ix_(active, active)
        x = np.linalg.lstsq(lhs[sub], rhs[active], rcond=None)[0]
        if np.all(x >= 0):
            sol[active] = x
            break
        active = [k for k, v in zip(active, x, strict=True) if v > 0]
    # Degrees of freedom of each estimate: the number of plane moments left after the fit (lhs diagonal).
    nu = np.diag(lhs)
    return float(sol[0]), float(sol[1]), float(nu[0]), float(nu[1])


def iid_covariance(J: npt.ArrayLike, weights: npt.ArrayLike, residuals_m: npt.ArrayLike) -> Array:
    """The naive covariance ``σ² (JᵀWJ)⁻¹``, ``σ² = Σ w r² / (N − 6)``, treating every point as independent.

    Kept for comparison: it ignores the camera-plane error shared by a plane's points and is over-confident
    (see the module docstring).

    Returns
    -------
    (6, 6) covariance, SI units.
    """
    Jm = _as(J, (None, 6), "J")
    n = Jm.shape[0]
    w = _as(weights, (n,), "weights")
    r = _as(residuals_m, (n,), "residuals_m")
    sigma2 = float(w @ (r * r)) / max(n - 6, 1)
    out: Array = sigma2 * _inverse(Jm.T @ (w[:, None] * Jm))
    return out


def translation_covariance(covariance: npt.ArrayLike, t_cam_lidar: npt.ArrayLike) -> Array:
    """Covariance of the translation vector ``t`` from that of ``δ = (ρ, φ)`` (left perturbation).

    ``exp(δ) T`` has translation ``t + ρ + φ × t`` to first order, so ``δt = [I, −[t]×] δ``.

    Returns
    -------
    (3, 3) covariance of ``t``, m².
    """
    C = _as(covariance, (6, 6), "covariance")
    t = _as(t_cam_lidar, (3,), "t_cam_lidar")
    Amat = np.concatenate([np.eye(3), -hat(t)], axis=1)
    out: Array = Amat @ C @ Amat.T
    return out


@dataclass(frozen=True, eq=False)
class Observability:
    """Eigen-analysis of the information matrix ``JᵀWJ`` in comparable units.

    Attributes
    ----------
    eigenvalues
        (6,) ascending, of ``S JᵀWJ S`` with ``S = diag(L, L, L, 1, 1, 1)`` (translations in units of L).
    eigenvectors
        (6, 6) columns, in the same scaled coordinates.
    characteristic_range_m
        L, metres.
    ratio
        ``sqrt(eigenvalues[0] / eigenvalues[-1])``.
    weak_direction
        (6,) the weakest direction in physical units ``(ρ [m], φ [rad])``, unit norm in scaled units.
    description
        The weak direction and the pose to add, in words.
    """

    eigenvalues: Array
    eigenvectors: Array
    characteristic_range_m: float
    ratio: float
    weak_direction: Array
    description: str

    @property
    def degenerate(self) -> bool:
        return self.ratio < MIN_OBSERVABILITY_RATIO


def check_observability(
    J: npt.ArrayLike,
    W: npt.ArrayLike,
    *,
    characteristic_range_m: float | None = None,
    R_cam_lidar: npt.ArrayLike | None = None,
    min_ratio: float = MIN_OBSERVABILITY_RATIO,
    raise_on_degenerate: bool = True,
) -> Observability:
    """Check that the point-to-plane residuals constrain all six degrees of freedom.

    Parameters
    ----------
    J
        (N, 6) residual Jacobian (``δ = (ρ, φ)`` in the camera frame; its first three columns are the camera
        normals).
    W
        (N,) non-negative weights.
    characteristic_range_m
        Lever arm used to make translations comparable with rotations (metres); default: the ratio of the RMS
        norms of the rotation and translation columns of ``J``.
    R_cam_lidar
        (3, 3) rotation used to also name the weak direction in LiDAR axes.
    min_ratio
        Threshold on ``sqrt(λ_min / λ_max)`` (see :data:`MIN_OBSERVABILITY_RATIO`).
    raise_on_degenerate
        Raise instead of only reporting.

    Returns
    -------
    Observability

    Raises
    ------
    DegenerateError
        When the ratio is below ``min_ratio`` (and ``raise_on_degenerate``); the message names the weak
        direction in words and the pose to add.
    """
    Jm = _as(J, (None, 6), "J")
    w = _as(W, (Jm.shape[0],), "W")
    if np.any(w < 0) or not np.any(w > 0):
        raise ValueError("W must be non-negative with at least one positive weight")
    if characteristic_range_m is None:
        L = float(
            np.sqrt(np.sum(w[:, None] * Jm[:, 3:] ** 2) / max(np.sum(w[:, None] * Jm[:, :3] ** 2), 1e-300))
        )
    else:
        L = float(characteristic_range_m)
    if not (np.isfinite(L) and L > 0):
        L = 1.0
    scale = np.array([L, L, L, 1.0, 1.0, 1.0])
    Js = Jm * scale
    info = Js.T @ (w[:, None] * Js)
    lam, vec = np.linalg.eigh(info)
    lam = np.clip(lam, 0.0, None)
    ratio = float(np.sqrt(lam[0] / lam[-1])) if lam[-1] > 0 else 0.0
    v = vec[:, 0]
    R = None if R_cam_lidar is None else _as(R_cam_lidar, (3, 3), "R_cam_lidar")
    description = _describe(v, Jm[:, :3], w, R)
    result = Observability(
        eigenvalues=lam,
        eigenvectors=vec,
        characteristic_range_m=L,
        ratio=ratio,
        weak_direction=v * scale,
        description=description,
    )
    if raise_on_degenerate and ratio < min_ratio:
        raise DegenerateError(
            f"the calibration poses do not constrain {description} "
            f"(information ratio {ratio:.3g} < {min_ratio:g}, translations scaled by {L:.2f} m)"
        )
    return result


def name_direction(v: npt.ArrayLike, frame: Frame = "camera") -> tuple[str, str]:
    """Name a direction in words: ``("z", "the camera's z axis (forward)")`` or ``("", "the camera direction
    (+0.71, +0.00, +0.70)")`` when no axis is within 32° of it (the sign of ``v`` is ignored).
    """
    u = np.asarray(v, dtype=np.float64)
    u = u / np.linalg.norm(u)
    i = int(np.argmax(np.abs(u)))
    label = "camera" if frame == "camera" else "LiDAR"
    if abs(u[i]) >= 0.85:
        letter, word = _AXES[frame][i]
        return letter, f"the {label}'s {letter} axis ({word})"
    return "", f"the {label} direction ({', '.join(f'{c:+.2f}' for c in u)})"


def normal_spread_advice(
    normals: npt.ArrayLike, weights: npt.ArrayLike | None = None, frame: Frame = "camera"
) -> str | None:
    """Say how the target normals lack variety and which pose to add, or None when they vary enough.

    Parameters
    ----------
    normals
        (G, 3) unit normals of the target planes (or one row per point, with ``weights``).
    weights
        (G,) non-negative weights (default equal).
    frame
        ``"camera"`` (x right, y down, z forward) or ``"lidar"`` (x forward, y left, z up).

    Returns
    -------
    A sentence, or None when the normals spread by more than about 9° in every direction.
    """
    N = np.asarray(normals, dtype=np.float64)
    w = np.ones(N.shape[0]) if weights is None else np.asarray(weights, dtype=np.float64)
    moment = N.T @ (w[:, None] * N) / float(np.sum(w))
    lam, vec = np.linalg.eigh(moment)
    spread = np.sqrt(np.clip(lam, 0.0, None))
    if spread[1] < _MIN_NORMAL_SPREAD:
        _, main = name_direction(vec[:, 2], frame)
        cone = np.degrees(np.arcsin(min(float(np.hypot(spread[0], spread[1])), 1.0)))
        return (
            f"the target normals all point within about {cone:.1f}° of {main}: add poses with the target "
            "turned to face left or right and tilted up or down"
        )
    if spread[0] < _MIN_NORMAL_SPREAD:
        letter, weak = name_direction(vec[:, 0], frame)
        advice = _ADVICE[frame].get(letter, f"add poses whose target normal has a component along {weak}")
        deg = np.degrees(np.arcsin(float(spread[0])))
        return f"the target normals barely vary along {weak} (spread {deg:.1f}°): {advice}"
    return None


def _name_combination(v: Array, R: Array | None) -> str:
    """A (6,) combination ``(translation, rotation)`` (rotations scaled to be comparable) in words.

    Each part carrying at least a fifth of ``|v|²`` is named, in camera axes and (with ``R``) LiDAR axes.
    """
    parts = []
    total = float(v @ v)
    for block, kind in ((v[:3], "translation along"), (v[3:], "rotation about")):
        if float(block @ block) < 0.2 * total:
            continue
        text = f"{kind} {name_direction(block, 'camera')[1]}"
        if R is not None:
            text += f", i.e. {name_direction(R.T @ block, 'lidar')[1]}"
        parts.append(text)
    return " coupled with ".join(parts)


def _describe(v: Array, normals: Array, w: Array, R: Array | None) -> str:
    advice = normal_spread_advice(normals, w, "camera") or _GENERIC_ADVICE
    return _name_combination(v, R) + "; " + advice


@dataclass(frozen=True, eq=False)
class WeakestCombination:
    """The least determined combination of a calibration's six parameters.

    Attributes
    ----------
    sigma_m
        Its standard deviation, metres, with rotations counted at the targets' range (``range_m`` × rad).
    translation_m, rotation_rad
        (3,) one standard deviation of it: the translation and the rotation (left perturbation, camera frame).
    range_m
        The targets' median range from the camera, metres.
    target_rms_m
        RMS displacement this one-σ change causes on the target points, metres: much smaller than
        ``sigma_m`` when translation and rotation cancel on the targets (a lever-arm trade-off).
    frame_R
        (3, 3) ``R_cam_lidar``, to name the directions in the LiDAR frame as well, or None.
    """

    sigma_m: float
    translation_m: Array
    rotation_rad: Array
    range_m: float
    target_rms_m: float
    frame_R: Array | None = None

    @property
    def is_trade_off(self) -> bool:
        """True when the targets barely see it (they move by less than half of ``sigma_m``)."""
        return self.target_rms_m < 0.5 * self.sigma_m

    def describe(self) -> str:
        """One sentence: what the combination is, how uncertain, and what separates it."""
        scaled = np.concatenate([self.translation_m, self.range_m * self.rotation_rad])
        text = (
            f"least determined: {_name_combination(scaled, self.frame_R)}, σ {1000 * self.sigma_m:.1f} mm "
            f"(rotation counted at the targets' median range {self.range_m:.1f} m)"
        )
        if self.is_trade_off:
            text += (
                f"; it moves the target points by only {1000 * self.target_rms_m:.1f} mm RMS, so "
                f"{self._separating_poses()} are what tells the two apart"
            )
        return text

    def _separating_poses(self) -> str:
        """Where targets must also be for a lever-arm trade-off to show (``d(p) = ρ + φ × p`` varies)."""
        axis, _ = name_direction(self.rotation_rad, "camera")
        shift, _ = name_direction(self.translation_m, "camera")
        if axis in ("x", "y"):
            return "targets nearer and farther"
        if axis == "z" and shift == "x":
            return "targets higher and lower in the image"
        if axis == "z" and shift == "y":
            return "targets further left and right in the image"
        return "targets at other distances and places in the image"


def weakest_combination(
    covariance: npt.ArrayLike, points_cam: npt.ArrayLike, R_cam_lidar: npt.ArrayLike | None = None
) -> WeakestCombination:
    """The principal direction of largest variance of a calibration's covariance.

    Parameters
    ----------
    covariance
        (6, 6) covariance of the left perturbation ``δ = (ρ, φ)`` (metres, radians), camera frame.
    points_cam
        (N, 3) the target points in the camera frame, metres (N ≥ 1).
    R_cam_lidar
        (3, 3) rotation of the calibration, to name the translation in the LiDAR frame too (optional).

    Returns
    -------
    :class:`WeakestCombination`. Rotations are scaled by the points' median range so that both kinds are
    in metres at the targets.
    """
    C = _as(covariance, (6, 6), "covariance")
    P = _as(points_cam, (None, 3), "points_cam")
    if P.shape[0] == 0:
        raise ValueError("points_cam must hold at least one point")
    L = float(np.median(np.linalg.norm(P, axis=1)))
    if not L > 0:
        raise ValueError("the target points must not all sit at the camera's centre")
    D = np.diag([1.0, 1.0, 1.0, L, L, L])
    lam, vec = np.linalg.eigh(D @ (0.5 * (C + C.T)) @ D)
    sigma = float(np.sqrt(max(lam[-1], 0.0)))
    v = vec[:, -1] * sigma
    if v[int(np.argmax(np.abs(v)))] < 0:
        v = -v
    rho, phi = v[:3], v[3:] / L
    moved = rho[None, :] + np.cross(phi[None, :], P)
    rms = float(np.sqrt(np.mean(np.sum(moved * moved, axis=1))))
    R = None if R_cam_lidar is None else _as(R_cam_lidar, (3, 3), "R_cam_lidar")
    return WeakestCombination(sigma, rho, phi, L, rms, R)


@dataclass(frozen=True, eq=False)
class LeaveOneOut:
    """The spread of the solution when each pair in turn is left out.

    Attributes
    ----------
    pair_ids
        (P,) the pair left out in each run.
    deltas
        (P, 6) ``log(T_i T_ref⁻¹)`` (``ρ`` metres, ``φ`` radians), NaN where leaving the pair out made the
        problem degenerate.
    rotation_deg, translation_m
        (P,) angle and translation distance between each run and the reference.
    covariance
        (6, 6) jackknife covariance ``(n−1)/n Σ (δ_i − δ̄)(δ_i − δ̄)ᵀ`` over the valid runs.
    std_rotation_deg, std_translation_m
        (3,) jackknife standard deviations (rotation about the camera axes; components of ``t``).
    degenerate_pairs
        Pairs without which the problem is degenerate (each is indispensable).
    """

    pair_ids: tuple[str, ...]
    deltas: Array
    rotation_deg: Array
    translation_m: Array
    covariance: Array
    std_rotation_deg: Array
    std_translation_m: Array
    degenerate_pairs: tuple[str, ...]

    @property
    def most_influential_pair(self) -> str:
        """The pair whose removal moves the solution most (by rotation angle)."""
        return self.pair_ids[int(np.nanargmax(self.rotation_deg))]


def leave_one_out(
    observations: Sequence[PlaneObservation] | ExtrinsicProblem,
    reference: ExtrinsicResult | None = None,
    **refine_kwargs: Any,
) -> LeaveOneOut:
    """Re-run the refinement with each pair left out, starting from the full solution.

    Parameters
    ----------
    observations
        The plane observations.
    reference
        The solution on all pairs (computed with :meth:`ExtrinsicResult.from_estimate` if not given).
    **refine_kwargs
        Passed to :func:`~thermomap.calib.extrinsic.refine_extrinsic` (loss, loss_scale_m, ...).

    Returns
    -------
    LeaveOneOut

    Raises
    ------
    ValueError
        With fewer than two pairs.
    """
    # Imported here: extrinsic uses this module's covariance functions.
    from thermomap.calib.extrinsic import ExtrinsicProblem, ExtrinsicResult, refine_extrinsic

    problem = ExtrinsicProblem.of(observations)
    ids = problem.pair_ids
    if len(ids) < 2:
        raise ValueError(f"leave-one-out needs at least 2 pairs, got {len(ids)}")
    if reference is None:
        reference = ExtrinsicResult.from_estimate(problem, **refine_kwargs)
    T_ref: Transform = reference.T_cam_lidar
    deltas = np.full((len(ids), 6), np.nan)
    trans = np.full(len(ids), np.nan)
    degenerate = []
    for i, pid in enumerate(ids):
        try:
            res = refine_extrinsic(problem.without_pair(pid), T_ref, **refine_kwargs)
        except DegenerateError:
            degenerate.append(pid)
            continue
        deltas[i] = (res.T_cam_lidar @ T_ref.inverse()).log()
        trans[i] = res.T_cam_lidar.translation_distance_to(T_ref)
    valid = ~np.isnan(deltas[:, 0])
    dv = deltas[valid]
    nv = dv.shape[0]
    cov = (
        (nv - 1) / nv * (dv - dv.mean(axis=0)).T @ (dv - dv.mean(axis=0))
        if nv > 1
        else np.full((6, 6), np.nan)
    )
    rot = np.degrees(np.linalg.norm(deltas[:, 3:], axis=1))
    cov_t = translation_covariance(cov, T_ref.t) if nv > 1 else np.full((3, 3), np.nan)
    return LeaveOneOut(
        pair_ids=ids,
        deltas=deltas,
        rotation_deg=rot,
        translation_m=trans,
        covariance=cov,
        std_rotation_deg=np.degrees(np.sqrt(np.clip(np.diag(cov)[3:], 0, None))),
        std_translation_m=np.sqrt(np.clip(np.diag(cov_t), 0, None)),
        degenerate_pairs=tuple(degenerate),
    )


def _inverse(H: Array) -> Array:
    try:
        return np.asarray(np.linalg.inv(H), dtype=np.float64)
    except np.linalg.LinAlgError:
        return np.asarray(np.linalg.pinv(H), dtype=np.float64)


def _as(array: npt.ArrayLike, shape: tuple[int | None, ...], name: str) -> Array:
    return check_array(array, shape, name)


def _per_plane(values: npt.ArrayLike | None, G: int, name: str) -> Array:
    if values is None:
        return np.full(G, np.nan)
    out = np.asarray(values, dtype=np.float64)
    if out.shape != (G,):
        raise ValueError(f"{name} must have shape ({G},), got {out.shape}")
    return out
