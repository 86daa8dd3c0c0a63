"""The uncertainty-weighted refinement: generalised least squares over rays and camera planes.

Every LiDAR point is a range measured along a known ray (its direction from the sensor's origin is exact,
the range is noisy), and every camera plane carries its own error, shared by all its points. The
statistically right estimator weights both by their actual uncertainty:

* **Range along the ray.** A range error ``ε`` moves the point along its ray, so its residual is
  ``ε c`` (``c = n_c · R ray``, the cosine of the incidence) and its in-plane position moves too. The
  residual's weight is ``1 / c²`` (the range residual ``r / c``), and its Jacobian is taken at the
  ray's intersection with the plane, ``q̃ = q − (r / c) R ray``: that is the exact gradient of
  ``Σ (r / c)²``. The Jacobian at the measured point ``q`` (plain point-to-plane least squares)
  correlates with the noise (``E[r (q × n)] = σ² c (R ray × n)``) and biases the rotation by
  ``σ² c sin θ / var(u)`` per plane, about 0.2° for a VLP-16 plate at 2–3 m (about 0.02° after
  averaging 15 plates).
* **The camera plane's error.** Plane ``j``'s residuals have the covariance ``σ_j² W⁻¹ + A S_j Aᵀ``
  (``A`` the rows ``(1, u1, u2)``, ``S_j`` the plane's offset and tilt variances, from its PnP covariance
  and the level estimated from the residuals); its inverse (Woodbury, see
  :func:`thermomap.calib.noise_model.gls_influence`) counts the points as independent except for what the
  camera plane's error explains. With a good camera plane every point counts (a plate close to the LiDAR
  with many points is worth more), with a poor one the plane is worth what its camera plane is: nothing
  is thrown away and no plane dominates beyond its information.

The robust loss enters as IRLS weights on the point-to-plane residuals, outliers as zero weights.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from thermomap.calib._lm import damped_step
from thermomap.calib.noise_model import NoiseModel, affine_maps, gls_influence, nuisance_inverse
from thermomap.geometry import Transform

__all__ = ["MIN_INCIDENCE_COSINE", "RayGeometry", "ray_geometry", "solve_gls"]

logger = logging.getLogger(__name__)

Array = npt.NDArray[np.float64]
# Cosines below this (incidence beyond 87°) are clamped: such returns barely constrain the plane anyway.
MIN_INCIDENCE_COSINE = 0.05


@dataclass(frozen=True, eq=False)
class RayGeometry:
    """The points of a problem seen along their rays at one transform.

    Attributes
    ----------
    points_cam_3n
        (3, N) the measured points in the camera frame, metres.
    on_plane_3n
        (3, N) their rays' intersections with their camera planes ``q̃``, metres.
    residuals_m
        (N,) point-to-plane residuals ``n_c · q − d_c``, metres.
    cosines
        (N,) ``|n_c · R ray|`` clamped to at least :data:`MIN_INCIDENCE_COSINE`.
    """

    points_cam_3n: Array
    on_plane_3n: Array
    residuals_m: Array
    cosines: Array


def unit_rays_3n(points_lidar_3n: Array) -> Array:
    """(3, N) unit directions of the points from the LiDAR's origin (zero-range points: along x)."""
    norm = np.sqrt(np.sum(points_lidar_3n * points_lidar_3n, axis=0))
    out: Array = np.where(norm > 0, points_lidar_3n / np.where(norm > 0, norm, 1.0), [[1.0], [0.0], [0.0]])
    return out


def ray_geometry(
    points_lidar_3n: Array, rays_3n: Array, normals_cam_3n: Array, distances_cam_m: Array, T: Transform
) -> RayGeometry:
    """:class:`RayGeometry` of (3, N) points with (3, N) unit rays and their planes' (3, N) normals, (N,) distances."""
    q = T.R @ points_lidar_3n + T.t[:, None]
    n = normals_cam_3n
    r = n[0] * q[0] + n[1] * q[1] + n[2] * q[2] - distances_cam_m
    ray = T.R @ rays_3n
    c = n[0] * ray[0] + n[1] * ray[1] + n[2] * ray[2]
    c = np.where(c >= 0, np.maximum(c, MIN_INCIDENCE_COSINE), np.minimum(c, -MIN_INCIDENCE_COSINE))
    on_plane = q - (r / c) * ray
    return RayGeometry(q, on_plane, r, np.abs(c))


def _moments(
    points_3n: Array, weights: Array, values: Array, starts: npt.NDArray[np.intp]
) -> tuple[Array, Array, Array]:
    """Per plane ``Σ w X Xᵀ`` (G, 4, 4), ``Σ w X v`` (G, 4) and ``Σ w v²`` (G,), ``X = (1, q)``."""
    n = points_3n.shape[1]
    X = np.vstack([np.ones(n), points_3n])
    iu = np.triu_indices(4)
    upper = np.add.reduceat(X[iu[0]] * X[iu[1]] * weights, starts, axis=1).T
    G = starts.shape[0]
    S = np.zeros((G, 4, 4))
    S[:, iu[0], iu[1]] = upper
    S[:, iu[1], iu[0]] = upper
    h = np.add.reduceat(X * (weights * values), starts, axis=1).T
    ss = np.add.reduceat(weights * values * values, starts)
    return S, h, ss


@dataclass(frozen=True, eq=False)
class _Linearisation:
    cost: float
    gradient: Array
    hessian: Array


def _linearise(
    geometry: RayGeometry,
    robust_w: Array,
    plane_normals: Array,
    centroids: Array,
    starts: npt.NDArray[np.intp],
    noise: NoiseModel,
) -> _Linearisation:
    """GLS cost ``Σ_j σ_j⁻² (rᵀWr − rᵀWA M⁻¹ AᵀWr)``, its gradient (half) and Gauss–Newton Hessian."""
    w = robust_w / (geometry.cosines * geometry.cosines)
    S, h, ss = _moments(geometry.on_plane_3n, w, geometry.residuals_m, starts)
    Mmap = affine_maps(plane_normals, centroids)
    X = np.einsum("gik,gkl,gjl->gij", Mmap, S, Mmap)
    hx = np.einsum("gik,gk->gi", Mmap, h)
    s2 = np.maximum(np.asarray(noise.sigma_lidar_m) ** 2, 1e-12)
    # Scaled by the mean LiDAR variance, the cost stays in m² (equal to Σ r² for unit cosines, no camera error).
    ref = float(np.mean(s2))
    C = ref * gls_influence(X, noise)
    AWr = hx[:, :3]
    gradient = np.einsum("gij,gj->i", C, hx)
    hessian = np.einsum("gij,gjk->ik", C, X[:, :, 3:])
    Minv = nuisance_inverse(X[:, :3, :3], noise.camera_sigmas, s2)
    cost = ref * float(np.sum((ss - np.einsum("gi,gij,gj->g", AWr, Minv, AWr)) / s2))
    return _Linearisation(cost, gradient, 0.5 * (hessian + hessian.T))


def solve_gls(
    points_lidar_3n: Array,
    normals_cam_3n: Array,
    distances_cam_m: Array,
    plane_normals_cam: Array,
    starts: npt.NDArray[np.intp],
    initial: Transform,
    mask: npt.NDArray[np.bool_],
    noise: NoiseModel,
    robust: object,
    *,
    max_iterations: int,
    ftol: float,
    xtol: float,
    range_m: float,
) -> tuple[Transform, int, bool, Array]:
    """Levenberg–Marquardt on the GLS cost (module docstring) from ``initial``.

    Parameters
    ----------
    points_lidar_3n, normals_cam_3n, distances_cam_m
        (3, N) points, (3, N) and (N,) their planes, as :class:`~thermomap.calib.problem.StackedPlanes`.
    plane_normals_cam, starts
        (G, 3) camera normals and (G,) first point of every plane.
    initial
        Starting transform.
    mask
        (N,) points used (inliers).
    noise
        Per-plane LiDAR range noise and camera-plane errors (the weights).
    robust
        ``robust(residuals_m) -> (N,)`` IRLS weights of the robust loss.
    max_iterations, ftol, xtol, range_m
        As for :func:`thermomap.calib.extrinsic.refine_extrinsic`.

    Returns
    -------
    The transform, the number of iterations, whether it converged, and the cost history.
    """
    rays = unit_rays_3n(points_lidar_3n)
    mask_f = mask.astype(np.float64)

    def geometry(T: Transform) -> RayGeometry:
        return ray_geometry(points_lidar_3n, rays, normals_cam_3n, distances_cam_m, T)

    T = initial
    geo = geometry(T)
    k = np.maximum(np.add.reduceat(mask_f, starts), 1.0)
    q_on = geo.on_plane_3n * mask_f
    centroids = (np.add.reduceat(q_on, starts, axis=1) / k).T
    assert callable(robust)
    rw = mask_f * robust(geo.residuals_m)
    lin = _linearise(geo, rw, plane_normals_cam, centroids, starts, noise)
    history = [lin.cost]
    lam = 1e-3
    step_scale = np.array([1.0 / range_m] * 3 + [1.0] * 3)
    converged = False
    iterations = 0
    while iterations < max_iterations:
        iterations += 1
        H, g = lin.hessian, lin.gradient
        delta = damped_step(H, g, lam, "extrinsic GLS refinement")
        if delta is None:
            lam *= 10.0
            continue
        T_new = Transform.exp(delta) @ T
        geo_new = geometry(T_new)
        trial = _linearise(geo_new, rw, plane_normals_cam, centroids, starts, noise)
        step = float(np.linalg.norm(delta * step_scale))
        if trial.cost < lin.cost:
            decrease = lin.cost - trial.cost
            T, geo = T_new, geo_new
            rw = mask_f * robust(geo.residuals_m)
            lin = _linearise(geo, rw, plane_normals_cam, centroids, starts, noise)
            history.append(lin.cost)
            lam = max(lam / 10.0, 1e-12)
            if decrease <= ftol * max(trial.cost, 1e-300) or step <= xtol:
                converged = True
                break
        else:
            if step <= xtol or trial.cost == lin.cost:
                converged = True
                break
            lam *= 10.0
            if lam > 1e12:
                converged = True
                break
    if not converged:
        logger.warning("extrinsic GLS refinement did not converge in %d iterations", max_iterations)
    return T, iterations, converged, np.array(history)
