"""The two-level noise model of the point-to-plane residuals, and the per-plane maps that both the GLS
solve (:mod:`thermomap.calib.gls`) and the covariance (:mod:`thermomap.calib.uncertainty`) build on it.

The residual of point ``k`` of plane ``j`` at the true transform is

    r_jk = e_j0 + e_j1 u_k1 + e_j2 u_k2 + ε_k,

with ``u_k`` the point's in-plane coordinates about the plane's inlier centroid (metres, along two orthonormal
in-plane axes of the camera plane), ``e_j0`` the camera plane's offset along its normal at the centroid
(variance ``σ_0²``), ``(e_j1, e_j2)`` its tilt (radians, variance ``σ_n²`` each) and ``ε_k`` the LiDAR noise
along the normal (variance ``σ_l,j²``, independent per point): the camera plane's error is shared by all the
plane's points, the LiDAR noise is not.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from thermomap.geometry import hat

__all__ = ["NoiseModel", "affine_maps", "gls_influence", "in_plane_basis", "nuisance_inverse"]

Array = npt.NDArray[np.float64]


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

    @property
    def camera_sigmas(self) -> Array:
        """(G, 3) square roots of every plane's camera-error variances ``S = diag(σ_0², σ_n², σ_n²)``."""
        out: Array = np.stack([self.sigma_cam_m, self.sigma_cam_rad, self.sigma_cam_rad], axis=1)
        return out


def in_plane_basis(normals: Array) -> tuple[Array, Array]:
    """Two (G, 3) unit in-plane axes ``(e1, e2)`` of (G, 3) unit normals, ``(e1, e2, n)`` right-handed."""
    helper = np.where(np.abs(normals[:, :1]) < 0.9, [[1.0, 0.0, 0.0]], [[0.0, 1.0, 0.0]])
    e1 = np.cross(normals, helper)
    e1 /= np.linalg.norm(e1, axis=1, keepdims=True)
    return e1, np.cross(normals, e1)


def affine_maps(plane_normals: Array, centroids: Array, axes: Array | None = None) -> Array:
    """(G, 9, 4) maps from (1, q) to (a0, a1, a2, J_ρ, J_φ) for every plane.

    ``a = (1, e1·(q − c), e2·(q − c))`` with ``(e1, e2)`` in-plane axes (``axes`` (G, 2, 3), default any
    orthonormal pair, :func:`in_plane_basis`) about the (G, 3) ``centroids`` ``c``; ``J_ρ = n``;
    ``J_φ = q × n = −[n]× q``.
    """
    G = plane_normals.shape[0]
    e1, e2 = in_plane_basis(plane_normals) if axes is None else (axes[:, 0], axes[:, 1])
    M = np.zeros((G, 9, 4))
    M[:, 0, 0] = 1.0
    M[:, 1, 0] = -np.einsum("gi,gi->g", e1, centroids)
    M[:, 1, 1:] = e1
    M[:, 2, 0] = -np.einsum("gi,gi->g", e2, centroids)
    M[:, 2, 1:] = e2
    M[:, 3:6, 0] = plane_normals
    M[:, 6:9, 1:] = -hat(plane_normals)
    return M


def nuisance_inverse(awa: Array, camera_sigmas: Array, lidar_variance: Array) -> Array:
    """(G, 3, 3) ``M⁻¹ = (σ_l² S⁻¹ + AᵀWA)⁻¹`` of every plane, computed as ``√S (√S AᵀWA √S + σ_l² I)⁻¹ √S``
    so that ``S`` may be 0.

    Parameters
    ----------
    awa
        (G, 3, 3) per-plane ``Σ_k w_k a_k a_kᵀ``, ``a_k = (1, u_k1, u_k2)``.
    camera_sigmas
        (G, 3) ``√S`` (:attr:`NoiseModel.camera_sigmas`).
    lidar_variance
        (G,) ``σ_l²``, m².
    """
    root = camera_sigmas
    inner = root[:, :, None] * awa * root[:, None, :] + lidar_variance[:, None, None] * np.eye(3)
    out: Array = root[:, :, None] * np.linalg.inv(inner) * root[:, None, :]
    return out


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
    root = noise.camera_sigmas
    if root.shape != (G, 3) or s2.shape != (G,):
        raise ValueError(f"noise must describe {G} planes")
    Minv = nuisance_inverse(X[:, :3, :3], root, s2)
    C = np.zeros((G, 6, 9))
    C[:, :, :3] = -np.einsum("gij,gjk->gik", X[:, 3:, :3], Minv)
    C[:, :, 3:] = np.eye(6)
    out: Array = C / s2[:, None, None]
    return out
