"""The lean per-point pass (pinhole model): float32 arithmetic and reads, 5 bytes out per point.

:func:`map_points_lean_kernel` drops what a temperature-mapping caller does not need. Per block of
:data:`LEAN_BLOCK` points:

1. :func:`planar_block`: the points' rows copied into three float32 columns (unit-stride loads for the
   projection loop);
2. :func:`project_block`: the projection in float32 arithmetic, one branch-free SIMD loop
   (``fastmath``; the camera model of :mod:`.lens` with float32 constants, so nothing widens), writing
   each reading's top-left pixel index (int32), weights, depth-test pixel, depth and code;
3. :func:`.bilinear.gather_block`: four float32 pixels and one float32 depth-test value per point;
4. :func:`mix_block`: the bilinear mix and the depth test, branch-free, writing float32 kelvin and a
   uint8 ``LEAN_*`` code per point; :func:`nan_fix_block` re-reads the rare shown readings that came out
   NaN from their pixels of non-zero weight (still NaN: :data:`LEAN_NO_DATA`).

Results within ~1e-3 K of the float64 pass (:mod:`.per_point`); a point within float32 rounding of the
image border or of the depth-test tolerance may get the other code.
The block functions take their arrays one by one: packed in a tuple argument, they cost instructions in
the loops.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from thermomap.mapping._kernels.bilinear import bilinear_mix, gather_block, nonzero_weight_reading
from thermomap.mapping._kernels.jit import jit, jit_fast
from thermomap.mapping._kernels.lens import (
    camera_parameters,
    check_image_size,
    pinhole_distortion,
    to_camera_frame,
    to_pixels,
)

__all__ = [
    "LEAN_BEHIND",
    "LEAN_BLOCK",
    "LEAN_INVALID",
    "LEAN_NO_DATA",
    "LEAN_OCCLUDED",
    "LEAN_OK",
    "LEAN_OUTSIDE",
    "map_points_lean_kernel",
    "mix_block",
    "nan_fix_block",
    "planar_block",
    "project_block",
]

# one uint8 code per point instead of status + occluded flag
LEAN_OK = 0  # shown: the temperature is finite
LEAN_OUTSIDE = 1  # in front, but beyond the valid field of view or outside the image
LEAN_BEHIND = 2  # z <= 0 in the camera frame
LEAN_OCCLUDED = 3  # inside the image, hidden behind the z-buffer by more than the tolerance
LEAN_INVALID = 4  # non-finite coordinates (or beyond the float32 range)
LEAN_NO_DATA = 5  # shown, but a pixel of non-zero weight is NaN
LEAN_BLOCK = 512  # points per block: the lean block buffers (~20 B per point) plus the gather rows stay in L1


@jit_fast
def project_block(
    camera: Any,
    planar: Any,
    count: int,
    nearest_footprint: bool,
    pixel_index: Any,
    depth_index: Any,
    weight_u: Any,
    weight_v: Any,
    z_cam_m: Any,
    code: Any,
) -> None:
    """Pinhole projection of ``count`` points in float32 arithmetic (8 lanes), one branch-free loop.

    ``camera`` (25,) float32 :func:`.lens.camera_vector`; ``planar`` (3, >= count) float32 x, y, z
    columns (:func:`planar_block`). Writes per point the top-left pixel index ``pixel_index`` (int32)
    and weights ``weight_u``, ``weight_v`` of its bilinear reading, the index ``depth_index`` of its
    depth-test value (the reading's own for the bilinear footprint, the rounded pixel for
    the nearest); its depth into ``z_cam_m`` and its code into ``code`` (:data:`LEAN_OK` for inside the
    image, else why not). Every constant is a float32 variable so that nothing widens to float64.
    """
    f32 = np.float32
    xs, ys, zs = planar[0], planar[1], planar[2]
    rotation, translation, pixel_parameters, distortion, limit, width_f, height_f = camera_parameters(camera)
    zero, one, half, two, inf = f32(0.0), f32(1.0), f32(0.5), f32(2.0), f32(math.inf)
    u_hi, v_hi = width_f - half, height_f - half
    u_max, v_max = width_f - two, height_f - two  # the top-left pixel's largest column and row
    u_last, v_last = width_f - one, height_f - one
    row = np.int32(width_f)
    ok, outside, behind, invalid = (
        np.uint8(LEAN_OK),
        np.uint8(LEAN_OUTSIDE),
        np.uint8(LEAN_BEHIND),
        np.uint8(LEAN_INVALID),
    )
    for k in range(count):
        px, py, pz = xs[k], ys[k], zs[k]
        finite = (abs(px) < inf) & (abs(py) < inf) & (abs(pz) < inf)
        x_cam, y_cam, z_cam = to_camera_frame(px, py, pz, rotation, translation)
        inv_z = one / z_cam
        xd, yd, r2, det = pinhole_distortion(x_cam * inv_z, y_cam * inv_z, distortion, one)
        u, v = to_pixels(xd, yd, pixel_parameters)
        front = zero < z_cam
        valid = front & (r2 < limit) & (det > zero)
        inside = valid & finite & (u >= -half) & (u < u_hi) & (v >= -half) & (v < v_hi)
        point_code = ok if inside else outside
        point_code = point_code if front else behind
        point_code = point_code if finite else invalid
        u = u if inside else zero
        v = v if inside else zero
        u0 = min(max(np.floor(u), zero), u_max)
        v0 = min(max(np.floor(v), zero), v_max)
        i = np.int32(v0) * row + np.int32(u0)
        pixel_index[k] = i
        weight_u[k] = min(max(u - u0, zero), one)
        weight_v[k] = min(max(v - v0, zero), one)
        if nearest_footprint:
            depth_index[k] = np.int32(min(max(np.rint(v), zero), v_last)) * row + np.int32(
                min(max(np.rint(u), zero), u_last)
            )
        else:
            depth_index[k] = i
        z_cam_m[k] = z_cam
        code[k] = point_code


@jit
def planar_block(points_flat: Any, count: int, out: Any) -> None:
    """``count`` points' rows (``points_flat`` (>= 3 count,): x, y, z one after the other) as float32
    columns ``out[:, :count]``.

    Read inside the projection loop, the (m, 3) rows cost vector permutes to deinterleave; this copy
    into L1 lets the projection read three unit-stride float32 columns (``docs/mapping-performance.md``).
    """
    xs, ys, zs = out[0], out[1], out[2]
    for k in range(count):
        xs[k] = np.float32(points_flat[3 * k])
        ys[k] = np.float32(points_flat[3 * k + 1])
        zs[k] = np.float32(points_flat[3 * k + 2])


@jit_fast
def mix_block(
    gathered: Any,
    weight_u: Any,
    weight_v: Any,
    z_cam_m: Any,
    point_code: Any,
    count: int,
    use_depth: bool,
    noise_m: Any,
    relative_tolerance: Any,
    temperature_k: Any,
    code: Any,
) -> bool:
    """Bilinear mix (float32) and depth test of gathered readings, branch-free; writes the outputs.

    ``weight_u``, ``weight_v``: the readings' weights (:func:`project_block`); ``point_code``: the
    block's codes from :func:`project_block`; ``noise_m`` and ``relative_tolerance`` float32. Returns
    whether a shown reading came out NaN (for :func:`nan_fix_block`).
    """
    top_left, top_right, bottom_left, bottom_right = gathered[0], gathered[1], gathered[2], gathered[3]
    depth_value = gathered[4]
    one = np.float32(1.0)
    nan = np.float32(math.nan)
    ok, occluded = np.uint8(LEAN_OK), np.uint8(LEAN_OCCLUDED)
    any_nan = False  # a flag, not a count: numba widens integer sums to int64, halving the vector width
    for k in range(count):
        fu = weight_u[k]
        fv = weight_v[k]
        value = bilinear_mix(top_left[k], top_right[k], bottom_left[k], bottom_right[k], fu, fv, one)
        z = z_cam_m[k]
        this_code = point_code[k]
        hidden = (
            use_depth & (this_code == ok) & (depth_value[k] * (z - (noise_m + relative_tolerance * z)) > one)
        )
        this_code = occluded if hidden else this_code
        shown = this_code == ok
        any_nan |= shown & (value != value)
        code[k] = this_code
        temperature_k[k] = value if shown else nan
    return any_nan


@jit
def nan_fix_block(
    gathered: Any, weight_u: Any, weight_v: Any, count: int, temperature_k: Any, code: Any
) -> None:
    """Shown readings that came out NaN: the pixels of non-zero weight only (still NaN: no data)."""
    top_left, top_right, bottom_left, bottom_right = gathered[0], gathered[1], gathered[2], gathered[3]
    one = np.float32(1.0)
    for k in range(count):
        if code[k] != LEAN_OK or not math.isnan(temperature_k[k]):
            continue
        value = nonzero_weight_reading(
            top_left[k], top_right[k], bottom_left[k], bottom_right[k], weight_u[k], weight_v[k], one
        )
        temperature_k[k] = value
        if math.isnan(value):
            code[k] = LEAN_NO_DATA


@jit
def map_points_lean_kernel(
    camera: Any,
    points: Any,
    image_k: Any,
    depth_px: Any,
    depth_test: Any,
    temperature_k: Any,
    code: Any,
) -> None:
    """The lean per-point pass (pinhole model): float32 arithmetic, float32 reads, 5 bytes out per point.

    ``camera`` (25,) float32 :func:`.lens.camera_vector` of a pinhole camera; ``points`` (n, 3)
    C-contiguous, float32 (read as they are) or float64 (rounded to float32 on load); ``image_k`` (H, W)
    float32 kelvin and ``depth_px`` (H, W) float32 (:func:`.bilinear.depth_footprint_kernel` of the
    z-buffer; any (2, 2) array without a depth test), both of the camera's size; ``depth_test`` =
    (use_depth, nearest_footprint, noise_m, relative_tolerance) as :func:`.per_point.lookup_kernel`. Writes
    ``temperature_k`` (n,) float32 kelvin (NaN unless shown) and ``code`` (n,) uint8 (``LEAN_*``).
    """
    n = points.shape[0]
    check_image_size(camera, image_k.shape[1], image_k.shape[0])
    width = image_k.shape[1]
    points_flat = points.reshape(points.size)
    image_flat = image_k.reshape(image_k.size)
    depth_flat = depth_px.reshape(depth_px.size)
    use_depth, nearest_footprint, noise_m, relative_tolerance = depth_test
    noise_f32, relative_f32 = np.float32(noise_m), np.float32(relative_tolerance)
    pixel_index, depth_index = np.empty(LEAN_BLOCK, dtype=np.int32), np.empty(LEAN_BLOCK, dtype=np.int32)
    weight_u, weight_v = np.empty(LEAN_BLOCK, dtype=np.float32), np.empty(LEAN_BLOCK, dtype=np.float32)
    z_block = np.empty(LEAN_BLOCK, dtype=np.float32)
    code_block = np.empty(LEAN_BLOCK, dtype=np.uint8)
    gathered = np.empty((5, LEAN_BLOCK + 16), dtype=np.float32)  # rows not a page multiple apart
    planar = np.empty((3, LEAN_BLOCK + 16), dtype=np.float32)
    for start in range(0, n, LEAN_BLOCK):
        count = min(LEAN_BLOCK, n - start)
        stop = start + count
        planar_block(points_flat[3 * start : 3 * stop], count, planar)
        project_block(
            camera, planar, count, nearest_footprint, pixel_index, depth_index, weight_u, weight_v, z_block,
            code_block,
        )  # fmt: skip
        gather_block(pixel_index, depth_index, count, image_flat, width, depth_flat, use_depth, gathered)
        block_temperature, block_code = temperature_k[start:stop], code[start:stop]
        if mix_block(
            gathered, weight_u, weight_v, z_block, code_block, count, use_depth, noise_f32, relative_f32,
            block_temperature, block_code,
        ):  # fmt: skip
            nan_fix_block(gathered, weight_u, weight_v, count, block_temperature, block_code)
