"""Compiled loops for the per-point path (projection, depth test, bilinear lookup) and the rasteriser.

These are the same computations as the NumPy path, written as scalar loops that numba compiles
(``numba.njit``) when it is installed; without numba they stay plain Python functions, far too slow
for real clouds but still runnable, which is how the tests check them against the NumPy path on small
inputs. :data:`HAVE_NUMBA` says which is the case. Every expression follows the NumPy code's order of
operations (``thermomap.camera.pinhole``, ``thermomap.camera.fisheye``, :mod:`.sampling`,
:mod:`.occlusion`, :mod:`.raster`), so the two paths agree to rounding.

Point status codes written by the projection kernels: see the ``STATUS_*`` constants.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any, TypeVar

__all__ = [
    "HAVE_NUMBA",
    "STATUS_BEHIND",
    "STATUS_INVALID",
    "STATUS_IN_IMAGE",
    "STATUS_OUTSIDE_FOV",
    "STATUS_OUTSIDE_IMAGE",
    "lookup_kernel",
    "project_fisheye_kernel",
    "project_pinhole_kernel",
    "rasterize_kernel",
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


def _jit(fn: F) -> F:
    if numba is None:
        return fn
    return numba.njit(cache=True, nogil=True)(fn)  # type: ignore[return-value]


@_jit
def project_pinhole_kernel(
    points: Any,
    R: Any,
    t: Any,
    intr: Any,
    dist: Any,
    r_max2: float,
    width: int,
    height: int,
    uv: Any,
    z_cam: Any,
    status: Any,
) -> None:
    """Pinhole + radial-tangential projection of (n, 3) LiDAR points (``PinholeCamera._project_chunk``).

    ``intr`` = (fx, fy, skew, cx, cy), ``dist`` = (k1, k2, p1, p2, k3); ``r_max2`` the squared valid
    normalised radius. Writes ``uv`` (n, 2, NaN unless projected), ``z_cam`` (n,) and ``status`` (n,).
    """
    fx, fy, skew, cx, cy = intr[0], intr[1], intr[2], intr[3], intr[4]
    k1, k2, p1, p2, k3 = dist[0], dist[1], dist[2], dist[3], dist[4]
    for i in range(points.shape[0]):
        px, py, pz = points[i, 0], points[i, 1], points[i, 2]
        X = px * R[0, 0] + py * R[0, 1] + pz * R[0, 2] + t[0]
        Y = px * R[1, 0] + py * R[1, 1] + pz * R[1, 2] + t[1]
        Z = px * R[2, 0] + py * R[2, 1] + pz * R[2, 2] + t[2]
        uv[i, 0] = math.nan
        uv[i, 1] = math.nan
        if not (math.isfinite(px) and math.isfinite(py) and math.isfinite(pz)):
            z_cam[i] = math.nan
            status[i] = STATUS_INVALID
            continue
        z_cam[i] = Z
        if not Z > 0.0:
            status[i] = STATUS_BEHIND
            continue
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
        if not (x * x + y * y < r_max2 and j00 * j11 - j01 * j01 > 0.0):
            status[i] = STATUS_OUTSIDE_FOV
            continue
        u = fx * xd + skew * yd + cx
        v = fy * yd + cy
        uv[i, 0] = u
        uv[i, 1] = v
        inside = u >= -0.5 and u < width - 0.5 and v >= -0.5 and v < height - 0.5
        status[i] = STATUS_IN_IMAGE if inside else STATUS_OUTSIDE_IMAGE


@_jit
def project_fisheye_kernel(
    points: Any,
    R: Any,
    t: Any,
    intr: Any,
    dist: Any,
    theta_max: float,
    width: int,
    height: int,
    uv: Any,
    z_cam: Any,
    status: Any,
) -> None:
    """OpenCV fisheye projection of (n, 3) LiDAR points (``FisheyeCamera._project_chunk``).

    ``intr`` = (fx, fy, skew, cx, cy), ``dist`` = (k1, k2, k3, k4); outputs as the pinhole kernel.
    """
    fx, fy, skew, cx, cy = intr[0], intr[1], intr[2], intr[3], intr[4]
    k1, k2, k3, k4 = dist[0], dist[1], dist[2], dist[3]
    for i in range(points.shape[0]):
        px, py, pz = points[i, 0], points[i, 1], points[i, 2]
        X = px * R[0, 0] + py * R[0, 1] + pz * R[0, 2] + t[0]
        Y = px * R[1, 0] + py * R[1, 1] + pz * R[1, 2] + t[1]
        Z = px * R[2, 0] + py * R[2, 1] + pz * R[2, 2] + t[2]
        uv[i, 0] = math.nan
        uv[i, 1] = math.nan
        if not (math.isfinite(px) and math.isfinite(py) and math.isfinite(pz)):
            z_cam[i] = math.nan
            status[i] = STATUS_INVALID
            continue
        z_cam[i] = Z
        if not Z > 0.0:
            status[i] = STATUS_BEHIND
            continue
        rho = math.hypot(X, Y)
        theta = math.atan2(rho, Z)
        if not theta < theta_max:
            status[i] = STATUS_OUTSIDE_FOV
            continue
        s = theta * theta
        acc = (((k4 * s + k3) * s + k2) * s + k1) * s  # odd_poly's Horner loop, unrolled
        theta_d = theta * (1.0 + acc)
        g = theta_d / rho if rho > 0.0 else 1.0 / Z
        xd = g * X
        yd = g * Y
        u = fx * xd + skew * yd + cx
        v = fy * yd + cy
        uv[i, 0] = u
        uv[i, 1] = v
        inside = u >= -0.5 and u < width - 0.5 and v >= -0.5 and v < height - 0.5
        status[i] = STATUS_IN_IMAGE if inside else STATUS_OUTSIDE_IMAGE


@_jit
def lookup_kernel(
    uv: Any,
    z_cam: Any,
    status: Any,
    image: Any,
    inv_depth: Any,
    use_depth: bool,
    bilinear_footprint: bool,
    noise_m: float,
    relative_tolerance: float,
    temperature: Any,
    occluded: Any,
) -> None:
    """Depth test and bilinear lookup of the points with ``status == STATUS_IN_IMAGE``.

    As :func:`.occlusion.occluded_points` (with ``tolerance = noise_m + relative_tolerance · z``) and
    :func:`.sampling.sample_bilinear`. Writes ``temperature`` (NaN unless read) and ``occluded``.
    """
    height, width = image.shape[0], image.shape[1]
    for i in range(uv.shape[0]):
        temperature[i] = math.nan
        occluded[i] = False
        if status[i] != STATUS_IN_IMAGE:
            continue
        u, v = uv[i, 0], uv[i, 1]
        u0 = min(max(math.floor(u), 0.0), width - 2.0)
        v0 = min(max(math.floor(v), 0.0), height - 2.0)
        c0 = int(u0)
        r0 = int(v0)
        if use_depth:
            if bilinear_footprint:
                w = max(
                    max(inv_depth[r0, c0], inv_depth[r0, c0 + 1]),
                    max(inv_depth[r0 + 1, c0], inv_depth[r0 + 1, c0 + 1]),
                )
            else:
                col = min(max(round(u), 0), width - 1)
                row = min(max(round(v), 0), height - 1)
                w = inv_depth[row, col]
            z = z_cam[i]
            if w * (z - (noise_m + relative_tolerance * z)) > 1.0:
                occluded[i] = True
                continue
        fu = min(max(u - u0, 0.0), 1.0)
        fv = min(max(v - v0, 0.0), 1.0)
        a, b = image[r0, c0], image[r0, c0 + 1]
        c, d = image[r0 + 1, c0], image[r0 + 1, c0 + 1]
        top = a * (1.0 - fu) + b * fu
        bottom = c * (1.0 - fu) + d * fu
        value = top * (1.0 - fv) + bottom * fv
        if math.isnan(value):  # leave out NaN pixels of zero weight, as sampling._careful
            value = 0.0
            if (1.0 - fu) * (1.0 - fv) > 0.0:
                value += a * ((1.0 - fu) * (1.0 - fv))
            if fu * (1.0 - fv) > 0.0:
                value += b * (fu * (1.0 - fv))
            if (1.0 - fu) * fv > 0.0:
                value += c * ((1.0 - fu) * fv)
            if fu * fv > 0.0:
                value += d * (fu * fv)
        temperature[i] = value


@_jit
def rasterize_kernel(uv: Any, inv_depth: Any, triangles: Any, buf: Any) -> None:
    """Inverse-depth z-buffer of triangles, merged into ``buf`` (as :func:`.raster.rasterize_triangles`)."""
    height, width = buf.shape[0], buf.shape[1]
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
        dw1, dw2 = w_1 - w_0, w_2 - w_0
        plane_a = (dw1 * dv2 - dw2 * dv1) / area
        plane_b = (dw2 * du1 - dw1 * du2) / area
        plane_c = w_0 - plane_a * u_0 - plane_b * v_0
        row_lo = max(math.ceil(min(v_0, v_1, v_2) - _EDGE_EPS), 0)
        row_hi = min(math.floor(max(v_0, v_1, v_2) + _EDGE_EPS), height - 1)
        for row in range(row_lo, row_hi + 1):
            y = float(row)
            x_min = math.inf
            x_max = -math.inf
            for e in range(3):
                if e == 0:
                    ui, uj, vi, vj = u_0, u_1, v_0, v_1
                elif e == 1:
                    ui, uj, vi, vj = u_1, u_2, v_1, v_2
                else:
                    ui, uj, vi, vj = u_2, u_0, v_2, v_0
                if y < min(vi, vj) - _EDGE_EPS or y > max(vi, vj) + _EDGE_EPS:
                    continue
                if vj == vi:
                    x_min = min(x_min, min(ui, uj))
                    x_max = max(x_max, max(ui, uj))
                else:
                    f = min(max((y - vi) / (vj - vi), 0.0), 1.0)
                    x = ui + f * (uj - ui)
                    x_min = min(x_min, x)
                    x_max = max(x_max, x)
            if not x_min <= x_max:
                continue
            c_lo = math.ceil(max(x_min - _EDGE_EPS, 0.0))
            c_hi = math.floor(min(x_max + _EDGE_EPS, width - 1.0))
            for col in range(c_lo, c_hi + 1):
                value = plane_a * col + plane_b * y + plane_c
                if value > buf[row, col]:
                    buf[row, col] = value
