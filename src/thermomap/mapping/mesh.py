"""A multi-ring LiDAR scan in its own range image (ring × azimuth): neighbours, triangles, normals.

A spinning LiDAR samples the scene on rings (cones of constant elevation, 2° apart on a VLP-16) at
fine azimuth steps (0.2° at 10 Hz). Seen from the sensor, neighbouring samples of one surface are
neighbours in ring and azimuth, so the scan is triangulated in that grid: consecutive points of a
ring are joined, and two adjacent rings are "zipped" together in azimuth order (each point after the
first of either ring closes one triangle with its predecessor on the same ring and the latest point
of the other ring). This needs no regular grid, so missing returns and the per-laser azimuth offsets
of a real sensor are handled as they come.

An edge is kept only when both ends can lie on one surface, which removes the triangles that would
bridge an object's silhouette and the background behind it:

- its azimuth span is at most ``max_gap_steps`` azimuth steps (no missing returns in between), and
- its ranges are continuous: a plane seen by the LiDAR at an incidence below ``max_incidence_deg``
  produces, over two rays ``α`` apart, ranges in the ratio at most ``cos(θ_max − α) / cos θ_max``;
  farther apart than that (plus the range noise) the ends lie on different surfaces.

A triangle is kept when its three edges are. Normals come from principal components over a patch of
the range image (:meth:`RangeImage.normals`); where surfaces end is :mod:`thermomap.mapping.silhouettes`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from thermomap.geometry.checks import check_points
from thermomap.mapping._kernels import surfaces
from thermomap.mapping._kernels.jit import HAVE_NUMBA
from thermomap.types import ring_numbers

__all__ = [
    "MeshOptions",
    "RangeImage",
    "smallest_eigenvector",
    "triangulate_rings",
    "vertex_normals",
]

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.intp]
BoolArray = npt.NDArray[np.bool_]

# Normals: azimuth steps either side of a point in its patch; a patch whose middle principal axis is
# shorter than this fraction of the longest one is a line, without a defined normal.
_NORMAL_HALF_WIDTH = 8
_PLANARITY = 0.01
_PAIRS = ((0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2))
_SYMMETRIC = np.array([[0, 1, 2], [1, 3, 4], [2, 4, 5]])  # (3, 3) matrix from the 6 products


@dataclass(frozen=True)
class MeshOptions:
    """When two neighbouring LiDAR samples are taken to lie on one surface.

    Attributes
    ----------
    max_incidence_deg
        Largest incidence (angle between the LiDAR ray and the surface normal) of a surface that is
        still triangulated, degrees. 80° keeps walls seen obliquely and breaks silhouettes: between two
        rings 2° apart it allows a range ratio of 1.20, along a ring (0.2°) one of 1.02.
    range_noise_m
        Standard deviation of the LiDAR range noise, metres (VLP-16: 1.5 cm).
    noise_sigmas
        Range differences are allowed ``noise_sigmas · √2 · range_noise_m`` on top of the geometric bound.
    max_gap_steps
        Two points more than this many azimuth steps apart are not joined (missing returns between them).
        The step is estimated from the scan (median azimuth difference of consecutive ring points).
    """

    max_incidence_deg: float = 80.0
    range_noise_m: float = 0.015
    noise_sigmas: float = 3.0
    max_gap_steps: float = 2.5

    def __post_init__(self) -> None:
        if not 0.0 < self.max_incidence_deg < 90.0:
            raise ValueError(f"max_incidence_deg must lie in (0, 90), got {self.max_incidence_deg}")
        if not (self.range_noise_m >= 0.0 and self.noise_sigmas >= 0.0 and self.max_gap_steps >= 1.0):
            raise ValueError(
                "need range_noise_m >= 0, noise_sigmas >= 0 and max_gap_steps >= 1, got "
                f"{self.range_noise_m}, {self.noise_sigmas}, {self.max_gap_steps}"
            )

    @property
    def noise_slack_m(self) -> float:
        """Range difference the noise of two samples explains, metres."""
        return self.noise_sigmas * math.sqrt(2.0) * self.range_noise_m


@dataclass(frozen=True, eq=False)
class RangeImage:
    """The valid points of a scan sorted by ring (in elevation order), then azimuth.

    Build it with :meth:`from_points`. Attributes are in sorted order; ``index`` maps back to the input.

    Attributes
    ----------
    index
        (M,) index of each sorted point in the input.
    range_m
        (M,) distance from the LiDAR, metres.
    unit
        (M, 3) unit ray directions in the LiDAR frame.
    azimuth
        (M,) azimuth from the seam, radians in ``[0, 2π)``.
    rank
        (M,) ring rank (0 = lowest ring present).
    step_rad
        Azimuth step estimated from the scan, radians (0 when unknown).
    ring_spacing_rad
        Median elevation difference of adjacent rings, radians (0 with fewer than two rings).
    options
        Continuity thresholds.
    compiled
        Whether continuity tests and normals run as compiled loops (the same formulas) or in NumPy.
    """

    index: IntArray
    range_m: FloatArray
    unit: FloatArray
    azimuth: FloatArray
    rank: IntArray
    step_rad: float
    ring_spacing_rad: float
    options: MeshOptions
    compiled: bool = False
    # neighbour pairs and their continuity per direction, computed once (normals and silhouettes reuse them)
    _pairs: dict[int, tuple[IntArray, IntArray, BoolArray]] = field(
        default_factory=dict, init=False, repr=False, compare=False
    )

    @classmethod
    def from_points(
        cls,
        points_lidar: npt.ArrayLike,
        ring: npt.ArrayLike,
        options: MeshOptions | None = None,
        *,
        seam_azimuth_rad: float = math.pi,
        compiled: bool | None = None,
    ) -> RangeImage:
        """Sort a scan into its range image.

        Parameters
        ----------
        points_lidar
            (N, 3) points in the LiDAR frame (the sensor at the origin), metres. Non-finite points and
            points at the origin are left out.
        ring
            (N,) laser index of each point. Rings are put in order of their mean elevation, so any
            numbering works; adjacent rings in that order are neighbours.
        options
            Continuity thresholds (module notes).
        seam_azimuth_rad
            Azimuth (``atan2(y, x)``) where the 360° sweep is cut open: nothing is joined across it.
            Put it where nothing is looked at, e.g. behind the camera.
        compiled
            Run the continuity tests and normals as compiled loops (numba; ~10× faster, the same formulas)
            or in NumPy; default: compiled when numba is installed.
        """
        opts = options or MeshOptions()
        P = check_points(points_lidar, "points_lidar", finite=False)
        rings = ring_numbers(ring, P.shape[0])
        range_m = np.sqrt(np.einsum("ij,ij->i", P, P))
        keep = np.flatnonzero(np.isfinite(range_m) & (range_m > 0.0))
        P, range_m, rings = P[keep], range_m[keep], rings[keep]
        unit = P / range_m[:, None]
        azimuth = np.mod(np.arctan2(P[:, 1], P[:, 0]) - seam_azimuth_rad, 2.0 * math.pi)
        rank, ring_elevation = _ring_ranks(rings, np.arcsin(np.clip(unit[:, 2], -1.0, 1.0)))
        spacing = float(np.median(np.diff(ring_elevation))) if ring_elevation.size > 1 else 0.0
        # One float key (azimuth < 2π < 8) sorts faster than np.lexsort.
        order = np.argsort(rank * 8.0 + azimuth, kind="stable")
        rank = rank[order]
        azimuth = azimuth[order]
        diffs = np.diff(azimuth)[rank[1:] == rank[:-1]]
        diffs = diffs[diffs > 0.0]
        step = float(np.median(diffs)) if diffs.size else 0.0
        use_kernels = HAVE_NUMBA if compiled is None else compiled
        return cls(keep[order], range_m[order], unit[order], azimuth, rank, step, spacing, opts, use_kernels)

    def __len__(self) -> int:
        return int(self.index.shape[0])

    @property
    def max_gap_rad(self) -> float:
        """Largest azimuth difference of joined neighbours, radians."""
        return self.options.max_gap_steps * self.step_rad

    def joined(self, i: IntArray, j: IntArray) -> BoolArray:
        """Whether sorted points ``i`` and ``j`` are neighbours on one surface (module notes)."""
        if self.compiled:
            out = np.empty(np.shape(i), dtype=bool)
            surfaces.joined_kernel(
                self.azimuth,
                self.range_m,
                self.unit,
                np.ascontiguousarray(i, dtype=np.intp),
                np.ascontiguousarray(j, dtype=np.intp),
                self.max_gap_rad,
                math.radians(self.options.max_incidence_deg),
                self.options.noise_slack_m,
                out,
            )
            return out
        close: BoolArray = np.abs(self.azimuth[i] - self.azimuth[j]) <= self.max_gap_rad
        return close & _continuous(self.range_m[i], self.range_m[j], self.unit[i], self.unit[j], self.options)

    def triangles(self) -> IntArray:
        """(T, 3) triangles, indices into the input points (orientation not normalised)."""
        if len(self) < 3 or self.step_rad <= 0.0:
            return np.zeros((0, 3), dtype=np.intp)
        tri = _zip_adjacent_rings(self.azimuth, self.rank)
        ok = np.ones(tri.shape[0], dtype=bool)
        for a, b in ((0, 1), (1, 2), (2, 0)):
            ok &= self.joined(tri[:, a], tri[:, b])
        out: IntArray = self.index[tri[ok]]
        return out

    def normals(self, half_width: int = _NORMAL_HALF_WIDTH) -> FloatArray:
        """Surface normals by principal components over a patch of the range image.

        The patch of a point holds the points up to ``half_width`` azimuth steps away on its own ring and
        on the rings just above and below, as far as they are joined to it (same surface): ~1.6° by 4° on
        a VLP-16. Normals of single triangles are useless on such a scan, whose ring neighbours are ~20
        times closer than its ring spacing and barely farther apart than the range noise.

        Parameters
        ----------
        half_width
            Azimuth steps either side.

        Returns
        -------
        (M, 3) unit normals (M: the points the range image was built from, input order), LiDAR frame,
        turned towards the sensor; NaN where the patch is (nearly) a line: a surface crossed by one
        ring only, or the patch has fewer than 3 points.
        """
        m = len(self)
        n_in = int(self.index.max()) + 1 if m else 0
        out = np.full((n_in, 3), np.nan)
        if m < 3 or self.step_rad <= 0.0:
            return out
        points = self.unit * self.range_m[:, None]
        joined_next = np.zeros(m, dtype=bool)  # point i and i + 1: one ring, one surface
        a, b, ok = self.joined_neighbours(3)
        joined_next[a[ok]] = True
        # runs of joined points along a ring, and each point's run bounds
        run_start = np.flatnonzero(np.concatenate([[True], ~joined_next[:-1]]))
        run_of = np.cumsum(np.concatenate([[True], ~joined_next[:-1]])) - 1
        first_of = run_start[run_of]
        last_of = np.concatenate([run_start[1:], [m]])[run_of] - 1
        # window sums from prefix sums of the coordinates and their products
        products = np.column_stack([points[:, i] * points[:, j] for i, j in _PAIRS])
        prefix1 = np.concatenate([np.zeros((1, 3)), np.cumsum(points, axis=0)])
        prefix2 = np.concatenate([np.zeros((1, 6)), np.cumsum(products, axis=0)])
        centres = [np.arange(m)]
        for kind in (0, 1):
            a, b, ok = self.joined_neighbours(kind)
            other = np.full(m, -1, dtype=np.intp)
            other[a[ok]] = b[ok]
            centres.append(other)
        if self.compiled:
            normal = np.empty((m, 3))
            surfaces.patch_normals_kernel(
                points, prefix1, prefix2, first_of, last_of, np.stack(centres), half_width, _PLANARITY, normal
            )
            out[self.index] = normal
            return out
        total = np.zeros(m)
        first = np.zeros((m, 3))
        second6 = np.zeros((m, 6))
        for centre in centres:
            has = centre >= 0
            c = np.maximum(centre, 0)
            lo = np.maximum(c - half_width, first_of[c])
            hi = np.minimum(c + half_width, last_of[c]) + 1
            total += np.where(has, hi - lo, 0)
            first += np.where(has[:, None], prefix1[hi] - prefix1[lo], 0.0)
            second6 += np.where(has[:, None], prefix2[hi] - prefix2[lo], 0.0)
        second = second6[:, _SYMMETRIC]
        with np.errstate(invalid="ignore", divide="ignore"):
            mean = first / total[:, None]
            cov = second / total[:, None, None] - mean[:, :, None] * mean[:, None, :]
        good = total >= 3
        eigenvalues, normal = smallest_eigenvector(np.where(good[:, None, None], cov, np.eye(3)))
        # a line-like patch (one ring) has two small eigenvalues: its normal is undetermined
        good &= eigenvalues[:, 1] > _PLANARITY * eigenvalues[:, 2]
        normal *= np.where(np.einsum("ij,ij->i", normal, points) > 0.0, -1.0, 1.0)[:, None]
        out[self.index[good]] = normal[good]
        return out

    def neighbours(self, kind: int) -> tuple[IntArray, IntArray]:
        """Sorted points ``a`` and their neighbour ``b`` in one direction of the range image.

        ``kind`` 0 / 1: the ring below / above (nearest azimuth); 2 / 3: the previous / next point of the
        same ring. Only neighbours within ``max_gap_rad`` in azimuth are returned.
        """
        a, b, _ = self.joined_neighbours(kind)
        return a, b

    def joined_neighbours(self, kind: int) -> tuple[IntArray, IntArray, BoolArray]:
        """:meth:`neighbours` and whether each pair is :meth:`joined` (computed once per direction)."""
        if kind not in self._pairs:
            a, b = self._neighbours(kind)
            self._pairs[kind] = (a, b, self.joined(a, b))
        return self._pairs[kind]

    def _neighbours(self, kind: int) -> tuple[IntArray, IntArray]:
        m = len(self)
        if kind in (0, 1):
            direction = 2 * kind - 1
            key = self.rank * 8.0 + self.azimuth
            target = (self.rank + direction) * 8.0 + self.azimuth
            j = np.clip(np.searchsorted(key, target), 1, max(m - 1, 1))
            cand = np.where(np.abs(key[j] - target) < np.abs(key[j - 1] - target), j, j - 1)
            a = np.flatnonzero(self.rank[cand] == self.rank + direction)
            b = cand[a]
        elif kind in (2, 3):
            direction = 2 * kind - 5
            a = np.arange(max(0, -direction), m - max(0, direction))
            b = a + direction
            same = self.rank[a] == self.rank[b]
            a, b = a[same], b[same]
        else:
            raise ValueError(f"kind must be 0, 1, 2 or 3, got {kind}")
        close = np.abs(self.azimuth[a] - self.azimuth[b]) <= self.max_gap_rad
        return a[close], b[close]


def triangulate_rings(
    points_lidar: npt.ArrayLike,
    ring: npt.ArrayLike,
    options: MeshOptions | None = None,
    *,
    seam_azimuth_rad: float = math.pi,
) -> IntArray:
    """Triangles of a multi-ring scan, built in its range image (see :class:`RangeImage`).

    Parameters
    ----------
    points_lidar
        (N, 3) points in the LiDAR frame (the sensor at the origin), metres.
    ring
        (N,) laser index of each point.
    options
        Continuity thresholds (module notes).
    seam_azimuth_rad
        Azimuth where the sweep is cut open.

    Returns
    -------
    (T, 3) indices into ``points_lidar``, each row one triangle.

    Examples
    --------
    >>> az = np.deg2rad(np.arange(0.0, 1.0, 0.2))
    >>> el = np.deg2rad([0.0, 2.0])
    >>> A, E = np.meshgrid(az, el)
    >>> pts = 5.0 * np.column_stack([np.cos(E.ravel()) * np.cos(A.ravel()),
    ...                              np.cos(E.ravel()) * np.sin(A.ravel()), np.sin(E.ravel())])
    >>> triangulate_rings(pts, np.repeat([0, 1], az.size)).shape
    (8, 3)
    """
    return RangeImage.from_points(points_lidar, ring, options, seam_azimuth_rad=seam_azimuth_rad).triangles()


def _ring_ranks(ring: IntArray, elevation: FloatArray) -> tuple[IntArray, FloatArray]:
    """Rank of every point's ring when the rings are ordered by mean elevation, and those elevations."""
    ids, inverse = np.unique(ring, return_inverse=True)
    mean_elevation = np.bincount(inverse, weights=elevation) / np.bincount(inverse)
    order = np.argsort(mean_elevation, kind="stable")
    rank = np.empty(ids.size, dtype=np.intp)
    rank[order] = np.arange(ids.size)
    out: IntArray = rank[inverse]
    return out, mean_elevation[order]


def _zip_adjacent_rings(azimuth: FloatArray, rank: IntArray) -> IntArray:
    """Zipper triangulation of every pair of adjacent rings (indices into the sorted points).

    The points of ring ``k`` take part in the strip ``(k - 1, k)`` as its upper side and in the strip
    ``(k, k + 1)`` as its lower side. In each strip, points are merged by azimuth; every point closes the
    triangle (itself, the previous point of its own ring, the latest point of the other ring).
    """
    n = azimuth.size
    n_rank = int(rank.max()) + 1 if n else 0
    if n_rank < 2:
        return np.zeros((0, 3), dtype=np.intp)
    idx = np.arange(n)
    lower = rank < n_rank - 1  # lower side of strip `rank`
    upper = rank > 0  # upper side of strip `rank - 1`
    point = np.concatenate([idx[lower], idx[upper]])
    strip = np.concatenate([rank[lower], rank[upper] - 1])
    side = np.concatenate([np.zeros(int(lower.sum()), np.intp), np.ones(int(upper.sum()), np.intp)])
    order = np.lexsort((side, azimuth[point], strip))
    point, strip, side = point[order], strip[order], side[order]
    pos = np.arange(point.size)
    start = np.searchsorted(strip, strip, side="left")  # first entry of each entry's strip
    # latest entry of each side strictly before every entry (-1: none)
    before = [
        np.concatenate([[-1], np.maximum.accumulate(np.where(side == s, pos, -1))[:-1]]) for s in (0, 1)
    ]
    same = np.where(side == 0, before[0], before[1])
    other = np.where(side == 0, before[1], before[0])
    valid = (same >= start) & (other >= start)
    tri = np.column_stack([pos[valid], same[valid], other[valid]])
    out: IntArray = point[tri]
    return out


def _continuous(
    range_a: FloatArray, range_b: FloatArray, unit_a: FloatArray, unit_b: FloatArray, opts: MeshOptions
) -> BoolArray:
    """Whether two samples can lie on one surface seen at an incidence below ``max_incidence_deg``."""
    # Angle between the rays, accurate for tiny angles: 2 asin(|a − b| / 2).
    chord = np.linalg.norm(unit_a - unit_b, axis=1)
    alpha = 2.0 * np.arcsin(np.clip(chord / 2.0, 0.0, 1.0))
    theta_max = math.radians(opts.max_incidence_deg)
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.where(alpha < theta_max, np.cos(theta_max - alpha) / math.cos(theta_max), np.inf)
    near = np.minimum(range_a, range_b)
    far = np.maximum(range_a, range_b)
    ok: BoolArray = far <= near * ratio + opts.noise_slack_m
    return ok


def smallest_eigenvector(matrices: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Eigenvalues and the eigenvector of the smallest one of symmetric 3×3 matrices, in closed form.

    Eigenvalues by the trigonometric solution of the characteristic cubic (exact for symmetric
    matrices); the eigenvector as the largest cross product of two rows of ``A − λ_min I``. About 50 times
    faster than ``np.linalg.eigh`` on many small matrices.

    Parameters
    ----------
    matrices
        (N, 3, 3) symmetric matrices.

    Returns
    -------
    eigenvalues
        (N, 3) ascending.
    vector
        (N, 3) unit eigenvectors of the smallest eigenvalue (sign arbitrary); any unit vector where that
        eigenvalue is not simple.
    """
    A = matrices
    a00, a11, a22 = A[:, 0, 0], A[:, 1, 1], A[:, 2, 2]
    a01, a02, a12 = A[:, 0, 1], A[:, 0, 2], A[:, 1, 2]
    q = (a00 + a11 + a22) / 3.0
    off = a01 * a01 + a02 * a02 + a12 * a12
    p = np.sqrt(((a00 - q) ** 2 + (a11 - q) ** 2 + (a22 - q) ** 2 + 2.0 * off) / 6.0)
    with np.errstate(invalid="ignore", divide="ignore"):
        b00, b11, b22 = (a00 - q) / p, (a11 - q) / p, (a22 - q) / p
        b01, b02, b12 = a01 / p, a02 / p, a12 / p
    det = b00 * (b11 * b22 - b12 * b12) - b01 * (b01 * b22 - b12 * b02) + b02 * (b01 * b12 - b11 * b02)
    phi = np.arccos(np.clip(np.nan_to_num(det / 2.0), -1.0, 1.0)) / 3.0
    largest = q + 2.0 * p * np.cos(phi)
    smallest = q + 2.0 * p * np.cos(phi + 2.0 * math.pi / 3.0)
    middle = 3.0 * q - largest - smallest
    eigenvalues = np.column_stack([smallest, middle, largest])
    rows = A - smallest[:, None, None] * np.eye(3)
    candidates = np.stack(
        [
            np.cross(rows[:, 0], rows[:, 1]),
            np.cross(rows[:, 0], rows[:, 2]),
            np.cross(rows[:, 1], rows[:, 2]),
        ],
        axis=1,
    )
    norms = np.linalg.norm(candidates, axis=2)
    best = np.argmax(norms, axis=1)
    vector = candidates[np.arange(A.shape[0]), best]
    length = norms[np.arange(A.shape[0]), best]
    with np.errstate(invalid="ignore", divide="ignore"):
        vector = np.where(length[:, None] > 0.0, vector / length[:, None], np.array([0.0, 0.0, 1.0]))
    return eigenvalues, vector


def vertex_normals(points: npt.ArrayLike, triangles: npt.ArrayLike) -> FloatArray:
    """Unit normals at the vertices of a triangle mesh: area-weighted means of the adjacent faces.

    Face normals are oriented towards the origin of ``points``' frame (the LiDAR), so that faces of
    either winding add up.

    Parameters
    ----------
    points
        (N, 3) vertices, metres.
    triangles
        (T, 3) vertex indices.

    Returns
    -------
    (N, 3) unit normals facing the origin; NaN rows for vertices of no (non-degenerate) triangle.
    """
    P = check_points(points, "points", finite=False)
    tri = np.asarray(triangles, dtype=np.intp).reshape(-1, 3)
    if tri.size and (tri.min() < 0 or tri.max() >= P.shape[0]):
        raise ValueError(f"triangle indices must lie in [0, {P.shape[0]}), got [{tri.min()}, {tri.max()}]")
    a, b, c = P[tri[:, 0]], P[tri[:, 1]], P[tri[:, 2]]
    face = np.cross(b - a, c - a)  # its length is twice the area: area weighting for free
    centroid = (a + b + c) / 3.0
    face *= np.where(np.einsum("ij,ij->i", face, centroid) > 0.0, -1.0, 1.0)[:, None]
    acc = np.zeros_like(P)
    for k in range(3):
        np.add.at(acc, tri[:, k], face)
    norm = np.linalg.norm(acc, axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        out: FloatArray = acc / norm[:, None]
    out[~(norm > 0.0)] = np.nan
    return out
