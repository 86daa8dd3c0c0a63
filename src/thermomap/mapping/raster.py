"""Vectorised z-buffers in the camera image: triangles and square splats.

Both rasterisers write *inverse* depth ``w = 1 / z`` (``z`` the camera-frame depth, metres) and keep the
largest value per pixel, i.e. the nearest surface; an empty pixel holds 0 (a surface at infinity).
Pixels are ``(u, v) = (column, row)`` with integer coordinates at pixel centres, images are indexed
``[row, col]``; a pixel is covered when its centre is.

Inverse depth is interpolated linearly over a projected triangle: for a pinhole camera this is exact
(``1/z`` is an affine function of the image coordinates over a plane), and for the small triangles of a
LiDAR scan the lens distortion changes it by far less than the depth test's tolerance.

The work is vectorised over triangles, rows and pixels (``np.repeat`` enumerates the rows of every
triangle, then the pixels of every row's span) and merged with ``np.maximum.at``. Batches of at most
``_MAX_CANDIDATES`` rows or pixels bound the temporaries.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

__all__ = ["rasterize_splats", "rasterize_triangles"]

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.intp]

_MAX_CANDIDATES = 1 << 21
# Barycentric coordinates down to -_EDGE_EPS count as inside, so that shared edges leave no cracks.
_EDGE_EPS = 1e-9


def _check_size(width: int, height: int) -> None:
    if width <= 0 or height <= 0:
        raise ValueError(f"image size must be positive, got {width}×{height}")


def _check_out(buf: FloatArray, width: int, height: int) -> None:
    if buf.shape != (height, width) or buf.dtype != np.float64 or not buf.flags.c_contiguous:
        raise ValueError(
            f"out must be a C-contiguous float64 array of shape ({height}, {width}), "
            f"got {buf.dtype} {buf.shape}"
        )


def _batches(counts: IntArray) -> list[slice]:
    """Consecutive index ranges whose ``counts`` add up to at most ``_MAX_CANDIDATES`` (or one item)."""
    if counts.size == 0:
        return []
    total = np.cumsum(counts)
    out, start = [], 0
    while start < counts.size:
        base = total[start - 1] if start else 0
        stop = int(np.searchsorted(total, base + _MAX_CANDIDATES, side="right"))
        stop = max(stop, start + 1)
        out.append(slice(start, stop))
        start = stop
    return out


def _spans(counts: IntArray) -> tuple[IntArray, IntArray]:
    """Item index and offset ``0 .. counts[item] - 1`` of every element of consecutive runs."""
    item = np.repeat(np.arange(counts.size), counts)
    offset = np.arange(item.size) - np.repeat(np.cumsum(counts) - counts, counts)
    return item, offset


def rasterize_triangles(
    uv: npt.ArrayLike,
    inv_depth: npt.ArrayLike,
    triangles: npt.ArrayLike,
    width: int,
    height: int,
    out: FloatArray | None = None,
) -> FloatArray:
    """Z-buffer of triangles in inverse depth.

    Each triangle is cut into one span of pixel centres per image row it crosses (the row's
    intersections with its edges); inverse depth is the plane ``w = A u + B v + C`` through its vertices.

    Parameters
    ----------
    uv
        (V, 2) projected vertices ``(u, v)``, pixels; triangles with a non-finite vertex are skipped.
    inv_depth
        (V,) inverse camera depth ``1 / z`` of the vertices, 1/metres (positive).
    triangles
        (T, 3) vertex indices.
    width, height
        Image size in pixels.
    out
        (height, width) C-contiguous float64 buffer to merge into (largest value wins); a new zero
        buffer when omitted.

    Returns
    -------
    (height, width) float64 image of the largest interpolated inverse depth per pixel; 0 where empty.
    """
    _check_size(width, height)
    p = np.asarray(uv, dtype=np.float64).reshape(-1, 2)
    w = np.asarray(inv_depth, dtype=np.float64).reshape(-1)
    if w.shape[0] != p.shape[0]:
        raise ValueError(f"inv_depth must have shape ({p.shape[0]},), got {w.shape}")
    tri = np.asarray(triangles, dtype=np.intp).reshape(-1, 3)
    if tri.size and (tri.min() < 0 or tri.max() >= p.shape[0]):
        raise ValueError(f"triangle indices must lie in [0, {p.shape[0]}), got [{tri.min()}, {tri.max()}]")
    buf = np.zeros((height, width)) if out is None else out
    _check_out(buf, width, height)
    if tri.shape[0] == 0:
        return buf
    tu, tv, tw = p[tri, 0], p[tri, 1], w[tri]  # (T, 3) each
    du1, du2 = tu[:, 1] - tu[:, 0], tu[:, 2] - tu[:, 0]
    dv1, dv2 = tv[:, 1] - tv[:, 0], tv[:, 2] - tv[:, 0]
    area = du1 * dv2 - du2 * dv1  # twice the signed area
    ok = np.isfinite(area) & (np.abs(area) > 1e-12) & (tw > 0.0).all(axis=1)
    v_lo = np.ceil(np.where(ok, tv.min(axis=1), 0.0) - _EDGE_EPS).clip(0, None)
    v_hi = np.floor(np.where(ok, tv.max(axis=1), -1.0) + _EDGE_EPS).clip(None, height - 1)
    rows = np.where(ok & (tu.max(axis=1) >= -0.5) & (tu.min(axis=1) <= width - 0.5), v_hi - v_lo + 1, 0)
    live = np.flatnonzero(rows > 0)
    if live.size == 0:
        return buf
    tu, tv, tw, area, v_lo, rows = tu[live], tv[live], tw[live], area[live], v_lo[live], rows[live]
    dw1, dw2 = tw[:, 1] - tw[:, 0], tw[:, 2] - tw[:, 0]
    plane_a = (dw1 * dv2[live] - dw2 * dv1[live]) / area
    plane_b = (dw2 * du1[live] - dw1 * du2[live]) / area
    plane_c = tw[:, 0] - plane_a * tu[:, 0] - plane_b * tv[:, 0]
    # each edge (i, j) as u = u_i + (v - v_i) · slope over v ∈ [min(v_i, v_j), max(v_i, v_j)]
    ends = ((0, 1), (1, 2), (2, 0))
    flat = buf.reshape(-1)
    for batch in _batches(rows.astype(np.intp) * 4):  # rows are cheap; bound them like pixels
        t_row, k_row = _spans(rows[batch].astype(np.intp))
        t_row += batch.start
        y = v_lo[t_row] + k_row
        x_min = np.full(y.size, np.inf)
        x_max = np.full(y.size, -np.inf)
        for i, j in ends:
            ui, uj, vi, vj = tu[t_row, i], tu[t_row, j], tv[t_row, i], tv[t_row, j]
            crosses = (y >= np.minimum(vi, vj) - _EDGE_EPS) & (y <= np.maximum(vi, vj) + _EDGE_EPS)
            with np.errstate(divide="ignore", invalid="ignore"):
                t = np.clip((y - vi) / (vj - vi), 0.0, 1.0)
            x = np.where(vj == vi, np.minimum(ui, uj), ui + t * (uj - ui))
            x_min = np.where(crosses, np.minimum(x_min, x), x_min)
            x = np.where(vj == vi, np.maximum(ui, uj), x)
            x_max = np.where(crosses, np.maximum(x_max, x), x_max)
        c_lo = np.ceil(np.maximum(x_min - _EDGE_EPS, 0.0))
        c_hi = np.floor(np.minimum(x_max + _EDGE_EPS, width - 1.0))
        n_px = np.where(c_hi >= c_lo, c_hi - c_lo + 1.0, 0.0).astype(np.intp)
        for sub in _batches(n_px):
            r_px, k_px = _spans(n_px[sub])
            r_px += sub.start
            col = c_lo[r_px] + k_px
            row = y[r_px]
            t_px = t_row[r_px]
            value = plane_a[t_px] * col + plane_b[t_px] * row + plane_c[t_px]
            np.maximum.at(flat, row.astype(np.intp) * width + col.astype(np.intp), value)
    return buf


def rasterize_splats(
    uv: npt.ArrayLike,
    inv_depth: npt.ArrayLike,
    radius_px: npt.ArrayLike,
    width: int,
    height: int,
    out: FloatArray | None = None,
) -> FloatArray:
    """Z-buffer of square splats of constant inverse depth.

    Parameters
    ----------
    uv
        (N, 2) splat centres ``(u, v)``, pixels; non-finite centres are skipped.
    inv_depth
        (N,) inverse camera depth ``1 / z`` of each splat, 1/metres (positive).
    radius_px
        (N,) or scalar half-size of each square, pixels: the splat covers the pixel centres within
        ``radius_px`` of its centre along both axes.
    width, height
        Image size in pixels.
    out
        (height, width) buffer to merge into; a new zero buffer when omitted.

    Returns
    -------
    (height, width) float64 image of the largest inverse depth per pixel; 0 where empty.
    """
    _check_size(width, height)
    p = np.asarray(uv, dtype=np.float64).reshape(-1, 2)
    n = p.shape[0]
    w = np.asarray(inv_depth, dtype=np.float64).reshape(-1)
    r = np.broadcast_to(np.asarray(radius_px, dtype=np.float64), (n,))
    if w.shape[0] != n:
        raise ValueError(f"inv_depth must have shape ({n},), got {w.shape}")
    buf = np.zeros((height, width)) if out is None else out
    _check_out(buf, width, height)
    ok = np.isfinite(p).all(axis=1) & (w > 0.0) & np.isfinite(r) & (r >= 0.0)
    p, w, r = p[ok], w[ok], r[ok]
    u_lo = np.maximum(np.ceil(p[:, 0] - r), 0).astype(np.intp)
    u_hi = np.minimum(np.floor(p[:, 0] + r), width - 1).astype(np.intp)
    v_lo = np.maximum(np.ceil(p[:, 1] - r), 0).astype(np.intp)
    v_hi = np.minimum(np.floor(p[:, 1] + r), height - 1).astype(np.intp)
    nu = np.maximum(u_hi - u_lo + 1, 0)
    nv = np.maximum(v_hi - v_lo + 1, 0)
    live = np.flatnonzero(nu * nv > 0)
    w, u_lo, v_lo, nu, nv = w[live], u_lo[live], v_lo[live], nu[live], nv[live]
    flat = buf.reshape(-1)
    for batch in _batches(nu * nv):
        item, offset = _spans(nu[batch] * nv[batch])
        item += batch.start
        pu = u_lo[item] + offset % nu[item]
        pv = v_lo[item] + offset // nu[item]
        np.maximum.at(flat, pv * width + pu, w[item])
    return buf
