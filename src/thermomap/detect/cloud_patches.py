"""Planar patches grown from the straight scan-line pieces of adjacent rings.

Two pieces are neighbours when they lie on adjacent rings, overlap in azimuth and are close to each
other (at most a few ring spacings apart), or when they follow each other on one unbroken run of a
ring. Planes are handled as moments (count, sum, sum of outer products) of the pieces' points, so
testing a piece against a plane costs a 3×3 eigen-decomposition, not a pass over points, and every
test is batched.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from thermomap.detect.cloud_scan import ScanLines

__all__ = ["Patch", "PatchIndex", "PatchOptions", "grow_patches"]

logger = logging.getLogger(__name__)

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.intp]


@dataclass(frozen=True)
class PatchOptions:
    """How pieces are linked and grown into planar patches.

    Attributes
    ----------
    max_chord_m
        Longer pieces (walls, floor) never join a patch, metres.
    min_seed_chord_m
        Patches grow only from pieces at least this long, metres: a target is crossed by at least one
        ring over a good part of its width, while most clutter is small.
    piece_rms_m, patch_rms_m
        A piece joins a patch when its points' RMS distance to the patch's plane is at most
        ``piece_rms_m`` and the RMS of the plane refitted with it at most ``patch_rms_m``, metres.
        ``piece_rms_m`` allows for the ring-to-ring range offsets of a VLP-16 (up to 2 cm) on top
        of its range noise.
    link_min_m, link_factor
        Pieces of adjacent rings are neighbours when they are at most
        ``max(link_min_m, link_factor · range · Δelevation)`` apart, metres.
    max_turn_rad
        Linked pieces run within this angle of each other: two rings crossing one plane are nearly
        parallel there, while the pieces on either side of a fold turn.
    trim_points
        Points dropped at each end of a piece before its moments are taken: the first and last
        returns of a surface are often mixed with what lies behind.
    min_pieces
        Patches with fewer pieces are dropped.
    """

    max_chord_m: float = 1.2
    piece_rms_m: float = 0.03
    patch_rms_m: float = 0.02
    link_min_m: float = 0.1
    link_factor: float = 3.0
    min_seed_chord_m: float = 0.2
    max_turn_rad: float = float(np.deg2rad(30.0))
    trim_points: int = 2
    min_pieces: int = 2

    def __post_init__(self) -> None:
        for name in (
            "max_chord_m",
            "piece_rms_m",
            "patch_rms_m",
            "link_min_m",
            "link_factor",
            "max_turn_rad",
        ):
            if not getattr(self, name) > 0.0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)}")
        if not 0.0 <= self.min_seed_chord_m <= self.max_chord_m:
            raise ValueError(
                f"need 0 <= min_seed_chord_m <= max_chord_m, got {self.min_seed_chord_m} and {self.max_chord_m}"
            )
        if self.trim_points < 0 or self.min_pieces < 1:
            raise ValueError(
                f"need trim_points >= 0 and min_pieces >= 1, got {self.trim_points} and {self.min_pieces}"
            )


@dataclass(frozen=True, eq=False)
class Patch:
    """A set of scan-line pieces that lie on one plane.

    Attributes
    ----------
    pieces
        (Q,) piece ids into the :class:`~thermomap.detect.cloud_scan.ScanLines`.
    positions
        (K,) scan-order positions of the patch's points.
    ring_count
        Number of distinct rings among the pieces.
    normal
        (3,) unit normal of the least-squares plane through the (trimmed) pieces.
    rms_m
        RMS distance of the trimmed pieces from that plane, metres.
    """

    pieces: IntArray
    positions: IntArray
    ring_count: int
    normal: FloatArray
    rms_m: float


@dataclass(frozen=True, eq=False)
class PatchIndex:
    """Which patch each scan point belongs to.

    Attributes
    ----------
    owner
        (M,) patch number of each scan-order position, -1 for points in no patch.
    normals
        (Q, 3) unit normal of each patch.
    """

    owner: IntArray
    normals: FloatArray

    @classmethod
    def of(cls, scan: ScanLines, patches: list[Patch]) -> PatchIndex:
        owner = np.full(scan.points.shape[0], -1, dtype=np.intp)
        for k, patch in enumerate(patches):
            owner[patch.positions] = k
        normals = np.array([p.normal for p in patches]).reshape(-1, 3)
        return cls(owner, normals)

    def on_other_planes(
        self, positions: IntArray, normal: FloatArray, min_angle_rad: float
    ) -> npt.NDArray[np.bool_]:
        """(K,) True for the positions that belong to a patch turned more than ``min_angle_rad`` from ``normal``."""
        owner = self.owner[positions]
        inside = owner >= 0
        out = np.zeros(positions.size, dtype=bool)
        cos = np.abs(self.normals[owner[inside]] @ normal)
        out[inside] = cos < np.cos(min_angle_rad)
        return out


@dataclass(frozen=True, eq=False)
class _Moments:
    """Per-piece moments of the trimmed points: count (P,), sum (P, 3), sum of outer products (P, 3, 3)."""

    n: FloatArray
    s1: FloatArray
    s2: FloatArray


def grow_patches(scan: ScanLines, options: PatchOptions | None = None) -> list[Patch]:
    """Grow planar patches over the pieces of a scan.

    Every pair of neighbouring pieces is first tested on its own (the plane through both fits both,
    and they run in nearly the same direction); the pairs that pass link pieces into connected groups.
    A group whose single plane fits every one of its pieces is a patch as it stands (the common case:
    a target, a wall). The others (a plate chained to a box below it: two parallel ring traces always
    share a plane) are split RANSAC-like: the plane of the linked pair that fits the most points,
    refitted on them, takes its connected fitting pieces out of the group, and so on.

    Parameters
    ----------
    scan
        Scan lines from :func:`~thermomap.detect.cloud_scan.scan_lines`.
    options
        Linking and growing thresholds.

    Returns
    -------
    Patches with at least ``options.min_pieces`` pieces and one piece of at least
    ``options.min_seed_chord_m``, largest (most points) first. Each piece belongs to at most one patch.
    """
    opts = options or PatchOptions()
    p_count = scan.piece_count
    if p_count == 0:
        return []
    moments = _piece_moments(scan, opts.trim_points)
    centroid = moments.s1 / moments.n[:, None]
    cov = moments.s2 / moments.n[:, None, None] - centroid[:, :, None] * centroid[:, None, :]
    direction = np.linalg.eigh(cov)[1][:, :, 2]
    first, last = scan.points[scan.start], scan.points[scan.stop - 1]
    chord = np.abs(np.einsum("ij,ij->i", last - first, direction))
    eligible = (chord <= opts.max_chord_m) & (moments.n >= 2)
    edges = _candidate_edges(scan, centroid, direction, chord, eligible, opts)
    edges = edges[_pair_fits(edges, moments, direction, opts)]
    graph = coo_matrix((np.ones(edges.shape[0]), (edges[:, 0], edges[:, 1])), shape=(p_count, p_count))
    _, label = connected_components(graph, directed=False)

    groups = _split_by_label(label, eligible)
    seed_ok = eligible & (chord >= opts.min_seed_chord_m)
    groups = [g for g in groups if g.size >= opts.min_pieces and np.any(seed_ok[g])]
    flat = _groups_on_one_plane(groups, moments, opts)
    members_of = [g for g, ok in zip(groups, flat, strict=True) if ok]
    regrow = [g for g, ok in zip(groups, flat, strict=True) if not ok]
    for ids in regrow:
        members_of.extend(_split_group(ids, edges, moments, seed_ok, opts))

    patches = _patches(scan, members_of, moments)
    patches.sort(key=lambda p: -p.positions.size)
    logger.debug(
        "grow_patches: %d pieces, %d eligible, %d linked pairs, %d groups (%d split), %d patches",
        p_count,
        int(np.count_nonzero(eligible)),
        edges.shape[0],
        len(groups),
        len(regrow),
        len(patches),
    )
    return patches


def _patches(scan: ScanLines, members_of: list[IntArray], moments: _Moments) -> list[Patch]:
    if not members_of:
        return []
    n = np.array([moments.n[ids].sum() for ids in members_of])
    s1 = np.stack([moments.s1[ids].sum(axis=0) for ids in members_of])
    s2 = np.stack([moments.s2[ids].sum(axis=0) for ids in members_of])
    normal, _, rms = _batch_planes(n, s1, s2)
    rings = scan.piece_ring()
    return [
        Patch(
            pieces=ids,
            positions=scan.piece_positions(ids),
            ring_count=int(np.unique(rings[ids]).size),
            normal=normal[k],
            rms_m=float(rms[k]),
        )
        for k, ids in enumerate(members_of)
    ]


def _split_by_label(label: IntArray, keep: npt.NDArray[np.bool_]) -> list[IntArray]:
    """Ids of the kept items grouped by label (groups in label order, ids ascending)."""
    ids = np.flatnonzero(keep)
    order = np.argsort(label[ids], kind="stable")
    ids = ids[order]
    cuts = np.flatnonzero(np.diff(label[ids])) + 1
    return [g.astype(np.intp) for g in np.split(ids, cuts)] if ids.size else []


def _pair_fits(
    edges: IntArray, moments: _Moments, direction: FloatArray, opts: PatchOptions
) -> npt.NDArray[np.bool_]:
    """(E,) True where the plane through both pieces of a pair fits each of them (and they do not turn)."""
    if edges.shape[0] == 0:
        return np.zeros(0, dtype=bool)
    i, j = edges[:, 0], edges[:, 1]
    normal, offset, rms = _batch_planes(
        moments.n[i] + moments.n[j], moments.s1[i] + moments.s1[j], moments.s2[i] + moments.s2[j]
    )
    turn = np.arccos(np.clip(np.abs(np.einsum("ij,ij->i", direction[i], direction[j])), 0.0, 1.0))
    fit_i = _rms_to_planes(moments, i, normal, offset)
    fit_j = _rms_to_planes(moments, j, normal, offset)
    return np.asarray(
        (rms <= opts.patch_rms_m)
        & (np.maximum(fit_i, fit_j) <= opts.piece_rms_m)
        & (turn <= opts.max_turn_rad),
        dtype=bool,
    )


def _groups_on_one_plane(
    groups: list[IntArray], moments: _Moments, opts: PatchOptions
) -> npt.NDArray[np.bool_]:
    """(G,) whether each group's least-squares plane fits the group and each of its pieces."""
    if not groups:
        return np.zeros(0, dtype=bool)
    ids = np.concatenate(groups)
    owner = np.repeat(np.arange(len(groups)), [g.size for g in groups])
    g_count = len(groups)
    n = _weighted_count(owner, moments.n[ids], g_count)
    s1 = np.stack([_weighted_count(owner, moments.s1[ids, k], g_count) for k in range(3)], axis=1)
    s2 = np.stack(
        [_weighted_count(owner, moments.s2[ids, j, k], g_count) for j in range(3) for k in range(3)], axis=1
    ).reshape(g_count, 3, 3)
    normal, offset, rms = _batch_planes(n, s1, s2)
    fit = _rms_to_planes(moments, ids, normal[owner], offset[owner])
    worst = np.zeros(g_count)
    np.maximum.at(worst, owner, fit)
    return np.asarray((rms <= opts.patch_rms_m) & (worst <= opts.piece_rms_m), dtype=bool)


def _piece_moments(scan: ScanLines, trim: int) -> _Moments:
    """Moments of each piece's points without ``trim`` points at each end (kept when the piece is short)."""
    counts = scan.piece_counts()
    cut = np.where(counts >= 2 * trim + 3, trim, 0)
    lo, hi = scan.start + cut, scan.stop - cut
    lengths = hi - lo
    owner = np.repeat(np.arange(lo.size), lengths)
    pos = np.repeat(lo - np.cumsum(lengths) + lengths, lengths) + np.arange(int(lengths.sum()))
    p = scan.points[pos]
    n = lengths.astype(np.float64)
    s1 = np.stack([_weighted_count(owner, p[:, j], lo.size) for j in range(3)], axis=1)
    s2 = np.empty((lo.size, 3, 3))
    for j in range(3):
        for k in range(j, 3):
            s2[:, j, k] = s2[:, k, j] = _weighted_count(owner, p[:, j] * p[:, k], lo.size)
    return _Moments(n, s1, s2)


def _weighted_count(owner: IntArray, weights: FloatArray, size: int) -> FloatArray:
    """Sum of ``weights`` per owner id in ``[0, size)``."""
    return np.asarray(np.bincount(owner, weights, size), dtype=np.float64)


def _batch_planes(n: FloatArray, s1: FloatArray, s2: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Normals (B, 3), offsets (B,) and RMS residuals (B,) of the least-squares planes of B moment sets."""
    mean = s1 / n[:, None]
    cov = s2 / n[:, None, None] - mean[:, :, None] * mean[:, None, :]
    w, v = np.linalg.eigh(cov)
    normal = v[:, :, 0]
    return normal, np.einsum("ij,ij->i", normal, mean), np.sqrt(np.maximum(w[:, 0], 0.0))


def _candidate_edges(
    scan: ScanLines,
    centroid: FloatArray,
    direction: FloatArray,
    chord: FloatArray,
    eligible: npt.NDArray[np.bool_],
    opts: PatchOptions,
) -> IntArray:
    """(E, 2) pairs of eligible pieces that may lie on one surface.

    Pieces of adjacent rings pair when they overlap in azimuth and are close; consecutive pieces of
    one unbroken run always pair.
    """
    ring = scan.piece_ring()
    az_lo, az_hi = scan.azimuth_rad[scan.start], scan.azimuth_rad[scan.stop - 1]
    az_mid, az_half = (az_lo + az_hi) / 2.0, (az_hi - az_lo) / 2.0 + scan.azimuth_step_rad
    ids = np.flatnonzero(eligible)
    by_ring = {int(r): ids[ring[ids] == r] for r in np.unique(ring[ids])}
    lower_parts, upper_parts = [], []
    for r, lower in by_ring.items():
        upper = by_ring.get(r + 1)
        if upper is None:
            continue
        d_az = (az_mid[lower][:, None] - az_mid[upper][None, :] + np.pi) % (2.0 * np.pi) - np.pi
        li, ui = np.nonzero(np.abs(d_az) <= az_half[lower][:, None] + az_half[upper][None, :])
        lower_parts.append(lower[li])
        upper_parts.append(upper[ui])
    cross = np.zeros((0, 2), dtype=np.intp)
    if lower_parts:
        lo, up = np.concatenate(lower_parts), np.concatenate(upper_parts)
        gap = np.minimum(
            _distance_to_segment(centroid[up], centroid[lo], direction[lo], chord[lo]),
            _distance_to_segment(centroid[lo], centroid[up], direction[up], chord[up]),
        )
        rng_m = np.linalg.norm(centroid, axis=1)
        elevation = np.arcsin(np.clip(centroid[:, 2] / np.maximum(rng_m, 1e-12), -1.0, 1.0))
        limit = np.maximum(
            opts.link_min_m,
            opts.link_factor * (rng_m[lo] + rng_m[up]) / 2.0 * np.abs(elevation[lo] - elevation[up]),
        )
        close = gap <= limit
        cross = np.stack((lo[close], up[close]), axis=1)
    same_run = np.flatnonzero((scan.run[1:] == scan.run[:-1]) & eligible[1:] & eligible[:-1])
    return np.concatenate((cross, np.stack((same_run, same_run + 1), axis=1)), axis=0).astype(np.intp)


def _distance_to_segment(
    points: FloatArray, centre: FloatArray, direction: FloatArray, length: FloatArray
) -> FloatArray:
    """(K,) distance of each point (K, 3) from its segment ``centre ± length/2 · direction`` (K, 3), (K,)."""
    rel = points - centre
    along = np.clip(np.einsum("ij,ij->i", rel, direction), -length / 2.0, length / 2.0)
    return np.asarray(np.linalg.norm(rel - along[:, None] * direction, axis=1), dtype=np.float64)


def _split_group(
    ids: IntArray, edges: IntArray, moments: _Moments, seed_ok: npt.NDArray[np.bool_], opts: PatchOptions
) -> list[IntArray]:
    """Split a group of linked pieces that do not share one plane into patches, RANSAC-like.

    The hypotheses are the planes of the group's linked pairs; the best is the one whose fitting
    pieces hold the most points. It is refitted on them (twice), its pieces restricted to those
    connected to the hypothesis pair, thinned until their common plane is within ``patch_rms_m``,
    and taken out of the group; repeated while linked pairs remain.
    """
    p_count = moments.n.size
    remaining = np.zeros(p_count, dtype=bool)
    remaining[ids] = True
    group_edges = edges[remaining[edges[:, 0]] & remaining[edges[:, 1]]]
    patches: list[IntArray] = []
    while True:
        live = group_edges[remaining[group_edges[:, 0]] & remaining[group_edges[:, 1]]]
        # Patches need a seed piece: without one left, nothing more would be kept.
        if live.shape[0] == 0 or not np.any(seed_ok[remaining]):
            return patches
        rem = np.flatnonzero(remaining)
        i, j = live[:, 0], live[:, 1]
        normal, offset, _ = _batch_planes(
            moments.n[i] + moments.n[j], moments.s1[i] + moments.s1[j], moments.s2[i] + moments.s2[j]
        )
        fits = _rms_matrix(moments, rem, normal, offset) <= opts.piece_rms_m
        best = int(np.argmax(fits.astype(np.float64) @ moments.n[rem]))
        members = rem[fits[best]]
        for _ in range(2):
            plane_n, plane_d, _ = _batch_planes(
                moments.n[members].sum(keepdims=True),
                moments.s1[members].sum(axis=0, keepdims=True),
                moments.s2[members].sum(axis=0, keepdims=True),
            )
            refit = rem[_rms_matrix(moments, rem, plane_n, plane_d)[0] <= opts.piece_rms_m]
            if refit.size < 2:
                break
            members = refit
        members = _connected_to(int(live[best, 0]), np.union1d(members, live[best]), group_edges)
        members = _thinned(members, moments, opts.patch_rms_m)
        remaining[members] = False
        remaining[live[best]] = False
        if members.size >= opts.min_pieces and np.any(seed_ok[members]):
            patches.append(members)


def _connected_to(root: int, members: IntArray, edges: IntArray) -> IntArray:
    """The members connected to ``root`` through edges between members."""
    size = int(max(edges.max(initial=0), members.max(initial=0), root)) + 1
    member = np.zeros(size, dtype=bool)
    member[members] = True
    inner = edges[member[edges[:, 0]] & member[edges[:, 1]]]
    reached = np.zeros(size, dtype=bool)
    reached[root] = True
    count = 1
    while True:
        hit = reached[inner[:, 0]] | reached[inner[:, 1]]
        reached[inner[hit].ravel()] = True
        new = int(np.count_nonzero(reached))
        if new == count:
            return np.flatnonzero(reached).astype(np.intp)
        count = new


def _thinned(members: IntArray, moments: _Moments, patch_rms_m: float) -> IntArray:
    """Drop the worst-fitting piece until the members' common plane has RMS <= ``patch_rms_m``."""
    while members.size > 2:
        normal, offset, rms = _batch_planes(
            moments.n[members].sum(keepdims=True),
            moments.s1[members].sum(axis=0, keepdims=True),
            moments.s2[members].sum(axis=0, keepdims=True),
        )
        if rms[0] <= patch_rms_m:
            break
        worst = int(np.argmax(_rms_matrix(moments, members, normal, offset)[0]))
        members = np.delete(members, worst)
    return members


def _rms_matrix(moments: _Moments, ids: IntArray, normal: FloatArray, offset: FloatArray) -> FloatArray:
    """(H, R) RMS distance of the trimmed points of pieces ``ids`` (R,) from H planes ``normal · p = offset``."""
    quad = np.einsum("hi,rij,hj->hr", normal, moments.s2[ids], normal)
    lin = normal @ moments.s1[ids].T
    n = moments.n[ids][None, :]
    ms = (quad - 2.0 * offset[:, None] * lin + offset[:, None] ** 2 * n) / n
    return np.asarray(np.sqrt(np.maximum(ms, 0.0)), dtype=np.float64)


def _rms_to_planes(moments: _Moments, ids: IntArray, normal: FloatArray, offset: FloatArray) -> FloatArray:
    """RMS distance of each piece's trimmed points from its plane ``normal[b] · p = offset[b]``.

    ``ids`` (B,) pieces, ``normal`` (B, 3), ``offset`` (B,); computed from the pieces' moments.
    """
    quad = np.einsum("bi,bij,bj->b", normal, moments.s2[ids], normal)
    lin = np.einsum("bi,bi->b", moments.s1[ids], normal)
    n = moments.n[ids]
    return np.asarray(
        np.sqrt(np.maximum(quad - 2.0 * offset * lin + offset**2 * n, 0.0) / n), dtype=np.float64
    )
