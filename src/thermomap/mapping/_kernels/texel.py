"""The texel-table variant of the per-point pass: one 64-byte record per reading.

Per frame, :func:`texel_table_kernel` writes for every pixel the four kelvin values a bilinear
reading with that top-left pixel interpolates and its depth-test values, :data:`TEXEL_SLOTS` float64
values in one cache line; :func:`map_points_texel_kernel` then reads one record per point instead of
four image pixels and a depth value. The same operations in the same order on the same values as
:func:`.per_point.map_points_kernel`, so the results are identical; it is an opt-in variant
(``backends.map_points(texels=...)``), see ``docs/mapping-performance.md``.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from thermomap.mapping._kernels.bilinear import (
    bilinear_mix,
    footprint_buffers,
    hidden_by_depth,
    shown_reading,
)
from thermomap.mapping._kernels.jit import jit
from thermomap.mapping._kernels.lens import check_image_size
from thermomap.mapping._kernels.per_point import BLOCK, STATUS_IN_IMAGE, project_range

__all__ = ["TEXEL_SLOTS", "map_points_texel_kernel", "texel_lookup_block", "texel_table_kernel"]

TEXEL_SLOTS = 8  # one 64-byte cache line per pixel: four temperatures, then the depth-test values


@jit
def texel_table_kernel(
    image_k: Any, inv_depth: Any, use_depth: bool, nearest_footprint: bool, out: Any
) -> None:
    """The per-frame texel table: everything one point's reading needs, in one 64-byte record.

    ``out`` (H · W, 8) float64, row ``r · W + c`` for the reading whose top-left pixel is (r, c) (the last
    row and column are never read and stay unset): the four kelvin values ``image_k[r, c]``,
    ``image_k[r, c + 1]``, ``image_k[r + 1, c]``, ``image_k[r + 1, c + 1]``, then the depth-test values:
    for the bilinear footprint the largest of the four z-buffer pixels (as
    :func:`.bilinear.depth_footprint_kernel`), for the nearest footprint the four z-buffer pixels in the
    same order; zeros without a depth test.
    """
    height, width = image_k.shape[0], image_k.shape[1]
    for r in range(height - 1):
        for c in range(width - 1):
            record = out[r * width + c]
            record[0] = image_k[r, c]
            record[1] = image_k[r, c + 1]
            record[2] = image_k[r + 1, c]
            record[3] = image_k[r + 1, c + 1]
            record[4] = record[5] = record[6] = record[7] = 0.0
            if use_depth and nearest_footprint:
                record[4] = inv_depth[r, c]
                record[5] = inv_depth[r, c + 1]
                record[6] = inv_depth[r + 1, c]
                record[7] = inv_depth[r + 1, c + 1]
            elif use_depth:
                record[4] = max(
                    max(inv_depth[r, c], inv_depth[r, c + 1]),
                    max(inv_depth[r + 1, c], inv_depth[r + 1, c + 1]),
                )


@jit
def texel_lookup_block(
    footprints: Any,
    projection: Any,
    count: int,
    texels: Any,
    image_size: tuple[int, int],
    depth_test: Any,
    temperature_k: Any,
    occluded: Any,
) -> None:
    """:func:`.per_point.read_block` reading one texel record (:func:`texel_table_kernel`) per point.

    ``image_size`` = (width, height) in pixels; the other arguments as :func:`.per_point.read_block`.
    The same operations in the same order on the same values, so the results are identical.
    """
    pixel_index, weight_u, weight_v = footprints
    u_px, v_px, z_cam_m, status = projection
    use_depth, nearest_footprint, noise_m, relative_tolerance = depth_test
    width, height = image_size
    slots = np.uint64(TEXEL_SLOTS)
    flat = texels.reshape(texels.size)
    for k in range(count):
        inside = status[k] == STATUS_IN_IMAGE
        base = pixel_index[k] * slots
        t00 = flat[base]
        t01 = flat[base + np.uint64(1)]
        t10 = flat[base + np.uint64(2)]
        t11 = flat[base + np.uint64(3)]
        fu = weight_u[k]
        fv = weight_v[k]
        value = bilinear_mix(t00, t01, t10, t11, fu, fv, 1.0)
        hidden = False
        if use_depth:
            if nearest_footprint:  # which of the four pixels round(u), round(v) is (0 or 1 step each way)
                u = u_px[k] if inside else 0.0
                v = v_px[k] if inside else 0.0
                u0 = min(max(math.floor(u), 0.0), width - 2.0)
                v0 = min(max(math.floor(v), 0.0), height - 2.0)
                du = min(max(round(u), 0), width - 1) - u0
                dv = min(max(round(v), 0), height - 1) - v0
                w = flat[base + np.uint64(4 + 2 * dv + du)]
            else:
                w = flat[base + np.uint64(4)]
            hidden = inside & hidden_by_depth(w, z_cam_m[k], noise_m, relative_tolerance)
        occluded[k] = hidden
        temperature_k[k] = shown_reading(value, inside and not hidden, (t00, t01, t10, t11), fu, fv)


@jit
def map_points_texel_kernel(
    model: int,
    camera: Any,
    points: Any,
    texels: Any,
    image_size: tuple[int, int],
    depth_test: Any,
    out: tuple[Any, Any, Any, Any],
) -> None:
    """:func:`.per_point.map_points_kernel` reading one texel record per point (:func:`texel_table_kernel`).

    ``image_size`` = (width, height) in pixels; ``out`` as :func:`.per_point.map_points_kernel`. The same
    results; ValueError unless ``texels`` has one record per pixel of the camera's image.
    """
    uv_px, status, temperature_k, occluded = out
    n = points.shape[0]
    width_px, height_px = image_size
    check_image_size(camera, width_px, height_px)
    if texels.shape[0] != width_px * height_px or texels.shape[1] != TEXEL_SLOTS:
        raise ValueError("the texel table must have one record per pixel")
    points_flat, uv_flat = points.reshape(points.size), uv_px.reshape(uv_px.size)
    buffers = (np.empty(BLOCK), footprint_buffers(BLOCK))  # the block's depths and footprints
    for start in range(0, n, BLOCK):
        stop = min(start + BLOCK, n)
        projection = project_range(model, camera, points_flat, uv_flat, status, start, stop, buffers)
        texel_lookup_block(
            buffers[1], projection, stop - start, texels, image_size, depth_test, temperature_k[start:stop],
            occluded[start:stop],
        )  # fmt: skip
