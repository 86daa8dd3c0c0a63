"""Outlines of planar point sets: plane coordinates, convex hulls, rectangle fits and edge distances.

A target seen by a few LiDAR rings is sampled in stripes: the convex hull of its points lies inside
the target (up to range noise) and misses the strips above the top ring and below the bottom ring.
The helpers here measure such hulls against a known rectangle, and how deep each point lies inside.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
from scipy.spatial import ConvexHull, QhullError

from thermomap.geometry import Plane

__all__ = [
    "PlaneFrame",
    "RectangleFit",
    "bounding_extents",
    "convex_hull_2d",
    "depth_inside",
    "fit_rectangle",
    "polygon_area",
]

FloatArray = npt.NDArray[np.float64]

# Rectangle orientations tried by fit_rectangle, besides the hull's own edge directions.
_ANGLE_STEPS = 180
# Directions of the extreme points that prefilter convex_hull_2d.
_PREFILTER_DIRECTIONS = 16
_DIRECTIONS = np.stack(
    (
        np.cos(np.linspace(0.0, 2.0 * np.pi, _PREFILTER_DIRECTIONS, endpoint=False)),
        np.sin(np.linspace(0.0, 2.0 * np.pi, _PREFILTER_DIRECTIONS, endpoint=False)),
    )
)


@dataclass(frozen=True, eq=False)
class PlaneFrame:
    """2D coordinates on a plane: ``p = origin + u · e_u + v · e_v``.

    ``e_u`` is horizontal (perpendicular to the sensor's ``z``) unless the plane itself is horizontal;
    ``e_v = normal × e_u``.
    """

    origin: FloatArray
    e_u: FloatArray
    e_v: FloatArray

    @classmethod
    def on(cls, plane: Plane, centre: FloatArray) -> PlaneFrame:
        """The frame on ``plane`` with its origin at the projection of ``centre`` (3,) metres."""
        n = plane.normal
        # e_u = z × n, or y × n for a horizontal plane (written out: np.cross is slow on 3-vectors).
        e_u = np.array([-n[1], n[0], 0.0])
        if e_u @ e_u < 1e-12:
            e_u = np.array([n[2], 0.0, -n[0]])
        e_u /= np.sqrt(e_u @ e_u)
        e_v = np.array(
            [n[1] * e_u[2] - n[2] * e_u[1], n[2] * e_u[0] - n[0] * e_u[2], n[0] * e_u[1] - n[1] * e_u[0]]
        )
        origin = plane.project(centre[None, :])[0]
        return cls(origin, e_u, e_v)

    def to_2d(self, points: FloatArray) -> FloatArray:
        """(N, 2) plane coordinates of points (N, 3), metres (the out-of-plane part is dropped)."""
        rel = points - self.origin
        return np.stack((rel @ self.e_u, rel @ self.e_v), axis=1)

    def to_3d(self, uv: FloatArray) -> FloatArray:
        """(N, 3) points of plane coordinates (N, 2), metres."""
        return np.asarray(self.origin + uv[:, :1] * self.e_u + uv[:, 1:2] * self.e_v, dtype=np.float64)


@dataclass(frozen=True)
class RectangleFit:
    """How a convex hull compares with a ``width × height`` rectangle.

    Attributes
    ----------
    excess_m
        The least, over in-plane rotations, of how far the hull overflows the rectangle along its
        worse axis, metres; <= 0 when the hull fits inside.
    angle_rad
        The rotation of the rectangle's width axis from ``e_u`` at which ``excess_m`` is reached.
    extent_m
        ``(short, long)`` sides of the hull's minimum-area bounding rectangle, metres.
    """

    excess_m: float
    angle_rad: float
    extent_m: tuple[float, float]


def convex_hull_2d(uv: FloatArray) -> FloatArray | None:
    """(H, 2) counter-clockwise convex hull vertices of points (N, 2), or None when they are collinear.

    Points inside the polygon of the extreme points in 16 directions cannot be hull vertices and are
    dropped first (Akl–Toussaint), so Qhull sees a few dozen points instead of hundreds.
    """
    if uv.shape[0] < 3:
        return None
    candidates = uv
    if uv.shape[0] > 4 * _PREFILTER_DIRECTIONS:
        extreme = np.unique(np.argmax(uv @ _DIRECTIONS, axis=0))
        if extreme.size >= 3:
            poly = uv[extreme]
            centre = poly.mean(axis=0)
            poly = poly[np.argsort(np.arctan2(poly[:, 1] - centre[1], poly[:, 0] - centre[0]))]
            if polygon_area(poly) > 1e-12:
                candidates = uv[depth_inside(uv, poly) <= 1e-9]
    try:
        hull = ConvexHull(candidates)
    except QhullError:
        return None
    return np.asarray(candidates[hull.vertices], dtype=np.float64)


def bounding_extents(uv: FloatArray) -> tuple[float, float]:
    """Cheap bounds on a point set (N, 2) from its extents along 8 axes, metres and square metres.

    Returns ``(diameter_lower, area_upper)``: its diameter is at least the largest extent, and the
    area of its convex hull at most the smallest bounding-rectangle area over the 4 axis pairs.
    """
    extent = np.ptp(uv @ _DIRECTIONS[:, : _PREFILTER_DIRECTIONS // 2], axis=0)
    quarter = _PREFILTER_DIRECTIONS // 4
    return float(extent.max()), float(np.min(extent[:quarter] * extent[quarter:]))


def polygon_area(vertices: FloatArray) -> float:
    """Area of a simple polygon (H, 2) by the shoelace formula, square metres (> 0 counter-clockwise)."""
    x, y = vertices[:, 0], vertices[:, 1]
    return float(0.5 * (x @ np.roll(y, -1) - y @ np.roll(x, -1)))


def depth_inside(uv: FloatArray, hull: FloatArray) -> FloatArray:
    """(N,) signed distance of points (N, 2) inside a convex polygon (H, 2, counter-clockwise), metres.

    Positive inside: the distance to the nearest edge line, which for a convex polygon is the distance
    to its boundary. Negative outside: minus the largest distance beyond an edge line, which is at most
    the true distance to the polygon (equal to it except near vertices).
    """
    edge = np.roll(hull, -1, axis=0) - hull
    length = np.linalg.norm(edge, axis=1)
    keep = length > 1e-12
    edge, start, length = edge[keep], hull[keep], length[keep]
    inward = np.stack((-edge[:, 1], edge[:, 0]), axis=1) / length[:, None]
    signed = np.einsum("nhk,hk->nh", uv[:, None, :] - start[None, :, :], inward)
    return np.asarray(signed.min(axis=1), dtype=np.float64)


def fit_rectangle(hull: FloatArray, size_m: tuple[float, float]) -> RectangleFit:
    """Compare a convex hull (H, 2) with a ``(width, height)`` rectangle at every in-plane rotation.

    The rotations tried are the directions of the hull's edges (where the minimum-area bounding
    rectangle lies) and a 1° grid over half a turn.
    """
    w, h = size_m
    edge = np.roll(hull, -1, axis=0) - hull
    angles = np.concatenate(
        (np.arctan2(edge[:, 1], edge[:, 0]) % np.pi, np.linspace(0.0, np.pi, _ANGLE_STEPS, endpoint=False))
    )
    axis_a = np.stack((np.cos(angles), np.sin(angles)), axis=1)
    axis_b = np.stack((-axis_a[:, 1], axis_a[:, 0]), axis=1)
    proj_a, proj_b = hull @ axis_a.T, hull @ axis_b.T
    ext_a = proj_a.max(axis=0) - proj_a.min(axis=0)
    ext_b = proj_b.max(axis=0) - proj_b.min(axis=0)
    excess = np.maximum(ext_a - w, ext_b - h)
    best = int(np.argmin(excess))
    area = int(np.argmin(ext_a * ext_b))
    sides = sorted((float(ext_a[area]), float(ext_b[area])))
    return RectangleFit(float(excess[best]), float(angles[best]), (sides[0], sides[1]))
