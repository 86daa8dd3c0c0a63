"""Step 4 of :func:`~thermomap.detect.circles.detect_circle_grids`: sub-pixel circle centres from outlines.

Each circle's outline is found on 32 radial rays (the outermost falling edge, at its gradient maximum)
and a circle of the shape the grid's homography predicts is fitted to it (centre and scale free,
Tukey-reweighted): only the outline counts, so a circle whose interior is unevenly bright (a mirror-like
circle reflecting two different things) keeps its centre, and a touching neighbour does not pull it.
"""

from __future__ import annotations

import cv2
import numpy as np
import numpy.typing as npt

__all__ = ["refine_circles"]

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]

_RAYS = 32
_RAY_SAMPLES = 40
_RAY_START = 0.25  # along each ray, in units of the predicted ellipse's radius
_RAY_END = 2.0
_MAD_TO_SIGMA = 1.4826


def _row_median(values: FloatArray, mask: BoolArray) -> FloatArray:
    """Median of ``values`` over ``mask`` along the last axis (0 for an empty row), without masked arrays."""
    count = mask.sum(axis=-1)
    ordered = np.sort(np.where(mask, values, np.inf), axis=-1)
    lo = np.clip((count - 1) // 2, 0, None)[..., None]
    hi = np.clip(count // 2, 0, values.shape[-1] - 1)[..., None]
    med = 0.5 * (np.take_along_axis(ordered, lo, -1) + np.take_along_axis(ordered, hi, -1))[..., 0]
    return np.asarray(np.where(count > 0, med, 0.0))


def _outer_edges(
    response: npt.NDArray[np.float32], centres_uv: FloatArray, frames: FloatArray, noise_sigma: float
) -> tuple[FloatArray, BoolArray, FloatArray]:
    """Outermost falling edge on radial rays of predicted ellipses.

    Parameters
    ----------
    centres_uv
        (B, 2) ray origins, pixels.
    frames
        (B, 2, 2) maps of the unit circle onto the predicted ellipse (pixels).

    Returns
    -------
    radius
        (B, M) edge position along each ray, in units of the predicted ellipse.
    found
        (B, M) bool: an edge was found on the ray.
    unit
        (M, 2) ray directions in the unit-circle frame.
    """
    n = centres_uv.shape[0]
    theta = np.linspace(0.0, 2 * np.pi, _RAYS, endpoint=False)
    unit = np.stack([np.cos(theta), np.sin(theta)], -1)
    rho = np.linspace(_RAY_START, _RAY_END, _RAY_SAMPLES)
    step = rho[1] - rho[0]
    dirs = np.einsum("bij,mj->bmi", frames, unit)  # (B, M, 2) pixels per unit radius
    pts = centres_uv[:, None, None, :] + rho[None, None, :, None] * dirs[:, :, None, :]
    map_u = pts[..., 0].reshape(n * _RAYS, _RAY_SAMPLES).astype(np.float32)
    map_v = pts[..., 1].reshape(n * _RAYS, _RAY_SAMPLES).astype(np.float32)
    prof = cv2.remap(response, map_u, map_v, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    prof = prof.reshape(n, _RAYS, _RAY_SAMPLES).astype(np.float64)
    grad = -(prof[..., 2:] - prof[..., :-2]) / (2 * step)  # falling edges positive; grad[s-1] is at sample s
    # About one pixel either side of a sample, in samples along the rays (one width per call).
    px_per_rho = float(np.median(np.linalg.norm(dirs, axis=2)))
    width = int(np.clip(np.rint(1.0 / (step * max(px_per_rho, 1e-9))), 2, _RAY_SAMPLES // 4))
    idx = np.arange(2, _RAY_SAMPLES - 2)
    inner = prof[..., np.clip(idx - width, 0, None)]
    outer = prof[..., np.clip(idx + width, None, _RAY_SAMPLES - 1)]
    middle = prof[..., idx]
    g = grad[..., idx - 1]
    peak = (g >= grad[..., idx - 2]) & (g > grad[..., idx])
    drop = inner - outer
    # A falling edge of the outline: a gradient maximum halfway down a drop of several noise sigmas to
    # a level near the background (not to a dimmer part of the circle's own, mirror-like, interior).
    peak &= (drop > 5.0 * noise_sigma) & (outer < 0.5 * inner)
    peak &= np.abs(middle - 0.5 * (inner + outer)) < 0.3 * drop
    found = peak.any(axis=-1)
    last = (idx.size - 1) - np.argmax(peak[..., ::-1], axis=-1)
    s = idx[last]
    gc = np.take_along_axis(grad, (s - 1)[..., None], -1)[..., 0]
    gm = np.take_along_axis(grad, (s - 2)[..., None], -1)[..., 0]
    gp = np.take_along_axis(grad, s[..., None], -1)[..., 0]
    denom = gm - 2 * gc + gp
    safe = np.where(np.abs(denom) > 1e-12, denom, 1.0)
    offset = np.where(np.abs(denom) > 1e-12, 0.5 * (gm - gp) / safe, 0.0)
    radius = rho[s] + np.clip(offset, -0.5, 0.5) * step
    return radius, found, unit


def refine_circles(
    response: npt.NDArray[np.float32],
    centres_uv: FloatArray,
    frames: FloatArray,
    noise_sigma: float,
    max_edge_rms_px: float,
) -> tuple[FloatArray, FloatArray]:
    """Sub-pixel centres of circles whose imaged shape is predicted (the module docstring).

    Each circle's outline is sampled on radial rays; a circle is fitted to the outermost falling edges in
    the frame where the predicted ellipse is the unit circle (centre and scale free, shape fixed), by
    iteratively reweighted least squares. Fixing the shape keeps the fit well posed when only part of
    the outline has contrast, and makes an uneven interior irrelevant.

    Parameters
    ----------
    response
        (H, W) response image: circles positive, background near 0.
    centres_uv
        (B, 2) first guesses, pixels.
    frames
        (B, 2, 2) maps of the unit circle onto each predicted ellipse, pixels.
    noise_sigma
        Noise standard deviation of ``response``.
    max_edge_rms_px
        Largest accepted RMS distance of the outline points from the fit, pixels.

    Returns
    -------
    centres_uv
        (B, 2) refined centres, NaN where the outline was not found or not elliptic.
    edge_rms_px
        (B,) RMS of the kept outline points about the fit, pixels (NaN where rejected).
    """
    n = centres_uv.shape[0]
    if n == 0:
        return np.zeros((0, 2)), np.zeros(0)
    radius, found, unit = _outer_edges(response, centres_uv, frames, noise_sigma)
    px = np.linalg.norm(np.einsum("bij,mj->bmi", frames, unit), axis=2)  # pixels per unit, per ray
    # A circle of radius s centred at z (small) meets the ray along u at r ≈ s + z·u: linear in (s, z).
    # Robust fit by iteratively reweighted least squares (Tukey's biweight) from the median radius, so
    # rays running into a touching neighbour or stopping at a bright patch inside do not pull the centre.
    X = np.column_stack([np.ones(_RAYS), unit])
    beta = np.zeros((n, 3))
    beta[:, 0] = np.where(found.any(axis=1), _row_median(radius, found), 1.0)
    w = found.astype(np.float64)
    for _ in range(5):
        res = radius - beta @ X.T
        spread = _MAD_TO_SIGMA * _row_median(np.abs(res), found)
        scale = np.maximum(spread, 0.1 / np.maximum(px.mean(axis=1), 1e-9))
        t = res / (4.685 * scale[:, None])
        w = np.where(found & (np.abs(t) < 1.0), (1.0 - t * t) ** 2, 0.0)
        normal = np.einsum("bm,mi,mj->bij", w, X, X) + 1e-9 * np.eye(3)
        beta = np.linalg.solve(normal, np.einsum("bm,bm,mi->bi", w, radius, X)[..., None])[..., 0]
    res_px = (radius - beta @ X.T) * px
    inlier = found & (w > 0)
    count = inlier.sum(axis=1)
    rms = np.sqrt(np.sum(np.where(inlier, res_px**2, 0.0), axis=1) / np.maximum(count, 1))
    z, scale = beta[:, 1:], beta[:, 0]
    ok = (
        (count >= 0.5 * _RAYS)
        & (rms <= max_edge_rms_px)
        & (np.linalg.norm(z, axis=1) < 0.5)
        & (scale > 0.7)
        & (scale < 1.4)
    )
    refined = centres_uv + np.einsum("bij,bj->bi", frames, z)
    refined[~ok] = np.nan
    return refined, np.where(ok, rms, np.nan)
