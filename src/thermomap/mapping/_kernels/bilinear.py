"""The bilinear reading and the depth test, as the per-point passes share them.

A reading at pixel ``(u, v)`` interpolates the four pixel centres around it (as
:func:`thermomap.mapping.sampling.sample_bilinear`): its *footprint* is the top-left pixel's flat index
and the two weights (:func:`footprint`). A NaN pixel of zero weight does not spoil it
(:func:`nonzero_weight_reading`). The depth test (as :func:`thermomap.mapping.occlusion.occluded_points`)
hides a point of depth ``z`` behind a z-buffer value ``w`` when ``w · (z − (noise_m +
relative_tolerance · z)) > 1`` (:func:`hidden_by_depth`); per frame, :func:`depth_footprint_kernel`
reduces the z-buffer to the one value each footprint's test reads.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from thermomap.mapping._kernels.jit import jit, jit_inline

__all__ = [
    "bilinear_mix",
    "depth_footprint_kernel",
    "footprint",
    "footprint_buffers",
    "gather_block",
    "hidden_by_depth",
    "nonzero_weight_reading",
    "shown_reading",
]


@jit_inline
def footprint(u: float, v: float, inside: bool, width_px: int, height_px: int) -> tuple[Any, float, float]:
    """Top-left pixel index and bilinear weights of pixel (u, v) (as :func:`.sampling.sample_bilinear`).

    Points not inside the image (``inside`` false) read pixel (0, 0) and are masked by the lookup. Only
    rounding-exact operations (floor, clamps, one subtraction), so ``fastmath`` changes nothing here.
    """
    u = u if inside else 0.0
    v = v if inside else 0.0
    u0 = min(max(math.floor(u), 0.0), width_px - 2.0)
    v0 = min(max(math.floor(v), 0.0), height_px - 2.0)
    return np.uint64(v0 * width_px + u0), min(max(u - u0, 0.0), 1.0), min(max(v - v0, 0.0), 1.0)


@jit_inline
def bilinear_mix(
    top_left: Any, top_right: Any, bottom_left: Any, bottom_right: Any, weight_u: Any, weight_v: Any, one: Any
) -> Any:
    """Bilinear reading of four pixels: along u on the top and the bottom row, then along v.

    ``one`` carries the arithmetic's dtype (float64 or float32).
    """
    top = top_left * (one - weight_u) + top_right * weight_u
    bottom = bottom_left * (one - weight_u) + bottom_right * weight_u
    return top * (one - weight_v) + bottom * weight_v


@jit_inline
def shown_reading(value: float, shown: bool, pixels: Any, weight_u: float, weight_v: float) -> float:
    """The temperature a float64 reading ``value`` gives: NaN unless ``shown``; a NaN ``value`` read
    again from the ``pixels`` (top left, top right, bottom left, bottom right) of non-zero weight."""
    if shown and math.isnan(value):  # a NaN pixel of zero weight must not spoil it
        value = nonzero_weight_reading(pixels[0], pixels[1], pixels[2], pixels[3], weight_u, weight_v, 1.0)
    return value if shown else math.nan


@jit_inline
def nonzero_weight_reading(
    top_left: Any, top_right: Any, bottom_left: Any, bottom_right: Any, weight_u: Any, weight_v: Any, one: Any
) -> Any:
    """Bilinear reading of four pixels from those of non-zero weight only.

    A NaN pixel of zero weight must not spoil the reading. ``one`` carries the arithmetic's dtype
    (float64 for the default path, float32 for the lean one: nothing widens).
    """
    zero = one - one
    value = zero
    if (one - weight_u) * (one - weight_v) > zero:
        value += top_left * ((one - weight_u) * (one - weight_v))
    if weight_u * (one - weight_v) > zero:
        value += top_right * (weight_u * (one - weight_v))
    if (one - weight_u) * weight_v > zero:
        value += bottom_left * ((one - weight_u) * weight_v)
    if weight_u * weight_v > zero:
        value += bottom_right * (weight_u * weight_v)
    return value


@jit_inline
def hidden_by_depth(inv_depth: float, z_cam: float, noise_m: float, relative_tolerance: float) -> bool:
    """The depth test: the surface of ``inv_depth`` lies nearer than ``z_cam`` by more than the tolerance."""
    return inv_depth * (z_cam - (noise_m + relative_tolerance * z_cam)) > 1.0


@jit
def gather_block(
    pixel_index: Any,
    depth_index: Any,
    count: int,
    image_flat: Any,
    width_px: int,
    depth_flat: Any,
    use_depth: bool,
    gathered: Any,
) -> None:
    """The four pixels of each reading, and its depth-test value, into the rows of ``gathered`` (5, >= count).

    ``pixel_index``: the readings' top-left pixels, ``depth_index``: their depth-test pixels (flat
    indices into ``image_flat`` and ``depth_flat``). Nothing but loads and stores, so that the
    out-of-order core overlaps the scattered reads; the arithmetic follows in a SIMD loop.
    """
    row = np.uint64(width_px)  # unsigned indices: no negative-index wraparound per read
    one = np.uint64(1)
    top_left, top_right, bottom_left, bottom_right = gathered[0], gathered[1], gathered[2], gathered[3]
    depth_value = gathered[4]
    for k in range(count):
        i = np.uint64(pixel_index[k])
        top_left[k] = image_flat[i]
        top_right[k] = image_flat[i + one]
        bottom_left[k] = image_flat[i + row]
        bottom_right[k] = image_flat[i + row + one]
    if use_depth:
        for k in range(count):
            depth_value[k] = depth_flat[np.uint64(depth_index[k])]


@jit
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


@jit
def footprint_buffers(size: int) -> tuple[Any, Any, Any]:
    """Empty footprint buffers for ``size`` points: (pixel index (uint64), weight u, weight v)."""
    return np.empty(size, dtype=np.uint64), np.empty(size), np.empty(size)
