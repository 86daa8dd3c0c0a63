"""Covariance of the LiDAR→camera extrinsic estimate under the two-level noise model.

Why not ``σ² (JᵀWJ)⁻¹``
-----------------------
The point residuals of one plane are not independent. The camera plane ``(n_c, d_c)`` of every plane comes
from one PnP solution, and its error is shared by all the plane's points: unlike the LiDAR noise it does not
average out over the ``K`` points. The naive covariance (:func:`iid_covariance`, kept for comparison) treats
``K`` points as ``K`` independent measurements and is over-confident.

The two-level covariance
------------------------
With the residuals modelled as a camera-plane offset and tilt per plane plus independent LiDAR noise per point
(:mod:`thermomap.calib.noise_model`), :func:`two_level_covariance`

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
   its square root spread like a Student t.

The model assumes one camera-plane error level for all planes whose ``sigma_cam_*`` is unknown; PnP errors
grow with the distance, so with a wide spread of distances the reported standard deviations are an average.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from thermomap.calib.noise_model import NoiseModel, affine_maps, gls_influence, in_plane_basis
from thermomap.geometry import hat
from thermomap.geometry.checks import check_array

__all__ = ["MIN_TILT_LEVER_M", "iid_covariance", "translation_covariance", "two_level_covariance"]

Array = npt.NDArray[np.float64]

# Floor on the degrees of freedom of an estimated variance: caps the inflation ν / (ν − 2) at 3.
_MIN_DOF = 3.0
# Planes with fewer inliers than this use the pooled LiDAR noise.
_MIN_INLIERS_OWN_SIGMA = 8
# A plane's tilt about an in-plane axis enters the per-plane fits only when its points spread by at least this
# much (RMS, metres) across that axis: one VLP-16 ring spreads by its range noise only (≤ 1.5 cm).
MIN_TILT_LEVER_M = 0.025


def _segments(
    starts: npt.NDArray[np.intp], num_points: int
) -> tuple[npt.NDArray[np.intp], npt.NDArray[np.intp]]:
    """(G,) point counts of the planes starting at ``starts`` and (N,) the plane of every point."""
    counts = np.diff(np.append(starts, num_points)).astype(np.intp)
    return counts, np.repeat(np.arange(starts.shape[0], dtype=np.intp), counts)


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
    q = check_array(points_cam, (None, 3), "points_cam")
    n = q.shape[0]
    normals = check_array(plane_normals_cam, (None, 3), "plane_normals_cam")
    G = normals.shape[0]
    r = check_array(residuals_m, (n,), "residuals_m")
    w = check_array(weights, (n,), "weights")
    st = np.asarray(starts, dtype=np.intp)
    if st.shape != (G,) or st[0] != 0 or np.any(np.diff(st) <= 0) or st[-1] >= n:
        raise ValueError(f"starts must be {G} increasing plane offsets from 0 below N={n}, got {st}")
    m = np.ones(n) if inliers is None else np.asarray(inliers, dtype=bool).astype(np.float64)
    if m.shape != (n,):
        raise ValueError(f"inliers must have shape ({n},), got {m.shape}")
    s_pt = (
        np.ones(n) if point_noise_scale is None else check_array(point_noise_scale, (n,), "point_noise_scale")
    )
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
    Mmap = affine_maps(normals, centroid, axes)  # (G, 9, 4): x = (a, J) = M (1, q)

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


def _principal_axes(normals: Array, moments: Array, centroids: Array) -> tuple[Array, Array]:
    """(G, 2, 3) in-plane principal axes of every plane's points (widest first) and (G, 2) their spreads (m).

    ``moments`` are the per-plane ``Σ (1, q)(1, q)ᵀ`` (G, 4, 4), ``centroids`` (G, 3) the planes' centroids.
    """
    S = moments
    second = S[:, 1:, 1:] / S[:, :1, :1] - centroids[:, :, None] * centroids[:, None, :]
    E = np.stack(in_plane_basis(normals), axis=1)  # (G, 2, 3)
    C2 = np.einsum("gai,gij,gbj->gab", E, second, E)
    lam, vec = np.linalg.eigh(C2)  # ascending
    axes = np.einsum("gab,gai->gbi", vec[:, :, ::-1], E)
    return axes, np.sqrt(np.clip(lam[:, ::-1], 0.0, None))


def _moment_estimates(
    fit_jacobian: Array,
    hessian_inv: Array,
    camera_response: Array,
    lidar_diag: Array,
    fitted: Array,
    known_variances: Array,
    unknown: Array,
    fitted_terms: npt.NDArray[np.bool_],
) -> tuple[float, float, float, float]:
    """Method-of-moments estimates of the unknown camera offset and tilt variances, and their dof.

    With ``r⁰`` the residuals at the truth, the fitted per-plane coefficients are
    ``ẑ = L r⁰ − Z H⁻¹ Jᵀ W r⁰`` (``L``: per-plane affine fit, ``Z = L J``); the camera part gives
    ``ẑ = (I − Z H⁻¹ B) e``, the LiDAR part has the expected squares ``lidar_diag``. Equating the sums of
    ``ẑ²`` over offsets and over tilts with their expectations gives two linear equations in the unknowns.

    Parameters
    ----------
    fit_jacobian
        (3G, 6) ``Z = L J``: the per-plane fits' response to the six parameters.
    hessian_inv
        (6, 6) ``H⁻¹``.
    camera_response
        (6, 3G) ``B``: the estimator's response to the camera-plane errors.
    lidar_diag
        (3G,) expected ``ẑ²`` from the LiDAR noise.
    fitted
        (G, 3) ``ẑ``: every plane's fitted offset and tilts.
    known_variances
        (G, 3) the known camera-plane variances (zero where unknown).
    unknown
        (G, 3, 2) which variances are estimated: the offset's (last index 0), the tilts' (1).
    fitted_terms
        (G, 3) the terms the per-plane fits include (a tilt without lever arm is left out).

    Returns
    -------
    ``σ_0²``, ``σ_n²`` and the degrees of freedom of each.
    """
    G = fitted.shape[0]
    M = np.eye(3 * G) - fit_jacobian @ hessian_inv @ camera_response
    M2 = M * M
    expected_known = M2 @ known_variances.reshape(-1) + lidar_diag
    cols = M2 @ unknown.reshape(3 * G, 2)  # expected ẑ² per unit unknown variance
    observed = (fitted * fitted).reshape(-1)
    rows = np.zeros((2, 3 * G))
    rows[0, 0::3] = 1.0
    rows[1, 1::3] = rows[1, 2::3] = 1.0
    rows *= fitted_terms.reshape(-1)  # tilts the per-plane fits left out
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
    Jm = check_array(J, (None, 6), "J")
    n = Jm.shape[0]
    w = check_array(weights, (n,), "weights")
    r = check_array(residuals_m, (n,), "residuals_m")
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
    C = check_array(covariance, (6, 6), "covariance")
    t = check_array(t_cam_lidar, (3,), "t_cam_lidar")
    Amat = np.concatenate([np.eye(3), -hat(t)], axis=1)
    out: Array = Amat @ C @ Amat.T
    return out


def _inverse(matrix: Array) -> Array:
    """The inverse of a square matrix, its pseudo-inverse when singular."""
    try:
        return np.asarray(np.linalg.inv(matrix), dtype=np.float64)
    except np.linalg.LinAlgError:
        return np.asarray(np.linalg.pinv(matrix), dtype=np.float64)


def _per_plane(values: npt.ArrayLike | None, num_planes: int, name: str) -> Array:
    """(G,) per-plane values as floats, NaN (unknown) for all when None."""
    if values is None:
        return np.full(num_planes, np.nan)
    out = np.asarray(values, dtype=np.float64)
    if out.shape != (num_planes,):
        raise ValueError(f"{name} must have shape ({num_planes},), got {out.shape}")
    return out
