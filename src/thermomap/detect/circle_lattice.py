"""Step 3 of :func:`~thermomap.detect.circles.detect_circle_grids`: lattices grown over the blobs.

In the frame where a blob's ellipse is a circle of radius 2 (its covariance whitened), a neighbour of the
pattern lies at ``4 · neighbour distance / diameter`` (8 for 0.08 m / 0.04 m) whatever the perspective
(to first order). A grid grows from a blob and two perpendicular whitened neighbours (the nearest pair:
a diagonal pair spans every other circle, and is caught by the circles at its cell centres), predicting
each next site with a homography of the sites found so far; where no blob is there, the image is probed
for a circle of the predicted shape. The lattice is then matched to the pattern's layout
(:mod:`thermomap.detect.circle_layout`).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from thermomap.detect.circle_blobs import Blobs
from thermomap.detect.homography import apply_homography, fit_homography, homography_jacobians

__all__ = ["Lattice", "LatticeGrowth", "Probe", "lattice_seeds"]

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.intp]
BoolArray = npt.NDArray[np.bool_]

_STEPS = np.array([[1, 0], [-1, 0], [0, 1], [0, -1]], dtype=np.int64)


@dataclass(frozen=True, eq=False)
class Lattice:
    """Circles found on a square lattice of image sites.

    Attributes
    ----------
    sites
        (n, 2) lattice coordinates.
    blobs
        (n,) blob indices, −1 for a circle found by probing the image at a predicted site.
    centres
        (n, 2) pixels.
    """

    sites: npt.NDArray[np.int64]
    blobs: IntArray
    centres: FloatArray

    @property
    def used_blobs(self) -> IntArray:
        """Indices of the blobs on the lattice (the probed circles left out)."""
        return np.asarray(self.blobs[self.blobs >= 0])


Probe = Callable[[FloatArray, FloatArray], FloatArray]
"""``probe(guesses (F, 2), frames (F, 2, 2)) -> (F, 2)`` circle centres near the guesses, NaN where none."""


def _normalised_shapes(covariances: FloatArray) -> FloatArray:
    """(B, 3) log-Euclidean coordinates of the shape (covariance scaled to unit determinant)."""
    lam, vec = np.linalg.eigh(covariances)
    log_lam = np.log(np.maximum(lam, 1e-12))
    log_lam -= log_lam.mean(axis=1, keepdims=True)
    logm = np.einsum("bij,bj,bkj->bik", vec, log_lam, vec)
    return np.column_stack([logm[:, 0, 0], math.sqrt(2.0) * logm[:, 0, 1], logm[:, 1, 1]])


def lattice_seeds(
    blobs: Blobs, whitened_neighbour_distance: float, tolerance: float
) -> list[tuple[int, int, int]]:
    """Seeds (i, j, k): blob i and two whitened neighbours at the lattice distance, nearly perpendicular.

    Parameters
    ----------
    blobs
        The image's blobs.
    whitened_neighbour_distance
        Distance of neighbouring circles in the frame where a blob's ellipse is a circle of radius 2.
    tolerance
        Relative tolerance on that distance.

    Returns
    -------
    list of (int, int, int)
        Blob indices, the seeds with the most candidate neighbours first.
    """
    c = blobs.centres_uv
    n = c.shape[0]
    if n < 3:
        return []
    avg = 0.5 * (blobs.covariances[:, None] + blobs.covariances[None, :])
    inv = np.linalg.inv(avg)
    d = c[None, :, :] - c[:, None, :]
    whitened2 = np.einsum("ijk,ijkl,ijl->ij", d, inv, d)
    dist = np.sqrt(np.maximum(whitened2, 0.0))
    shapes = _normalised_shapes(blobs.covariances)
    shape_gap = np.linalg.norm(shapes[:, None] - shapes[None, :], axis=2)
    size = np.sqrt(np.linalg.det(blobs.covariances))
    size_ratio = np.abs(np.log(size[:, None] / size[None, :]))
    near = (
        (np.abs(dist / whitened_neighbour_distance - 1.0) < tolerance)
        & (shape_gap < 0.5)
        & (size_ratio < math.log(2.0))
    )
    np.fill_diagonal(near, False)
    # whitening of blob i: maps its ellipse to a circle, so lattice steps become orthogonal and equal
    lam, vec = np.linalg.eigh(blobs.covariances)
    white = np.einsum("bij,bj,bkj->bik", vec, 1.0 / np.sqrt(lam), vec)
    seeds: list[tuple[float, int, int, int]] = []
    for i in np.argsort(-blobs.contrast):
        nb = np.flatnonzero(near[i])
        if nb.size < 2:
            continue
        w = (white[i] @ d[i, nb].T).T
        w /= np.linalg.norm(w, axis=1, keepdims=True)
        cos = np.abs(w @ w.T)
        a, b = np.nonzero(np.triu(cos < 0.3, 1))
        if a.size == 0:
            continue
        # the nearest perpendicular pair: lattice steps, not diagonals (√2 farther)
        best = int(np.argmin(dist[i, nb[a]] + dist[i, nb[b]]))
        seeds.append((-float(nb.size), int(i), int(nb[a[best]]), int(nb[b[best]])))
    seeds.sort(key=lambda s: s[0])
    return [(i, j, k) for _, i, j, k in seeds]


def _frontier(sites: npt.NDArray[np.int64], failed: set[tuple[int, int]], span: int) -> npt.NDArray[np.int64]:
    """Empty 4-neighbours of ``sites`` not known to be empty, keeping the lattice within ``span``."""
    taken = set(map(tuple, sites.tolist())) | failed
    lo, hi = sites.min(axis=0), sites.max(axis=0)
    out = sorted(
        {
            (x, y)
            for x, y in (sites[:, None, :] + _STEPS[None]).reshape(-1, 2).tolist()
            if (x, y) not in taken
            and max(hi[0], x) - min(lo[0], x) < span
            and max(hi[1], y) - min(lo[1], y) < span
        }
    )
    return np.array(out, dtype=np.int64).reshape(-1, 2)


@dataclass(frozen=True, eq=False)
class LatticeGrowth:
    """How lattices grow over the blobs of one image.

    Attributes
    ----------
    centres_uv
        (B, 2) the blobs' centres, pixels.
    span
        Largest extent of a lattice along either axis, in sites.
    tolerance
        Search radius around a predicted site, as a fraction of the local lattice step.
    probe
        Finds circles in the image where no blob is.
    radius_lattice
        The circles' radius in lattice steps: the predicted shape a probe looks for.
    """

    centres_uv: FloatArray
    span: int
    tolerance: float
    probe: Probe
    radius_lattice: float

    def grow(self, seed: tuple[int, int, int], available: BoolArray) -> Lattice:
        """Grow a lattice from a seed over the ``available`` blobs.

        It is regrown on the lattice √2 finer if the seed's steps were diagonals.
        """
        lattice = self._grow_once(seed, available)
        finer = self._finer_seed(lattice, available)
        if finer is None:
            return lattice
        return self._grow_once(finer, available)

    def _finer_seed(self, lattice: Lattice, available: BoolArray) -> tuple[int, int, int] | None:
        """A seed on the lattice √2 finer when blobs sit at the centres of the lattice's cells, else None.

        Two diagonal steps of a square grid are perpendicular and of equal length too; the lattice they span
        holds every other circle, and the circles it misses sit at its cell centres.
        """
        tol, centres = self.tolerance, self.centres_uv
        S = lattice.sites
        if S.shape[0] < 4:
            return None
        keys = set(map(tuple, S.tolist()))
        corners = [
            (int(x), int(y)) for x, y in S.tolist() if {(x + 1, y), (x, y + 1), (x + 1, y + 1)} <= keys
        ]
        free = available.copy()
        free[lattice.used_blobs] = False
        cand = np.flatnonzero(free)
        if not corners or cand.size == 0:
            return None
        H = fit_homography(S.astype(np.float64), lattice.centres)
        cells = np.array(corners, dtype=np.float64) + 0.5
        pred = apply_homography(H, cells)
        step = np.linalg.norm(
            apply_homography(H, cells + np.array([0.5, 0.5])) - pred, axis=1
        )  # half a diagonal = finer step
        dist = np.linalg.norm(pred[:, None, :] - centres[cand][None], axis=2)
        if np.mean(dist.min(axis=1) < tol * step) < 0.4 or lattice.blobs[0] < 0:
            return None
        o = S[0].astype(np.float64)
        targets = apply_homography(H, o + np.array([[0.5, 0.5], [0.5, -0.5]]))
        d2 = np.linalg.norm(targets[:, None, :] - centres[cand][None], axis=2)
        j, k = cand[np.argmin(d2, axis=1)]
        if np.min(d2, axis=1).max() > tol * float(np.median(step)) or j == k:
            return None
        return int(lattice.blobs[0]), int(j), int(k)

    def _grow_once(self, seed: tuple[int, int, int], available: BoolArray) -> Lattice:
        """Grow a lattice from a seed, predicting each next site with a map fitted to the sites found so far.

        A predicted site takes the nearest free blob within ``tolerance`` steps (half that once six sites
        pin the map down); failing that, the image is probed there for a circle of the predicted shape,
        which finds circles merged with a neighbour or too uneven to be a blob.
        """
        tol, centres = self.tolerance, self.centres_uv
        sites = [(0, 0), (1, 0), (0, 1)]
        members = list(seed)
        positions = [centres[i] for i in seed]
        failed: set[tuple[int, int]] = set()
        free = available.copy()
        free[list(seed)] = False
        while True:
            S = np.array(sites, dtype=np.int64)
            H = fit_homography(S.astype(np.float64), np.array(positions))
            frontier = _frontier(S, failed, self.span)
            if frontier.shape[0] == 0:
                break
            F = frontier.astype(np.float64)
            pred = apply_homography(H, F)
            J = homography_jacobians(H, F)
            step = np.linalg.svd(J, compute_uv=False)[:, 1]  # the shorter lattice step, pixels
            radius = tol * step if len(sites) < 6 else 0.5 * tol * step
            cand = np.flatnonzero(free)
            best = np.full(len(F), -1, dtype=np.intp)
            if cand.size:
                dist = np.linalg.norm(pred[:, None, :] - centres[cand][None, :, :], axis=2)
                nearest = np.argmin(dist, axis=1)
                hit = dist[np.arange(len(F)), nearest] < radius
                best[hit] = cand[nearest[hit]]
            probed = np.full((len(F), 2), np.nan)
            miss = best < 0
            if miss.any():
                probed[miss] = self.probe(pred[miss], J[miss] * self.radius_lattice)
                far = np.linalg.norm(probed - pred, axis=1) >= tol * step
                probed[far] = np.nan
            added = False
            for f in range(len(F)):
                site = (int(frontier[f, 0]), int(frontier[f, 1]))
                if best[f] >= 0 and free[best[f]]:
                    sites.append(site)
                    members.append(int(best[f]))
                    positions.append(centres[best[f]])
                    free[best[f]] = False
                    added = True
                elif best[f] < 0 and np.isfinite(probed[f]).all():
                    sites.append(site)
                    members.append(-1)
                    positions.append(probed[f])
                    added = True
                elif best[f] < 0:
                    failed.add(site)
            if not added:
                break
        return Lattice(np.array(sites, dtype=np.int64), np.array(members, dtype=np.intp), np.array(positions))
