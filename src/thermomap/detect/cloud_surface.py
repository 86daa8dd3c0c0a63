"""From a planar patch to a measured surface: robust plane, supporting points, outline, neighbourhood.

A patch (:mod:`thermomap.detect.cloud_patches`) is a set of ring pieces; its surface is the RANSAC
plane of their points refitted by least squares on every scan point that lies on that plane within
the patch's outline. The outline (convex hull in plane coordinates) then says how large the surface
is, which points lie deep inside it, and whether the same plane continues beyond it, as a wall or a
floor does and a free-standing target does not.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from thermomap.detect.cloud_outline import PlaneFrame, convex_hull_2d, depth_inside, polygon_area
from thermomap.detect.cloud_patches import Patch, PatchIndex
from thermomap.detect.cloud_scan import ScanLines
from thermomap.geometry import Plane, fit_plane_ransac

__all__ = [
    "Surface",
    "along_rays",
    "continuation_count",
    "extend_surface",
    "patch_surface",
    "surface_on_plane",
]

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.intp]

# Points of patches turned more than this from a surface do not count as its continuation.
_OTHER_PLANE_RAD = float(np.deg2rad(20.0))


@dataclass(frozen=True, eq=False)
class Surface:
    """A plane measured on a scan, with its supporting points and their outline.

    Attributes
    ----------
    plane
        Least-squares plane of the supporting points (sensor frame; normal away from the sensor).
    positions
        (K,) scan-order positions of the supporting points.
    frame
        2D coordinates on the plane.
    uv
        (K, 2) plane coordinates of the supporting points, metres.
    hull
        (H, 2) their convex hull, counter-clockwise, metres.
    rms_m
        RMS distance of the supporting points from ``plane``, metres.
    ring_count
        Number of distinct rings among the supporting points.
    ray_uv
        (K, 2) plane coordinates of where the points' rays meet the plane (:func:`along_rays`), which
        :meth:`inner` uses; None: ``uv``.
    """

    plane: Plane
    positions: IntArray
    frame: PlaneFrame
    uv: FloatArray
    hull: FloatArray
    rms_m: float
    ring_count: int
    ray_uv: FloatArray | None = None

    @property
    def area_m2(self) -> float:
        """Area of the outline, square metres."""
        return polygon_area(self.hull)

    @property
    def radius_m(self) -> float:
        """Largest distance of an outline vertex from the frame's origin, metres."""
        return float(np.max(np.linalg.norm(self.hull, axis=1)))

    def inner(self, margin_m: float) -> npt.NDArray[np.bool_]:
        """(K,) True for the supporting points at least ``margin_m`` inside the outline.

        A point's place is where its ray meets the plane (``ray_uv``): chosen by its noisy position, the
        points kept near the margin would be those whose range error pushed them inwards, a selection that
        tilts the kept points' plane.
        """
        uv = self.uv if self.ray_uv is None else self.ray_uv
        return depth_inside(uv, self.hull) >= margin_m


def patch_surface(
    scan: ScanLines, patch: Patch, *, threshold_m: float, rng: np.random.Generator, min_points: int = 10
) -> Surface | None:
    """The RANSAC plane of a patch's points, refitted by least squares on its inliers.

    Parameters
    ----------
    scan
        The scan the patch was grown on.
    patch
        The patch.
    threshold_m
        RANSAC inlier threshold, metres.
    rng
        Random generator for RANSAC.
    min_points
        Fewest inliers.

    Returns
    -------
    The surface of the inliers, or None when no plane has ``min_points`` inliers or they are collinear.
    """
    pts = scan.points[patch.positions]
    if pts.shape[0] < max(min_points, 3):
        return None
    try:
        _, inliers = fit_plane_ransac(pts, threshold_m, rng, min_inliers=max(min_points, 3))
    except ValueError:
        return None
    return _surface_of(scan, patch.positions[inliers])


def extend_surface(
    scan: ScanLines, surface: Surface, *, threshold_m: float, grow_m: float = 0.03
) -> Surface | None:
    """Refit a surface on every scan point within ``threshold_m`` of its plane and ``grow_m`` of its outline.

    The points added are those of the short pieces dropped before growing (a ring grazing a corner of
    the target) and the ends of pieces trimmed as mixed returns, when they do lie on the plane.
    Returns None in the (degenerate) case where the refit points are collinear.
    """
    near = _near_plane(scan, surface.plane, surface.frame, surface.radius_m + grow_m, threshold_m)
    support = near[depth_inside(surface.frame.to_2d(scan.points[near]), surface.hull) >= -grow_m]
    return _surface_of(scan, np.union1d(support, surface.positions))


def _surface_of(scan: ScanLines, positions: IntArray) -> Surface | None:
    try:
        plane = Plane.from_points(scan.points[positions])
    except ValueError:
        return None
    return surface_on_plane(scan, positions, plane)


def along_rays(points: FloatArray, plane: Plane) -> FloatArray:
    """(K, 3) where the rays from the sensor's origin through ``points`` (K, 3) meet ``plane``, metres.

    A range error moves a return along its ray, so the orthogonal projection of a noisy point shifts across
    the plane with the noise (by up to its range error times the sine of the incidence); the ray's
    intersection does not. Selecting points by their place on the plane (deep inside the outline) must use
    the latter, or the kept points' range errors correlate with their position and tilt the plane (by
    about 0.2° per VLP-16 plate at 2–3 m). Rays within 3° of the plane keep the orthogonal projection.
    """
    norm = np.linalg.norm(points, axis=1)
    rays = points / np.maximum(norm, 1e-12)[:, None]
    cosine = rays @ plane.normal
    ok = np.abs(cosine) >= 0.05
    out = plane.project(points)
    out[ok] = rays[ok] * (plane.distance / cosine[ok])[:, None]
    return np.asarray(out, dtype=np.float64)


def surface_on_plane(scan: ScanLines, positions: IntArray, plane: Plane) -> Surface | None:
    """The surface of the given scan points on a given plane; None when they are collinear on it."""
    pts = scan.points[positions]
    frame = PlaneFrame.on(plane, pts.mean(axis=0))
    uv = frame.to_2d(pts)
    hull = convex_hull_2d(uv)
    if hull is None:
        return None
    return Surface(
        plane=plane,
        positions=positions,
        frame=frame,
        uv=uv,
        hull=hull,
        rms_m=plane.fit_rms(pts),
        ring_count=int(np.unique(scan.ring[positions]).size),
        ray_uv=frame.to_2d(along_rays(pts, plane)),
    )


def continuation_count(
    scan: ScanLines,
    surface: Surface,
    *,
    threshold_m: float,
    gap_m: float,
    halo_m: float,
    patches: PatchIndex | None = None,
) -> int:
    """Number of scan points on the surface's plane just outside its outline.

    Counts the points within ``threshold_m`` of the plane whose distance beyond the outline is between
    ``gap_m`` and ``halo_m``: a free-standing target has (nearly) none, a piece of wall or floor many.
    With ``patches``, points of patches turned more than 20° from the surface are not counted: they
    belong to another surface (a ring running along the fold between two trihedron faces is within
    the threshold of both).
    """
    near = _near_plane(scan, surface.plane, surface.frame, surface.radius_m + halo_m, threshold_m)
    near = np.setdiff1d(near, surface.positions, assume_unique=True)
    if patches is not None:
        near = near[~patches.on_other_planes(near, surface.plane.normal, _OTHER_PLANE_RAD)]
    outside = -depth_inside(surface.frame.to_2d(scan.points[near]), surface.hull)
    return int(np.count_nonzero((outside >= gap_m) & (outside <= halo_m)))


def _near_plane(
    scan: ScanLines, plane: Plane, frame: PlaneFrame, radius_m: float, threshold_m: float
) -> IntArray:
    """Scan positions within ``threshold_m`` of the plane and ``radius_m`` of the frame's origin."""
    o = frame.origin
    candidates = scan.positions_near(o, float(np.hypot(radius_m, threshold_m)))
    rel = scan.points[candidates] - o
    off = rel @ plane.normal
    close = (np.abs(off) <= threshold_m) & (np.einsum("ij,ij->i", rel, rel) - off**2 <= radius_m**2)
    return np.asarray(candidates[close], dtype=np.intp)
