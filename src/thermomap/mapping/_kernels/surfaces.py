"""The compiled loops that build the depth test's surfaces: ring-mesh normals and edges, silhouette arcs,
and the z-buffer rasteriser.

Each is the NumPy code's computation as a loop, in the same order of operations (:mod:`..mesh`,
:mod:`..occlusion`, :mod:`..raster`), so the two paths agree to rounding (the silhouette arcs exactly:
they read the image through the per-point pass of :mod:`.per_point`).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from thermomap.mapping._kernels.bilinear import footprint_buffers
from thermomap.mapping._kernels.jit import jit
from thermomap.mapping._kernels.lens import check_image_size
from thermomap.mapping._kernels.per_point import project_block, read_block

__all__ = [
    "joined_kernel",
    "patch_normals_kernel",
    "rasterize_kernel",
    "silhouette_fractions_kernel",
    "smallest_eigenvector",
]

_EDGE_EPS = 1e-9  # as raster._EDGE_EPS


@jit
def rasterize_kernel(uv_px: Any, inv_depth: Any, triangles: Any, zbuffer: Any) -> None:
    """Inverse-depth z-buffer of triangles, merged into ``zbuffer`` (as :func:`.raster.rasterize_triangles`).

    ``uv_px`` (N, 2) vertex pixels, ``inv_depth`` (N,) their inverse depths, ``triangles`` (T, 3) vertex
    indices, ``zbuffer`` (H, W), where each pixel keeps the largest value. Per triangle, each edge's
    reciprocal height is taken once; per row, the span between the edges' crossings (the NumPy
    rasteriser's ``(y − v_i) / (v_j − v_i)``, here as a product, equal to rounding).
    """
    height, width = zbuffer.shape[0], zbuffer.shape[1]
    edge_u = np.empty(3)  # edges (0, 1), (1, 2), (2, 0): start u, start v, u extent, 1 / v extent (0: flat)
    edge_v = np.empty(3)
    edge_du = np.empty(3)
    edge_inv_dv = np.empty(3)
    for k in range(triangles.shape[0]):
        i0, i1, i2 = triangles[k, 0], triangles[k, 1], triangles[k, 2]
        u_0, u_1, u_2 = uv_px[i0, 0], uv_px[i1, 0], uv_px[i2, 0]
        v_0, v_1, v_2 = uv_px[i0, 1], uv_px[i1, 1], uv_px[i2, 1]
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
        edge_u[0], edge_u[1], edge_u[2] = u_0, u_1, u_2
        edge_v[0], edge_v[1], edge_v[2] = v_0, v_1, v_2
        edge_du[0], edge_du[1], edge_du[2] = u_1 - u_0, u_2 - u_1, u_0 - u_2
        for e in range(3):
            dv = (v_1 - v_0) if e == 0 else ((v_2 - v_1) if e == 1 else (v_0 - v_2))
            edge_inv_dv[e] = 1.0 / dv if dv != 0.0 else 0.0
        for row in range(row_lo, row_hi + 1):
            y = float(row)
            x_min = math.inf
            x_max = -math.inf
            for e in range(3):
                ui, vi = edge_u[e], edge_v[e]
                vj = edge_v[(e + 1) % 3]
                if y < min(vi, vj) - _EDGE_EPS or y > max(vi, vj) + _EDGE_EPS:
                    continue
                if edge_inv_dv[e] == 0.0:
                    x_min = min(x_min, min(ui, ui + edge_du[e]))
                    x_max = max(x_max, max(ui, ui + edge_du[e]))
                else:
                    f = min(max((y - vi) * edge_inv_dv[e], 0.0), 1.0)
                    x = ui + f * edge_du[e]
                    x_min = min(x_min, x)
                    x_max = max(x_max, x)
            if not x_min <= x_max:
                continue
            c_lo = math.ceil(max(x_min - _EDGE_EPS, 0.0))
            c_hi = math.floor(min(x_max + _EDGE_EPS, width - 1.0))
            base = plane_b * y + plane_c
            line = zbuffer[row]
            for col in range(c_lo, c_hi + 1):
                value = plane_a * col + base
                if value > line[col]:
                    line[col] = value


@jit
def smallest_eigenvector(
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


@jit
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
        _, ev1, ev2, nx, ny, nz = smallest_eigenvector(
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


@jit
def joined_kernel(
    azimuth: Any,
    range_m: Any,
    unit: Any,
    first: Any,
    second: Any,
    max_gap_rad: float,
    theta_max_rad: float,
    noise_slack_m: float,
    out: Any,
) -> None:
    """Whether range-image points ``first[k]``, ``second[k]`` lie on one surface (:meth:`.mesh.RangeImage.joined`).

    The formulas of ``mesh._continuous``, one pair at a time: within ``max_gap_rad`` in azimuth, and
    ranges in a ratio a surface seen at up to ``theta_max_rad`` explains, plus the noise slack.
    """
    # cos(θ − α) / cos θ = cos α + tan θ · sin α with α = 2 asin(c / 2) for the chord c between the unit
    # rays: cos α = 1 − c² / 2, sin α = c √(1 − c² / 4); and α < θ ⇔ c < 2 sin(θ / 2). No
    # transcendental call per pair; equal to the NumPy form to rounding.
    tan_max = math.tan(theta_max_rad)
    chord_max = 2.0 * math.sin(theta_max_rad / 2.0)
    for k in range(first.shape[0]):
        a, b = first[k], second[k]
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


@jit
def silhouette_fractions_kernel(
    model: int,
    camera: Any,
    near_points: Any,
    far_unit: Any,
    arc_fractions: Any,
    image_k: Any,
    edge_contrast_k: float,
    out: Any,
) -> None:
    """How far each silhouette's surface reaches towards its far ray (:func:`.occlusion.silhouette_fractions`).

    ``near_points`` (S, 3) the near samples (LiDAR frame), ``far_unit`` (S, 3) the far rays,
    ``arc_fractions`` (K,) where along the arc to sample, ``image_k`` (H, W) kelvin. Per silhouette: the
    K arc points at the near sample's range, projected, read bilinearly; the fraction is the first
    sample departing from the start by more than half the largest departure, when that reaches
    ``edge_contrast_k``; 1 when the arc shows no edge; 1/2 when the start is not in the image. Writes
    ``out`` (S,).
    """
    n_samples = arc_fractions.shape[0]
    check_image_size(camera, image_k.shape[1], image_k.shape[0])
    arc = np.empty(3 * n_samples)  # the arc points' x, y, z one after the other
    arc_uv = np.empty(2 * n_samples)
    z_arc = np.empty(n_samples)
    footprints = footprint_buffers(n_samples)
    status = np.empty(n_samples, dtype=np.int8)
    values = np.empty(n_samples)
    hidden = np.empty(n_samples, dtype=np.bool_)
    gathered = np.empty((5, n_samples))
    no_depth_test = (False, False, 0.0, 0.0)
    for s in range(near_points.shape[0]):
        ax, ay, az = near_points[s, 0], near_points[s, 1], near_points[s, 2]
        r_a = math.sqrt(ax * ax + ay * ay + az * az)
        ux, uy, uz = ax / r_a, ay / r_a, az / r_a
        far_x, far_y, far_z = far_unit[s, 0], far_unit[s, 1], far_unit[s, 2]
        for k in range(n_samples):
            f = arc_fractions[k]
            dx = (1.0 - f) * ux + f * far_x
            dy = (1.0 - f) * uy + f * far_y
            dz = (1.0 - f) * uz + f * far_z
            scale = r_a / math.sqrt(dx * dx + dy * dy + dz * dz)
            arc[3 * k], arc[3 * k + 1], arc[3 * k + 2] = dx * scale, dy * scale, dz * scale
        project_block(model, camera, arc, n_samples, arc_uv, status, z_arc, footprints)
        projection = (arc_uv[0::2], arc_uv[1::2], z_arc, status)
        read_block(
            footprints, projection, n_samples, image_k, image_k, no_depth_test, gathered, values, hidden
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
        located = arc_fractions[0]
        for k in range(n_samples):
            if abs(values[k] - start) > 0.5 * largest:
                located = arc_fractions[k]
                break
        out[s] = located
