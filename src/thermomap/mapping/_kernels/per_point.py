"""The float64 per-point pass: projection, depth test and bilinear lookup, block by block.

The computations of the NumPy path (:mod:`.lens` for the camera models, :mod:`..sampling`,
:mod:`..occlusion`) as loops, in the same order of operations, so the two paths agree to rounding.
Points are handled in blocks of :data:`BLOCK` whose buffers stay in L1 cache. Per block:

1. :func:`project_block`, one branch-free SIMD loop (``fastmath``): reads the points straight from
   their (N, 3) rows (float64, or float32 as a VLP-16 driver delivers them, widened per point),
   projects them, writes pixels, status and depth, and takes each reading's bilinear footprint
   (top-left pixel index, unsigned, and the two weights);
2. :func:`.bilinear.gather_block`, scalar loads only: the four image pixels and one depth-test value per point
   (:func:`.bilinear.depth_footprint_kernel` precomputes, per frame, the largest of the four z-buffer
   pixels a reading covers);
3. :func:`mix_block`, branch-free: the bilinear mix and the depth test; :func:`nan_fix_block` then
   re-reads the rare shown readings that came out NaN from their pixels of non-zero weight.

:func:`read_block` runs steps 2 and 3 (the nearest footprint's depth test, which reads the rounded
pixel, in one loop of its own).

:func:`map_points_kernel` does it all in one pass for a z-buffer known in advance;
:func:`project_kernel` and :func:`lookup_kernel` are its two halves. Point status codes are the
``STATUS_*`` constants. The depth test's parameters travel as one tuple
``depth_test = (use_depth, nearest_footprint, noise_m, relative_tolerance)`` (:mod:`.bilinear`), a
block's footprints as ``footprints = (pixel_index, weight_u, weight_v)`` and what the projection wrote
for it as ``projection = (u_px, v_px, z_cam_m, status)``.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from thermomap.mapping._kernels.bilinear import (
    bilinear_mix,
    footprint,
    footprint_buffers,
    gather_block,
    hidden_by_depth,
    nonzero_weight_reading,
    shown_reading,
)
from thermomap.mapping._kernels.jit import jit, jit_fast, jit_inline
from thermomap.mapping._kernels.lens import (
    MODEL_PINHOLE,
    camera_parameters,
    check_image_size,
    fisheye_distortion,
    pinhole_distortion,
    to_camera_frame,
    to_pixels,
)

__all__ = [
    "BLOCK",
    "STATUS_BEHIND",
    "STATUS_INVALID",
    "STATUS_IN_IMAGE",
    "STATUS_OUTSIDE_FOV",
    "STATUS_OUTSIDE_IMAGE",
    "footprint_block",
    "lookup_kernel",
    "map_points_kernel",
    "mix_block",
    "nan_fix_block",
    "project_block",
    "project_kernel",
    "project_range",
    "read_block",
]

STATUS_INVALID = 0  # non-finite coordinates
STATUS_BEHIND = 1  # z <= 0 in the camera frame
STATUS_OUTSIDE_FOV = 2  # in front, beyond the model's valid field of view
STATUS_OUTSIDE_IMAGE = 3  # projected, outside the image
STATUS_IN_IMAGE = 4
BLOCK = 1024  # points per block


@jit_inline
def _load_point(
    points_flat: Any, k: int, rotation: Any, translation: Any
) -> tuple[bool, float, float, float]:
    """Point ``k`` of the flattened (m, 3) rows (widened to float64): finite, and its camera-frame x, y, z."""
    x, y, z = float(points_flat[3 * k]), float(points_flat[3 * k + 1]), float(points_flat[3 * k + 2])
    finite = (abs(x) < math.inf) & (abs(y) < math.inf) & (abs(z) < math.inf)
    x_cam, y_cam, z_cam = to_camera_frame(x, y, z, rotation, translation)
    return finite, x_cam, y_cam, z_cam


@jit_inline
def _classified(
    u: float, v: float, finite: bool, front: bool, valid: bool, u_hi: float, v_hi: float
) -> tuple[int, float, float]:
    """A projected point's status (``finite``, in ``front``, inside the ``valid`` field of view, inside
    the image ``[-0.5, u_hi) × [-0.5, v_hi)``), and its pixel: NaN unless projected."""
    inside = (u >= -0.5) & (u < u_hi) & (v >= -0.5) & (v < v_hi)
    code = STATUS_IN_IMAGE if inside else STATUS_OUTSIDE_IMAGE
    code = code if valid else STATUS_OUTSIDE_FOV
    code = code if front else STATUS_BEHIND
    code = code if finite else STATUS_INVALID
    ok = valid & finite
    return code, (u if ok else math.nan), (v if ok else math.nan)


@jit_fast
def project_block(
    model: int,
    camera: Any,
    points_flat: Any,
    count: int,
    uv_flat: Any,
    status: Any,
    z_cam_m: Any,
    footprints: Any,
) -> None:
    """Project ``count`` points and take their bilinear footprints, in one branch-free (SIMD) loop.

    ``model`` :data:`.lens.MODEL_PINHOLE` or :data:`.lens.MODEL_FISHEYE`; ``camera`` a
    :func:`.lens.camera_vector`; ``points_flat`` (>= 3 count,) the points' x, y, z one after the other (a
    flattened (m, 3) array, float64 or float32). Writes ``uv_flat`` (>= 2 count,) u, v one after the
    other (NaN unless projected), ``status`` (count,), ``z_cam_m`` (count,) depth (NaN for invalid
    points), and per point the top-left pixel index and weights of its reading (:func:`footprint`,
    meaningful only inside the image) into ``footprints``.
    """
    # One loop per model, each a SIMD loop with its stores written out in it: a model branch inside one
    # loop, the stores inside an inlined helper, or one tuple assignment for all of them make LLVM
    # vectorise it worse or not at all (the inlined helpers only compute).
    rotation, translation, pixel_parameters, distortion, limit, width_f, height_f = camera_parameters(camera)
    u_hi, v_hi, width_px, height_px = width_f - 0.5, height_f - 0.5, int(width_f), int(height_f)
    pixel_index, weight_u, weight_v = footprints
    if model == MODEL_PINHOLE:
        for k in range(count):
            finite, x_cam, y_cam, z_cam = _load_point(points_flat, k, rotation, translation)
            inv_z = 1.0 / z_cam
            xd, yd, r2, det = pinhole_distortion(x_cam * inv_z, y_cam * inv_z, distortion, 1.0)
            u, v = to_pixels(xd, yd, pixel_parameters)
            front = z_cam > 0.0
            code, u, v = _classified(u, v, finite, front, front & (r2 < limit) & (det > 0.0), u_hi, v_hi)
            status[k] = code
            z_cam_m[k] = z_cam if finite else math.nan
            uv_flat[2 * k], uv_flat[2 * k + 1] = u, v
            pixel_index[k], weight_u[k], weight_v[k] = footprint(
                u, v, code == STATUS_IN_IMAGE, width_px, height_px
            )
    else:
        for k in range(count):
            finite, x_cam, y_cam, z_cam = _load_point(points_flat, k, rotation, translation)
            xd, yd, theta = fisheye_distortion(x_cam, y_cam, z_cam, distortion)
            u, v = to_pixels(xd, yd, pixel_parameters)
            front = z_cam > 0.0
            code, u, v = _classified(u, v, finite, front, front & (theta < limit), u_hi, v_hi)
            status[k] = code
            z_cam_m[k] = z_cam if finite else math.nan
            uv_flat[2 * k], uv_flat[2 * k + 1] = u, v
            pixel_index[k], weight_u[k], weight_v[k] = footprint(
                u, v, code == STATUS_IN_IMAGE, width_px, height_px
            )


@jit_fast
def footprint_block(
    u_px: Any, v_px: Any, status: Any, count: int, width_px: int, height_px: int, footprints: Any
) -> None:
    """:func:`footprint` of ``count`` pixels ``u_px``, ``v_px`` with ``status`` (a SIMD loop)."""
    pixel_index, weight_u, weight_v = footprints
    for k in range(count):
        pixel_index[k], weight_u[k], weight_v[k] = footprint(
            u_px[k], v_px[k], status[k] == STATUS_IN_IMAGE, width_px, height_px
        )


@jit
def mix_block(
    gathered: Any,
    footprints: Any,
    projection: Any,
    count: int,
    depth_test: Any,
    temperature_k: Any,
    occluded: Any,
) -> int:
    """Bilinear mix and depth test of gathered footprints (:func:`.bilinear.gather_block`); branch-free.

    The expressions of :func:`read_block`'s single loop in the same order (no ``fastmath``: identical
    results).
    Returns how many shown readings came out NaN (a NaN among the four pixels), for :func:`nan_fix_block`.
    """
    top_left, top_right, bottom_left, bottom_right = gathered[0], gathered[1], gathered[2], gathered[3]
    depth_value = gathered[4]
    _, weight_u, weight_v = footprints
    _, _, z_cam_m, status = projection
    use_depth, _, noise_m, relative_tolerance = depth_test
    nan_count = 0
    for k in range(count):
        inside = status[k] == STATUS_IN_IMAGE
        fu = weight_u[k]
        fv = weight_v[k]
        # bilinear_mix written out: inlined, it left this loop vectorised half as much
        top = top_left[k] * (1.0 - fu) + top_right[k] * fu
        bottom = bottom_left[k] * (1.0 - fu) + bottom_right[k] * fu
        value = top * (1.0 - fv) + bottom * fv
        hidden = use_depth & inside & hidden_by_depth(depth_value[k], z_cam_m[k], noise_m, relative_tolerance)
        shown = inside & ~hidden
        nan_count += shown & (value != value)
        occluded[k] = hidden
        temperature_k[k] = value if shown else math.nan
    return nan_count


@jit
def nan_fix_block(
    gathered: Any, footprints: Any, status: Any, count: int, occluded: Any, temperature_k: Any
) -> None:
    """Shown readings that came out NaN: the pixels of non-zero weight only (as :func:`read_block`)."""
    top_left, top_right, bottom_left, bottom_right = gathered[0], gathered[1], gathered[2], gathered[3]
    _, weight_u, weight_v = footprints
    for k in range(count):
        if status[k] != STATUS_IN_IMAGE or occluded[k] or not math.isnan(temperature_k[k]):
            continue
        temperature_k[k] = nonzero_weight_reading(
            top_left[k], top_right[k], bottom_left[k], bottom_right[k], weight_u[k], weight_v[k], 1.0
        )


@jit
def read_block(
    footprints: Any,
    projection: Any,
    count: int,
    image_k: Any,
    depth_px: Any,
    depth_test: Any,
    gathered: Any,
    temperature_k: Any,
    occluded: Any,
) -> None:
    """Depth test and bilinear reading of ``count`` footprints into ``temperature_k``, ``occluded``.

    ``projection`` = (u_px, v_px, z_cam_m, status) of the block's points (:func:`project_block`);
    ``image_k`` (H, W) kelvin; ``depth_px`` (H, W) from :func:`.bilinear.depth_footprint_kernel`;
    ``gathered`` (5, >= count) scratch. The operations and their order are those of
    :func:`.occlusion.occluded_points` and :func:`.sampling.sample_bilinear`, so the results agree
    exactly. A pure gather (:func:`.bilinear.gather_block`), then a SIMD mix (:func:`mix_block`); the
    nearest footprint's depth read depends on the rounded pixel, not the footprint: one loop of its
    own, branch-free but for the rare NaN pixel.
    """
    use_depth, nearest_footprint, noise_m, relative_tolerance = depth_test
    image_flat = image_k.reshape(image_k.size)
    depth_flat = depth_px.reshape(depth_px.size)
    if not (use_depth and nearest_footprint):
        pixel_index = footprints[0]  # the depth test reads the reading's own top-left pixel
        gather_block(
            pixel_index, pixel_index, count, image_flat, image_k.shape[1], depth_flat, use_depth, gathered
        )
        if mix_block(gathered, footprints, projection, count, depth_test, temperature_k, occluded):
            nan_fix_block(gathered, footprints, projection[3], count, occluded, temperature_k)
        return
    pixel_index, weight_u, weight_v = footprints
    u_px, v_px, z_cam_m, status = projection
    height, width = image_k.shape[0], image_k.shape[1]
    row = np.uint64(width)  # unsigned indices: no negative-index wraparound per read
    one = np.uint64(1)
    for k in range(count):
        inside = status[k] == STATUS_IN_IMAGE
        i = pixel_index[k]
        fu = weight_u[k]
        fv = weight_v[k]
        pixels = (image_flat[i], image_flat[i + one], image_flat[i + row], image_flat[i + row + one])
        value = bilinear_mix(pixels[0], pixels[1], pixels[2], pixels[3], fu, fv, 1.0)
        u = u_px[k] if inside else 0.0
        v = v_px[k] if inside else 0.0
        w = depth_flat[min(max(round(v), 0), height - 1) * width + min(max(round(u), 0), width - 1)]
        hidden = inside & hidden_by_depth(w, z_cam_m[k], noise_m, relative_tolerance)
        occluded[k] = hidden
        temperature_k[k] = shown_reading(value, inside and not hidden, pixels, fu, fv)


@jit
def project_range(
    model: int,
    camera: Any,
    points_flat: Any,
    uv_flat: Any,
    status: Any,
    start: int,
    stop: int,
    buffers: tuple[Any, Any],
) -> tuple[Any, Any, Any, Any]:
    """:func:`project_block` of points ``start:stop`` into their rows of ``uv_flat`` and ``status``.

    ``points_flat`` and ``uv_flat``: all the points' (n, 3) and pixels' (n, 2) rows flattened;
    ``buffers`` = (z_cam_m, footprints) of the block. Returns the block's ``projection`` (u_px, v_px,
    z_cam_m, status), views of those rows and buffers.
    """
    z_cam_m, footprints = buffers
    block_uv, block_status = uv_flat[2 * start : 2 * stop], status[start:stop]
    block_points = points_flat[3 * start : 3 * stop]
    project_block(model, camera, block_points, stop - start, block_uv, block_status, z_cam_m, footprints)
    return block_uv[0::2], block_uv[1::2], z_cam_m, block_status


@jit
def project_kernel(model: int, camera: Any, points: Any, uv_px: Any, z_cam_m: Any, status: Any) -> None:
    """Project (n, 3) LiDAR points: ``uv_px`` (n, 2, NaN unless projected), ``z_cam_m`` (n,), ``status`` (n,).

    ``model``: :data:`.lens.MODEL_PINHOLE` or :data:`.lens.MODEL_FISHEYE`; ``camera``:
    :func:`.lens.camera_vector`; ``points`` and ``uv_px`` C-contiguous.
    """
    n = points.shape[0]
    points_flat, uv_flat = points.reshape(points.size), uv_px.reshape(uv_px.size)
    footprints = footprint_buffers(BLOCK)
    for start in range(0, n, BLOCK):
        stop = min(start + BLOCK, n)
        buffers = (z_cam_m[start:stop], footprints)
        project_range(model, camera, points_flat, uv_flat, status, start, stop, buffers)


@jit
def lookup_kernel(
    uv_px: Any,
    z_cam_m: Any,
    status: Any,
    image_k: Any,
    depth_px: Any,
    depth_test: Any,
    temperature_k: Any,
    occluded: Any,
) -> None:
    """Depth test and bilinear lookup of the points with ``status == STATUS_IN_IMAGE``.

    As :func:`.occlusion.occluded_points` (with ``tolerance = noise_m + relative_tolerance · z``) and
    :func:`.sampling.sample_bilinear`; ``depth_px`` is :func:`.bilinear.depth_footprint_kernel` of the
    z-buffer; ``depth_test`` = (use_depth, nearest_footprint, noise_m, relative_tolerance). Writes
    ``temperature_k`` (NaN unless read) and ``occluded``.
    """
    n = uv_px.shape[0]
    width, height = image_k.shape[1], image_k.shape[0]
    u_block, v_block = np.empty(BLOCK), np.empty(BLOCK)
    footprints = footprint_buffers(BLOCK)
    gathered = np.empty((5, BLOCK + 8))  # rows 8 doubles longer than a page multiple apart: no 4 KiB aliasing
    for start in range(0, n, BLOCK):
        count = min(BLOCK, n - start)
        stop = start + count
        for k in range(count):
            u_block[k] = uv_px[start + k, 0]
            v_block[k] = uv_px[start + k, 1]
        block_status = status[start:stop]
        footprint_block(u_block, v_block, block_status, count, width, height, footprints)
        projection = (u_block, v_block, z_cam_m[start:stop], block_status)
        read_block(
            footprints, projection, count, image_k, depth_px, depth_test, gathered, temperature_k[start:stop],
            occluded[start:stop],
        )  # fmt: skip


@jit
def map_points_kernel(
    model: int,
    camera: Any,
    points: Any,
    image_k: Any,
    depth_px: Any,
    depth_test: Any,
    out: tuple[Any, Any, Any, Any],
) -> None:
    """:func:`project_kernel` and :func:`lookup_kernel` block by block in one pass (no depth output).

    Per block of :data:`BLOCK` points, all in L1 cache: project, write the pixels and status, take the
    footprints (one SIMD loop), gather the pixels (scalar loads), mix and depth-test (SIMD). ``points``
    (float64 or float32) C-contiguous; ``image_k`` of the camera's size (ValueError otherwise);
    ``depth_test`` as :func:`lookup_kernel`. Writes ``out`` = (uv_px (n, 2) C-contiguous, status,
    temperature_k, occluded), as :func:`project_kernel` and :func:`lookup_kernel`.
    """
    uv_px, status, temperature_k, occluded = out
    n = points.shape[0]
    check_image_size(camera, image_k.shape[1], image_k.shape[0])
    points_flat, uv_flat = points.reshape(points.size), uv_px.reshape(uv_px.size)
    gathered = np.empty((5, BLOCK + 8))
    buffers = (np.empty(BLOCK), footprint_buffers(BLOCK))  # the block's depths and footprints
    for start in range(0, n, BLOCK):
        stop = min(start + BLOCK, n)
        projection = project_range(model, camera, points_flat, uv_flat, status, start, stop, buffers)
        read_block(
            buffers[1], projection, stop - start, image_k, depth_px, depth_test, gathered,
            temperature_k[start:stop], occluded[start:stop],
        )  # fmt: skip
