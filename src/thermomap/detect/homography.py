"""Plane-to-image homographies of the circle-grid detector: fit, apply and differentiate.

A circle grid's lattice (integer sites) or its pattern plane (metres) maps onto the image by a
homography, to first order whatever the lens: :func:`fit_homography` estimates one from point pairs
(normalised DLT, affine when the points cannot pin a homography down), :func:`apply_homography` maps
points with it and :func:`homography_jacobians` gives its local derivatives, which carry a circle of
the plane onto the ellipse it images to.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

__all__ = ["apply_homography", "fit_homography", "homography_jacobians"]

FloatArray = npt.NDArray[np.float64]


def fit_homography(source_points: FloatArray, target_points: FloatArray) -> FloatArray:
    """(3, 3) homography ``source → target`` (normalised DLT); affine when fewer than 5 points or collinear.

    Parameters
    ----------
    source_points, target_points
        (N, 2) corresponding points.
    """
    n = source_points.shape[0]
    mean_s, mean_d = source_points.mean(axis=0), target_points.mean(axis=0)
    scale_s = math.sqrt(2.0) / max(
        float(np.sqrt(np.mean(np.sum((source_points - mean_s) ** 2, axis=1)))), 1e-12
    )
    scale_d = math.sqrt(2.0) / max(
        float(np.sqrt(np.mean(np.sum((target_points - mean_d) ** 2, axis=1)))), 1e-12
    )
    Ts = np.array([[scale_s, 0, -scale_s * mean_s[0]], [0, scale_s, -scale_s * mean_s[1]], [0, 0, 1]])
    Td = np.array([[scale_d, 0, -scale_d * mean_d[0]], [0, scale_d, -scale_d * mean_d[1]], [0, 0, 1]])
    a = (source_points - mean_s) * scale_s
    b = (target_points - mean_d) * scale_d
    sv = np.linalg.svd(a, compute_uv=False) if n >= 2 else np.zeros(2)
    if n >= 5 and sv[1] > 1e-3 * max(sv[0], 1e-12):
        zeros, ones = np.zeros(n), np.ones(n)
        rows_u = np.column_stack([a, ones, zeros, zeros, zeros, -b[:, :1] * a, -b[:, 0]])
        rows_v = np.column_stack([zeros, zeros, zeros, a, ones, -b[:, 1:] * a, -b[:, 1]])
        _, _, vt = np.linalg.svd(np.vstack([rows_u, rows_v]))
        Hn = vt[-1].reshape(3, 3)
    else:
        A = np.column_stack([a, np.ones(n)])
        coef, *_ = np.linalg.lstsq(A, b, rcond=None)
        Hn = np.eye(3)
        Hn[:2, :] = coef.T
    H = np.linalg.inv(Td) @ Hn @ Ts
    return np.asarray(H / H[2, 2] if abs(H[2, 2]) > 1e-12 else H)


def apply_homography(homography: FloatArray, points: FloatArray) -> FloatArray:
    """(N, 2) images of ``points`` (N, 2) under ``homography`` (3, 3); inf or NaN at the horizon."""
    p = points @ homography[:, :2].T + homography[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.asarray(p[:, :2] / p[:, 2:3])


def homography_jacobians(homography: FloatArray, points: FloatArray) -> FloatArray:
    """(N, 2, 2) derivatives of ``homography`` (3, 3) at ``points`` (N, 2)."""
    H = homography
    p = points @ H[:, :2].T + H[:, 2]
    w = p[:, 2]
    J = (H[None, :2, :2] * w[:, None, None] - p[:, :2, None] * H[None, 2, :2][:, None, :]) / (w**2)[
        :, None, None
    ]
    return np.asarray(J)
