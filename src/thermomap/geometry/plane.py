"""Planes in Hesse normal form, least-squares and RANSAC plane fitting."""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from thermomap.geometry.checks import check_points, check_vector
from thermomap.geometry.transform import Transform

__all__ = ["Plane", "fit_plane_ransac"]

logger = logging.getLogger(__name__)

Array = npt.NDArray[np.float64]

# A plane closer to the origin than this keeps the normal it was given (the sign is then arbitrary).
_ORIGIN_TOL_M = 1e-12
# Point sets whose second singular value is below this fraction of the first are collinear.
_COLLINEAR_RATIO = 1e-9
# Upper bound on the (points × hypotheses) distance matrix scored at once by RANSAC.
_SCORE_BUDGET = 2_000_000
# Batches start small so that easy data stop early, then double up to the cap.
_FIRST_BATCH = 16
_MAX_BATCH = 512


@dataclass(frozen=True, eq=False)
class Plane:
    """A plane ``normal · p = distance`` in Hesse normal form.

    Attributes
    ----------
    normal
        (3,) unit normal. On construction any non-zero normal is accepted: normal and distance are
        divided by its norm, then both negated if needed so that ``distance >= 0``: the normal points
        from the origin towards the plane. A plane through the origin (``|distance| <= 1e-12`` m) keeps
        the normal it was given and gets ``distance = 0``.
    distance
        Distance of the plane from the origin, metres, ``>= 0``.
    """

    normal: Array
    distance: float

    def __post_init__(self) -> None:
        n = check_vector(self.normal, 3, "normal")
        d = float(self.distance)
        if not np.isfinite(d):
            raise ValueError(f"distance must be finite, got {d}")
        norm = float(np.linalg.norm(n))
        if norm < 1e-12:
            raise ValueError(f"normal must be non-zero, got {tuple(n)}")
        n, d = n / norm, d / norm
        if abs(d) <= _ORIGIN_TOL_M:
            d = 0.0
        elif d < 0.0:
            n, d = -n, -d
        n.setflags(write=False)
        object.__setattr__(self, "normal", n)
        object.__setattr__(self, "distance", d)

    @classmethod
    def from_points(cls, points: npt.ArrayLike) -> Plane:
        """Least-squares plane (minimum sum of squared orthogonal distances) through points.

        Parameters
        ----------
        points
            (N, 3) points, N >= 3, metres.

        Returns
        -------
        The plane through the centroid whose normal is the direction of least variance.

        Raises
        ------
        ValueError
            On fewer than 3 points, non-finite points, or points that are (nearly) collinear or coincident.
        """
        P = check_points(points, min_count=3)
        centroid = P.mean(axis=0)
        _, sv, Vt = np.linalg.svd(P - centroid, full_matrices=False)
        if sv[1] <= _COLLINEAR_RATIO * sv[0] or sv[0] == 0.0:
            raise ValueError(
                f"points are collinear or coincident (singular values {sv[0]:.3g}, {sv[1]:.3g}): "
                "no unique plane"
            )
        normal = Vt[2]
        return cls(normal, float(normal @ centroid))

    @property
    def point(self) -> Array:
        """(3,) the point of the plane closest to the origin, metres."""
        return self.distance * self.normal

    def signed_distance(self, points: npt.ArrayLike) -> Array:
        """Signed distances of (N, 3) points (metres) from the plane, positive on the side the normal
        points to: (N,) metres; non-finite points give non-finite distances."""
        P = check_points(points, finite=False)
        return P @ self.normal - self.distance

    def fit_rms(self, points: npt.ArrayLike) -> float:
        """Root-mean-square orthogonal distance of points from the plane, metres.

        Parameters
        ----------
        points
            (N, 3) points, N >= 1, metres.
        """
        P = check_points(points, min_count=1)
        return float(np.sqrt(np.mean(self.signed_distance(P) ** 2)))

    def project(self, points: npt.ArrayLike) -> Array:
        """The (N, 3) points (metres) projected orthogonally onto the plane: (N, 3) metres."""
        P = check_points(points, finite=False)
        return P - np.outer(self.signed_distance(P), self.normal)

    def transformed(self, T: Transform) -> Plane:
        """The same plane expressed in another frame.

        Parameters
        ----------
        T
            Maps points of this plane's frame into the new frame: for a plane fitted in the LiDAR
            frame, ``plane_lidar.transformed(T_cam_lidar)`` is the plane in the camera frame.

        Returns
        -------
        Plane with ``normal' = R n`` and ``distance' = d + normal' · t``.
        """
        normal = T.R @ self.normal
        return Plane(normal, self.distance + float(normal @ T.t))

    def angle_to(self, other: Plane, *, sign_agnostic: bool = False) -> float:
        """Angle between the normals, radians.

        Parameters
        ----------
        other
            The other plane.
        sign_agnostic
            Treat ``n`` and ``−n`` as the same orientation: the result is then in ``[0, π/2]``
            instead of ``[0, π]``.
        """
        cross = float(np.linalg.norm(np.cross(self.normal, other.normal)))
        dot = float(self.normal @ other.normal)
        return float(np.arctan2(cross, abs(dot) if sign_agnostic else dot))

    def __repr__(self) -> str:
        return f"Plane(normal={np.array2string(self.normal, precision=6)}, distance={self.distance:.6g})"


def fit_plane_ransac(
    points: npt.ArrayLike,
    threshold_m: float,
    rng: np.random.Generator,
    max_iterations: int = 1000,
    confidence: float = 0.999,
    min_inliers: int = 3,
) -> tuple[Plane, npt.NDArray[np.bool_]]:
    """Robust plane fit: RANSAC on 3-point samples, then a least-squares refit on the inliers.

    Hypotheses are drawn and scored in vectorised batches (16, 32, ... up to 512). The number of
    iterations adapts to the best inlier ratio ``w`` found so far: ``log(1 − confidence) / log(1 − w³)``,
    capped by ``max_iterations``. The best hypothesis (most inliers) is refitted by least squares on its
    inliers and the inlier set recomputed, repeated while the inlier count grows (at most 5 times).

    Parameters
    ----------
    points
        (N, 3) points, N >= 3, metres; must be finite.
    threshold_m
        Inlier threshold on the absolute orthogonal distance, metres, > 0.
    rng
        Random generator; the same seed gives the same result.
    max_iterations
        Maximum number of hypotheses.
    confidence
        Desired probability, in (0, 1), of drawing at least one all-inlier sample.
    min_inliers
        Fewest inliers a plane must have, >= 3.

    Returns
    -------
    plane
        The refitted plane.
    inliers
        (N,) bool mask of the points within ``threshold_m`` of ``plane``.

    Raises
    ------
    ValueError
        On invalid arguments, or when no plane has ``min_inliers`` inliers (including when every
        sample is degenerate) or the inliers are collinear.
    """
    P = check_points(points, min_count=3)
    n = P.shape[0]
    if not threshold_m > 0.0:
        raise ValueError(f"threshold_m must be > 0, got {threshold_m}")
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence must be in (0, 1), got {confidence}")
    if max_iterations < 1:
        raise ValueError(f"max_iterations must be >= 1, got {max_iterations}")
    if min_inliers < 3:
        raise ValueError(f"min_inliers must be >= 3, got {min_inliers}")
    if not isinstance(rng, np.random.Generator):
        raise ValueError(f"rng must be a numpy.random.Generator, got {type(rng).__name__}")

    batch_cap = int(max(1, min(_MAX_BATCH, _SCORE_BUDGET // n)))
    best_count, best_normal, best_d = 0, np.zeros(3), 0.0
    needed, done, size = max_iterations, 0, min(_FIRST_BATCH, batch_cap)
    while done < needed:
        size = min(size, needed - done)
        normals, ds = _hypotheses(P, _distinct_triples(n, size, rng))
        done += size
        ok = np.flatnonzero(np.isfinite(ds))
        if ok.size == 0:
            continue
        counts = np.count_nonzero(np.abs(P @ normals[ok].T - ds[ok]) <= threshold_m, axis=0)
        k = int(np.argmax(counts))
        if counts[k] > best_count:
            best_count, best_normal, best_d = int(counts[k]), normals[ok[k]], float(ds[ok[k]])
            needed = min(max_iterations, _iterations_needed(best_count / n, confidence))
        size = min(2 * size, batch_cap)
    logger.debug("fit_plane_ransac: %d hypotheses, best %d of %d inliers", done, best_count, n)
    if best_count < min_inliers:
        raise ValueError(
            f"no plane has {min_inliers} inliers within {threshold_m} m "
            f"(best {best_count} of {n} points after {done} hypotheses)"
        )

    inliers = np.abs(P @ best_normal - best_d) <= threshold_m
    plane = Plane.from_points(P[inliers])
    for _ in range(5):
        refit = np.abs(plane.signed_distance(P)) <= threshold_m
        if np.count_nonzero(refit) <= np.count_nonzero(inliers):
            break
        inliers = refit
        plane = Plane.from_points(P[inliers])
    inliers = np.abs(plane.signed_distance(P)) <= threshold_m
    if np.count_nonzero(inliers) < min_inliers:
        raise ValueError(
            f"the refitted plane keeps {np.count_nonzero(inliers)} inliers, "
            f"fewer than min_inliers={min_inliers}"
        )
    return plane, inliers


def _iterations_needed(inlier_ratio: float, confidence: float) -> int:
    p_good = inlier_ratio**3
    if p_good >= 1.0:
        return 1
    if p_good <= 0.0:
        return np.iinfo(np.int64).max
    return int(np.ceil(np.log1p(-confidence) / np.log1p(-p_good)))


def _distinct_triples(n: int, size: int, rng: np.random.Generator) -> npt.NDArray[np.intp]:
    """(size, 3) indices in ``[0, n)``, distinct within each row, uniformly distributed."""
    i = rng.integers(0, n, size)
    j = rng.integers(0, n - 1, size)
    j += j >= i
    lo, hi = np.minimum(i, j), np.maximum(i, j)
    k = rng.integers(0, n - 2, size)
    k += k >= lo
    k += k >= hi
    return np.stack([i, j, k], axis=1)


def _hypotheses(P: Array, triples: npt.NDArray[np.intp]) -> tuple[Array, Array]:
    """Unit normals (M, 3) and distances (M,) of the planes through each triple; NaN if degenerate."""
    a, b, c = P[triples[:, 0]], P[triples[:, 1]], P[triples[:, 2]]
    normals = np.cross(b - a, c - a)
    norm = np.linalg.norm(normals, axis=1)
    scale = np.maximum(np.linalg.norm(b - a, axis=1) * np.linalg.norm(c - a, axis=1), 1e-300)
    degenerate = norm <= 1e-9 * scale
    with np.errstate(invalid="ignore", divide="ignore"):
        normals = normals / np.where(degenerate, np.nan, norm)[:, None]
    return normals, np.einsum("ij,ij->i", normals, a)
