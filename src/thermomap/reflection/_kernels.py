"""Compiled per-pixel updates of the removers (numba, cached where writable): one call per frame.

Each kernel fuses the state update, the edge-aware threshold (3×3 Sobel of the background, scale 1/8,
reflect-101 border, NaN neighbours taken as the centre value) and the mask/fill into passes over
preallocated buffers, so a frame costs a few streaming passes instead of a dozen NumPy temporaries.

The envelope's sliding minimum over ``window`` frames uses the van Herk / Gil-Werman scheme in time:
frames are grouped in blocks of ``window``; the buffer holds the raw frames of the current block up to
the current position and, beyond it, the suffix minima of the previous block (computed in place once
per block). The window minimum is then ``fmin(prefix of this block, suffix of the last one)``: about
four passes per frame whatever the window. Minima follow ``np.fmin`` (NaN only where all are NaN).
"""

from __future__ import annotations

from typing import Any

import numba
import numpy as np

from thermomap._numba_cache import CACHE

__all__ = [
    "average_update",
    "back_warp",
    "envelope_decide",
    "envelope_finish",
    "envelope_stats",
    "mask_tiles",
    "sliding_min",
    "threshold_map",
    "window_blobs",
]


@numba.njit(cache=CACHE, nogil=True, error_model="numpy", inline="always")
def _at(b: Any, r: int, c: int, centre: float) -> float:
    x = b[r, c]
    return x if x == x else centre


@numba.njit(cache=CACHE, nogil=True, error_model="numpy", inline="always")
def _gradient(b: Any, i: int, j: int, centre: float) -> float:
    """``|∂b/∂u| + |∂b/∂v|`` by the 3×3 Sobel kernel scaled by 1/8 at pixel (i, j)."""
    rows, cols = b.shape
    im = i - 1 if i > 0 else min(1, rows - 1)
    ip = i + 1 if i < rows - 1 else max(rows - 2, 0)
    jm = j - 1 if j > 0 else min(1, cols - 1)
    jp = j + 1 if j < cols - 1 else max(cols - 2, 0)
    a, bb, c = _at(b, im, jm, centre), _at(b, im, j, centre), _at(b, im, jp, centre)
    d, f = _at(b, i, jm, centre), _at(b, i, jp, centre)
    g, h, k = _at(b, ip, jm, centre), _at(b, ip, j, centre), _at(b, ip, jp, centre)
    gu = (c + 2.0 * f + k) - (a + 2.0 * d + g)
    gv = (g + 2.0 * h + k) - (a + 2.0 * bb + c)
    return (abs(gu) + abs(gv)) * 0.125


@numba.njit(cache=CACHE, nogil=True, error_model="numpy")
def _threshold_at(b: Any, i: int, j: int, threshold_k: float, edge_px: float) -> float:
    c = b[i, j]
    return threshold_k + edge_px * _gradient(b, i, j, c) if c == c else threshold_k


@numba.njit(cache=CACHE, nogil=True, error_model="numpy")
def _threshold_interior(b: Any, threshold_k: float, edge_px: float, out: Any) -> None:
    """Interior pixels, branch-free float32 (SIMD); a NaN anywhere in the 3×3 gives NaN."""
    rows, cols = b.shape
    t = np.float32(threshold_k)
    e = np.float32(edge_px * 0.125)
    two = np.float32(2.0)
    for i in range(1, rows - 1):
        bm, b0, bp, o = b[i - 1], b[i], b[i + 1], out[i]
        for j in range(1, cols - 1):
            gu = (bm[j + 1] + two * b0[j + 1] + bp[j + 1]) - (bm[j - 1] + two * b0[j - 1] + bp[j - 1])
            gv = (bp[j - 1] + two * bp[j] + bp[j + 1]) - (bm[j - 1] + two * bm[j] + bm[j + 1])
            o[j] = t + e * (abs(gu) + abs(gv))


@numba.njit(cache=CACHE, nogil=True, error_model="numpy")
def threshold_map(b: Any, threshold_k: float, edge_px: float, out: Any) -> None:
    """``out = threshold_k + edge_px · (|∂b/∂u| + |∂b/∂v|)``; ``threshold_k`` where ``b`` is NaN."""
    rows, cols = b.shape
    if rows < 3 or cols < 3:
        for i in range(rows):
            for j in range(cols):
                out[i, j] = _threshold_at(b, i, j, threshold_k, edge_px)
        return
    _threshold_interior(b, threshold_k, edge_px, out)
    for j in range(cols):
        out[0, j] = _threshold_at(b, 0, j, threshold_k, edge_px)
        out[rows - 1, j] = _threshold_at(b, rows - 1, j, threshold_k, edge_px)
    for i in range(1, rows - 1):
        o = out[i]
        o[0] = _threshold_at(b, i, 0, threshold_k, edge_px)
        o[cols - 1] = _threshold_at(b, i, cols - 1, threshold_k, edge_px)
        b0 = b[i]
        nans = 0
        for j in range(1, cols - 1):  # a vectorised count first: rows without NaN are done
            nans += (o[j] != o[j]) | (b0[j] != b0[j])
        if nans:
            for j in range(1, cols - 1):
                if o[j] != o[j] or b0[j] != b0[j]:  # NaN neighbours take the centre value
                    o[j] = _threshold_at(b, i, j, threshold_k, edge_px)


@numba.njit(cache=CACHE, nogil=True, error_model="numpy")
def sliding_min(image: Any, sign: float, buf: Any, prefix: Any, pos: int, out: Any) -> None:
    """Store ``sign · image`` at block position ``pos``; ``out`` = its minimum over the window.

    ``sign = -1`` gives minus the window maximum. NaN only where all samples are NaN.
    """
    window, rows, cols = buf.shape
    last = pos == window - 1
    sg = np.float32(sign)
    for i in range(rows):
        x_row, stored, pre, o = image[i], buf[pos, i], prefix[i], out[i]
        if pos == 0:
            for j in range(cols):
                x = sg * x_row[j]
                stored[j] = x
                pre[j] = x
        else:
            for j in range(cols):
                x = sg * x_row[j]
                p = pre[j]
                stored[j] = x
                pre[j] = x if (x < p or p != p) else p
        if last:
            for j in range(cols):
                o[j] = pre[j]
        else:
            suffix = buf[pos + 1, i]
            for j in range(cols):
                p = pre[j]
                q = suffix[j]
                o[j] = q if (q < p or p != p) else p
    if last:  # the block is complete: its suffix minima, in place, for the next block
        for k in range(window - 2, -1, -1):
            for i in range(rows):
                a_row, s_row = buf[k, i], buf[k + 1, i]
                for j in range(cols):
                    a = a_row[j]
                    q = s_row[j]
                    a_row[j] = q if (q < a or a != a) else a


@numba.njit(cache=CACHE, nogil=True, error_model="numpy")
def envelope_stats(
    image: Any,
    low_buf: Any,
    low_prefix: Any,
    high_buf: Any,
    high_prefix: Any,
    pos: int,
    mean: Any,
    alpha: float,
    bias_k: float,
    threshold_k: float,
    edge_px: float,
    polarity: int,
    scratch: Any,
) -> None:
    """First half of an envelope step: store ``image`` at block position ``pos`` of both envelopes.

    ``scratch`` is a (6, rows, cols) float32 buffer; this writes the lower and upper envelopes
    (bias-corrected) to ``scratch[0]``, ``scratch[1]``, their thresholds to ``scratch[2]``,
    ``scratch[3]``, and copies of the envelopes with NaN as ``−inf`` / ``+inf`` to ``scratch[4]``,
    ``scratch[5]`` (for the spatial extremes, taken by OpenCV in place). ``mean`` is the exponential
    average of the pixel (weight ``alpha``), updated in place. ``polarity`` 0 (warm) skips the upper
    envelope and the mean, 1 (cold) the lower one and the mean (their buffers keep stale values).
    """
    rows, cols = image.shape
    use_low, use_high, use_mean = polarity != 1, polarity != 0, polarity == 2
    low, high, thr_low, thr_high, low_x, high_x = (
        scratch[0],
        scratch[1],
        scratch[2],
        scratch[3],
        scratch[4],
        scratch[5],
    )
    if use_low:
        sliding_min(image, 1.0, low_buf, low_prefix, pos, low)
    if use_high:
        sliding_min(image, -1.0, high_buf, high_prefix, pos, high)
    bias = np.float32(bias_k)  # E[min of n noisy samples] (negative): the envelopes move inwards by it
    a = np.float32(alpha)
    inf = np.float32(np.inf)
    for i in range(rows):
        lo, hi, m_row, x_row, lx, hx = low[i], high[i], mean[i], image[i], low_x[i], high_x[i]
        if use_low:
            for j in range(cols):
                lo_j = lo[j] - bias
                lo[j] = lo_j
                lx[j] = lo_j if lo_j == lo_j else -inf
        if use_high:
            for j in range(cols):
                hi_j = -hi[j] + bias
                hi[j] = hi_j
                hx[j] = hi_j if hi_j == hi_j else inf
        if use_mean:
            for j in range(cols):
                x = x_row[j]
                m = m_row[j]
                if m != m:
                    m_row[j] = x
                elif x == x:
                    m_row[j] = m + a * (x - m)
    if use_low:
        threshold_map(low, threshold_k, edge_px, thr_low)
    if use_high:
        threshold_map(high, threshold_k, edge_px, thr_high)


@numba.njit(cache=CACHE, nogil=True, error_model="numpy")
def envelope_decide(
    image: Any,
    low: Any,
    high: Any,
    thr_low: Any,
    thr_high: Any,
    low_tol: Any,
    high_tol: Any,
    mean: Any,
    polarity: int,
    cold_ratio: float,
    background: Any,
    mask: Any,
    sure: Any,
) -> None:
    """Second half: per pixel the background (``low`` = ``L``, or ``high`` = ``U`` for cold), the
    pixel's own test into ``mask`` and the test against the envelope's spatial extreme (``low_tol``:
    largest ``L`` nearby, ``high_tol``: smallest ``U``) into ``sure`` (uint8).

    ``polarity``: 0 warm reflections only (background ``L``), 1 cold only (``U``), 2 both (``U`` where
    ``U − M < cold_ratio · (M − L)``; a firm pixel must then also be off its mean ``M`` by the
    threshold on the same side: near an edge moved by registration neither envelope need be the
    background).
    """
    rows, cols = image.shape
    rho = np.float32(cold_ratio)
    for i in range(rows):
        lo, hi, tl, th, lt, ht = low[i], high[i], thr_low[i], thr_high[i], low_tol[i], high_tol[i]
        x_row, m_row, bg, hit_row, st = image[i], mean[i], background[i], mask[i], sure[i]
        if polarity == 0:
            for j in range(cols):
                x = x_row[j]
                b = lo[j]
                bg[j] = b
                hit_row[j] = x - b > tl[j]
                st[j] = x - lt[j] > tl[j]
        elif polarity == 1:
            for j in range(cols):
                x = x_row[j]
                b = hi[j]
                bg[j] = b
                hit_row[j] = b - x > th[j]
                st[j] = ht[j] - x > th[j]
        else:
            for j in range(cols):
                x = x_row[j]
                m = m_row[j]
                if (hi[j] - m) < rho * (m - lo[j]):
                    b = hi[j]
                    off = m - x > th[j]  # and colder than the pixel's mean
                    hit_row[j] = b - x > th[j]
                    st[j] = off and ht[j] - x > th[j]
                else:
                    b = lo[j]
                    off = x - m > tl[j]  # and warmer than the pixel's mean
                    hit_row[j] = x - b > tl[j]
                    st[j] = off and x - lt[j] > tl[j]
                bg[j] = b


@numba.njit(cache=CACHE, nogil=True, error_model="numpy")
def envelope_finish(image: Any, background: Any, near: Any, mask: Any, corrected: Any) -> None:
    """Last step: ``mask &= near`` (within reach of a firm pixel); fill the masked pixels."""
    rows, cols = image.shape
    for i in range(rows):
        x_row, bg, nr, hit_row, out = image[i], background[i], near[i], mask[i], corrected[i]
        for j in range(cols):
            hit = hit_row[j] and nr[j] != 0
            hit_row[j] = hit
            out[j] = bg[j] if hit else x_row[j]


@numba.njit(cache=CACHE, nogil=True, error_model="numpy")
def average_update(
    image: Any,
    avg1: Any,
    avg2: Any,
    w_fast: float,
    w_slow: float,
    threshold_k: float,
    edge_px: float,
    threshold: Any,
    corrected: Any,
    mask: Any,
) -> None:
    """One step of the paper's two averages, in place; ``threshold`` is a scratch (rows, cols) buffer.

    The threshold comes from ``I_avg2`` before this step's update (its edges).
    """
    rows, cols = image.shape
    threshold_map(avg2, threshold_k, edge_px, threshold)
    wf, wf1 = np.float32(w_fast), np.float32(1.0 - w_fast)
    ws, ws1 = np.float32(w_slow), np.float32(1.0 - w_slow)
    for i in range(rows):
        x_row, a1_row, a2_row, thr = image[i], avg1[i], avg2[i], threshold[i]
        hit_row, out = mask[i], corrected[i]
        for j in range(cols):
            x = x_row[j]
            seen = x == x
            a1 = a1_row[j]
            a2 = a2_row[j]
            if seen and a1 != a1:  # first sight of a pixel starts both averages
                a1 = x
                a2 = x
            if seen:
                a1 = wf * x + wf1 * a1
            a1_row[j] = a1
            hit = seen and abs(x - a1) > thr[j]
            if seen and not hit:
                a2 = ws * x + ws1 * a2
            a2_row[j] = a2
            hit_row[j] = hit
            out[j] = a2 if hit else x


@numba.njit(cache=CACHE, nogil=True, error_model="numpy")
def mask_tiles(mask: Any, tile_px: int, tiles: Any) -> bool:
    """``tiles[r, c]`` = any of ``mask`` in the ``tile_px`` square tile (r, c); True if any is set."""
    rows, cols = mask.shape
    tiles[:] = 0
    hit = False
    for i in range(rows):
        ti = i // tile_px
        for j in range(cols):
            if mask[i, j]:
                tiles[ti, j // tile_px] = 1
                hit = True
    return hit


_BLOCK = 8  # frame block size of the back-warp's coarse pass, pixels


@numba.njit(cache=CACHE, nogil=True, error_model="numpy")
def _blocks_to_visit(coords: Any, H: Any, tiles: Any, tile_px: int, ref_rows: int, ref_cols: int) -> Any:
    """(BR, BC) bool: frame blocks whose corners' reference box (2 px margin) holds a masked tile."""
    _, height, width = coords.shape
    nbr = -(-height // _BLOCK)
    nbc = -(-width // _BLOCK)
    vu = np.empty((nbr + 1, nbc + 1))
    vv = np.empty((nbr + 1, nbc + 1))
    for r in range(nbr + 1):  # block corners, shared by neighbouring blocks
        i = min(r * _BLOCK, height - 1)
        for c in range(nbc + 1):
            j = min(c * _BLOCK, width - 1)
            x = coords[0, i, j]
            y = coords[1, i, j]
            w = 1.0 / (H[2, 0] * x + H[2, 1] * y + H[2, 2])
            vu[r, c] = (H[0, 0] * x + H[0, 1] * y + H[0, 2]) * w
            vv[r, c] = (H[1, 0] * x + H[1, 1] * y + H[1, 2]) * w
    trows, tcols = tiles.shape
    visit = np.zeros((nbr, nbc), dtype=np.bool_)
    for r in range(nbr):
        for c in range(nbc):
            u_lo = min(vu[r, c], vu[r, c + 1], vu[r + 1, c], vu[r + 1, c + 1])
            u_hi = max(vu[r, c], vu[r, c + 1], vu[r + 1, c], vu[r + 1, c + 1])
            v_lo = min(vv[r, c], vv[r, c + 1], vv[r + 1, c], vv[r + 1, c + 1])
            v_hi = max(vv[r, c], vv[r, c + 1], vv[r + 1, c], vv[r + 1, c + 1])
            if not (u_lo == u_lo and u_hi == u_hi and v_lo == v_lo and v_hi == v_hi):
                visit[r, c] = True  # cannot tell: look at the pixels
                continue
            if u_hi < -2.0 or v_hi < -2.0 or u_lo > ref_cols + 1.0 or v_lo > ref_rows + 1.0:
                continue
            c0 = max(int(np.floor((u_lo - 2.0) / tile_px)), 0)
            c1 = min(int(np.floor((u_hi + 2.0) / tile_px)), tcols - 1)
            r0 = max(int(np.floor((v_lo - 2.0) / tile_px)), 0)
            r1 = min(int(np.floor((v_hi + 2.0) / tile_px)), trows - 1)
            hit = False
            for tr in range(r0, r1 + 1):
                for tc in range(c0, c1 + 1):
                    if tiles[tr, tc]:
                        hit = True
            visit[r, c] = hit
    return visit


@numba.njit(cache=CACHE, nogil=True, error_model="numpy")
def back_warp(
    coords: Any,
    H_ref_img: Any,
    mask_ref: Any,
    fill_ref: Any,
    tiles: Any,
    tile_px: int,
    corrected: Any,
    mask_out: Any,
) -> None:
    """Write the reference view's fill into the frame where the warped-back mask is set.

    For each frame pixel, with image coordinates ``coords[:, row, col]`` ((2, H, W): pixels or
    normalised), the reference position is ``H_ref_img · (x, y, 1)``; the mask and the fill are
    sampled bilinearly there (pixels whose 2×2 neighbourhood leaves the reference view are left alone)
    and where the mask reaches 0.5 and the fill is finite, ``corrected`` takes the fill and
    ``mask_out`` is set. The frame is walked in 8×8 blocks; a block is skipped when the reference box
    around its corners (2 px margin) holds no masked tile of ``tiles`` (:func:`mask_tiles`); the
    corners bound the block's image for a homography and, over 8 px, for a lens's distortion too.
    """
    rows, cols = mask_ref.shape
    height, width = corrected.shape
    h00, h01, h02 = H_ref_img[0, 0], H_ref_img[0, 1], H_ref_img[0, 2]
    h10, h11, h12 = H_ref_img[1, 0], H_ref_img[1, 1], H_ref_img[1, 2]
    h20, h21, h22 = H_ref_img[2, 0], H_ref_img[2, 1], H_ref_img[2, 2]
    us = np.empty(_BLOCK)
    vs = np.empty(_BLOCK)
    u_max = cols - 1.0
    v_max = rows - 1.0
    visit = _blocks_to_visit(coords, H_ref_img, tiles, tile_px, rows, cols)
    for br in range(visit.shape[0]):
        i0 = br * _BLOCK
        i1 = min(i0 + _BLOCK, height)
        for bc in range(visit.shape[1]):
            if not visit[br, bc]:
                continue
            j0 = bc * _BLOCK
            j1 = min(j0 + _BLOCK, width)
            for i in range(i0, i1):
                for j in range(j0, j1):
                    x = coords[0, i, j]
                    y = coords[1, i, j]
                    r = 1.0 / (h20 * x + h21 * y + h22)  # 0: inf/NaN, rejected by the range test below
                    us[j - j0] = (h00 * x + h01 * y + h02) * r
                    vs[j - j0] = (h10 * x + h11 * y + h12) * r
                for j in range(j0, j1):
                    u = us[j - j0]
                    v = vs[j - j0]
                    if not (u >= 0.0 and v >= 0.0 and u < u_max and v < v_max):
                        continue
                    u0 = int(u)
                    v0 = int(v)
                    m00, m01 = mask_ref[v0, u0], mask_ref[v0, u0 + 1]
                    m10, m11 = mask_ref[v0 + 1, u0], mask_ref[v0 + 1, u0 + 1]
                    if not (m00 or m01 or m10 or m11):
                        continue
                    fu = u - u0
                    fv = v - v0
                    w00 = (1.0 - fu) * (1.0 - fv)
                    w01 = fu * (1.0 - fv)
                    w10 = (1.0 - fu) * fv
                    w11 = fu * fv
                    if w00 * m00 + w01 * m01 + w10 * m10 + w11 * m11 < 0.5:
                        continue
                    f = (
                        w00 * fill_ref[v0, u0]
                        + w01 * fill_ref[v0, u0 + 1]
                        + w10 * fill_ref[v0 + 1, u0]
                        + w11 * fill_ref[v0 + 1, u0 + 1]
                    )
                    if f == f:
                        corrected[i, j] = f
                        mask_out[i, j] = True


@numba.njit(cache=CACHE, nogil=True, error_model="numpy")
def window_blobs(window: Any, threshold: float, min_area: int) -> tuple[Any, Any]:
    """Marker-like blobs of a small window: centres (K, 2) ``(u, v)`` in window pixels and areas (K,).

    The same rule as ``markers._blobs`` (8-connected components above ``threshold``; kept when at
    least ``min_area`` pixels and filled like an ellipse, or tiny and blocky) and
    ``markers._weighted_centre`` (centroid weighted by the value above the padded box's minimum,
    clipped at the blob's plateau), in one pass without temporaries.
    """
    h, w = window.shape
    labels = np.zeros((h, w), dtype=np.int32)
    queue = np.empty(h * w, dtype=np.int64)
    centres = np.empty((h * w // max(min_area, 1) + 1, 2))
    areas = np.empty(h * w // max(min_area, 1) + 1)
    n = 0
    label = 0
    for si in range(h):
        for sj in range(w):
            if labels[si, sj] or not window[si, sj] > threshold:
                continue
            label += 1
            labels[si, sj] = label
            queue[0] = si * w + sj
            head, tail = 0, 1
            i_lo, i_hi, j_lo, j_hi = si, si, sj, sj
            while head < tail:
                k = queue[head]
                head += 1
                i, j = k // w, k % w
                i_lo, i_hi, j_lo, j_hi = min(i_lo, i), max(i_hi, i), min(j_lo, j), max(j_hi, j)
                for di in (-1, 0, 1):
                    for dj in (-1, 0, 1):
                        a, b = i + di, j + dj
                        if 0 <= a < h and 0 <= b < w and not labels[a, b] and window[a, b] > threshold:
                            labels[a, b] = label
                            queue[tail] = a * w + b
                            tail += 1
            area = tail
            bw, bh = j_hi - j_lo + 1, i_hi - i_lo + 1
            fill = area / (bw * bh)
            keep = area >= min_area and 0.6 < fill < 0.95 and max(bw, bh) < 6 * min(bw, bh)
            keep = keep or (min_area <= area <= 12 and fill > 0.5)
            if not keep:
                continue
            ya, yb = max(i_lo - 2, 0), min(i_hi + 3, h)
            xa, xb = max(j_lo - 2, 0), min(j_hi + 3, w)
            low = np.inf
            above_sum, above_n = 0.0, 0
            for i in range(ya, yb):
                for j in range(xa, xb):
                    x = float(window[i, j])
                    low = min(low, x)
                    if x > threshold:
                        above_sum += x
                        above_n += 1
            plateau = above_sum / above_n if above_n else threshold
            scale = 1.0 / max(plateau - low, 1e-6)
            total, su, sv = 0.0, 0.0, 0.0
            for i in range(ya, yb):
                for j in range(xa, xb):
                    wt = min(max((float(window[i, j]) - low) * scale, 0.0), 1.0)
                    total += wt
                    su += wt * j
                    sv += wt * i
            centres[n, 0] = su / total
            centres[n, 1] = sv / total
            areas[n] = area
            n += 1
    return centres[:n], areas[:n]
