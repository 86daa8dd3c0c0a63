"""Robust PnP of the target poses: closed-form starts, Levenberg–Marquardt with Huber weights, covariance.

:func:`solve_pnp` starts from OpenCV's closed-form solutions on normalised image coordinates (IPPE's two
for a planar target, SQPnP's one otherwise) and refines each by Levenberg–Marquardt on the pixel
reprojection error with Huber weights (:class:`PoseFit`). Circle centres can be marked as such: a
circle's image is not centred on the image of its centre, and that offset is modelled.

The pose covariance is ``σ² (Jᵀ W J)⁻¹`` at the solution (left perturbation ``T ← exp(ξ) T``,
``ξ = (ρ, φ)`` in the camera frame, Huber weights ``W``), ``σ²`` the weighted residual variance.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

import cv2
import numpy as np
import numpy.typing as npt

from thermomap.camera import CameraModel, Intrinsics, camera_from_intrinsics
from thermomap.geometry import Transform, hat, nearest_rotation, so3_exp

__all__ = [
    "MIN_SIGMA_PX",
    "PoseFit",
    "camera_model",
    "initial_poses",
    "normalised_coordinates",
    "reprojection_residuals",
    "solve_pnp",
]

logger = logging.getLogger(__name__)

FloatArray = npt.NDArray[np.float64]

_HUBER_K = 1.345
_MAD_TO_SIGMA = 1.4826
MIN_SIGMA_PX = 0.02
"""Floor of the robust residual scale (the Huber weights' and the reprojection margins'), pixels."""
_LM_ITERATIONS = 15


@dataclass(frozen=True, eq=False)
class PoseFit:
    """A target pose refined on its image points.

    Attributes
    ----------
    T_cam_target
        Maps target-frame points into the camera frame.
    rms_px
        RMS reprojection error over the points used, pixels.
    covariance
        (6, 6) covariance of the pose's left perturbation ``ξ = (ρ, φ)`` (metres, radians).
    n_points
        Number of points used.
    """

    T_cam_target: Transform
    rms_px: float
    covariance: FloatArray
    n_points: int


def camera_model(camera: CameraModel | Intrinsics) -> CameraModel:
    """The camera model of ``camera`` (built from intrinsics, or ``camera`` itself)."""
    return camera_from_intrinsics(camera) if isinstance(camera, Intrinsics) else camera


def normalised_coordinates(camera: CameraModel, uv: FloatArray) -> tuple[FloatArray, npt.NDArray[np.bool_]]:
    """(N, 2) normalised image coordinates ``x / z, y / z`` of pixels ``uv`` (N, 2), and where they exist.

    NaN rows, and False, where a pixel does not unproject to a ray in front of the camera.
    """
    rays = camera.unproject(uv)
    ok = np.isfinite(rays).all(axis=1) & (rays[:, 2] > 1e-9)
    xy = np.full((uv.shape[0], 2), np.nan)
    xy[ok] = rays[ok, :2] / rays[ok, 2:3]
    return xy, ok


def _transform(rvec: npt.ArrayLike, tvec: npt.ArrayLike) -> Transform:
    """The transform of an OpenCV rotation vector and translation."""
    R, _ = cv2.Rodrigues(np.asarray(rvec, dtype=np.float64).reshape(3, 1))
    return Transform(np.asarray(R, dtype=np.float64), np.asarray(tvec, dtype=np.float64).reshape(3))


def initial_poses(object_points: FloatArray, xy: FloatArray, planar: bool) -> list[Transform]:
    """Closed-form poses from normalised image coordinates: IPPE's two (planar) or SQPnP's one."""
    obj = np.ascontiguousarray(object_points, dtype=np.float64)
    img = np.ascontiguousarray(xy, dtype=np.float64)
    K = np.eye(3)
    try:
        if planar:
            count, rvecs, tvecs, _ = cv2.solvePnPGeneric(obj, img, K, None, flags=cv2.SOLVEPNP_IPPE)
            return [_transform(rvecs[i], tvecs[i]) for i in range(count)]
        ok, rvec, tvec = cv2.solvePnP(obj, img, K, None, flags=cv2.SOLVEPNP_SQPNP)
    except cv2.error as err:
        logger.debug("PnP initialisation failed: %s", err)
        return []
    return [_transform(rvec, tvec)] if ok else []


def reprojection_residuals(
    camera: CameraModel, T_cam_target: Transform, object_points: FloatArray, uv: FloatArray
) -> FloatArray:
    """(N, 2) projected minus observed pixels, NaN where a point does not project."""
    projected, valid = camera.project(T_cam_target.apply(object_points))
    res = projected - uv
    res[~valid] = np.nan
    return np.asarray(res)


def _pixel_residuals(
    camera: CameraModel,
    rotation: FloatArray,
    translation: FloatArray,
    object_points: FloatArray,
    uv: FloatArray,
) -> FloatArray:
    """:func:`reprojection_residuals` of a pose given as a rotation matrix and a translation (LM's steps)."""
    projected, valid = camera.project(object_points @ rotation.T + translation)
    res = projected - uv
    res[~valid] = np.nan
    return np.asarray(res)


def _refine(camera: CameraModel, start: Transform, object_points: FloatArray, uv: FloatArray) -> PoseFit:
    """Levenberg–Marquardt on the pixel reprojection error with Huber weights; covariance at the end.

    Steps are left perturbations ``(R, t) ← (exp(φ) R, exp(φ) t + ρ)``, whose derivative at zero is that
    of ``Transform.exp(ξ) @ T``, so the covariance refers to ``ξ = (ρ, φ)``.
    """
    R, t = start.R.copy(), start.t.copy()
    n = object_points.shape[0]
    lam = 1e-3
    res = _pixel_residuals(camera, R, t, object_points, uv)
    w = _huber_weights(res)
    cost = _cost(res, w)
    J = np.zeros((n, 2, 6))
    for _ in range(_LM_ITERATIONS):
        p = object_points @ R.T + t
        _, valid, Jp = camera.project_with_jacobian(p)
        J = np.concatenate([Jp, -Jp @ hat(p)], axis=2)  # d uv / d (rho, phi)
        J[~valid] = 0.0
        r = np.where(np.isfinite(res), res, 0.0)
        A = np.einsum("n,nki,nkj->ij", w, J, J)
        g = np.einsum("n,nki,nk->i", w, J, r)
        improved = False
        while lam < 1e8:
            delta = -np.linalg.solve(A + lam * np.diag(np.diag(A) + 1e-12), g)
            dR = so3_exp(delta[3:])
            R_new, t_new = dR @ R, dR @ t + delta[:3]
            res_new = _pixel_residuals(camera, R_new, t_new, object_points, uv)
            cost_new = _cost(res_new, w)
            if cost_new <= cost:
                R, t, res, cost, lam, improved = R_new, t_new, res_new, cost_new, max(lam / 10, 1e-9), True
                break
            lam *= 10
        if not improved:
            break
        w = _huber_weights(res)
        previous, cost = cost, _cost(res, w)
        if np.linalg.norm(delta) < 1e-9 or abs(previous - cost) <= 1e-10 * max(cost, 1e-12):
            break
    finite = np.asarray(np.isfinite(res).all(axis=1))
    r = np.where(finite[:, None], res, 0.0)
    dof = max(2 * int(finite.sum()) - 6, 1)
    sigma2 = float(np.sum(w * np.sum(r * r, axis=1)) / dof)
    A = np.einsum("n,nki,nkj->ij", w * finite, J, J)
    try:
        cov = sigma2 * np.linalg.inv(A)
    except np.linalg.LinAlgError:
        cov = np.full((6, 6), np.inf)
    rms = float(np.sqrt(np.mean(np.sum(r[finite] ** 2, axis=1)))) if finite.any() else math.inf
    return PoseFit(Transform(nearest_rotation(R), t), rms, cov, int(finite.sum()))


def _huber_weights(residuals: FloatArray) -> FloatArray:
    """(N,) Huber weights of residuals (N, 2) at a robust scale (MAD, at least ``MIN_SIGMA_PX``); 0 if NaN."""
    norm = np.linalg.norm(np.where(np.isfinite(residuals), residuals, np.inf), axis=1)
    finite = np.isfinite(norm)
    if not finite.any():
        return np.zeros(residuals.shape[0])
    sigma = max(_MAD_TO_SIGMA * float(np.median(norm[finite])) / math.sqrt(2 * math.log(2)), MIN_SIGMA_PX)
    k = _HUBER_K * sigma
    w = np.where(norm <= k, 1.0, k / np.maximum(norm, 1e-300))
    return np.where(finite, w, 0.0)


def _cost(residuals: FloatArray, weights: FloatArray) -> float:
    """Weighted sum of squared residuals; a point that stops projecting while weighted costs 1e12."""
    r2 = np.sum(np.where(np.isfinite(residuals), residuals, 0.0) ** 2, axis=1)
    bad = ~np.isfinite(residuals).all(axis=1) & (weights > 0)
    return float(np.sum(weights * r2) + 1e12 * np.count_nonzero(bad))


def _ellipse_offsets(
    camera: CameraModel, T_cam_target: Transform, centres: FloatArray, axes: FloatArray, radius_m: float
) -> FloatArray:
    """(N, 2) image of each circle's outline, ellipse centre minus the projected circle centre, pixels.

    A circle's image is not centred on the image of its centre (perspective, and distortion): the
    offset grows with the circle's size and tilt, and is the same for all circles of a face, so it
    biases a pose unless it is modelled.

    Parameters
    ----------
    centres
        (N, 3) circle centres in the target frame, metres.
    axes
        (N, 2, 3) two orthonormal in-plane directions per circle, target frame.
    """
    theta = np.linspace(0.0, 2 * np.pi, 16, endpoint=False)
    ring = radius_m * (
        np.cos(theta)[None, :, None] * axes[:, None, 0] + np.sin(theta)[None, :, None] * axes[:, None, 1]
    )
    outline = (centres[:, None, :] + ring).reshape(-1, 3)
    uv, _ = camera.project(T_cam_target.apply(outline))
    uv = uv.reshape(centres.shape[0], theta.size, 2)
    centre_uv, _ = camera.project(T_cam_target.apply(centres))
    q = uv - centre_uv[:, None, :]
    x, y = q[..., 0], q[..., 1]
    phi = np.stack([x * x, x * y, y * y, x, y], axis=-1)
    A = np.einsum("nmi,nmj->nij", phi, phi)
    b = np.einsum("nmi->ni", phi)
    ok = np.isfinite(A).all(axis=(1, 2)) & (np.abs(np.linalg.det(A)) > 1e-300)
    out = np.zeros((centres.shape[0], 2))
    if ok.any():
        c = np.linalg.solve(A[ok], b[ok][..., None])[..., 0]
        M = np.stack([np.stack([2 * c[:, 0], c[:, 1]], -1), np.stack([c[:, 1], 2 * c[:, 2]], -1)], -2)
        out[ok] = np.linalg.solve(M, -c[:, 3:5][..., None])[..., 0]
    return np.where(np.isfinite(out), out, 0.0)


def solve_pnp(
    camera: CameraModel,
    object_points: FloatArray,
    uv: FloatArray,
    planar: bool,
    start: Transform | None = None,
    circles: tuple[FloatArray, float] | None = None,
) -> PoseFit | None:
    """Robust PnP: closed-form start(s) on normalised coordinates, then LM in pixels; best of the starts.

    ``start``, when given, replaces the closed-form starts. ``circles = (axes (N, 2, 3), radius_m)`` marks the points as circle centres: the observations are
    then compared with the images' ellipse centres (one correction, recomputed at the solution).
    """
    ok = np.asarray(np.isfinite(uv).all(axis=1))
    xy, rays_ok = normalised_coordinates(camera, np.where(ok[:, None], uv, 0.0))
    ok &= rays_ok
    if ok.sum() < 4:
        return None
    starts = [start] if start is not None else initial_poses(object_points[ok], xy[ok], planar)
    fits = [_refine(camera, T, object_points[ok], uv[ok]) for T in starts]
    fits = [
        f
        for f in fits
        if math.isfinite(f.rms_px) and float(np.min(f.T_cam_target.apply(object_points[ok])[:, 2])) > 0
    ]
    if not fits:
        return None
    best = min(fits, key=lambda f: f.rms_px)
    if circles is not None:
        axes, radius_m = circles
        offsets = _ellipse_offsets(camera, best.T_cam_target, object_points[ok], axes[ok], radius_m)
        best = _refine(camera, best.T_cam_target, object_points[ok], uv[ok] - offsets)
    return best
