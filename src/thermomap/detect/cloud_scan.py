"""Scan lines of a multi-ring LiDAR: points ordered by ring and azimuth, cut into straight pieces.

A spinning LiDAR such as the VLP-16 samples the scene along rings (cones of fixed elevation, 2° apart
for a VLP-16) at fixed azimuth steps (0.2° at 10 Hz). Ordered by azimuth, the points of one ring form
a polyline; where it jumps in range (an object's silhouette), skips azimuth (no return), or bends (a
fold between two faces), one surface ends and another starts. :func:`scan_lines` finds those places
and returns the straight pieces between them, the building blocks of the planar patches of
:mod:`thermomap.detect.cloud_patches`.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from functools import cached_property

import numpy as np
import numpy.typing as npt

from thermomap.types import PointCloud, ring_numbers

__all__ = [
    "VLP16_ELEVATIONS_RAD",
    "ScanLineOptions",
    "ScanLines",
    "check_cloud",
    "rings_from_elevation",
    "scan_lines",
]

logger = logging.getLogger(__name__)

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.intp]
BoolArray = npt.NDArray[np.bool_]

# Velodyne VLP-16 ring elevations in ring order (the velodyne_pointcloud driver numbers rings bottom up).
VLP16_ELEVATIONS_RAD: FloatArray = np.deg2rad(np.arange(-15.0, 16.0, 2.0))
# Ring keys: ring · stride + unwrapped azimuth (a ring spans less than 4π of unwrapped azimuth).
_RING_KEY_STRIDE = 16.0
# Splitting a piece at its farthest point stops after this many rounds (a piece halves at least every round).
_MAX_SPLIT_ROUNDS = 40


@dataclass(frozen=True)
class ScanLineOptions:
    """How ring polylines are cut into straight pieces.

    Attributes
    ----------
    min_range_m, max_range_m
        Points outside this range are ignored, metres.
    jump_min_m
        Consecutive points of a ring farther apart than ``max(jump_min_m, jump_steps · Δφ · range)``
        lie on different surfaces (``Δφ``: the scan's azimuth step), metres.
    jump_steps
        See ``jump_min_m``; 8 steps accept surfaces seen up to ~80° from their normal.
    max_gap_steps
        More than this many azimuth steps without a return also ends a piece.
    line_tolerance_m
        A piece is split at its point farthest from its chord while that distance exceeds this, metres.
        The polyline is first smoothed over ``smooth_points`` points so that range noise does not split.
    smooth_points
        Width of the moving average used for splitting (odd, >= 1).
    min_piece_points
        Pieces with fewer points are dropped.
    """

    min_range_m: float = 0.5
    max_range_m: float = 8.0
    jump_min_m: float = 0.08
    jump_steps: float = 8.0
    max_gap_steps: float = 10.0
    line_tolerance_m: float = 0.03
    smooth_points: int = 5
    min_piece_points: int = 5

    def __post_init__(self) -> None:
        if not 0.0 <= self.min_range_m < self.max_range_m:
            raise ValueError(
                f"need 0 <= min_range_m < max_range_m, got {self.min_range_m} and {self.max_range_m}"
            )
        for name in ("jump_min_m", "jump_steps", "max_gap_steps", "line_tolerance_m"):
            if not getattr(self, name) > 0.0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)}")
        if self.smooth_points < 1 or self.smooth_points % 2 == 0:
            raise ValueError(f"smooth_points must be an odd integer >= 1, got {self.smooth_points}")
        if self.min_piece_points < 2:
            raise ValueError(f"min_piece_points must be >= 2, got {self.min_piece_points}")


@dataclass(frozen=True, eq=False)
class ScanLines:
    """The valid points of a scan in ring-then-azimuth order, and the straight pieces they form.

    Arrays indexed by position in scan order have length M (the valid points); arrays indexed by
    piece have length P. Piece ``k`` holds the positions ``start[k] <= i < stop[k]``.

    Attributes
    ----------
    points
        (M, 3) points in scan order, metres.
    index
        (M,) index of each point in the input cloud.
    ring
        (M,) ring number, renumbered by elevation (0 = the lowest ring present).
    azimuth_rad
        (M,) azimuth ``atan2(y, x)``, unwrapped within a ring so that it increases along the ring.
    range_m
        (M,) distance from the sensor, metres.
    azimuth_step_rad
        The scan's azimuth step (median over the rings).
    start, stop
        (P,) piece bounds; pieces are sorted by ``start``.
    run
        (P,) id of the unbroken run (no jump, no gap) each piece comes from; pieces of one run were
        separated only by bends or dropped short pieces.
    """

    points: FloatArray
    index: IntArray
    ring: IntArray
    azimuth_rad: FloatArray
    range_m: FloatArray
    azimuth_step_rad: float
    start: IntArray
    stop: IntArray
    run: IntArray

    def positions_near(self, centre: FloatArray, radius_m: float) -> IntArray:
        """Scan positions of (at least) every point within ``radius_m`` of ``centre`` (3,), metres.

        Uses the scan order: per ring, the points whose azimuth lies within the angle the sphere
        subtends, found by binary search; a few points beyond the sphere may be included.
        """
        m = self.points.shape[0]
        rho = float(np.hypot(centre[0], centre[1]))
        if m == 0 or rho <= radius_m:
            return np.arange(m, dtype=np.intp)
        phi, half = float(np.arctan2(centre[1], centre[0])), float(np.arcsin(radius_m / rho))
        rings = self._rings
        shifts = np.array([-2.0 * np.pi, 0.0, 2.0 * np.pi])
        base = rings[:, None] * _RING_KEY_STRIDE + shifts[None, :]
        lo = np.searchsorted(self._ring_key, (base + phi - half).ravel(), side="left")
        hi = np.searchsorted(self._ring_key, (base + phi + half).ravel(), side="right")
        lengths = np.maximum(hi - lo, 0)
        pos = np.repeat(lo - np.cumsum(lengths) + lengths, lengths) + np.arange(int(lengths.sum()))
        return np.unique(pos).astype(np.intp)

    @cached_property
    def _ring_key(self) -> FloatArray:
        """(M,) ``ring · stride + azimuth``: increasing along the scan order."""
        return np.asarray(self.ring * _RING_KEY_STRIDE + self.azimuth_rad, dtype=np.float64)

    @cached_property
    def _rings(self) -> IntArray:
        """The distinct ring numbers."""
        return np.unique(self.ring)

    @property
    def piece_count(self) -> int:
        return int(self.start.size)

    def piece_ring(self) -> IntArray:
        """(P,) ring of each piece."""
        return self.ring[self.start]

    def piece_counts(self) -> IntArray:
        """(P,) number of points of each piece."""
        return self.stop - self.start

    def piece_positions(self, pieces: npt.ArrayLike) -> IntArray:
        """Scan-order positions of the points of the given pieces, concatenated."""
        ids = np.asarray(pieces, dtype=np.intp)
        if ids.size == 0:
            return np.zeros(0, dtype=np.intp)
        lengths = self.stop[ids] - self.start[ids]
        offsets = np.repeat(self.start[ids] - np.cumsum(lengths) + lengths, lengths)
        positions: IntArray = offsets + np.arange(int(lengths.sum()))
        return positions


def check_cloud(cloud: PointCloud) -> tuple[FloatArray, IntArray | None]:
    """Return a cloud's (N, 3) points and its (N,) ring numbers (None when it has no ``ring`` field).

    Raises
    ------
    ValueError
        If ``cloud`` is not a :class:`PointCloud`, or its ``ring`` field is not integral and non-negative.
    """
    if not isinstance(cloud, PointCloud):
        raise ValueError(f"cloud must be a thermomap.types.PointCloud, got {type(cloud).__name__}")
    ring_field = cloud.fields.get("ring")
    if ring_field is None:
        return cloud.points, None
    return cloud.points, ring_numbers(ring_field, len(cloud))


def rings_from_elevation(points: FloatArray, elevations_rad: FloatArray = VLP16_ELEVATIONS_RAD) -> IntArray:
    """Ring number of each point: the index of the nearest of the sensor's ring ``elevations_rad``."""
    elevation = np.arctan2(points[:, 2], np.hypot(points[:, 0], points[:, 1]))
    edges = (elevations_rad[1:] + elevations_rad[:-1]) / 2.0
    return np.searchsorted(edges, elevation).astype(np.intp)


def scan_lines(cloud: PointCloud, options: ScanLineOptions | None = None) -> ScanLines:
    """Order a scan's points by ring and azimuth and cut each ring into straight pieces.

    Parameters
    ----------
    cloud
        A scan in the sensor frame (the sensor at the origin), points in metres. Its ``ring`` field is
        used when present (in any numbering: rings are renumbered by mean elevation); without it, rings
        are assigned by elevation from the VLP-16 table :data:`VLP16_ELEVATIONS_RAD`.
    options
        Thresholds; the defaults suit a VLP-16 indoors.

    Returns
    -------
    The pieces; pieces with fewer than ``options.min_piece_points`` points are dropped.

    Raises
    ------
    ValueError
        If ``cloud`` is not a :class:`PointCloud` or has an invalid ``ring`` field.
    """
    opts = options or ScanLineOptions()
    points, ring_field = check_cloud(cloud)
    range_all = np.sqrt(np.einsum("ij,ij->i", points, points))
    valid = np.isfinite(range_all) & (range_all >= opts.min_range_m) & (range_all <= opts.max_range_m)
    index = np.flatnonzero(valid)
    pts = points[index]
    ring = rings_from_elevation(pts) if ring_field is None else _by_elevation(ring_field[index], pts)
    azimuth = np.arctan2(pts[:, 1], pts[:, 0])
    # One float key (ring, then azimuth in [0, 2π)) sorts ~4x faster than np.lexsort.
    order = np.argsort(ring * 8.0 + (azimuth + np.pi))
    index, pts, ring, azimuth = index[order], pts[order], ring[order], azimuth[order]
    range_m = range_all[index]
    step = _azimuth_step(azimuth, ring)

    breaks = _breaks(pts, ring, azimuth, range_m, step, opts)
    order, azimuth, breaks = _roll_rings(ring, azimuth, breaks)
    index, pts, range_m = index[order], pts[order], range_m[order]
    ring = ring[order]

    run_start = np.flatnonzero(np.concatenate(([True], breaks[:-1])))
    run_stop = np.append(run_start[1:], pts.shape[0]).astype(np.intp)
    start, stop, run = _split_runs(pts, run_start, run_stop, opts)
    keep = (stop - start) >= opts.min_piece_points
    logger.debug(
        "scan_lines: %d valid points, %d runs, %d pieces (%d kept), azimuth step %.3f deg",
        pts.shape[0],
        run_start.size,
        start.size,
        int(np.count_nonzero(keep)),
        np.rad2deg(step),
    )
    return ScanLines(
        points=pts,
        index=index,
        ring=ring,
        azimuth_rad=azimuth,
        range_m=range_m,
        azimuth_step_rad=step,
        start=start[keep],
        stop=stop[keep],
        run=run[keep],
    )


def _by_elevation(ring: IntArray, pts: FloatArray) -> IntArray:
    """Renumber rings 0, 1, ... by increasing mean elevation (drivers that number lasers in firing
    order, not bottom up, would otherwise make neighbouring ring numbers non-adjacent rings)."""
    if ring.size == 0:
        return ring
    values, inverse = np.unique(ring, return_inverse=True)
    elevation = np.arctan2(pts[:, 2], np.hypot(pts[:, 0], pts[:, 1]))
    mean = np.bincount(inverse, elevation, values.size) / np.bincount(inverse, minlength=values.size)
    rank = np.empty(values.size, dtype=np.intp)
    rank[np.argsort(mean, kind="stable")] = np.arange(values.size)
    return rank[inverse]


def _azimuth_step(azimuth: FloatArray, ring: IntArray) -> float:
    """Median azimuth step between consecutive returns of a ring (0.2° for a VLP-16 at 10 Hz)."""
    d = np.diff(azimuth)
    same = (ring[1:] == ring[:-1]) & (d > 1e-6)
    if not np.any(same):
        return float(np.deg2rad(0.2))
    return float(np.median(d[same]))


def _breaks(
    pts: FloatArray,
    ring: IntArray,
    azimuth: FloatArray,
    range_m: FloatArray,
    step: float,
    opts: ScanLineOptions,
) -> BoolArray:
    """(M,) True where the point after position i (cyclically within its ring) starts a new surface.

    The last point of a ring is compared with the ring's first point across the ±π seam.
    """
    m = pts.shape[0]
    if m == 0:
        return np.zeros(0, dtype=bool)
    nxt = np.arange(1, m + 1)
    ring_end = np.flatnonzero(np.append(ring[1:] != ring[:-1], True))
    ring_begin = np.concatenate(([0], ring_end[:-1] + 1))
    nxt[ring_end] = ring_begin
    d_az = azimuth[nxt] - azimuth
    d_az[ring_end] += 2.0 * np.pi
    step_vec = pts[nxt] - pts
    jump = np.sqrt(np.einsum("ij,ij->i", step_vec, step_vec))
    near = np.minimum(range_m, range_m[nxt])
    limit = np.maximum(opts.jump_min_m, opts.jump_steps * step * near)
    out: BoolArray = (jump > limit) | (d_az > opts.max_gap_steps * step)
    # A ring with a single point, or whose only neighbour is itself, is a run of its own.
    out[nxt == np.arange(m)] = True
    return out


def _roll_rings(
    ring: IntArray, azimuth: FloatArray, breaks: BoolArray
) -> tuple[IntArray, FloatArray, BoolArray]:
    """Rotate each ring so that it starts right after a break: no run then straddles the ±π seam.

    Returns the new order (positions into the inputs), the azimuths unwrapped along each ring, and
    the breaks in the new order (each ring's last point always breaks).
    """
    m = ring.size
    order = np.arange(m)
    az = azimuth.copy()
    out = breaks.copy()
    ring_end = np.flatnonzero(np.append(ring[1:] != ring[:-1], True)) if m else np.zeros(0, dtype=np.intp)
    ring_begin = np.concatenate(([0], ring_end[:-1] + 1)) if m else ring_end
    for a, b in zip(ring_begin, ring_end + 1, strict=True):
        internal = np.flatnonzero(breaks[a:b])
        if internal.size == 0 or internal[-1] == b - a - 1:
            continue
        # The ring's last run wraps across the seam into its first run: start after the last break.
        cut = a + int(internal[-1]) + 1
        order[a:b] = np.concatenate((np.arange(cut, b), np.arange(a, cut)))
        seg_az = azimuth[order[a:b]].copy()
        seg_az[b - cut :] += 2.0 * np.pi
        az[a:b] = seg_az
        out[a:b] = breaks[order[a:b]]
    return order, az, out


def _moving_average(pts: FloatArray, run_start: IntArray, run_stop: IntArray, width: int) -> FloatArray:
    """Moving average of ``width`` points along each run, the window clipped to the run."""
    m = pts.shape[0]
    if width == 1 or m == 0:
        return pts
    half = width // 2
    lengths = run_stop - run_start
    lo_bound = np.repeat(run_start, lengths)
    hi_bound = np.repeat(run_stop, lengths)
    i = np.arange(m)
    lo = np.maximum(i - half, lo_bound)
    hi = np.minimum(i + half + 1, hi_bound)
    csum = np.vstack((np.zeros((1, 3)), np.cumsum(pts, axis=0)))
    return np.asarray((csum[hi] - csum[lo]) / (hi - lo)[:, None], dtype=np.float64)


def _split_runs(
    pts: FloatArray, run_start: IntArray, run_stop: IntArray, opts: ScanLineOptions
) -> tuple[IntArray, IntArray, IntArray]:
    """Split runs recursively at the point farthest from the chord (Douglas–Peucker), all pieces at once."""
    smooth = _moving_average(pts, run_start, run_stop, opts.smooth_points)
    start, stop = run_start.astype(np.intp), run_stop.astype(np.intp)
    run = np.arange(start.size, dtype=np.intp)
    settled = (stop - start) < 3
    for _ in range(_MAX_SPLIT_ROUNDS):
        active = np.flatnonzero(~settled)
        if active.size == 0:
            break
        lengths = stop[active] - start[active]
        owner = np.repeat(np.arange(active.size), lengths)
        pos = np.repeat(start[active] - np.cumsum(lengths) + lengths, lengths) + np.arange(int(lengths.sum()))
        a = smooth[start[active]][owner]
        chord = smooth[stop[active] - 1][owner] - a
        rel = smooth[pos] - a
        # |rel × chord|² = |rel|²|chord|² − (rel · chord)², divided by |chord|².
        rel2 = np.einsum("ij,ij->i", rel, rel)
        chord2 = np.einsum("ij,ij->i", chord, chord)
        along = np.einsum("ij,ij->i", rel, chord)
        off2 = np.where(chord2 > 1e-18, rel2 - along**2 / np.maximum(chord2, 1e-18), rel2)
        dist = np.sqrt(np.maximum(off2, 0.0))
        seg_starts = np.concatenate(([0], np.cumsum(lengths)[:-1]))
        worst = np.maximum.reduceat(dist, seg_starts)
        # First position attaining each piece's maximum.
        hit = np.flatnonzero(dist >= worst[owner])
        first = hit[np.unique(owner[hit], return_index=True)[1]]
        split = worst > opts.line_tolerance_m
        settled[active[~split]] = True
        if not np.any(split):
            break
        old = active[split]
        cut = np.minimum(pos[first[split]], stop[old] - 2)
        new_start, new_stop, new_run = cut + 1, stop[old].copy(), run[old]
        stop[old] = cut + 1
        start = np.concatenate((start, new_start))
        stop = np.concatenate((stop, new_stop))
        run = np.concatenate((run, new_run))
        settled = np.concatenate((settled, np.zeros(new_start.size, dtype=bool)))
        settled |= (stop - start) < 3
    order = np.argsort(start, kind="stable")
    return start[order], stop[order], run[order]
