"""A circle grid pattern's layout on the square lattice of its nearest neighbours, and its symmetries.

In the frame where an imaged circle is a circle of radius 2 (its ellipse's covariance whitened), a
neighbour of the pattern lies at ``4 · neighbour distance / diameter`` (8 for 0.08 m / 0.04 m) whatever
the perspective (to first order): the detector finds lattices, not grids
(:mod:`thermomap.detect.circle_lattice`). Here the pattern's side of it: the integer lattice coordinates
of its circles (:func:`pattern_lattice`), the placements of a found lattice on them under the 8
lattice symmetries (:func:`lattice_placements`), and the pattern's own symmetries
(:func:`pattern_symmetries`, :func:`symmetry_signs`), the orderings a detection cannot tell apart.
"""

from __future__ import annotations

import functools

import numpy as np
import numpy.typing as npt

from thermomap.targets import CircleGridPattern

__all__ = ["lattice_placements", "pattern_lattice", "pattern_symmetries", "symmetry_signs"]

IntArray = npt.NDArray[np.intp]

# The 8 symmetries of the square lattice: 4 rotations, then 4 mirrors.
_D4 = np.array(
    [
        [[1, 0], [0, 1]],
        [[0, -1], [1, 0]],
        [[-1, 0], [0, -1]],
        [[0, 1], [-1, 0]],
        [[1, 0], [0, -1]],
        [[0, 1], [1, 0]],
        [[-1, 0], [0, 1]],
        [[0, -1], [-1, 0]],
    ],
    dtype=np.int64,
)
# Lattice sites are hashed as one integer each: (x + _KEY / 2) · _KEY + (y + _KEY / 2).
_KEY = 1 << 20


def pattern_lattice(pattern: CircleGridPattern) -> npt.NDArray[np.int64]:
    """(N, 2) integer coordinates of the pattern's circles on the square lattice of nearest neighbours.

    A symmetric grid's lattice is ``(column, row)``; an asymmetric grid's nearest neighbours lie along the
    diagonals, so its lattice axes are ``(s, s)`` and ``(−s, s)``: ``((x + y) / 2s, (y − x) / 2s)``.
    Rows follow :meth:`CircleGridPattern.object_points`.
    """
    cols, rows = pattern.grid
    grid_col, grid_row = np.meshgrid(np.arange(cols), np.arange(rows))
    col, row = grid_col.ravel(), grid_row.ravel()
    if pattern.kind == "circles_symmetric":
        return np.column_stack([col, row]).astype(np.int64)
    x = 2 * col + row % 2
    return np.column_stack([(x + row) // 2, (row - x) // 2]).astype(np.int64)


def _keys(sites: npt.NDArray[np.int64]) -> npt.NDArray[np.int64]:
    """One integer key per lattice site (..., 2)."""
    return np.asarray((sites[..., 0] + _KEY // 2) * _KEY + (sites[..., 1] + _KEY // 2), dtype=np.int64)


def lattice_placements(
    found_sites: npt.NDArray[np.int64], pattern_sites: npt.NDArray[np.int64]
) -> tuple[int, list[npt.NDArray[np.intp]]]:
    """Best placements of lattice sites ``found_sites`` (n, 2) onto the pattern's ``pattern_sites`` (N, 2).

    A placement is one of the 8 lattice symmetries followed by a translation. Returns the largest number
    of found sites that land on pattern sites and, per placement reaching it, the (n,) pattern index of
    each found site (−1 off the pattern).
    """
    pattern_keys = _keys(pattern_sites)
    order = np.argsort(pattern_keys)
    sorted_keys = pattern_keys[order]
    best = 0
    results: list[npt.NDArray[np.intp]] = []
    for g in _D4:
        moved = found_sites @ g.T
        diffs = _keys(pattern_sites[:, None, :] - moved[None, :, :]).ravel()
        values, counts = np.unique(diffs, return_counts=True)
        top = int(counts.max())
        if top < best:
            continue
        for key in values[counts == top]:
            t = np.array([key // _KEY - _KEY // 2, key % _KEY - _KEY // 2])
            k = _keys(moved + t)
            pos = np.clip(np.searchsorted(sorted_keys, k), 0, len(sorted_keys) - 1)
            index = np.where(sorted_keys[pos] == k, order[pos], -1).astype(np.intp)
            if top > best:
                best, results = top, []
            results.append(index)
    return best, results


def pattern_symmetries(pattern: CircleGridPattern) -> IntArray:
    """(K, N) permutations ``π`` that map the pattern onto itself, the identity first (read-only).

    If ``centres[a]`` images pattern point ``a``, so does ``centres[π[a]]`` under another homography (the
    pattern composed with its symmetry): these are the orderings a detection cannot tell apart.
    """
    return _symmetries(pattern)[0]


def symmetry_signs(pattern: CircleGridPattern) -> npt.NDArray[np.int8]:
    """(K,) sign of the determinant of each of :func:`pattern_symmetries` (−1: a mirror), read-only."""
    return _symmetries(pattern)[1]


@functools.lru_cache(maxsize=32)
def _symmetries(pattern: CircleGridPattern) -> tuple[IntArray, npt.NDArray[np.int8]]:
    """The permutations of :func:`pattern_symmetries` and the sign of each one's determinant (−1: mirror)."""
    lattice = pattern_lattice(pattern)
    count, placements = lattice_placements(lattice, lattice)
    perms = [np.argsort(p) for p in placements if count == lattice.shape[0]]
    identity = np.arange(lattice.shape[0])
    unique = {tuple(p.tolist()) for p in perms}
    rest = sorted(p for p in unique if p != tuple(identity.tolist()))
    out = np.asarray([identity.tolist(), *rest], dtype=np.intp)
    xy = pattern.object_points()[:, :2]
    A = np.column_stack([xy, np.ones(len(xy))])
    signs = np.empty(out.shape[0], dtype=np.int8)
    for k, perm in enumerate(out):  # the affine map taking each point to its image: exact
        coef, *_ = np.linalg.lstsq(A, xy[perm], rcond=None)
        signs[k] = 1 if np.linalg.det(coef[:2].T) > 0 else -1
    out.setflags(write=False)
    signs.setflags(write=False)
    return out, signs
