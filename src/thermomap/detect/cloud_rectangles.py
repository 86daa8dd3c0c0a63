"""Which planar patches of a scan can be a rectangle of known size (a plate, a trihedron face)?

A patch passes when, in this order (cheapest first):

1. it is crossed by ``min_rings`` rings and holds ``min_points`` points;
2. on its own least-squares plane, its outline fits inside the rectangle (within twice the size
   tolerance) and covers ``0.8 · min_coverage`` of it;
3. its plane does not continue beyond its outline (a free-standing target, not a piece of wall);
4. after RANSAC, the least-squares refit on every scan point of the plane within the outline
   (:func:`~thermomap.detect.cloud_surface.extend_surface`) still fits inside the rectangle within
   ``size_tolerance_m``, covers ``min_coverage`` of it and is crossed by ``min_rings`` rings.

:func:`rectangle_surface` judges one patch; :func:`rectangle_candidates` cuts a whole scan into patches
and judges each (the common first half of the plate and the trihedron searches).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from thermomap.detect.cloud_outline import (
    PlaneFrame,
    RectangleFit,
    bounding_extents,
    convex_hull_2d,
    fit_rectangle,
)
from thermomap.detect.cloud_patches import Patch, PatchIndex, PatchOptions, grow_patches
from thermomap.detect.cloud_scan import ScanLineOptions, ScanLines, scan_lines
from thermomap.detect.cloud_surface import (
    Surface,
    continuation_count,
    extend_surface,
    patch_surface,
)
from thermomap.geometry import Plane
from thermomap.types import PointCloud

__all__ = [
    "RectangleCriteria",
    "Rejection",
    "check_criteria",
    "rectangle_candidates",
    "rectangle_surface",
    "size_match",
]


@dataclass(frozen=True)
class RectangleCriteria:
    """What a rectangle target must look like in a scan.

    Attributes
    ----------
    size_m
        ``(width, height)`` of the rectangle, metres; any in-plane rotation is accepted.
    threshold_m
        Plane inlier threshold, metres.
    size_tolerance_m
        How far the sampled outline may overflow the rectangle, metres.
    min_coverage
        Least sampled outline area, as a fraction of the rectangle's area.
    min_rings, min_points
        Fewest rings crossing the surface and fewest points on it.
    continuation_fraction
        More than this fraction of the surface's points (and more than 5) again on its plane, between
        ``continuation_gap_m`` and ``continuation_halo_m`` outside its outline, make it part of a larger
        surface.
    continuation_gap_m, continuation_halo_m
        See ``continuation_fraction``, metres.
    """

    size_m: tuple[float, float]
    threshold_m: float = 0.03
    size_tolerance_m: float = 0.1
    min_coverage: float = 0.3
    min_rings: int = 3
    min_points: int = 30
    continuation_fraction: float = 0.05
    continuation_gap_m: float = 0.05
    continuation_halo_m: float = 0.3

    @property
    def area_m2(self) -> float:
        return self.size_m[0] * self.size_m[1]

    @property
    def diagonal_m(self) -> float:
        return float(np.hypot(*self.size_m))


@dataclass(frozen=True)
class Rejection:
    """A planar patch that was not taken for (part of) the target, and why.

    Attributes
    ----------
    centre_m
        (3,) centroid of the patch's points, metres.
    point_count, ring_count
        Size of the patch.
    reason
        One line.
    """

    centre_m: tuple[float, float, float]
    point_count: int
    ring_count: int
    reason: str


def check_criteria(criteria: RectangleCriteria) -> RectangleCriteria:
    """Return ``criteria`` after checking every field; raise :class:`ValueError` naming the bad one."""
    size = np.asarray(criteria.size_m, dtype=np.float64)
    if size.shape != (2,) or not np.all(np.isfinite(size) & (size > 0.0)):
        raise ValueError(f"size_m must be two positive finite lengths, got {criteria.size_m!r}")
    if not criteria.threshold_m > 0.0:
        raise ValueError(f"distance_threshold_m must be > 0, got {criteria.threshold_m}")
    if not criteria.size_tolerance_m >= 0.0:
        raise ValueError(f"size_tolerance_m must be >= 0, got {criteria.size_tolerance_m}")
    if not 0.0 <= criteria.min_coverage <= 1.0:
        raise ValueError(f"min_coverage must be in [0, 1], got {criteria.min_coverage}")
    if criteria.min_rings < 1 or criteria.min_points < 3:
        raise ValueError(
            f"need min_rings >= 1 and min_points >= 3, got {criteria.min_rings} and {criteria.min_points}"
        )
    if not 0.0 <= criteria.continuation_fraction < 1.0:
        raise ValueError(f"continuation_fraction must be in [0, 1), got {criteria.continuation_fraction}")
    if not 0.0 <= criteria.continuation_gap_m < criteria.continuation_halo_m:
        raise ValueError(
            "need 0 <= continuation_gap_m < continuation_halo_m, got "
            f"{criteria.continuation_gap_m} and {criteria.continuation_halo_m}"
        )
    return criteria


def size_match(fit: RectangleFit, size_m: tuple[float, float]) -> float:
    """``Π min(e, p) / max(e, p)`` over the sorted outline sides ``e`` and rectangle sides ``p``, in (0, 1]."""
    sides = sorted(size_m)
    return float(np.prod([min(e, p) / max(e, p) for e, p in zip(fit.extent_m, sides, strict=True)]))


def rectangle_surface(
    scan: ScanLines,
    patch: Patch,
    criteria: RectangleCriteria,
    rng: np.random.Generator,
    patches: PatchIndex | None = None,
) -> tuple[Surface, RectangleFit] | Rejection:
    """The patch's surface and how it compares with the rectangle, or why it cannot be the rectangle.

    ``patches`` (all the scan's patches) lets the continuation test ignore points of other surfaces.
    """
    c = criteria
    if patch.ring_count < c.min_rings:
        return _rejection(scan, patch, f"too few rings ({patch.ring_count} < {c.min_rings})")
    if patch.positions.size < c.min_points:
        return _rejection(scan, patch, f"too few points ({patch.positions.size} < {c.min_points})")
    reason, first = _first_look(scan, patch, c)
    if first is None:
        return _rejection(scan, patch, reason or "no plane")
    beyond = continuation_count(
        scan,
        first,
        threshold_m=c.threshold_m,
        gap_m=c.continuation_gap_m,
        halo_m=c.continuation_halo_m,
        patches=patches,
    )
    if beyond > max(5, c.continuation_fraction * first.positions.size):
        return _rejection(scan, patch, f"continues beyond its outline ({beyond} points on its plane)")
    surface = patch_surface(scan, patch, threshold_m=c.threshold_m, rng=rng, min_points=c.min_points)
    if surface is not None:
        surface = extend_surface(scan, surface, threshold_m=c.threshold_m)
    if surface is None:
        return _rejection(scan, patch, "no plane")
    fit = fit_rectangle(surface.hull, c.size_m)
    reason = _size_problem(fit, surface.area_m2 / c.area_m2, c.size_tolerance_m, c.min_coverage)
    if reason is not None:
        return _rejection(scan, patch, reason)
    if surface.ring_count < c.min_rings:
        return _rejection(scan, patch, f"too few rings ({surface.ring_count} < {c.min_rings})")
    return surface, fit


def rectangle_candidates(
    cloud: PointCloud,
    criteria: RectangleCriteria,
    rng: np.random.Generator,
    *,
    max_range_m: float,
    min_seed_chord_m: float,
    scan_options: ScanLineOptions | None,
    patch_options: PatchOptions | None,
) -> tuple[ScanLines, list[Patch], list[tuple[Surface, RectangleFit] | Rejection]]:
    """Cut a scan into planar patches and judge each with :func:`rectangle_surface`, in patch order.

    Parameters
    ----------
    cloud
        One scan in the LiDAR frame.
    criteria
        The rectangle (already checked); its ``threshold_m`` is also the scan lines' bend tolerance.
    rng
        Random generator for RANSAC.
    max_range_m, min_seed_chord_m
        The scan lines' range and the patches' least seed chord, metres, for the default options.
    scan_options, patch_options
        Low-level thresholds; by default derived from ``criteria`` and the two lengths above.

    Returns
    -------
    scan
        The scan's lines.
    patches
        Its planar patches.
    results
        Per patch, its surface and rectangle fit, or why it is not the rectangle.
    """
    threshold_m = criteria.threshold_m
    s_opts = scan_options or ScanLineOptions(max_range_m=max_range_m, line_tolerance_m=threshold_m)
    p_opts = patch_options or PatchOptions(
        max_chord_m=criteria.diagonal_m + criteria.size_tolerance_m,
        min_seed_chord_m=min_seed_chord_m,
        piece_rms_m=threshold_m,
        patch_rms_m=2.0 / 3.0 * threshold_m,
    )
    scan = scan_lines(cloud, s_opts)
    patches = grow_patches(scan, p_opts)
    index = PatchIndex.of(scan, patches)
    return scan, patches, [rectangle_surface(scan, patch, criteria, rng, index) for patch in patches]


def _rejection(scan: ScanLines, patch: Patch, reason: str) -> Rejection:
    c = scan.points[patch.positions].mean(axis=0)
    return Rejection(
        (float(c[0]), float(c[1]), float(c[2])), int(patch.positions.size), patch.ring_count, reason
    )


def _first_look(scan: ScanLines, patch: Patch, c: RectangleCriteria) -> tuple[str | None, Surface | None]:
    """The patch on its own least-squares plane (no RANSAC yet), or why it cannot be the rectangle."""
    tolerance_m, min_coverage = 2.0 * c.size_tolerance_m, 0.8 * c.min_coverage
    pts = scan.points[patch.positions]
    centre = pts.mean(axis=0)
    plane = Plane(patch.normal, float(patch.normal @ centre))
    frame = PlaneFrame.on(plane, centre)
    uv = frame.to_2d(pts)
    diameter, area = bounding_extents(uv)
    if diameter > c.diagonal_m + tolerance_m:
        return f"larger than the target (spans {diameter:.2f} m)", None
    if area < min_coverage * c.area_m2:
        return f"covers too little of the target (under {area / c.area_m2:.0%})", None
    hull = convex_hull_2d(uv)
    if hull is None:
        return "no plane", None
    off = (pts - centre) @ plane.normal
    surface = Surface(
        plane, patch.positions, frame, uv, hull, float(np.sqrt(np.mean(off**2))), patch.ring_count
    )
    fit = fit_rectangle(surface.hull, c.size_m)
    reason = _size_problem(fit, surface.area_m2 / c.area_m2, tolerance_m, min_coverage)
    return reason, (surface if reason is None else None)


def _size_problem(fit: RectangleFit, coverage: float, tolerance_m: float, min_coverage: float) -> str | None:
    if fit.excess_m > tolerance_m:
        return (
            f"larger than the target ({fit.extent_m[0]:.2f} x {fit.extent_m[1]:.2f} m, "
            f"overflows by {fit.excess_m:.2f} m)"
        )
    if coverage < min_coverage:
        return f"covers too little of the target ({coverage:.0%} < {min_coverage:.0%})"
    return None
