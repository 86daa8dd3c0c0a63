"""Exact, vectorised ray intersection kernels and packet culling.

Every kernel works in the primitive's *local* frame on coordinate-major arrays: ``o`` and ``d`` have
shape (3, M) (``o`` may be (3, 1) when all rays share an origin). Directions need not be unit
vectors; the returned ray parameter ``t`` is in units of ``|d|`` (metres for unit directions). A
kernel returns only ``t`` (inf where the ray misses or the hit lies at ``t <= t_min``); a second
pass computes the face, surface coordinates and normal from the local hit points of the winning
rays only (:func:`surface_planar`, :func:`surface_box`, :func:`surface_cylinder`).

Local frames:

- rectangle: ``x ∈ [0, width]``, ``y ∈ [0, height]``, ``z = 0``; normal ``+z``; coords ``(x, y)``;
- disc: centre at the origin in ``z = 0``; normal ``+z``; coords ``(x, y)``;
- box: ``[0, sx] × [0, sy] × [0, sz]``; face ``2i`` lies at ``x_i = 0`` and ``2i + 1`` at
  ``x_i = size_i``; coords ``(x_{i+1}, x_{i+2})`` (cyclic); outward normals;
- cylinder: axis ``z ∈ [0, height]``, radius ``r``; face 0 the lateral surface with coords
  ``(r·φ, z)`` (arc length from ``+x`` towards ``+y``, in [0, 2πr)), face 1 the cap at ``z = 0`` and
  face 2 the cap at ``z = height``, both with coords ``(x, y)``; outward normals.

Packet culling: rays handed over in coherent groups (an image tile, a LiDAR firing block) are
bounded by a cone (apex sphere, axis, half-angle). A primitive whose bounding spheres all lie
outside a packet's cone, or a plane that the whole packet starts on one side of and points away
from, cannot be hit by any of its rays, so the exact kernel runs only on candidate packets. The
tests are conservative, never an approximation.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
import numpy.typing as npt

__all__ = [
    "PacketBounds",
    "Sides",
    "box_spheres",
    "intersect_box",
    "intersect_cylinder",
    "intersect_disc",
    "intersect_rectangle",
    "packet_bounds",
    "packets_crossing_planes",
    "packets_near_spheres",
    "surface_box",
    "surface_cylinder",
    "surface_planar",
]

FloatArray = npt.NDArray[np.float64]
FaceArray = npt.NDArray[np.int8]
Sides = Literal["both", "+z", "-z"]


def _side_mask(dz: FloatArray, sides: Sides) -> npt.NDArray[np.bool_] | bool:
    if sides == "+z":
        return dz < 0  # seen only from the +z half-space
    if sides == "-z":
        return dz > 0
    return True


def intersect_rectangle(
    o: FloatArray, d: FloatArray, width: float, height: float, sides: Sides = "both", t_min: float = 0.0
) -> FloatArray:
    """Ray parameters (M,) of hits on the rectangle ``[0, width] × [0, height]`` of ``z = 0`` (inf: miss)."""
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        t = -o[2] / d[2]
        x = o[0] + t * d[0]
        y = o[1] + t * d[1]
    ok = (t > t_min) & (x >= 0.0) & (x <= width) & (y >= 0.0) & (y <= height) & _side_mask(d[2], sides)
    return np.where(ok, t, np.inf)


def intersect_disc(
    o: FloatArray, d: FloatArray, radius: float, sides: Sides = "both", t_min: float = 0.0
) -> FloatArray:
    """Ray parameters (M,) of hits on the disc of ``radius`` centred at the origin of ``z = 0``."""
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        t = -o[2] / d[2]
        x = o[0] + t * d[0]
        y = o[1] + t * d[1]
    ok = (t > t_min) & (x * x + y * y <= radius * radius) & _side_mask(d[2], sides)
    return np.where(ok, t, np.inf)


def intersect_box(o: FloatArray, d: FloatArray, size: FloatArray, t_min: float = 0.0) -> FloatArray:
    """Ray parameters (M,) of hits on the faces of the box ``[0, sx] × [0, sy] × [0, sz]`` (slab method).

    A ray that starts inside the box hits the face it leaves through, so a box also models a room.
    """
    t_near = np.full(d.shape[1], -np.inf)
    t_far = np.full(d.shape[1], np.inf)
    for i in range(3):  # the three slabs
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            inv = 1.0 / d[i]
            t0 = -o[i] * inv
            t1 = (size[i] - o[i]) * inv
        # NaN (a ray parallel to a slab, starting on its boundary) constrains nothing: fmax/fmin skip it.
        t_near = np.fmax(t_near, np.fmin(t0, t1))
        t_far = np.fmin(t_far, np.fmax(t0, t1))
    crosses = (t_near <= t_far) & (t_far > t_min)
    return np.where(crosses, np.where(t_near > t_min, t_near, t_far), np.inf)


def intersect_cylinder(
    o: FloatArray, d: FloatArray, radius: float, height: float, caps: bool = True, t_min: float = 0.0
) -> FloatArray:
    """Ray parameters (M,) of hits on a cylinder about ``z``, ``z ∈ [0, height]``, with optional caps."""
    ox, oy, oz = o[0], o[1], o[2]
    dx, dy, dz = d[0], d[1], d[2]
    a = dx * dx + dy * dy
    half_b = ox * dx + oy * dy
    c = ox * ox + oy * oy - radius * radius
    disc = half_b * half_b - a * c
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        root = np.sqrt(np.maximum(disc, 0.0))
        q = -(half_b + np.copysign(root, half_b))  # the root pair without cancellation
        r1 = q / a
        r2 = c / q
        t_lo = np.fmin(r1, r2)
        t_hi = np.fmax(r1, r2)
        z_lo = oz + t_lo * dz
        z_hi = oz + t_hi * dz
    real = disc >= 0.0
    ok_lo = real & (t_lo > t_min) & (z_lo >= 0.0) & (z_lo <= height)
    ok_hi = real & (t_hi > t_min) & (z_hi >= 0.0) & (z_hi <= height)
    t_best = np.where(ok_lo, t_lo, np.where(ok_hi, t_hi, np.inf))
    if caps:
        r2_max = radius * radius
        for z_cap in (0.0, height):
            with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
                t = (z_cap - oz) / dz
                x = ox + t * dx
                y = oy + t * dy
            t_best = np.where((t > t_min) & (t < t_best) & (x * x + y * y <= r2_max), t, t_best)
    return t_best


def surface_planar(p: FloatArray) -> tuple[FaceArray, FloatArray, FloatArray, FloatArray]:
    """Face 0, coordinates ``(x, y)`` (M,) and normal ``+z`` (3, M) at local points (3, M) of ``z = 0``."""
    normal = np.zeros_like(p)
    normal[2] = 1.0
    return np.zeros(p.shape[1], dtype=np.int8), p[0].copy(), p[1].copy(), normal


def surface_box(p: FloatArray, size: FloatArray) -> tuple[FaceArray, FloatArray, FloatArray, FloatArray]:
    """Face, surface coordinates (M,) and outward normals (3, M) at local points (3, M) on a box's faces.

    The face is the one the point lies closest to (a point on an edge belongs to either face).
    """
    best = np.abs(p[0])
    face = np.zeros(p.shape[1], dtype=np.int8)
    for f in range(1, 6):
        axis, upper = divmod(f, 2)
        gap = np.abs(p[axis] - size[axis]) if upper else np.abs(p[axis])
        closer = gap < best
        best = np.where(closer, gap, best)
        face[closer] = f
    axis_of = face // 2
    x_ax, y_ax = axis_of == 0, axis_of == 1
    s = np.where(x_ax, p[1], np.where(y_ax, p[2], p[0]))
    t = np.where(x_ax, p[2], np.where(y_ax, p[0], p[1]))
    sign = np.where(face % 2 == 1, 1.0, -1.0)
    normal = np.stack(
        [np.where(x_ax, sign, 0.0), np.where(y_ax, sign, 0.0), np.where(axis_of == 2, sign, 0.0)]
    )
    return face, s, t, normal


def surface_cylinder(
    p: FloatArray, radius: float, height: float
) -> tuple[FaceArray, FloatArray, FloatArray, FloatArray]:
    """Face, surface coordinates (M,) and outward normals (3, M) at local points (3, M) on a cylinder."""
    rho = np.hypot(p[0], p[1])
    gaps = np.stack([np.abs(rho - radius), np.abs(p[2]), np.abs(p[2] - height)])
    face = np.argmin(gaps, axis=0).astype(np.int8)
    lateral = face == 0
    phi = np.mod(np.arctan2(p[1], p[0]), 2.0 * np.pi)
    s = np.where(lateral, radius * phi, p[0])
    t = np.where(lateral, p[2], p[1])
    normal = np.zeros_like(p)
    normal[0] = np.where(lateral, p[0] / radius, 0.0)
    normal[1] = np.where(lateral, p[1] / radius, 0.0)
    normal[2] = np.where(lateral, 0.0, np.where(face == 2, 1.0, -1.0))
    return face, s, t, normal


@dataclass(frozen=True)
class PacketBounds:
    """Cones bounding consecutive groups of ``size`` rays (the last group may be shorter).

    Attributes
    ----------
    apex
        (P, 3) centre of each packet's origins.
    apex_radius_m
        (P,) largest distance of an origin from its packet's apex.
    axis
        (P, 3) unit mean direction.
    half_angle_rad
        (P,) largest angle between a ray of the packet and its axis.
    size
        Rays per packet.
    n_rays
        Total number of rays.
    """

    apex: FloatArray
    apex_radius_m: FloatArray
    axis: FloatArray
    half_angle_rad: FloatArray
    size: int
    n_rays: int

    def ray_indices(self, packets: npt.NDArray[np.bool_]) -> npt.NDArray[np.intp] | slice:
        """Indices of the rays in the selected packets (a full slice when all are selected)."""
        if packets.all():
            return slice(None)
        ids = np.flatnonzero(packets)
        idx = (ids[:, None] * self.size + np.arange(self.size)).ravel()
        return idx[idx < self.n_rays]


def _pad_to_packets(a: FloatArray, size: int) -> FloatArray:
    n = a.shape[1]
    n_packets = -(-n // size)
    pad = n_packets * size - n
    if pad:
        a = np.concatenate([a, np.repeat(a[:, -1:], pad, axis=1)], axis=1)
    return a.reshape(3, n_packets, size)


def packet_bounds(o: FloatArray, d: FloatArray, size: int) -> PacketBounds:
    """Bound consecutive groups of ``size`` rays by cones.

    Parameters
    ----------
    o
        (3, N) origins, or (3, 1) for rays sharing one origin.
    d
        (3, N) unit directions.
    size
        Rays per packet.
    """
    n = d.shape[1]
    dp = _pad_to_packets(d, size)
    axis = dp.sum(axis=2).T
    norm = np.linalg.norm(axis, axis=1, keepdims=True)
    axis = np.where(norm > 0, axis / np.where(norm > 0, norm, 1.0), np.array([[0.0, 0.0, 1.0]]))
    cos_min = np.min(np.einsum("ipk,pi->pk", dp, axis), axis=1)
    half_angle = np.arccos(np.clip(cos_min, -1.0, 1.0)) + 1e-9
    if o.shape[1] == 1:
        apex = np.repeat(o.T, axis.shape[0], axis=0)
        radius = np.zeros(axis.shape[0])
    else:
        op = _pad_to_packets(o, size)
        apex = op.mean(axis=2).T
        radius = np.sqrt(np.max(np.sum((op - apex.T[:, :, None]) ** 2, axis=0), axis=1))
    return PacketBounds(apex, radius * (1 + 1e-12) + 1e-12, axis, half_angle, size, n)


def packets_near_spheres(
    bounds: PacketBounds, centres: FloatArray, radii: FloatArray, starts: npt.NDArray[np.intp] | None = None
) -> npt.NDArray[np.bool_]:
    """Return which packets may contain a ray that meets a sphere (conservative).

    Parameters
    ----------
    bounds
        Packet cones.
    centres
        (K, 3) sphere centres, world metres.
    radii
        (K,) sphere radii, metres.
    starts
        Optional (G,) first sphere of each of G consecutive groups (one group per primitive).

    Returns
    -------
    numpy.ndarray
        (P,) bool, or (P, G) with ``starts``: packet ``p`` may meet a sphere of group ``g``.
    """
    # (P, K) component by component: much faster than einsum over a trailing axis of 3
    rx = centres[None, :, 0] - bounds.apex[:, 0:1]
    ry = centres[None, :, 1] - bounds.apex[:, 1:2]
    rz = centres[None, :, 2] - bounds.apex[:, 2:3]
    dist = np.sqrt(rx * rx + ry * ry + rz * rz)
    r = radii[None, :] + bounds.apex_radius_m[:, None]  # every origin lies within apex_radius of the apex
    inside = dist <= r
    safe = np.where(inside, 1.0, dist)
    cos_phi = (rx * bounds.axis[:, 0:1] + ry * bounds.axis[:, 1:2] + rz * bounds.axis[:, 2:3]) / safe
    # phi <= beta + alpha with sin(alpha) = r / dist, written with cosines (no arccos per pair)
    beta = bounds.half_angle_rad[:, None] + 1e-9
    sin_a = np.clip(r / safe, 0.0, 1.0)
    cos_a = np.sqrt(1.0 - sin_a * sin_a)
    cos_sum = np.cos(beta) * cos_a - np.sin(beta) * sin_a  # cos(beta + alpha)
    wide = beta + np.arcsin(sin_a.max(axis=1, keepdims=True)) >= np.pi  # the cone may cover everything
    near = inside | wide | (cos_phi >= cos_sum - 1e-12)
    if starts is None:
        return np.asarray(near.any(axis=1), dtype=np.bool_)
    return np.asarray(np.logical_or.reduceat(near, starts, axis=1), dtype=np.bool_)


def packets_crossing_planes(
    bounds: PacketBounds, normals: FloatArray, points: FloatArray
) -> npt.NDArray[np.bool_]:
    """Return which packets may contain a ray that reaches each plane (conservative).

    A packet whose origins all lie on one side of a plane and whose cone points away from it cannot
    reach the plane: this halves the work of the walls of a room.

    Parameters
    ----------
    bounds
        Packet cones.
    normals
        (G, 3) unit plane normals.
    points
        (G, 3) a point of each plane.

    Returns
    -------
    numpy.ndarray
        (P, G) bool.
    """
    side = bounds.apex @ normals.T - np.einsum("gj,gj->g", points, normals)[None, :]  # (P, G) signed distance
    towards = -np.sign(side)  # the direction a ray must have along n to approach the plane
    cos_axis = (bounds.axis @ normals.T) * towards  # cos of the angle between the axis and that direction
    angle = np.arccos(np.clip(cos_axis, -1.0, 1.0))
    away = (np.abs(side) > bounds.apex_radius_m[:, None]) & (
        angle - bounds.half_angle_rad[:, None] >= np.pi / 2 + 1e-9
    )
    return np.asarray(~away, dtype=np.bool_)


def box_spheres(lo: npt.ArrayLike, hi: npt.ArrayLike, max_per_axis: int = 8) -> tuple[FloatArray, FloatArray]:
    """Cover the axis-aligned box ``[lo, hi]`` (possibly flat) with spheres of nearly cubic cells.

    Returns centres (K, 3) and radii (K,); one sphere for a cube, several for a long or flat box,
    so that culling stays tight for elongated primitives.
    """
    lo_a = np.asarray(lo, dtype=np.float64)
    hi_a = np.asarray(hi, dtype=np.float64)
    extent = hi_a - lo_a
    cell = max(float(extent[extent > 0].min()), float(extent.max()) / max_per_axis)
    counts = np.maximum(1, np.ceil(extent / cell - 1e-9)).astype(int)
    step = extent / counts
    grids = [lo_a[i] + step[i] * (np.arange(counts[i]) + 0.5) for i in range(3)]
    centres = np.stack(np.meshgrid(*grids, indexing="ij"), axis=-1).reshape(-1, 3)
    return centres, np.full(centres.shape[0], 0.5 * float(np.linalg.norm(step)))
