"""Per-laser range offsets of a multi-beam LiDAR, estimated jointly with the LiDAR→camera extrinsic.

Model
-----
Each laser ring ``k`` of a VLP-16 measures ranges with its own constant bias: the measured point is
``p = (ρ + o_k) u`` for the true range ``ρ`` along the unit ray ``u`` (the manual allows ±3 cm). The
corrected point is ``p − o_k u``, so with the current transform its point-to-plane residual is
``r − o_k c`` with ``c = n_c · R u`` (the signed incidence cosine).

Estimation
----------
The objective is the GLS one of :mod:`thermomap.calib.gls` (range noise along the rays, weight
``1 / (σ_j c)²``; a camera-plane offset and two tilts per plane with the variances the GLS solve
estimated) with the offsets as extra parameters. It is minimised by a converging alternation:

1. the extrinsic is solved by :meth:`ExtrinsicResult.from_estimate` (GLS, outlier rejection, noise
   levels) on the corrected points;
2. at that solution the problem is linearised in the extrinsic ``δ`` (6), the offsets' free components
   ``z`` and every plane's camera-plane nuisance ``(offset, tilt, tilt)`` (with its prior); the
   nuisances are eliminated per plane (Schur complement) and the joint normal equations of ``(δ, z)``
   are solved. Only the offset step is kept (the extrinsic is re-solved exactly in 1): it is the
   Gauss–Newton step of the objective with the extrinsic profiled out, so it already accounts for how
   the extrinsic will move, and the loop converges in a few rounds (a plain coordinate descent, which
   ignores that coupling, needs dozens).

It stops when the largest offset change falls below ``tol_m``. The offsets' standard deviations are
the marginal ones of that joint system at the solution (they include the extrinsic's uncertainty).

Gauge
-----
Offsets that vary smoothly with elevation can hardly be told apart from the extrinsic: a common offset
moves every plate along its line of sight like a translation, and an offset linear in elevation tilts
every plate like a pitch of the LiDAR (exactly so for plates at one range; the acfr plates are all at
1.8–2.1 m). On the acfr set, freeing the extrinsic keeps 14 % of the information on a common offset and
20 % on a linear trend, but more than 99.8 % on every other direction (a quadratic trend included). These
components are fixed: the estimated offsets satisfy ``Σ_k n_k e_k^p o_k = 0`` for ``p = 0 … gauge_degree``
(``n_k`` the ring's point count, ``e_k`` its elevation; default ``gauge_degree = 1``: no common offset and
no linear trend in elevation over the points). What the data determine is the truth minus its
count-weighted least-squares line in elevation; that line stays in the extrinsic, as without offsets.
:attr:`RingOffsetSolution.information_kept` says how much information the least determined free
direction keeps once the extrinsic is free (a low value asks for a higher ``gauge_degree``).

Rings with fewer than ``min_points`` points are not estimated: their offset is 0 and the summary says
so. The ring of a point is given (the cloud's ``ring`` field) or found from its elevation against the
VLP-16 table (:data:`VLP16_RING_ELEVATIONS_DEG`); a point more than ``tolerance_deg`` from every laser
elevation is refused.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
import numpy.typing as npt

from thermomap.calib.extrinsic import ExtrinsicResult
from thermomap.calib.noise_model import in_plane_basis
from thermomap.calib.observation import PlaneObservation
from thermomap.calib.problem import point_to_plane_jacobian
from thermomap.calib.robust import robust_weights
from thermomap.errors import InputError
from thermomap.geometry import Transform
from thermomap.geometry.checks import check_points

__all__ = [
    "RING_TOLERANCE_DEG",
    "VLP16_RING_ELEVATIONS_DEG",
    "RingOffsetSolution",
    "RingOffsets",
    "apply_ring_offsets",
    "gauge_basis",
    "rings_from_elevation",
    "shift_along_rays",
    "solve_with_ring_offsets",
]

logger = logging.getLogger(__name__)

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.intp]

#: Elevation of every VLP-16 ring (ring 0 the lowest beam), degrees: the user manual's −15° … +15° in 2°
#: steps, as ``velodyne_pointcloud`` numbers the ``ring`` field (``thermomap.sim.lidar`` fires them in
#: its laser-id order; calib must not import sim, so the table lives here).
VLP16_RING_ELEVATIONS_DEG: tuple[float, ...] = tuple(float(e) for e in range(-15, 16, 2))
#: A point farther than this from every laser elevation is not a VLP-16 return (degrees).
RING_TOLERANCE_DEG = 0.4
_MIN_SIGMA = 1e-6  # floor of the camera-plane sigmas (m, rad): a zero sigma is an exact camera plane


def rings_from_elevation(
    points_lidar: npt.ArrayLike,
    elevations_deg: npt.ArrayLike = VLP16_RING_ELEVATIONS_DEG,
    tolerance_deg: float = RING_TOLERANCE_DEG,
) -> IntArray:
    """The ring of every point: the laser whose elevation is nearest to the point's.

    Parameters
    ----------
    points_lidar
        (N, 3) points in the LiDAR frame (origin at the optical centre), metres.
    elevations_deg
        (L,) elevation of every ring, degrees, ring order.
    tolerance_deg
        Largest accepted distance to the nearest elevation, degrees.

    Returns
    -------
    (N,) ring indices into ``elevations_deg``.

    Raises
    ------
    InputError
        A point is farther than ``tolerance_deg`` from every laser elevation (not a VLP-16 cloud, or
        motion-compensated / transformed points).
    """
    points = check_points(points_lidar, "points_lidar")
    table = np.asarray(elevations_deg, dtype=np.float64)
    if table.ndim != 1 or table.size == 0:
        raise ValueError(f"elevations_deg must have shape (L,), got {table.shape}")
    norm = np.linalg.norm(points, axis=1)
    elevation = np.degrees(np.arcsin(np.clip(points[:, 2] / np.where(norm > 0, norm, 1.0), -1.0, 1.0)))
    gap = np.abs(elevation[:, None] - table[None, :])
    ring: IntArray = np.argmin(gap, axis=1).astype(np.intp)
    worst = gap[np.arange(points.shape[0]), ring]
    bad = (worst > tolerance_deg) | (norm <= 0)
    if bad.any():
        k = int(np.argmax(np.where(bad, worst, -1.0)))
        raise InputError(
            f"{int(bad.sum())} of {points.shape[0]} points are not within {tolerance_deg}° of a laser "
            f"elevation (e.g. {elevation[k]:.2f}°, {worst[k]:.2f}° from the nearest); their rings are "
            "unknown: give the clouds' ring field"
        )
    return ring


def gauge_basis(elevations_deg: npt.ArrayLike, counts: npt.ArrayLike, degree: int) -> FloatArray:
    """(L, k) basis of the offsets allowed by the gauge (module docstring).

    Columns are zero on the rings with no weight and satisfy ``Σ_k n_k e_k^p o_k = 0`` for
    ``p = 0 … degree`` (``n_k`` the rings' point counts, ``e_k`` their elevations): the offsets carry no
    polynomial trend over the points; ``k = #rings with n_k > 0 − degree − 1``.
    """
    el = np.asarray(elevations_deg, dtype=np.float64)
    weight = np.asarray(counts, dtype=np.float64)
    if el.ndim != 1 or weight.shape != el.shape:
        raise ValueError(
            f"elevations_deg and counts must have the same shape (L,), got {el.shape}, {weight.shape}"
        )
    mask = weight > 0
    if degree < -1:
        raise ValueError(f"degree must be >= -1 (-1: no gauge constraint), got {degree}")
    n = int(mask.sum())
    k = n - degree - 1
    if k < 1:
        raise ValueError(f"{n} estimated rings leave nothing to estimate beyond a degree-{degree} gauge")
    B = np.zeros((el.size, k))
    if degree < 0:
        B[mask] = np.eye(n)
        return B
    scale = max(float(np.abs(el).max()), 1.0)
    # Orthonormal in the count-weighted inner product: o = D^(-1/2) u with u ⟂ D^(1/2) V.
    root = np.sqrt(weight[mask])
    V = np.vander(el[mask] / scale, degree + 1, increasing=True) * root[:, None]
    U = np.linalg.svd(V, full_matrices=True)[0]  # the last n - (degree + 1) columns span span(V)'s complement
    B[mask] = U[:, degree + 1 :] / root[:, None]
    return B


@dataclass(frozen=True, eq=False)
class RingOffsets:
    """Estimated range offset of every laser ring.

    Attributes
    ----------
    elevations_deg
        (L,) elevation of every ring, degrees.
    offsets_m
        (L,) range offset ``o_k`` (measured − true range), metres; 0 for the rings not estimated.
    std_m
        (L,) their standard deviations, metres (marginal, extrinsic included); NaN where not estimated.
    counts
        (L,) number of points of every ring on the targets (the gauge's weights ``n_k``).
    estimated
        (L,) whether the ring's offset was estimated (enough points).
    gauge_degree
        The offsets carry no polynomial trend of this degree in elevation over the points (module docstring).
    """

    elevations_deg: FloatArray
    offsets_m: FloatArray
    std_m: FloatArray
    counts: IntArray
    estimated: npt.NDArray[np.bool_]
    gauge_degree: int = 1

    def __post_init__(self) -> None:
        el = np.asarray(self.elevations_deg, dtype=np.float64)
        if el.ndim != 1:
            raise ValueError(f"elevations_deg must have shape (L,), got {el.shape}")
        object.__setattr__(self, "elevations_deg", el)
        for name, dtype in (("offsets_m", np.float64), ("std_m", np.float64), ("counts", np.intp)):
            value = np.asarray(getattr(self, name), dtype=dtype)
            if value.shape != el.shape:
                raise ValueError(f"{name} must have shape {el.shape}, got {value.shape}")
            object.__setattr__(self, name, value)
        estimated = np.asarray(self.estimated, dtype=bool)
        if estimated.shape != el.shape:
            raise ValueError(f"estimated must have shape {el.shape}, got {estimated.shape}")
        object.__setattr__(self, "estimated", estimated)

    @property
    def num_rings(self) -> int:
        return int(self.elevations_deg.shape[0])

    def gauge_text(self) -> str:
        """The gauge in words, one line."""
        d = self.gauge_degree
        if d < 0:
            return "no gauge constraint"
        if d == 0:
            return "gauge: no common offset over the points, left in the extrinsic"
        if d > 3:
            return f"gauge: no polynomial trend of degree <= {d} in elevation over the points, left in the extrinsic"
        terms = ["linear", "quadratic", "cubic"][:d]
        text = " and no ".join([", no ".join(terms[:-1]), terms[-1]] if len(terms) > 1 else terms)
        sep = " and no " if d == 1 else ", no "
        return f"gauge: no common offset{sep}{text} trend in elevation over the points, left in the extrinsic"

    def summary_lines(self) -> list[str]:
        """One line per ring (elevation, offset ± σ in mm, points) and the gauge; σ counts the points as
        independent (the extrinsic's uncertainty included)."""
        lines = [f"ring range offsets ({self.gauge_text()}):"]
        for k in range(self.num_rings):
            if self.estimated[k]:
                value = f"{1000 * self.offsets_m[k]:+6.1f} ± {1000 * self.std_m[k]:.1f} mm"
            else:
                value = "not estimated (too few points), 0"
            lines.append(
                f"  ring {k:2d} ({self.elevations_deg[k]:+5.1f}°): {value}, {int(self.counts[k])} points"
            )
        return lines


def apply_ring_offsets(
    points_lidar: npt.ArrayLike, rings: npt.ArrayLike, offsets_m: npt.ArrayLike
) -> FloatArray:
    """Corrected points ``p − o_ring u`` ((N, 3), metres) for (N,) ring indices and (L,) offsets."""
    points = check_points(points_lidar, "points_lidar")
    ring = np.asarray(rings, dtype=np.intp)
    if ring.shape != (points.shape[0],):
        raise ValueError(f"rings must have shape ({points.shape[0]},), got {ring.shape}")
    offsets = np.asarray(offsets_m, dtype=np.float64)
    if offsets.ndim != 1 or (ring.size and (ring.min() < 0 or ring.max() >= offsets.size)):
        raise ValueError(
            f"rings must index offsets_m of shape (L,), got rings up to {ring.max()} for {offsets.shape}"
        )
    return shift_along_rays(points, offsets[ring])


def shift_along_rays(points_lidar: FloatArray, shift_m: FloatArray) -> FloatArray:
    """(N, 3) points moved back along their rays from the sensor's origin, ``p − s p / |p|`` (metres).

    ``shift_m`` (N,) per point; a point at the origin stays there, a non-finite one stays non-finite. No
    input checks: :func:`apply_ring_offsets` (and the pipeline's cloud corrector) check their inputs.
    """
    norm = np.linalg.norm(points_lidar, axis=1, keepdims=True)
    rays = points_lidar / np.where(norm > 0, norm, 1.0)
    out: FloatArray = points_lidar - shift_m[:, None] * rays
    return out


@dataclass(frozen=True, eq=False)
class RingOffsetSolution:
    """The extrinsic with ring offsets, and without them for comparison.

    Attributes
    ----------
    result
        The extrinsic at the joint solution (its problem holds the corrected points).
    baseline
        The extrinsic without offsets (the first solve).
    offsets
        The ring offsets.
    iterations
        Offset steps taken.
    converged
        Whether the last offset step was below the tolerance.
    step_history_m
        Largest offset change of every step, metres.
    information_kept
        (k,) for the free offset directions, the fraction of their information kept once the extrinsic is
        free too (eigenvalues of the extrinsic-profiled information relative to the extrinsic-fixed one),
        ascending: near 1 means not confounded with the extrinsic.
    """

    result: ExtrinsicResult
    baseline: ExtrinsicResult
    offsets: RingOffsets
    iterations: int
    converged: bool
    step_history_m: FloatArray
    information_kept: FloatArray

    @property
    def rms_before_m(self) -> float:
        return float(self.baseline.rms_m)

    @property
    def rms_after_m(self) -> float:
        return float(self.result.rms_m)

    def summary_lines(self) -> list[str]:
        """The offsets per ring, the RMS before and after, the convergence."""
        state = "converged" if self.converged else "NOT converged"
        return [
            *self.offsets.summary_lines(),
            f"point-to-plane RMS {1000 * self.rms_before_m:.2f} mm without ring offsets, "
            f"{1000 * self.rms_after_m:.2f} mm with; {state} after {self.iterations} offset steps; the least "
            f"determined offset direction keeps {100 * float(self.information_kept.min()):.1f} % of its "
            "information with the extrinsic free",
        ]


def _corrected(
    observations: Sequence[PlaneObservation], rings: Sequence[IntArray], offsets_m: FloatArray
) -> list[PlaneObservation]:
    if not np.any(offsets_m):
        return list(observations)
    return [
        replace(o, points_lidar=apply_ring_offsets(o.points_lidar, r, offsets_m))
        for o, r in zip(observations, rings, strict=True)
    ]


def _joint_system(
    result: ExtrinsicResult, rings: IntArray, basis: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """Normal matrix and gradient of ``(δ, z)`` (nuisances eliminated) at ``result``; module docstring."""
    problem = result.problem
    stacked = problem.stacked
    T = result.T_cam_lidar
    points = stacked.points_lidar
    rays = points / np.linalg.norm(points, axis=1, keepdims=True)
    normals = stacked.normals_cam
    q = stacked.transformed(T)
    plane = stacked.plane_index
    cos = np.einsum("ij,ij->i", rays @ T.R.T, normals)
    c_floor = np.maximum(np.abs(cos), 0.05)
    sigma_lidar = np.maximum(result.noise.sigma_lidar_m, _MIN_SIGMA)[plane]
    r = result.residuals_m
    # The GLS solve's own weights: inliers, the robust loss's IRLS weights, range noise along the rays.
    w = result.inliers * robust_weights(r, result.loss, result.loss_scale_m) / (sigma_lidar * c_floor) ** 2
    # Columns: the extrinsic (δ), then the offsets' free components (a shift o moves the residual by -o c).
    X = np.column_stack([point_to_plane_jacobian(problem, T), -cos[:, None] * basis[rings]])
    # Camera-plane nuisance per plane: offset and two tilts, rows (1, e1·(q − c), e2·(q − c)).
    G = stacked.num_planes
    counts = np.maximum(np.bincount(plane, weights=result.inliers.astype(np.float64), minlength=G), 1.0)
    sums = np.stack([np.bincount(plane, weights=result.inliers * q[:, i], minlength=G) for i in range(3)], 1)
    centroid = sums / counts[:, None]
    n_plane = stacked.plane_normals_cam
    e1, e2 = in_plane_basis(n_plane)
    d = q - centroid[plane]
    A = np.column_stack(
        [np.ones(r.size), np.einsum("ij,ij->i", d, e1[plane]), np.einsum("ij,ij->i", d, e2[plane])]
    )
    prior = np.stack(
        [
            np.maximum(result.noise.sigma_cam_m, _MIN_SIGMA) ** -2,
            np.maximum(result.noise.sigma_cam_rad, _MIN_SIGMA) ** -2,
            np.maximum(result.noise.sigma_cam_rad, _MIN_SIGMA) ** -2,
        ],
        axis=1,
    )
    H_xx = X.T @ (w[:, None] * X)
    g_x = X.T @ (w * r)
    H_xa = stacked.segment_sum((w[:, None, None] * X[:, :, None]) * A[:, None, :])  # (G, m, 3)
    H_aa = stacked.segment_sum((w[:, None, None] * A[:, :, None]) * A[:, None, :])  # (G, 3, 3)
    H_aa = H_aa + prior[:, :, None] * np.eye(3)[None]
    g_a = stacked.segment_sum((w * r)[:, None] * A)  # (G, 3)
    K = np.linalg.solve(H_aa, np.transpose(H_xa, (0, 2, 1)))  # (G, 3, m): H_aa⁻¹ H_ax
    H = H_xx - np.einsum("gma,gan->mn", H_xa, K)
    g = g_x - np.einsum("gma,ga->m", H_xa, np.linalg.solve(H_aa, g_a[:, :, None])[:, :, 0])
    H = 0.5 * (H + H.T)
    return H, g


def solve_with_ring_offsets(
    observations: Sequence[PlaneObservation],
    rings: Sequence[npt.ArrayLike] | None = None,
    initial: Transform | None = None,
    *,
    elevations_deg: Sequence[float] = VLP16_RING_ELEVATIONS_DEG,
    gauge_degree: int = 1,
    min_points: int = 50,
    max_iterations: int = 15,
    tol_m: float = 1e-5,
    **refine_kwargs: Any,
) -> RingOffsetSolution:
    """Estimate the extrinsic and one range offset per laser ring (module docstring: model, gauge).

    Parameters
    ----------
    observations
        The plane observations, points in the LiDAR frame as measured (metres).
    rings
        Per observation, (K,) ring index of every point (the cloud's ``ring`` field); None: from the
        points' elevations (:func:`rings_from_elevation`).
    initial
        Starting transform (default: the closed-form initial guess).
    elevations_deg
        (L,) elevation of every ring, degrees.
    gauge_degree
        Degree of the elevation trend the offsets are kept free of (1: common offset and linear trend).
    min_points
        Rings with fewer points on the targets are not estimated (offset 0).
    max_iterations
        Most offset steps.
    tol_m
        Stop when the largest offset change is below this, metres.
    **refine_kwargs
        Passed to :meth:`ExtrinsicResult.from_estimate` (``weighting``, ``loss``, ``extra_camera_noise``, ...).

    Raises
    ------
    InputError
        Points off every laser elevation (rings unknown), or too few rings with ``min_points`` points to
        estimate anything beyond the gauge.
    ValueError
        Ring arrays of the wrong shape or out of range, bad options.
    DegenerateError, CalibrationError
        From the extrinsic solve.
    """
    if max_iterations < 1 or not tol_m > 0 or min_points < 1:
        raise ValueError(
            f"need max_iterations >= 1, tol_m > 0, min_points >= 1; got {max_iterations}, {tol_m}, {min_points}"
        )
    table = np.asarray(elevations_deg, dtype=np.float64)
    obs = list(observations)
    if rings is None:
        ring_list = [rings_from_elevation(o.points_lidar, table) for o in obs]
    else:
        if len(rings) != len(obs):
            raise ValueError(f"rings must hold {len(obs)} arrays (one per observation), got {len(rings)}")
        ring_list = []
        for j, (o, r) in enumerate(zip(obs, rings, strict=True)):
            ring = np.asarray(r)
            if ring.shape != (o.num_points,) or ring.dtype.kind not in "iu":
                raise ValueError(
                    f"rings[{j}] must be ({o.num_points},) integers, got {ring.shape} {ring.dtype}"
                )
            if ring.size and (ring.min() < 0 or ring.max() >= table.size):
                raise ValueError(f"rings[{j}] must lie in [0, {table.size}), got {ring.min()} … {ring.max()}")
            ring_list.append(ring.astype(np.intp))
    counts = np.bincount(np.concatenate(ring_list), minlength=table.size).astype(np.intp)
    estimated = counts >= min_points
    if int(estimated.sum()) <= gauge_degree + 1:
        raise InputError(
            f"only {int(estimated.sum())} laser rings have >= {min_points} points on the targets; "
            f"ring offsets need more than {gauge_degree + 1} (points per ring: {counts.tolist()})"
        )
    # The problem's point order: planes sorted by pair and plane id.
    key_to_ring = {(o.pair_id, o.plane_id): r for o, r in zip(obs, ring_list, strict=True)}
    baseline = ExtrinsicResult.from_estimate(obs, initial, **refine_kwargs)
    ordered = list(baseline.problem.observations)
    ordered_rings = [key_to_ring[(o.pair_id, o.plane_id)] for o in ordered]
    stacked_rings = np.concatenate(ordered_rings)
    if not estimated.all():
        logger.info(
            "rings %s have fewer than %d points: offsets left at 0", np.flatnonzero(~estimated), min_points
        )
    B = gauge_basis(table, np.where(estimated, counts, 0), gauge_degree)
    offsets = np.zeros(table.size)
    result = baseline
    steps: list[float] = []
    converged = False
    for _ in range(max_iterations):
        H, g = _joint_system(result, stacked_rings, B)
        step = -np.linalg.solve(H, g)
        delta = B @ step[6:]
        offsets = offsets + delta
        steps.append(float(np.abs(delta).max()))
        result = ExtrinsicResult.from_estimate(
            _corrected(ordered, ordered_rings, offsets), result.T_cam_lidar, **refine_kwargs
        )
        logger.debug(
            "ring offsets step %d: largest change %.3g m, rms %.4g m", len(steps), steps[-1], result.rms_m
        )
        if steps[-1] < tol_m:
            converged = True
            break
    H, _ = _joint_system(result, stacked_rings, B)
    cov_z = np.linalg.inv(H)[6:, 6:]
    H_zz = H[6:, 6:]
    profiled = H_zz - H[6:, :6] @ np.linalg.solve(H[:6, :6], H[:6, 6:])
    L = np.linalg.cholesky(H_zz)
    kept = np.linalg.eigvalsh(np.linalg.solve(L, np.linalg.solve(L, profiled).T))
    std = np.sqrt(np.maximum(np.einsum("lk,kj,lj->l", B, cov_z, B), 0.0))
    ring_offsets = RingOffsets(
        table, offsets, np.where(estimated, std, np.nan), counts, estimated, gauge_degree
    )
    if not converged:
        logger.warning(
            "ring offsets: not converged after %d steps (last change %.3g m)", len(steps), steps[-1]
        )
    return RingOffsetSolution(
        result, baseline, ring_offsets, len(steps), converged, np.array(steps), np.sort(kept)
    )
