"""Compiled loops for the per-point path (projection, depth test, bilinear lookup) and the rasteriser.

These are the same computations as the NumPy path, written as loops that numba compiles (``numba.njit``)
when it is installed; without numba they stay plain Python functions, far too slow for real clouds but
still runnable, which is how the tests check them against the NumPy path on small inputs.
:data:`HAVE_NUMBA` says which is the case. Every expression follows the NumPy code's order of operations
(``thermomap.camera.pinhole``, ``thermomap.camera.fisheye``, :mod:`.sampling`, :mod:`.occlusion`,
:mod:`.raster`), so the two paths agree to rounding.

Layout for speed: points are handled in blocks of :data:`BLOCK` points whose buffers stay in L1 cache.
Per block, one branch-free loop that runs in SIMD lanes (``_project_block``, compiled with the
``_FASTMATH`` flags) reads the points straight from their (N, 3) rows (float64, or float32 as a VLP-16
driver delivers them), projects them, writes pixels, status and depth, and takes each reading's bilinear
footprint; then a pure gather loop loads the four image values and one depth-test value per point
(:func:`depth_footprint_kernel` precomputes, per frame, the largest of the four z-buffer pixels a
reading covers; unsigned indices) and a branch-free loop mixes them and applies the depth test. The
gather is scalar: gathers are slow on this hardware and LLVM does not emit them. :func:`map_points_kernel`
does it all in one pass over the points for a z-buffer known in advance. Measured on one core at
~2.3 GHz (``bench/bench_mapping.py``, L1-resident blocks): projection ~4.4 ns per point (~3.5 ns with
512-bit vectors, which LLVM does not use on this CPU unless told to, ``NUMBA_CPU_FEATURES`` with
``-prefer-256-bit``; no gain for the whole pass), footprints ~1 ns, reads ~5.4 ns (~6.4 ns as one
loop); what is left is memory traffic: 24 bytes in and 26 bytes out per point (writing the outputs alone
takes ~3.7 ns per point). Tried and not kept as default: float32 image reads (a conversion per read);
a per-frame texel table (:func:`texel_table_kernel`, :func:`map_points_texel_kernel`: one 64-byte record
per reading instead of five scattered reads, same results; no faster in scan order, ~30 % slower on
shuffled points, its 20 MB table against the 5 MB of image and depth image).

The lean pass (:func:`map_points_lean_kernel`, pinhole model) drops what a temperature-mapping caller
does not need: per block of :data:`LEAN_BLOCK` points, a copy of the points into three float32 columns
(reading the (m, 3) rows inside the projection loop makes LLVM deinterleave them with 512-bit permutes on
this AVX-512 CPU, which ran that loop at ~6 ns per point instead of ~2.3), the projection in float32
arithmetic (8 lanes, ``<8 x float>``), a gather of four float32 pixels and one float32 depth-test value
(int32 indices), and a branch-free mix writing 4 bytes of float32 kelvin and a uint8 ``LEAN_*`` code per
point. Measured per point (``bench/bench_mapping.py``, 1 M points): copy ~0.6–0.9 ns, projection ~2.3 ns,
gather ~2.3 ns, mix and writes ~0.3–0.5 ns.

Camera parameters travel as one float64 vector (:func:`camera_vector`); point status codes are the
``STATUS_*`` constants.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any, TypeVar

import numpy as np

__all__ = [
    "HAVE_NUMBA",
    "LEAN_BEHIND",
    "LEAN_INVALID",
    "LEAN_NO_DATA",
    "LEAN_OCCLUDED",
    "LEAN_OK",
    "LEAN_OUTSIDE",
    "STATUS_BEHIND",
    "STATUS_INVALID",
    "STATUS_IN_IMAGE",
    "STATUS_OUTSIDE_FOV",
    "STATUS_OUTSIDE_IMAGE",
    "camera_vector",
    "lookup_kernel",
    "map_points_kernel",
    "map_points_lean_kernel",
    "map_points_texel_kernel",
    "project_kernel",
    "rasterize_kernel",
    "texel_table_kernel",
]

try:  # pragma: no cover - depends on the environment
    import numba
except ImportError:  # pragma: no cover
    numba = None  # type: ignore[assignment]
HAVE_NUMBA = numba is not None

F = TypeVar("F", bound=Callable[..., Any])

STATUS_INVALID = 0  # non-finite coordinates
STATUS_BEHIND = 1  # z <= 0 in the camera frame
STATUS_OUTSIDE_FOV = 2  # in front, beyond the model's valid field of view
STATUS_OUTSIDE_IMAGE = 3  # projected, outside the image
STATUS_IN_IMAGE = 4
_EDGE_EPS = 1e-9  # as raster._EDGE_EPS
BLOCK = 1024
TEXEL_SLOTS = 8  # one 64-byte cache line per pixel: four temperatures, then the depth-test values
MODEL_PINHOLE = 0
MODEL_FISHEYE = 1
# camera vector: R (9, row-major), t (3), fx, fy, skew, cx, cy, distortion (5; fisheye: 4 + 0), limit, width, height
_CAMERA_VECTOR_SIZE = 25


# fastmath without "nnan" / "ninf": NaN and infinity keep their meaning (invalid points, the status
# tests); what is left allows fused multiply-adds and reassociation, which moves projections by
# ~1e-13 px (measured; tests bound it at 1e-9 px).
_FASTMATH = {"nsz", "arcp", "contract", "reassoc"}


def _jit(fn: F) -> F:
    if numba is None:
        return fn
    return numba.njit(cache=True, nogil=True, error_model="numpy")(fn)  # type: ignore[return-value]


def _jit_fast(fn: F) -> F:
    """As :func:`_jit` with the ``_FASTMATH`` flags, for the SIMD loops."""
    if numba is None:
        return fn
    return numba.njit(cache=True, nogil=True, error_model="numpy", fastmath=_FASTMATH)(fn)  # type: ignore[return-value]


def _jit_inline(fn: F) -> F:
    """As :func:`_jit`, inlined into its callers' loops (so that they stay SIMD loops)."""
    if numba is None:
        return fn
    return numba.njit(cache=True, nogil=True, error_model="numpy", inline="always")(fn)  # type: ignore[return-value]


@_jit_inline
def _footprint(u: float, v: float, good: bool, width: int, height: int) -> tuple[Any, float, float]:
    """Top-left pixel index and bilinear weights of pixel (u, v) (as :func:`.sampling.sample_bilinear`).

    Points not inside the image (``good`` false) read pixel (0, 0) and are masked by the lookup. Only
    rounding-exact operations (floor, clamps, one subtraction), so ``fastmath`` changes nothing here.
    """
    u = u if good else 0.0
    v = v if good else 0.0
    u0 = min(max(math.floor(u), 0.0), width - 2.0)
    v0 = min(max(math.floor(v), 0.0), height - 2.0)
    return np.uint64(v0 * width + u0), min(max(u - u0, 0.0), 1.0), min(max(v - v0, 0.0), 1.0)


def camera_vector(
    R: Any,
    t: Any,
    intr: tuple[float, float, float, float, float],
    dist: Any,
    limit: float,
    width: int,
    height: int,
) -> Any:
    """The kernels' camera parameters as one float64 vector.

    ``intr`` = (fx, fy, skew, cx, cy); ``dist`` = (k1, k2, p1, p2, k3) for the pinhole model or
    (k1, k2, k3, k4) for the fisheye model; ``limit`` = the squared valid normalised radius (pinhole) or
    the valid incidence angle in radians (fisheye).
    """
    d = list(dist) + [0.0] * (5 - len(dist))
    values = [
        *np.asarray(R, dtype=np.float64).ravel(),
        *np.asarray(t, dtype=np.float64),
        *intr,
        *d,
        limit,
        width,
        height,
    ]
    return np.array(values, dtype=np.float64)


@_jit_fast
def _project_block(
    model: int,
    cam: Any,
    src: Any,
    m: int,
    uv: Any,
    status: Any,
    z_cam: Any,
    bidx: Any,
    bfu: Any,
    bfv: Any,
) -> None:
    """Project ``m`` points and take their bilinear footprints, in one branch-free (SIMD) loop.

    ``src`` (>= 3m,) the points' x, y, z one after the other (a flattened (m, 3) array, float64 or
    float32); writes ``uv`` (>= 2m,) u, v one after the other (NaN unless projected), ``status`` (m,),
    ``z_cam`` (m,) depth (NaN for invalid points), and per point the top-left pixel index ``bidx`` and
    weights ``bfu``, ``bfv`` of its reading (:func:`_footprint`; meaningful only inside the image).
    """
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = (
        cam[0],
        cam[1],
        cam[2],
        cam[3],
        cam[4],
        cam[5],
        cam[6],
        cam[7],
        cam[8],
    )
    t0, t1, t2 = cam[9], cam[10], cam[11]
    fx, fy, skew, cx, cy = cam[12], cam[13], cam[14], cam[15], cam[16]
    c1, c2, c3, c4, c5 = cam[17], cam[18], cam[19], cam[20], cam[21]
    limit = cam[22]
    width, height = int(cam[23]), int(cam[24])
    u_hi = cam[23] - 0.5
    v_hi = cam[24] - 0.5
    if model == MODEL_PINHOLE:
        k1, k2, p1, p2, k3 = c1, c2, c3, c4, c5
        for k in range(m):
            px, py, pz = float(src[3 * k]), float(src[3 * k + 1]), float(src[3 * k + 2])
            finite = (abs(px) < math.inf) & (abs(py) < math.inf) & (abs(pz) < math.inf)
            X = px * r00 + py * r01 + pz * r02 + t0
            Y = px * r10 + py * r11 + pz * r12 + t1
            Z = px * r20 + py * r21 + pz * r22 + t2
            inv_z = 1.0 / Z
            x = X * inv_z
            y = Y * inv_z
            xx = x * x
            yy = y * y
            xy = x * y
            s = xx + yy
            radial = 1.0 + s * (k1 + s * (k2 + s * k3))
            dradial = k1 + s * (2.0 * k2 + s * (3.0 * k3))
            xd = x * radial + 2.0 * p1 * xy + p2 * (s + 2.0 * xx)
            yd = y * radial + p1 * (s + 2.0 * yy) + 2.0 * p2 * xy
            j00 = radial + 2.0 * xx * dradial + 2.0 * p1 * y + 6.0 * p2 * x
            j01 = 2.0 * xy * dradial + 2.0 * p1 * x + 2.0 * p2 * y
            j11 = radial + 2.0 * yy * dradial + 6.0 * p1 * y + 2.0 * p2 * x
            u = fx * xd + skew * yd + cx
            v = fy * yd + cy
            front = Z > 0.0
            valid = front & (x * x + y * y < limit) & (j00 * j11 - j01 * j01 > 0.0)
            inside = (u >= -0.5) & (u < u_hi) & (v >= -0.5) & (v < v_hi)
            code = STATUS_IN_IMAGE if inside else STATUS_OUTSIDE_IMAGE
            code = code if valid else STATUS_OUTSIDE_FOV
            code = code if front else STATUS_BEHIND
            code = code if finite else STATUS_INVALID
            ok = valid & finite
            u = u if ok else math.nan
            v = v if ok else math.nan
            status[k] = code
            z_cam[k] = Z if finite else math.nan
            uv[2 * k] = u
            uv[2 * k + 1] = v
            bidx[k], bfu[k], bfv[k] = _footprint(u, v, code == STATUS_IN_IMAGE, width, height)
    else:
        k1, k2, k3, k4 = c1, c2, c3, c4
        for k in range(m):
            px, py, pz = float(src[3 * k]), float(src[3 * k + 1]), float(src[3 * k + 2])
            finite = (abs(px) < math.inf) & (abs(py) < math.inf) & (abs(pz) < math.inf)
            X = px * r00 + py * r01 + pz * r02 + t0
            Y = px * r10 + py * r11 + pz * r12 + t1
            Z = px * r20 + py * r21 + pz * r22 + t2
            rho = math.hypot(X, Y)
            theta = math.atan2(rho, Z)
            s = theta * theta
            acc = (((k4 * s + k3) * s + k2) * s + k1) * s  # odd_poly's Horner loop, unrolled
            theta_d = theta * (1.0 + acc)
            g = theta_d / rho if rho > 0.0 else 1.0 / Z
            u = fx * (g * X) + skew * (g * Y) + cx
            v = fy * (g * Y) + cy
            front = Z > 0.0
            valid = front & (theta < limit)
            inside = (u >= -0.5) & (u < u_hi) & (v >= -0.5) & (v < v_hi)
            code = STATUS_IN_IMAGE if inside else STATUS_OUTSIDE_IMAGE
            code = code if valid else STATUS_OUTSIDE_FOV
            code = code if front else STATUS_BEHIND
            code = code if finite else STATUS_INVALID
            ok = valid & finite
            u = u if ok else math.nan
            v = v if ok else math.nan
            status[k] = code
            z_cam[k] = Z if finite else math.nan
            uv[2 * k] = u
            uv[2 * k + 1] = v
            bidx[k], bfu[k], bfv[k] = _footprint(u, v, code == STATUS_IN_IMAGE, width, height)


@_jit_inline
def _nonzero_weight_reading(a: Any, b: Any, c: Any, d: Any, fu: Any, fv: Any, zero: Any, one: Any) -> Any:
    """Bilinear reading of the pixels ``a`` (top left), ``b``, ``c``, ``d`` with non-zero weight only.

    A NaN pixel of zero weight must not spoil the reading. ``zero`` and ``one`` carry the arithmetic's
    dtype (float64 for the default path, float32 for the lean one: nothing widens).
    """
    value = zero
    if (one - fu) * (one - fv) > zero:
        value += a * ((one - fu) * (one - fv))
    if fu * (one - fv) > zero:
        value += b * (fu * (one - fv))
    if (one - fu) * fv > zero:
        value += c * ((one - fu) * fv)
    if fu * fv > zero:
        value += d * (fu * fv)
    return value


@_jit_fast
def _footprint_block(
    bu: Any, bv: Any, bs: Any, m: int, width: int, height: int, bidx: Any, bfu: Any, bfv: Any
) -> None:
    """:func:`_footprint` of ``m`` pixels ``bu``, ``bv`` with status ``bs`` (a SIMD loop)."""
    for k in range(m):
        bidx[k], bfu[k], bfv[k] = _footprint(bu[k], bv[k], bs[k] == STATUS_IN_IMAGE, width, height)


@_jit
def _lookup_block(
    bidx: Any,
    bfu: Any,
    bfv: Any,
    bu: Any,
    bv: Any,
    bw: Any,
    bs: Any,
    m: int,
    image: Any,
    depth_px: Any,
    use_depth: bool,
    nearest_footprint: bool,
    noise_m: float,
    relative_tolerance: float,
    temperature: Any,
    occluded: Any,
) -> None:
    """Depth test and bilinear reading of ``m`` footprints into ``temperature[:m]``, ``occluded[:m]``.

    ``image`` (H, W) in kelvin; ``depth_px`` (H, W) from :func:`depth_footprint_kernel`. The operations
    and their order are those of :func:`.occlusion.occluded_points` and :func:`.sampling.sample_bilinear`,
    so the results agree exactly. Branch-free but for the rare NaN pixel.
    """
    height, width = image.shape[0], image.shape[1]
    row = np.uint64(width)  # unsigned indices: no negative-index wraparound per read
    one = np.uint64(1)
    img = image.reshape(image.size)
    zb = depth_px.reshape(depth_px.size)
    for k in range(m):
        good = bs[k] == STATUS_IN_IMAGE
        idx = bidx[k]
        fu = bfu[k]
        fv = bfv[k]
        top = img[idx] * (1.0 - fu) + img[idx + one] * fu
        bottom = img[idx + row] * (1.0 - fu) + img[idx + row + one] * fu
        value = top * (1.0 - fv) + bottom * fv
        hidden = False
        if use_depth:
            if nearest_footprint:
                u = bu[k] if good else 0.0
                v = bv[k] if good else 0.0
                w = zb[min(max(round(v), 0), height - 1) * width + min(max(round(u), 0), width - 1)]
            else:
                w = zb[idx]
            z = bw[k]
            hidden = good & (w * (z - (noise_m + relative_tolerance * z)) > 1.0)
        if good and not hidden and math.isnan(value):  # a NaN pixel of zero weight must not spoil it
            value = _nonzero_weight_reading(
                img[idx], img[idx + one], img[idx + row], img[idx + row + one], fu, fv, 0.0, 1.0
            )
        occluded[k] = hidden
        temperature[k] = value if (good and not hidden) else math.nan


@_jit
def _gather_block(bidx: Any, m: int, img: Any, width: int, zb: Any, use_depth: bool, g: Any) -> None:
    """The four pixels of each footprint, and its depth-test value, into the rows of ``g`` (5, >= m).

    Nothing but loads and stores, so that the out-of-order core overlaps the scattered reads; the
    arithmetic follows in :func:`_mix_block` as a SIMD loop.
    """
    row = np.uint64(width)
    one = np.uint64(1)
    g0, g1, g2, g3, g4 = g[0], g[1], g[2], g[3], g[4]
    if use_depth:
        for k in range(m):
            i = bidx[k]
            g0[k] = img[i]
            g1[k] = img[i + one]
            g2[k] = img[i + row]
            g3[k] = img[i + row + one]
            g4[k] = zb[i]
    else:
        for k in range(m):
            i = bidx[k]
            g0[k] = img[i]
            g1[k] = img[i + one]
            g2[k] = img[i + row]
            g3[k] = img[i + row + one]


@_jit
def _mix_block(
    g: Any,
    bfu: Any,
    bfv: Any,
    bw: Any,
    bs: Any,
    m: int,
    use_depth: bool,
    noise_m: float,
    relative_tolerance: float,
    temperature: Any,
    occluded: Any,
) -> int:
    """Bilinear mix and depth test of gathered footprints (:func:`_gather_block`); branch-free.

    The expressions of :func:`_lookup_block` in the same order (no ``fastmath``: identical results).
    Returns how many shown readings came out NaN (a NaN among the four pixels), for :func:`_nan_fix_block`.
    """
    g0, g1, g2, g3, g4 = g[0], g[1], g[2], g[3], g[4]
    nan_count = 0
    for k in range(m):
        good = bs[k] == STATUS_IN_IMAGE
        fu = bfu[k]
        fv = bfv[k]
        top = g0[k] * (1.0 - fu) + g1[k] * fu
        bottom = g2[k] * (1.0 - fu) + g3[k] * fu
        value = top * (1.0 - fv) + bottom * fv
        z = bw[k]
        hidden = use_depth & good & (g4[k] * (z - (noise_m + relative_tolerance * z)) > 1.0)
        shown = good & ~hidden
        nan_count += shown & (value != value)
        occluded[k] = hidden
        temperature[k] = value if shown else math.nan
    return nan_count


@_jit
def _nan_fix_block(g: Any, bfu: Any, bfv: Any, bs: Any, m: int, occluded: Any, temperature: Any) -> None:
    """Shown readings that came out NaN: the pixels of non-zero weight only (as :func:`_lookup_block`)."""
    g0, g1, g2, g3 = g[0], g[1], g[2], g[3]
    for k in range(m):
        if bs[k] != STATUS_IN_IMAGE or occluded[k] or not math.isnan(temperature[k]):
            continue
        temperature[k] = _nonzero_weight_reading(g0[k], g1[k], g2[k], g3[k], bfu[k], bfv[k], 0.0, 1.0)


@_jit
def _read_block(
    bidx: Any,
    bfu: Any,
    bfv: Any,
    bu: Any,
    bv: Any,
    bw: Any,
    bs: Any,
    m: int,
    image: Any,
    depth_px: Any,
    use_depth: bool,
    nearest_footprint: bool,
    noise_m: float,
    relative_tolerance: float,
    g: Any,
    temperature: Any,
    occluded: Any,
) -> None:
    """:func:`_lookup_block`'s results, split in a pure gather and a SIMD mix (``g``: (5, >= m) scratch).

    The nearest footprint's depth read depends on the rounded pixel, not the footprint: it takes the
    single-loop :func:`_lookup_block`.
    """
    if use_depth and nearest_footprint:
        _lookup_block(
            bidx, bfu, bfv, bu, bv, bw, bs, m, image, depth_px, True, True, noise_m, relative_tolerance,
            temperature, occluded,
        )  # fmt: skip
        return
    img = image.reshape(image.size)
    zb = depth_px.reshape(depth_px.size)
    _gather_block(bidx, m, img, image.shape[1], zb, use_depth, g)
    if _mix_block(g, bfu, bfv, bw, bs, m, use_depth, noise_m, relative_tolerance, temperature, occluded):
        _nan_fix_block(g, bfu, bfv, bs, m, occluded, temperature)


@_jit
def texel_table_kernel(
    image: Any, inv_depth: Any, use_depth: bool, nearest_footprint: bool, out: Any
) -> None:
    """The per-frame texel table: everything one point's reading needs, in one 64-byte record.

    ``out`` (H · W, 8) float64, row ``r · W + c`` for the reading whose top-left pixel is (r, c) (the last
    row and column are never read and stay unset): the four kelvin values ``image[r, c]``,
    ``image[r, c + 1]``, ``image[r + 1, c]``, ``image[r + 1, c + 1]``, then the depth-test values: for
    the bilinear footprint the largest of the four z-buffer pixels (as :func:`depth_footprint_kernel`),
    for the nearest footprint the four z-buffer pixels in the same order; zeros without a depth test.
    """
    height, width = image.shape[0], image.shape[1]
    for r in range(height - 1):
        for c in range(width - 1):
            rec = out[r * width + c]
            rec[0] = image[r, c]
            rec[1] = image[r, c + 1]
            rec[2] = image[r + 1, c]
            rec[3] = image[r + 1, c + 1]
            rec[4] = rec[5] = rec[6] = rec[7] = 0.0
            if use_depth and nearest_footprint:
                rec[4] = inv_depth[r, c]
                rec[5] = inv_depth[r, c + 1]
                rec[6] = inv_depth[r + 1, c]
                rec[7] = inv_depth[r + 1, c + 1]
            elif use_depth:
                rec[4] = max(
                    max(inv_depth[r, c], inv_depth[r, c + 1]),
                    max(inv_depth[r + 1, c], inv_depth[r + 1, c + 1]),
                )


@_jit
def _texel_lookup_block(
    bidx: Any,
    bfu: Any,
    bfv: Any,
    bu: Any,
    bv: Any,
    bw: Any,
    bs: Any,
    m: int,
    texels: Any,
    width: int,
    height: int,
    use_depth: bool,
    nearest_footprint: bool,
    noise_m: float,
    relative_tolerance: float,
    temperature: Any,
    occluded: Any,
) -> None:
    """:func:`_lookup_block` reading one texel record (:func:`texel_table_kernel`) per point.

    The same operations in the same order on the same values, so the results are identical.
    """
    slots = np.uint64(TEXEL_SLOTS)
    flat = texels.reshape(texels.size)
    for k in range(m):
        good = bs[k] == STATUS_IN_IMAGE
        base = bidx[k] * slots
        t00 = flat[base]
        t01 = flat[base + np.uint64(1)]
        t10 = flat[base + np.uint64(2)]
        t11 = flat[base + np.uint64(3)]
        fu = bfu[k]
        fv = bfv[k]
        top = t00 * (1.0 - fu) + t01 * fu
        bottom = t10 * (1.0 - fu) + t11 * fu
        value = top * (1.0 - fv) + bottom * fv
        hidden = False
        if use_depth:
            if nearest_footprint:  # which of the four pixels round(u), round(v) is (0 or 1 step each way)
                u = bu[k] if good else 0.0
                v = bv[k] if good else 0.0
                u0 = min(max(math.floor(u), 0.0), width - 2.0)
                v0 = min(max(math.floor(v), 0.0), height - 2.0)
                du = min(max(round(u), 0), width - 1) - u0
                dv = min(max(round(v), 0), height - 1) - v0
                w = flat[base + np.uint64(4 + 2 * dv + du)]
            else:
                w = flat[base + np.uint64(4)]
            z = bw[k]
            hidden = good & (w * (z - (noise_m + relative_tolerance * z)) > 1.0)
        if good and not hidden and math.isnan(value):  # a NaN pixel of zero weight must not spoil it
            value = _nonzero_weight_reading(t00, t01, t10, t11, fu, fv, 0.0, 1.0)
        occluded[k] = hidden
        temperature[k] = value if (good and not hidden) else math.nan


@_jit
def depth_footprint_kernel(inv_depth: Any, nearest_footprint: bool, out: Any) -> None:
    """The z-buffer value each pixel's depth test reads, into ``out`` (H, W).

    Bilinear footprint: ``out[r, c]`` = the largest of ``inv_depth[r:r + 2, c:c + 2]`` (the four
    pixels a reading with top-left pixel (r, c) is interpolated from; the last row and column are
    never read); nearest footprint: a copy. One read per point instead of four.
    """
    height, width = inv_depth.shape[0], inv_depth.shape[1]
    if nearest_footprint:
        out[:, :] = inv_depth
        return
    for r in range(height - 1):
        for c in range(width - 1):
            out[r, c] = max(
                max(inv_depth[r, c], inv_depth[r, c + 1]), max(inv_depth[r + 1, c], inv_depth[r + 1, c + 1])
            )
    out[height - 1, :] = 0.0
    out[:, width - 1] = 0.0


@_jit
def _check_image_size(cam: Any, width: int, height: int) -> None:
    """The footprints index the image by the camera's size (``cam``): the two must agree."""
    if width != int(cam[23]) or height != int(cam[24]):
        raise ValueError("the image must have the camera's size")


@_jit
def project_kernel(model: int, cam: Any, points: Any, uv: Any, z_cam: Any, status: Any) -> None:
    """Project (n, 3) LiDAR points: ``uv`` (n, 2, NaN unless projected), ``z_cam`` (n,), ``status`` (n,).

    ``model``: :data:`MODEL_PINHOLE` or :data:`MODEL_FISHEYE`; ``cam``: :func:`camera_vector`;
    ``points`` and ``uv`` C-contiguous.
    """
    n = points.shape[0]
    points_flat, uv_flat = points.reshape(points.size), uv.reshape(uv.size)
    bfu, bfv = np.empty(BLOCK), np.empty(BLOCK)
    bidx = np.empty(BLOCK, dtype=np.uint64)
    for start in range(0, n, BLOCK):
        m = min(BLOCK, n - start)
        stop = start + m
        _project_block(
            model, cam, points_flat[3 * start : 3 * stop], m, uv_flat[2 * start : 2 * stop], status[start:stop],
            z_cam[start:stop], bidx, bfu, bfv,
        )  # fmt: skip


@_jit
def lookup_kernel(
    uv: Any,
    z_cam: Any,
    status: Any,
    image: Any,
    depth_px: Any,
    use_depth: bool,
    nearest_footprint: bool,
    noise_m: float,
    relative_tolerance: float,
    temperature: Any,
    occluded: Any,
) -> None:
    """Depth test and bilinear lookup of the points with ``status == STATUS_IN_IMAGE``.

    As :func:`.occlusion.occluded_points` (with ``tolerance = noise_m + relative_tolerance · z``) and
    :func:`.sampling.sample_bilinear`; ``depth_px`` is :func:`depth_footprint_kernel` of the z-buffer.
    Writes ``temperature`` (NaN unless read) and ``occluded``.
    """
    n = uv.shape[0]
    width, height = image.shape[1], image.shape[0]
    bu, bv, bfu, bfv = np.empty(BLOCK), np.empty(BLOCK), np.empty(BLOCK), np.empty(BLOCK)
    bidx = np.empty(BLOCK, dtype=np.uint64)
    g = np.empty((5, BLOCK + 8))  # rows 8 doubles longer than a page multiple apart: no 4 KiB aliasing
    for start in range(0, n, BLOCK):
        m = min(BLOCK, n - start)
        stop = start + m
        for k in range(m):
            bu[k] = uv[start + k, 0]
            bv[k] = uv[start + k, 1]
        bs = status[start:stop]
        _footprint_block(bu, bv, bs, m, width, height, bidx, bfu, bfv)
        _read_block(
            bidx,
            bfu,
            bfv,
            bu,
            bv,
            z_cam[start:stop],
            bs,
            m,
            image,
            depth_px,
            use_depth,
            nearest_footprint,
            noise_m,
            relative_tolerance,
            g,
            temperature[start:stop],
            occluded[start:stop],
        )


@_jit
def map_points_kernel(
    model: int,
    cam: Any,
    points: Any,
    image: Any,
    depth_px: Any,
    use_depth: bool,
    nearest_footprint: bool,
    noise_m: float,
    relative_tolerance: float,
    uv: Any,
    status: Any,
    temperature: Any,
    occluded: Any,
) -> None:
    """:func:`project_kernel` and :func:`lookup_kernel` block by block in one pass (no depth output).

    Per block of :data:`BLOCK` points, all in L1 cache: project, write the pixels and status, take the
    footprints (one SIMD loop), gather the pixels (scalar loads), mix and depth-test (SIMD). ``points``
    (float64 or float32) and ``uv`` C-contiguous; ``image`` of the camera's size (ValueError otherwise).
    """
    n = points.shape[0]
    _check_image_size(cam, image.shape[1], image.shape[0])
    points_flat, uv_flat = points.reshape(points.size), uv.reshape(uv.size)
    bw, bfu, bfv = np.empty(BLOCK), np.empty(BLOCK), np.empty(BLOCK)
    bidx = np.empty(BLOCK, dtype=np.uint64)
    g = np.empty((5, BLOCK + 8))
    for start in range(0, n, BLOCK):
        m = min(BLOCK, n - start)
        stop = start + m
        block_uv, bs = uv_flat[2 * start : 2 * stop], status[start:stop]
        _project_block(model, cam, points_flat[3 * start : 3 * stop], m, block_uv, bs, bw, bidx, bfu, bfv)
        bu, bv = block_uv[0::2], block_uv[1::2]
        _read_block(
            bidx,
            bfu,
            bfv,
            bu,
            bv,
            bw,
            bs,
            m,
            image,
            depth_px,
            use_depth,
            nearest_footprint,
            noise_m,
            relative_tolerance,
            g,
            temperature[start:stop],
            occluded[start:stop],
        )


@_jit
def map_points_texel_kernel(
    model: int,
    cam: Any,
    points: Any,
    texels: Any,
    width: int,
    height: int,
    use_depth: bool,
    nearest_footprint: bool,
    noise_m: float,
    relative_tolerance: float,
    uv: Any,
    status: Any,
    temperature: Any,
    occluded: Any,
) -> None:
    """:func:`map_points_kernel` reading one texel record per point (:func:`texel_table_kernel`).

    The same results; measured no faster on this hardware (``bench/bench_mapping.py``), so opt-in.
    """
    n = points.shape[0]
    _check_image_size(cam, width, height)
    if texels.shape[0] != width * height or texels.shape[1] != TEXEL_SLOTS:
        raise ValueError("the texel table must have one record per pixel")
    points_flat, uv_flat = points.reshape(points.size), uv.reshape(uv.size)
    bw, bfu, bfv = np.empty(BLOCK), np.empty(BLOCK), np.empty(BLOCK)
    bidx = np.empty(BLOCK, dtype=np.uint64)
    for start in range(0, n, BLOCK):
        m = min(BLOCK, n - start)
        stop = start + m
        block_uv, bs = uv_flat[2 * start : 2 * stop], status[start:stop]
        _project_block(model, cam, points_flat[3 * start : 3 * stop], m, block_uv, bs, bw, bidx, bfu, bfv)
        bu, bv = block_uv[0::2], block_uv[1::2]
        _texel_lookup_block(
            bidx,
            bfu,
            bfv,
            bu,
            bv,
            bw,
            bs,
            m,
            texels,
            width,
            height,
            use_depth,
            nearest_footprint,
            noise_m,
            relative_tolerance,
            temperature[start:stop],
            occluded[start:stop],
        )


# lean path (:func:`map_points_lean_kernel`): one uint8 code per point instead of status + occluded flag
LEAN_OK = 0  # shown: the temperature is finite
LEAN_OUTSIDE = 1  # in front, but beyond the valid field of view or outside the image
LEAN_BEHIND = 2  # z <= 0 in the camera frame
LEAN_OCCLUDED = 3  # inside the image, hidden behind the z-buffer by more than the tolerance
LEAN_INVALID = 4  # non-finite coordinates (or beyond the float32 range)
LEAN_NO_DATA = 5  # shown, but a pixel of non-zero weight is NaN
LEAN_BLOCK = 512  # points per block: the lean block buffers (~20 B per point) plus the gather rows stay in L1


@_jit_fast
def _lean_project_block(
    cam: Any,
    points: Any,
    m: int,
    width: int,
    height: int,
    nearest_footprint: bool,
    bidx: Any,
    didx: Any,
    bfu: Any,
    bfv: Any,
    bz: Any,
    bcode: Any,
) -> None:
    """Pinhole projection of ``m`` points in float32 arithmetic (8 lanes), one branch-free loop.

    ``cam`` (25,) float32 :func:`camera_vector`; ``points`` (3, >= m) float32 x, y, z columns
    (:func:`_lean_planar_block`). Writes per point the top-left pixel index
    ``bidx`` (int32) and weights ``bfu``, ``bfv`` of its bilinear reading, the index ``didx`` of its
    depth-test value (the reading's own for the bilinear footprint, the rounded pixel for the nearest),
    its depth ``bz`` and its code ``bcode`` (:data:`LEAN_OK` for inside the image, else why not).
    The expressions of :func:`_project_block` in float32; every constant is a float32 variable so
    that nothing widens to float64.
    """
    f32 = np.float32
    xs, ys, zs = points[0], points[1], points[2]
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = (
        cam[0], cam[1], cam[2], cam[3], cam[4], cam[5], cam[6], cam[7], cam[8],
    )  # fmt: skip
    t0, t1, t2 = cam[9], cam[10], cam[11]
    fx, fy, skew, cx, cy = cam[12], cam[13], cam[14], cam[15], cam[16]
    k1, k2, p1, p2, k3 = cam[17], cam[18], cam[19], cam[20], cam[21]
    limit = cam[22]
    zero, one, half, inf = f32(0.0), f32(1.0), f32(0.5), f32(math.inf)
    two_k2, three_k3 = f32(2.0) * k2, f32(3.0) * k3
    two_p1, two_p2, six_p1, six_p2 = f32(2.0) * p1, f32(2.0) * p2, f32(6.0) * p1, f32(6.0) * p2
    two = f32(2.0)
    u_hi, v_hi = cam[23] - half, cam[24] - half
    u_max, v_max = cam[23] - two, cam[24] - two  # the top-left pixel's largest column and row
    u_last, v_last = cam[23] - one, cam[24] - one
    row = np.int32(width)
    ok, outside, behind, invalid = (
        np.uint8(LEAN_OK),
        np.uint8(LEAN_OUTSIDE),
        np.uint8(LEAN_BEHIND),
        np.uint8(LEAN_INVALID),
    )
    for k in range(m):
        px, py, pz = xs[k], ys[k], zs[k]
        finite = (abs(px) < inf) & (abs(py) < inf) & (abs(pz) < inf)
        X = px * r00 + py * r01 + pz * r02 + t0
        Y = px * r10 + py * r11 + pz * r12 + t1
        Z = px * r20 + py * r21 + pz * r22 + t2
        inv_z = one / Z
        x = X * inv_z
        y = Y * inv_z
        xx = x * x
        yy = y * y
        xy = x * y
        s = xx + yy
        radial = one + s * (k1 + s * (k2 + s * k3))
        dradial = k1 + s * (two_k2 + s * three_k3)
        xd = x * radial + two_p1 * xy + p2 * (s + two * xx)
        yd = y * radial + p1 * (s + two * yy) + two_p2 * xy
        j00 = radial + two * xx * dradial + two_p1 * y + six_p2 * x
        j01 = two * xy * dradial + two_p1 * x + two_p2 * y
        j11 = radial + two * yy * dradial + six_p1 * y + two_p2 * x
        u = fx * xd + skew * yd + cx
        v = fy * yd + cy
        front = zero < Z
        valid = front & (s < limit) & (j00 * j11 - j01 * j01 > zero)
        inside = valid & finite & (u >= -half) & (u < u_hi) & (v >= -half) & (v < v_hi)
        code = ok if inside else outside
        code = code if front else behind
        code = code if finite else invalid
        u = u if inside else zero
        v = v if inside else zero
        u0 = min(max(np.floor(u), zero), u_max)
        v0 = min(max(np.floor(v), zero), v_max)
        i = np.int32(v0) * row + np.int32(u0)
        bidx[k] = i
        bfu[k] = min(max(u - u0, zero), one)
        bfv[k] = min(max(v - v0, zero), one)
        if nearest_footprint:
            didx[k] = np.int32(min(max(np.rint(v), zero), v_last)) * row + np.int32(
                min(max(np.rint(u), zero), u_last)
            )
        else:
            didx[k] = i
        bz[k] = Z
        bcode[k] = code


@_jit
def _lean_planar_block(src: Any, m: int, out: Any) -> None:
    """``m`` points' rows (``src`` (>= 3m,): x, y, z one after the other) as float32 columns ``out[:, :m]``.

    Reading the (m, 3) rows inside the projection loop makes LLVM deinterleave them with 512-bit
    permutes on this CPU (AVX-512 target), which made that loop ~2× slower; this copy into L1 costs
    ~1.4 ns per point and lets the projection read three unit-stride float32 columns.
    """
    xs, ys, zs = out[0], out[1], out[2]
    for k in range(m):
        xs[k] = np.float32(src[3 * k])
        ys[k] = np.float32(src[3 * k + 1])
        zs[k] = np.float32(src[3 * k + 2])


@_jit
def _lean_gather_block(
    bidx: Any, didx: Any, m: int, img: Any, width: int, zb: Any, use_depth: bool, g: Any
) -> None:
    """The four float32 pixels of each reading and its float32 depth-test value into ``g`` (5, >= m)."""
    row = np.uint64(width)
    one = np.uint64(1)
    g0, g1, g2, g3, g4 = g[0], g[1], g[2], g[3], g[4]
    for k in range(m):
        i = np.uint64(bidx[k])
        g0[k] = img[i]
        g1[k] = img[i + one]
        g2[k] = img[i + row]
        g3[k] = img[i + row + one]
    if use_depth:
        for k in range(m):
            g4[k] = zb[np.uint64(didx[k])]


@_jit_fast
def _lean_mix_block(
    g: Any,
    bfu: Any,
    bfv: Any,
    bz: Any,
    bcode: Any,
    m: int,
    use_depth: bool,
    noise_m: Any,
    relative_tolerance: Any,
    temperature: Any,
    code_out: Any,
) -> bool:
    """Bilinear mix (float32) and depth test of gathered readings, branch-free; writes the outputs.

    Returns whether a shown reading came out NaN (for :func:`_lean_nan_fix_block`).
    """
    g0, g1, g2, g3, g4 = g[0], g[1], g[2], g[3], g[4]
    one = np.float32(1.0)
    nan = np.float32(math.nan)
    ok, occluded = np.uint8(LEAN_OK), np.uint8(LEAN_OCCLUDED)
    any_nan = False  # a flag, not a count: numba widens integer sums to int64, halving the vector width
    for k in range(m):
        fu = bfu[k]
        fv = bfv[k]
        top = g0[k] * (one - fu) + g1[k] * fu
        bottom = g2[k] * (one - fu) + g3[k] * fu
        value = top * (one - fv) + bottom * fv
        z = bz[k]
        code = bcode[k]
        hidden = use_depth & (code == ok) & (g4[k] * (z - (noise_m + relative_tolerance * z)) > one)
        code = occluded if hidden else code
        shown = code == ok
        any_nan |= shown & (value != value)
        code_out[k] = code
        temperature[k] = value if shown else nan
    return any_nan


@_jit
def _lean_nan_fix_block(g: Any, bfu: Any, bfv: Any, m: int, temperature: Any, code_out: Any) -> None:
    """Shown readings that came out NaN: the pixels of non-zero weight only (still NaN: no data)."""
    g0, g1, g2, g3 = g[0], g[1], g[2], g[3]
    zero, one = np.float32(0.0), np.float32(1.0)
    for k in range(m):
        if code_out[k] != LEAN_OK or not math.isnan(temperature[k]):
            continue
        value = _nonzero_weight_reading(g0[k], g1[k], g2[k], g3[k], bfu[k], bfv[k], zero, one)
        temperature[k] = value
        if math.isnan(value):
            code_out[k] = LEAN_NO_DATA


@_jit
def map_points_lean_kernel(
    cam: Any,
    points: Any,
    image: Any,
    depth_px: Any,
    use_depth: bool,
    nearest_footprint: bool,
    noise_m: float,
    relative_tolerance: float,
    temperature: Any,
    code: Any,
) -> None:
    """The lean per-point pass (pinhole model): float32 arithmetic, float32 reads, 5 bytes out per point.

    ``cam`` (25,) float32 :func:`camera_vector` of a pinhole camera; ``points`` (n, 3) C-contiguous,
    float32 (read as they are) or float64 (rounded to float32 on load); ``image`` (H, W) float32 kelvin
    and ``depth_px`` (H, W) float32 (:func:`depth_footprint_kernel` of the z-buffer; any (2, 2) array
    without a depth test), both of the camera's size. Writes ``temperature`` (n,) float32 kelvin (NaN
    unless shown) and ``code`` (n,) uint8 (``LEAN_*``). Per block of :data:`LEAN_BLOCK` points: one
    SIMD projection loop, one gather loop, one SIMD mix loop writing the outputs.
    """
    n = points.shape[0]
    _check_image_size(cam, image.shape[1], image.shape[0])
    width, height = image.shape[1], image.shape[0]
    points_flat = points.reshape(points.size)
    img = image.reshape(image.size)
    zb = depth_px.reshape(depth_px.size)
    noise = np.float32(noise_m)
    rel = np.float32(relative_tolerance)
    bidx = np.empty(LEAN_BLOCK, dtype=np.int32)
    didx = np.empty(LEAN_BLOCK, dtype=np.int32)
    bfu = np.empty(LEAN_BLOCK, dtype=np.float32)
    bfv = np.empty(LEAN_BLOCK, dtype=np.float32)
    bz = np.empty(LEAN_BLOCK, dtype=np.float32)
    bcode = np.empty(LEAN_BLOCK, dtype=np.uint8)
    g = np.empty((5, LEAN_BLOCK + 16), dtype=np.float32)  # rows not a page multiple apart
    planar = np.empty((3, LEAN_BLOCK + 16), dtype=np.float32)
    for start in range(0, n, LEAN_BLOCK):
        m = min(LEAN_BLOCK, n - start)
        stop = start + m
        _lean_planar_block(points_flat[3 * start : 3 * stop], m, planar)
        _lean_project_block(cam, planar, m, width, height, nearest_footprint, bidx, didx, bfu, bfv, bz, bcode)
        _lean_gather_block(bidx, didx, m, img, width, zb, use_depth, g)
        t_block, c_block = temperature[start:stop], code[start:stop]
        if _lean_mix_block(g, bfu, bfv, bz, bcode, m, use_depth, noise, rel, t_block, c_block):
            _lean_nan_fix_block(g, bfu, bfv, m, t_block, c_block)


@_jit
def rasterize_kernel(uv: Any, inv_depth: Any, triangles: Any, buf: Any) -> None:
    """Inverse-depth z-buffer of triangles, merged into ``buf`` (as :func:`.raster.rasterize_triangles`).

    Per triangle, each edge's reciprocal height is taken once; per row, the span between the edges'
    crossings (the NumPy rasteriser's ``(y − v_i) / (v_j − v_i)``, here as a product, equal to rounding).
    """
    height, width = buf.shape[0], buf.shape[1]
    eu = np.empty(3)
    ev = np.empty(3)
    ed = np.empty(3)
    ei = np.empty(3)
    for k in range(triangles.shape[0]):
        i0, i1, i2 = triangles[k, 0], triangles[k, 1], triangles[k, 2]
        u_0, u_1, u_2 = uv[i0, 0], uv[i1, 0], uv[i2, 0]
        v_0, v_1, v_2 = uv[i0, 1], uv[i1, 1], uv[i2, 1]
        w_0, w_1, w_2 = inv_depth[i0], inv_depth[i1], inv_depth[i2]
        du1, du2 = u_1 - u_0, u_2 - u_0
        dv1, dv2 = v_1 - v_0, v_2 - v_0
        area = du1 * dv2 - du2 * dv1
        if not (math.isfinite(area) and abs(area) > 1e-12 and w_0 > 0.0 and w_1 > 0.0 and w_2 > 0.0):
            continue
        if max(u_0, u_1, u_2) < -0.5 or min(u_0, u_1, u_2) > width - 0.5:
            continue
        row_lo = max(math.ceil(min(v_0, v_1, v_2) - _EDGE_EPS), 0)
        row_hi = min(math.floor(max(v_0, v_1, v_2) + _EDGE_EPS), height - 1)
        if row_lo > row_hi:
            continue
        dw1, dw2 = w_1 - w_0, w_2 - w_0
        plane_a = (dw1 * dv2 - dw2 * dv1) / area
        plane_b = (dw2 * du1 - dw1 * du2) / area
        plane_c = w_0 - plane_a * u_0 - plane_b * v_0
        # edges (0, 1), (1, 2), (2, 0): start u, start v, u extent, 1 / v extent (0: horizontal)
        eu[0], eu[1], eu[2] = u_0, u_1, u_2
        ev[0], ev[1], ev[2] = v_0, v_1, v_2
        ed[0], ed[1], ed[2] = u_1 - u_0, u_2 - u_1, u_0 - u_2
        for e in range(3):
            dv = (v_1 - v_0) if e == 0 else ((v_2 - v_1) if e == 1 else (v_0 - v_2))
            ei[e] = 1.0 / dv if dv != 0.0 else 0.0
        for row in range(row_lo, row_hi + 1):
            y = float(row)
            x_min = math.inf
            x_max = -math.inf
            for e in range(3):
                ui, vi = eu[e], ev[e]
                vj = ev[(e + 1) % 3]
                if y < min(vi, vj) - _EDGE_EPS or y > max(vi, vj) + _EDGE_EPS:
                    continue
                if ei[e] == 0.0:
                    x_min = min(x_min, min(ui, ui + ed[e]))
                    x_max = max(x_max, max(ui, ui + ed[e]))
                else:
                    f = min(max((y - vi) * ei[e], 0.0), 1.0)
                    x = ui + f * ed[e]
                    x_min = min(x_min, x)
                    x_max = max(x_max, x)
            if not x_min <= x_max:
                continue
            c_lo = math.ceil(max(x_min - _EDGE_EPS, 0.0))
            c_hi = math.floor(min(x_max + _EDGE_EPS, width - 1.0))
            base = plane_b * y + plane_c
            line = buf[row]
            for col in range(c_lo, c_hi + 1):
                value = plane_a * col + base
                if value > line[col]:
                    line[col] = value


@_jit
def _smallest_eigenvector(
    a00: float, a01: float, a02: float, a11: float, a12: float, a22: float
) -> tuple[float, float, float, float, float, float]:
    """One symmetric 3×3 matrix: (smallest, middle, largest eigenvalue, unit eigenvector of the smallest).

    The closed form of :func:`thermomap.mapping.mesh.smallest_eigenvector`, term by term.
    """
    q = (a00 + a11 + a22) / 3.0
    off = a01 * a01 + a02 * a02 + a12 * a12
    p = math.sqrt(((a00 - q) ** 2 + (a11 - q) ** 2 + (a22 - q) ** 2 + 2.0 * off) / 6.0)
    if not p > 0.0:  # a multiple of the identity (what the NumPy form gives through its NaN path)
        return q, q, q, 0.0, 0.0, 1.0
    b00, b11, b22 = (a00 - q) / p, (a11 - q) / p, (a22 - q) / p
    b01, b02, b12 = a01 / p, a02 / p, a12 / p
    det = b00 * (b11 * b22 - b12 * b12) - b01 * (b01 * b22 - b12 * b02) + b02 * (b01 * b12 - b11 * b02)
    half = det / 2.0
    half = 0.0 if math.isnan(half) else half
    phi = math.acos(min(max(half, -1.0), 1.0)) / 3.0
    largest = q + 2.0 * p * math.cos(phi)
    smallest = q + 2.0 * p * math.cos(phi + 2.0 * math.pi / 3.0)
    middle = 3.0 * q - largest - smallest
    r00, r11, r22 = a00 - smallest, a11 - smallest, a22 - smallest
    # rows of A − λ I: (r00, a01, a02), (a01, r11, a12), (a02, a12, r22); their pairwise cross products
    c0 = (a01 * a12 - a02 * r11, a02 * a01 - r00 * a12, r00 * r11 - a01 * a01)
    c1 = (a01 * r22 - a02 * a12, a02 * a02 - r00 * r22, r00 * a12 - a01 * a02)
    c2 = (r11 * r22 - a12 * a12, a12 * a02 - a01 * r22, a01 * a12 - r11 * a02)
    n0 = math.sqrt(c0[0] * c0[0] + c0[1] * c0[1] + c0[2] * c0[2])
    n1 = math.sqrt(c1[0] * c1[0] + c1[1] * c1[1] + c1[2] * c1[2])
    n2 = math.sqrt(c2[0] * c2[0] + c2[1] * c2[1] + c2[2] * c2[2])
    best, length = c0, n0
    if n1 > length:
        best, length = c1, n1
    if n2 > length:
        best, length = c2, n2
    if length > 0.0:
        return smallest, middle, largest, best[0] / length, best[1] / length, best[2] / length
    return smallest, middle, largest, 0.0, 0.0, 1.0


@_jit
def patch_normals_kernel(
    points: Any,
    prefix1: Any,
    prefix2: Any,
    first_of: Any,
    last_of: Any,
    centres: Any,
    half_width: int,
    planarity: float,
    normals: Any,
) -> None:
    """Principal-component normals over range-image patches (:meth:`.mesh.RangeImage.normals`).

    ``points`` (M, 3) sorted points; ``prefix1`` (M + 1, 3) and ``prefix2`` (M + 1, 6) prefix sums of
    the coordinates and of their products (xx, xy, xz, yy, yz, zz); ``first_of`` / ``last_of`` (M,)
    bounds of each point's run of joined ring neighbours; ``centres`` (3, M): the point itself and its
    joined neighbours on the rings below and above (-1: none). Writes ``normals`` (M, 3), turned
    towards the sensor, NaN where the patch has fewer than 3 points or is (nearly) a line.
    """
    m = points.shape[0]
    for i in range(m):
        total = 0.0
        s1 = np.zeros(3)
        s2 = np.zeros(6)
        for j in range(3):
            c = centres[j, i]
            if c < 0:
                continue
            lo = max(c - half_width, first_of[c])
            hi = min(c + half_width, last_of[c]) + 1
            total += hi - lo
            for d in range(3):
                s1[d] += prefix1[hi, d] - prefix1[lo, d]
            for d in range(6):
                s2[d] += prefix2[hi, d] - prefix2[lo, d]
        if total < 3.0:
            normals[i, 0] = normals[i, 1] = normals[i, 2] = math.nan
            continue
        mx, my, mz = s1[0] / total, s1[1] / total, s1[2] / total
        _, ev1, ev2, nx, ny, nz = _smallest_eigenvector(
            s2[0] / total - mx * mx,
            s2[1] / total - mx * my,
            s2[2] / total - mx * mz,
            s2[3] / total - my * my,
            s2[4] / total - my * mz,
            s2[5] / total - mz * mz,
        )
        if not ev1 > planarity * ev2:
            normals[i, 0] = normals[i, 1] = normals[i, 2] = math.nan
            continue
        sign = -1.0 if nx * points[i, 0] + ny * points[i, 1] + nz * points[i, 2] > 0.0 else 1.0
        normals[i, 0] = sign * nx
        normals[i, 1] = sign * ny
        normals[i, 2] = sign * nz


@_jit
def joined_kernel(
    azimuth: Any,
    range_m: Any,
    unit: Any,
    i: Any,
    j: Any,
    max_gap_rad: float,
    theta_max_rad: float,
    noise_slack_m: float,
    out: Any,
) -> None:
    """Whether range-image points ``i[k]``, ``j[k]`` lie on one surface (:meth:`.mesh.RangeImage.joined`).

    The formulas of ``mesh._continuous``, one pair at a time: within ``max_gap_rad`` in azimuth, and
    ranges in a ratio a surface seen at up to ``theta_max_rad`` explains, plus the noise slack.
    """
    # cos(θ − α) / cos θ = cos α + tan θ · sin α with α = 2 asin(c / 2) for the chord c between the unit
    # rays: cos α = 1 − c² / 2, sin α = c √(1 − c² / 4); and α < θ ⇔ c < 2 sin(θ / 2). No
    # transcendental call per pair; equal to the NumPy form to rounding.
    tan_max = math.tan(theta_max_rad)
    chord_max = 2.0 * math.sin(theta_max_rad / 2.0)
    for k in range(i.shape[0]):
        a, b = i[k], j[k]
        d0 = unit[a, 0] - unit[b, 0]
        d1 = unit[a, 1] - unit[b, 1]
        d2 = unit[a, 2] - unit[b, 2]
        c2 = min(d0 * d0 + d1 * d1 + d2 * d2, 4.0)
        sin_alpha = math.sqrt(c2 * (1.0 - 0.25 * c2))
        ratio = (1.0 - 0.5 * c2) + tan_max * sin_alpha if c2 < chord_max * chord_max else math.inf
        near = min(range_m[a], range_m[b])
        far = max(range_m[a], range_m[b])
        close = abs(azimuth[a] - azimuth[b]) <= max_gap_rad
        out[k] = close and far <= near * ratio + noise_slack_m


@_jit
def silhouette_fractions_kernel(
    model: int,
    cam: Any,
    near_points: Any,
    far_unit: Any,
    t: Any,
    image: Any,
    edge_contrast_k: float,
    out: Any,
) -> None:
    """How far each silhouette's surface reaches towards its far ray (:func:`.occlusion.silhouette_fractions`).

    ``near_points`` (S, 3) the near samples (LiDAR frame), ``far_unit`` (S, 3) the far rays, ``t`` (K,)
    the arc fractions, ``image`` (H, W) kelvin. Per silhouette: the K arc points at
    the near sample's range, projected, read bilinearly; the fraction is the first sample departing from
    the start by more than half the largest departure, when that reaches ``edge_contrast_k``; 1 when
    the arc shows no edge; 1/2 when the start is not in the image. Writes ``out`` (S,).
    """
    n_samples = t.shape[0]
    _check_image_size(cam, image.shape[1], image.shape[0])
    arc = np.empty(3 * n_samples)  # the arc points' x, y, z one after the other
    arc_uv = np.empty(2 * n_samples)
    bu, bv = arc_uv[0::2], arc_uv[1::2]
    bw, bfu, bfv = np.empty(n_samples), np.empty(n_samples), np.empty(n_samples)
    bidx = np.empty(n_samples, dtype=np.uint64)
    bs = np.empty(n_samples, dtype=np.int8)
    values = np.empty(n_samples)
    hidden = np.empty(n_samples, dtype=np.bool_)
    g = np.empty((5, n_samples))
    for s in range(near_points.shape[0]):
        ax, ay, az = near_points[s, 0], near_points[s, 1], near_points[s, 2]
        r_a = math.sqrt(ax * ax + ay * ay + az * az)
        ux, uy, uz = ax / r_a, ay / r_a, az / r_a
        fx, fy, fz = far_unit[s, 0], far_unit[s, 1], far_unit[s, 2]
        for k in range(n_samples):
            f = t[k]
            dx = (1.0 - f) * ux + f * fx
            dy = (1.0 - f) * uy + f * fy
            dz = (1.0 - f) * uz + f * fz
            scale = r_a / math.sqrt(dx * dx + dy * dy + dz * dz)
            arc[3 * k], arc[3 * k + 1], arc[3 * k + 2] = dx * scale, dy * scale, dz * scale
        _project_block(model, cam, arc, n_samples, arc_uv, bs, bw, bidx, bfu, bfv)
        _read_block(
            bidx, bfu, bfv, bu, bv, bw, bs, n_samples, image, image, False, False, 0.0, 0.0, g, values, hidden
        )
        start = values[0]
        if math.isnan(start):
            out[s] = 0.5
            continue
        largest = 0.0
        for k in range(n_samples):
            departure = abs(values[k] - start)
            if departure > largest:  # NaN (sample off the image) never counts
                largest = departure
        if not largest >= edge_contrast_k:
            out[s] = 1.0
            continue
        located = t[0]
        for k in range(n_samples):
            if abs(values[k] - start) > 0.5 * largest:
                located = t[k]
                break
        out[s] = located
