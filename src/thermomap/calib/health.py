"""Calibration health check without a target: do the cloud's depth edges fall on the image's edges?

Where a LiDAR ring jumps in range (the silhouette of a nearer object against a farther one) the camera
sees an edge too: of temperature in a thermal image (two surfaces, two temperatures), of brightness in a
colour one. With a right extrinsic the projected depth edges land on image edges; a drifted one moves
them off. The score of an extrinsic over a set of frames is

    s(T) = Σ_f Σ_i w_i E_f(π(T p_i)) / Σ_f Σ_i w_i,

with ``p_i`` the near points of the depth edges of frame ``f`` (weight ``w_i = √jump``, metres), ``π`` the
camera model and ``E_f`` the frame's edge map: the gradient magnitude (Sobel) scaled to [0, 1] by its
99th percentile and blurred by a few pixels, so that the score varies smoothly around its maximum.

:func:`check_extrinsic` looks around the given extrinsic for the perturbation ``δ = (ω, δt)``
(``R' = exp(ω) R``, ``t' = t + δt``, the calibration file's convention) that maximises the score, a
pattern search over the 6 degrees of freedom from steps of 0.5° and 2 cm down to 0.02° and 0.5 mm. The
spread of that best δ comes from the frames themselves: ``H⁻¹ G H⁻¹`` with ``H`` the score's curvature
there and ``G`` the covariance of the frames' score gradients (an M-estimator's sandwich). The
calibration is *consistent* when

    m² = δᵀ (C_δ + C_cal + C_tol)⁻¹ δ ≤ χ²₆(0.99) = 16.8,

``C_δ`` that covariance, ``C_cal`` the calibration's own covariance (if known) and ``C_tol``
the check's resolution (``tolerance_deg``, ``tolerance_m``: drifts below these are not reported, they are
below what edges in a few frames resolve) and the correction does not raise the score, frame by frame,
by more than 4.5 standard errors of its mean (where rotation and translation shift the edges alike the
correction is poorly placed, but its gain still shows); else it has *drifted*, by ``δ`` (the most
likely correction).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np
import numpy.typing as npt
from scipy.ndimage import gaussian_filter

from thermomap.camera import CameraModel
from thermomap.geometry import Transform, so3_exp
from thermomap.limits import CHECK_TOLERANCE_DEG, CHECK_TOLERANCE_M

__all__ = [
    "CHI2_6_99",
    "DEFAULT_TOLERANCE_DEG",
    "DEFAULT_TOLERANCE_M",
    "GAIN_T_MAX",
    "MIN_FRAMES",
    "EdgeFrame",
    "HealthResult",
    "alignment_score",
    "check_extrinsic",
    "edge_frame",
    "perturbed",
]

FloatArray = npt.NDArray[np.float64]

CHI2_6_99 = 16.812  # 99 % quantile of χ² with 6 degrees of freedom
DEFAULT_TOLERANCE_DEG = CHECK_TOLERANCE_DEG  # the check's resolution: drifts below these are not reported
DEFAULT_TOLERANCE_M = CHECK_TOLERANCE_M
GAIN_T_MAX = 4.5  # a correction that raises the score by more standard errors than this is a drift
MIN_FRAMES = 7  # the frames' spread of a 6-vector gradient needs at least 7 of them
_START_STEP = np.array([math.radians(0.5)] * 3 + [0.02] * 3)
_MIN_STEP = np.array([math.radians(0.02)] * 3 + [0.0005] * 3)
_MAX_DRIFT = np.array([math.radians(3.0)] * 3 + [0.15] * 3)  # the search stays within this box


@dataclass(frozen=True)
class EdgeFrame:
    """One frame's depth edges (LiDAR frame) and image edge map.

    Attributes
    ----------
    points
        (M, 3) the near points of the cloud's depth edges, LiDAR frame, metres.
    weights
        (M,) their weights (√ of the range jump, metres).
    edge_map
        (H, W) the image's edge map in [0, 1] (module notes).
    """

    points: FloatArray
    weights: FloatArray
    edge_map: npt.NDArray[np.float32]


def edge_frame(
    points_lidar: npt.ArrayLike,
    ring: npt.ArrayLike,
    image: npt.ArrayLike,
    *,
    min_jump_m: float = 0.3,
    relative_jump: float = 0.1,
    blur_px: float | None = None,
) -> EdgeFrame:
    """The depth edges of a ring-ordered scan and the edge map of its image.

    Parameters
    ----------
    points_lidar
        (N, 3) the scan, LiDAR frame, metres (NaN rows ignored).
    ring
        (N,) every point's laser; points of one ring are taken in azimuth order.
    image
        (H, W) or (H, W, 3) the synchronised image (kelvin, counts or colour).
    min_jump_m, relative_jump
        A neighbour along the ring farther by more than ``max(min_jump_m, relative_jump · range)`` makes
        the nearer point an edge point.
    blur_px
        The edge map's blur, pixels; default 1/320 of the image width, at least 1.5 px.
    """
    P = np.asarray(points_lidar, dtype=np.float64).reshape(-1, 3)
    rings = np.asarray(ring).reshape(-1).astype(np.int64)
    if rings.shape[0] != P.shape[0]:
        raise ValueError(f"ring must have {P.shape[0]} entries, got {rings.shape[0]}")
    finite = np.isfinite(P).all(axis=1)
    idx = np.flatnonzero(finite)
    rng_m = np.linalg.norm(P[idx], axis=1)
    azimuth = np.arctan2(P[idx, 1], P[idx, 0])
    order = np.lexsort((azimuth, rings[idx]))
    idx, rng_m, ring_sorted = idx[order], rng_m[order], rings[idx][order]
    same = ring_sorted[1:] == ring_sorted[:-1]
    jump = rng_m[1:] - rng_m[:-1]  # > 0: the next point is farther
    threshold = np.maximum(min_jump_m, relative_jump * np.minimum(rng_m[1:], rng_m[:-1]))
    weight = np.zeros(idx.size)
    near_first = same & (jump > threshold)  # point k is the near side
    near_second = same & (-jump > threshold)  # point k + 1 is the near side
    np.maximum.at(weight, np.flatnonzero(near_first), np.sqrt(np.minimum(jump[near_first], 5.0)))
    np.maximum.at(weight, np.flatnonzero(near_second) + 1, np.sqrt(np.minimum(-jump[near_second], 5.0)))
    edge = weight > 0
    return EdgeFrame(P[idx[edge]], weight[edge], edge_map(image, blur_px))


def edge_map(image: npt.ArrayLike, blur_px: float | None = None) -> npt.NDArray[np.float32]:
    """(H, W) gradient magnitude of ``image`` (grey for a colour one) in [0, 1], blurred (module notes)."""
    img = np.asarray(image)
    if img.ndim == 3:
        img = cv2.cvtColor(np.ascontiguousarray(img[..., :3]), cv2.COLOR_RGB2GRAY)
    if img.ndim != 2 or min(img.shape) < 3:
        raise ValueError(f"an image must be (H, W) or (H, W, 3) and at least 3×3, got shape {img.shape}")
    grey = np.asarray(img, dtype=np.float32)
    grey = np.where(np.isfinite(grey), grey, float(np.nanmean(grey)))
    gx = cv2.Sobel(grey, cv2.CV_32F, 1, 0, ksize=3)
    gy = cv2.Sobel(grey, cv2.CV_32F, 0, 1, ksize=3)
    magnitude = np.hypot(gx, gy).astype(np.float64)
    scale = float(np.percentile(magnitude, 99.0))
    magnitude = np.clip(magnitude / scale, 0.0, 1.0) if scale > 0 else np.zeros_like(magnitude)
    s = max(1.5, grey.shape[1] / 320.0) if blur_px is None else blur_px
    out: FloatArray = gaussian_filter(magnitude, s)
    peak = float(out.max())
    scaled: npt.NDArray[np.float32] = (out / peak if peak > 0 else out).astype(np.float32)
    return scaled


def perturbed(T: Transform, delta: npt.ArrayLike) -> Transform:
    """``T`` moved by ``δ = (ω, δt)``: ``R' = exp(ω) R``, ``t' = t + δt``."""
    d = np.asarray(delta, dtype=np.float64).reshape(6)
    return Transform(so3_exp(d[:3]) @ T.R, T.t + d[3:])


# Every frame's edge points may fall into this many vertical stripes of its image, each a unit of its
# own; the objects of one frame share its errors (timing, blur) too much, so one stripe: units = frames.
_STRIPES = 1


@dataclass(frozen=True)
class _Stacked:
    """Every frame's edge points in one array, and the edge maps in one stack (one projection per δ).

    The scores are summed per *unit* (a frame, or a vertical stripe of its image where the given
    extrinsic projects the point: ``_STRIPES``), the independent pieces whose spread gives ``G``.
    """

    points: FloatArray  # (M, 3)
    weights: FloatArray  # (M,)
    frame: npt.NDArray[np.intp]  # (M,) index into the stack of maps
    unit: npt.NDArray[np.intp]  # (M,) index of the unit
    maps: npt.NDArray[np.float32]  # (F, H, W)
    count: int  # units

    @classmethod
    def of(cls, frames: Sequence[EdgeFrame], camera: CameraModel, T: Transform) -> _Stacked:
        shapes = {f.edge_map.shape for f in frames}
        if len(shapes) != 1:
            raise ValueError(f"the frames' images differ in size: {sorted(shapes)}")
        points = np.concatenate([f.points for f in frames])
        weights = np.concatenate([f.weights for f in frames])
        frame = np.concatenate([np.full(f.points.shape[0], j, dtype=np.intp) for j, f in enumerate(frames)])
        height, width = frames[0].edge_map.shape
        uv, valid = camera.project(T.apply(points))
        # Only the points the given extrinsic puts inside the image (a margin in) take part: a nearby
        # extrinsic must not score by bringing more points into the image.
        margin = 0.03 * max(width, height)
        keep = valid & camera.in_image(np.nan_to_num(uv, nan=-1e9), margin_px=margin)
        points, weights, frame, uv = points[keep], weights[keep], frame[keep], uv[keep]
        stripe = np.clip(np.nan_to_num(uv[:, 0], nan=0.0) * _STRIPES / width, 0, _STRIPES - 1).astype(np.intp)
        units, unit = np.unique(frame * _STRIPES + stripe, return_inverse=True)
        return cls(
            points,
            weights,
            frame,
            unit.astype(np.intp),
            np.stack([f.edge_map for f in frames]),
            int(units.size),
        )

    def unit_weights(self) -> FloatArray:
        out: FloatArray = np.bincount(self.unit, self.weights, self.count).astype(np.float64)
        return out


def _frame_scores(stack: _Stacked, camera: CameraModel, T: Transform, deltas: FloatArray) -> FloatArray:
    """(K, F) weighted sum of the edge map at the projected edge points, per δ and frame."""
    K, M = deltas.shape[0], stack.points.shape[0]
    p_cam = T.apply(stack.points)
    R = so3_exp(deltas[:, :3])  # (K, 3, 3)
    moved = np.einsum("kij,mj->kmi", R, p_cam) + (deltas[:, 3:] + T.t - R @ T.t)[:, None, :]
    # exp(ω) R p + t + δt = exp(ω) (R p + t) + t + δt − exp(ω) t
    uv, valid = camera.project(moved.reshape(-1, 3))
    _, h, w = stack.maps.shape
    u = np.where(valid, uv[:, 0], -1.0)
    v = np.where(valid, uv[:, 1], -1.0)
    inside = (u >= 0) & (v >= 0) & (u <= w - 1) & (v <= h - 1)
    frame = np.tile(stack.frame, K)
    values = np.zeros(K * M)
    values[inside] = _bilinear(stack.maps, frame[inside], u[inside], v[inside])
    weighted = values * np.tile(stack.weights, K)
    group = np.repeat(np.arange(K), M) * stack.count + np.tile(stack.unit, K)
    out: FloatArray = np.bincount(group, weighted, K * stack.count).reshape(K, stack.count).astype(np.float64)
    return out


def _bilinear(
    maps: npt.NDArray[np.float32], f: npt.NDArray[np.intp], u: FloatArray, v: FloatArray
) -> FloatArray:
    _, h, w = maps.shape
    u0 = np.clip(np.floor(u).astype(np.intp), 0, w - 2)
    v0 = np.clip(np.floor(v).astype(np.intp), 0, h - 2)
    fu, fv = u - u0, v - v0
    top = maps[f, v0, u0] * (1 - fu) + maps[f, v0, u0 + 1] * fu
    bottom = maps[f, v0 + 1, u0] * (1 - fu) + maps[f, v0 + 1, u0 + 1] * fu
    out: FloatArray = top * (1 - fv) + bottom * fv
    return out


def alignment_score(
    frames: Sequence[EdgeFrame], camera: CameraModel, T: Transform, delta: npt.ArrayLike | None = None
) -> float:
    """The score ``s`` (module notes) of ``T`` moved by ``delta`` (default none), in [0, 1]."""
    d = np.zeros((1, 6)) if delta is None else np.asarray(delta, dtype=np.float64).reshape(1, 6)
    total = float(sum(f.weights.sum() for f in frames))
    if total <= 0:
        return float("nan")
    return float(_frame_scores(_Stacked.of(frames, camera, T), camera, T, d).sum() / total)


def _search(
    frames: _Stacked,
    camera: CameraModel,
    T: Transform,
    frame_weights: FloatArray,
    start: FloatArray,
    step: FloatArray,
) -> FloatArray:
    """Pattern search for the δ of highest score (frames weighted by ``frame_weights``)."""
    best = start.copy()
    best_score = float((_frame_scores(frames, camera, T, best[None]) @ frame_weights)[0])
    step = step.copy()
    while np.any(step >= _MIN_STEP):
        moves = np.concatenate([np.diag(step), -np.diag(step)])
        candidates = np.clip(best + moves, -_MAX_DRIFT, _MAX_DRIFT)
        scores = _frame_scores(frames, camera, T, candidates) @ frame_weights
        k = int(np.argmax(scores))
        if scores[k] > best_score:
            best, best_score = candidates[k], float(scores[k])
        else:
            step = step / 2.0
    out: FloatArray = np.asarray(best, dtype=np.float64)
    return out


_H_STEP = np.array([math.radians(0.1)] * 3 + [0.005] * 3)  # finite-difference steps of the curvature


def _sandwich(
    stack: _Stacked, camera: CameraModel, T: Transform, best: FloatArray, weights_total: FloatArray
) -> FloatArray:
    """(6, 6) covariance of the best δ from the frames' spread: H⁻¹ G H⁻¹ (an M-estimator's sandwich).

    ``H`` is the curvature of the mean per-unit score at ``best`` and ``G`` the covariance of the mean of
    the units' score gradients (central differences). A direction along which the score does not
    change (vertical edges move along themselves) gets no curvature, hence a huge variance: the check
    does not claim a drift there.
    """
    h = _H_STEP
    eye = np.eye(6)
    plus, minus = best + eye * h, best - eye * h
    pairs = [(a, b) for a in range(6) for b in range(a + 1, 6)]
    mixed = np.array(
        [best + eye[a] * h[a] + eye[b] * h[b] for a, b in pairs]
        + [best - eye[a] * h[a] - eye[b] * h[b] for a, b in pairs]
    )
    scores = _frame_scores(stack, camera, T, np.concatenate([best[None], plus, minus, mixed]))
    scores = scores / weights_total  # per unit, in [0, 1]
    n = stack.count
    f0, fp, fm = scores[0], scores[1:7], scores[7:13]
    fpp, fmm = scores[13 : 13 + len(pairs)], scores[13 + len(pairs) :]
    grad = (fp - fm) / (2.0 * h[:, None])  # (6, F)
    H = np.zeros((6, 6))
    H[np.arange(6), np.arange(6)] = (fp - 2.0 * f0 + fm).mean(axis=-1) / h**2
    for k, (a, b) in enumerate(pairs):
        # f(+a+b) + f(−a−b) = 2 f0 + h_a² H_aa + h_b² H_bb + 2 h_a h_b H_ab
        value = ((fpp[k] + fmm[k] - 2.0 * f0).mean() - h[a] ** 2 * H[a, a] - h[b] ** 2 * H[b, b]) / (
            2.0 * h[a] * h[b]
        )
        H[a, b] = H[b, a] = value
    G = np.cov(grad) / n
    # at a maximum H is negative definite; directions of (near) zero or positive curvature are free
    evals, evecs = np.linalg.eigh(-0.5 * (H + H.T))
    scale = float(np.max(np.abs(evals))) if evals.size else 1.0
    inv = np.where(evals > 1e-3 * scale, 1.0 / np.where(evals > 0, evals, 1.0), 1e6 / max(scale, 1e-12))
    H_inv = (evecs * inv) @ evecs.T
    out: FloatArray = H_inv @ G @ H_inv
    return out


@dataclass(frozen=True)
class HealthResult:
    """What :func:`check_extrinsic` found.

    Attributes
    ----------
    consistent
        The data agree with the extrinsic (``mahalanobis_sq <= CHI2_6_99``).
    drift
        (6,) the most likely correction ``δ = (ω, δt)`` (rad, m): the extrinsic that fits best is
        ``perturbed(T, drift)``.
    drift_covariance
        (6, 6) the covariance of ``drift`` from the frames' spread (module notes).
    mahalanobis_sq
        ``m²`` of the module notes.
    gain_t
        The best correction's gain in score, frame by frame, in standard errors of its mean.
    score, best_score
        The score of the extrinsic as given and at the best correction.
    score_sigma
        The score's own spread: the standard error of the mean of the frames' scores.
    frames, edge_points
        How many frames and depth-edge points were used.
    """

    consistent: bool
    drift: FloatArray
    drift_covariance: FloatArray
    mahalanobis_sq: float
    gain_t: float
    score: float
    best_score: float
    score_sigma: float
    frames: int
    edge_points: int

    @property
    def drift_deg(self) -> float:
        """The rotation of the correction, degrees."""
        return math.degrees(float(np.linalg.norm(self.drift[:3])))

    @property
    def drift_mm(self) -> float:
        """The translation of the correction, millimetres."""
        return 1000.0 * float(np.linalg.norm(self.drift[3:]))

    @property
    def drift_sigma(self) -> FloatArray:
        """(6,) the σ of every component of ``drift`` (rad, m)."""
        out: FloatArray = np.sqrt(np.diag(self.drift_covariance))
        return out


def check_extrinsic(
    frames: Sequence[EdgeFrame],
    camera: CameraModel,
    T_cam_lidar: Transform,
    covariance: npt.ArrayLike | None = None,
    *,
    tolerance_deg: float = DEFAULT_TOLERANCE_DEG,
    tolerance_m: float = DEFAULT_TOLERANCE_M,
) -> HealthResult:
    """Is ``T_cam_lidar`` consistent with the edges of ``frames``? (module notes)

    Parameters
    ----------
    frames
        The frames' depth edges and edge maps (:func:`edge_frame`).
    camera
        The camera model.
    T_cam_lidar
        The extrinsic to check.
    covariance
        Its (6, 6) covariance of ``(ω, t)``, if known.
    tolerance_deg, tolerance_m
        The check's resolution: drifts of this size are consistent whatever the spread.

    Raises
    ------
    ValueError
        Fewer than :data:`MIN_FRAMES` frames with depth edges in the image.
    """
    nonempty = [f for f in frames if f.points.shape[0] > 0]
    if len(nonempty) < MIN_FRAMES:
        raise ValueError(
            f"{len(nonempty)} of {len(frames)} frames have depth edges; the check needs at least {MIN_FRAMES}"
        )
    used = _Stacked.of(nonempty, camera, T_cam_lidar)
    if used.count < MIN_FRAMES:
        raise ValueError(
            f"{used.count} of {len(frames)} frames have depth edges in the image; "
            f"the check needs at least {MIN_FRAMES}"
        )
    n = used.count
    weights_total = used.unit_weights()
    ones = np.ones(n) / weights_total.sum()
    best = _search(used, camera, T_cam_lidar, ones, np.zeros(6), _START_STEP)
    at = _frame_scores(used, camera, T_cam_lidar, np.stack([np.zeros(6), best]))
    C_drift = _sandwich(used, camera, T_cam_lidar, best, weights_total)
    C_tol = np.diag([math.radians(tolerance_deg) ** 2] * 3 + [tolerance_m**2] * 3)
    C = C_drift + C_tol
    if covariance is not None:
        C = C + np.asarray(covariance, dtype=np.float64).reshape(6, 6)
    m2 = float(best @ np.linalg.solve(C, best))
    per_frame = at[0] / weights_total
    score_sigma = float(np.std(per_frame, ddof=1) / math.sqrt(n))
    # the gain of the best correction, frame by frame, in standard errors of its mean
    gain = (at[1] - at[0]) / weights_total
    gain_se = float(np.std(gain, ddof=1) / math.sqrt(n))
    gain_t = float(gain.mean() / gain_se) if gain_se > 0 else (math.inf if gain.mean() > 0 else 0.0)
    return HealthResult(
        consistent=m2 <= CHI2_6_99 and gain_t <= GAIN_T_MAX,
        gain_t=gain_t,
        drift=best,
        drift_covariance=C_drift,
        mahalanobis_sq=m2,
        score=float(at[0] @ ones),
        best_score=float(at[1] @ ones),
        score_sigma=score_sigma,
        frames=used.count,
        edge_points=int(used.points.shape[0]),
    )
