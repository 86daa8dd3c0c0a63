"""Automatic checks of a dataset's calibration pairs, before calibration.

Per pair (thresholds in :class:`VerifyThresholds`, reasons in ``docs/verify.md``):

* **plane fit**: RMS of the LiDAR points about their own least-squares plane (metres), flag ``plane_rms``;
* **coverage**: points and VLP-16 rings on each plane, flags ``few_points``, ``few_rings``;
* **pattern**: reprojection RMS of the detected pattern under the stored ``T_cam_target`` (pixels),
  flag ``reprojection``;
* **agreement**: a provisional calibration on every pair not rejected, then each pair's point-to-plane
  RMS and LiDAR-vs-camera normal angle under it, and the same *held out* (solved without the pair, when
  the rest still constrain the six degrees of freedom). A pair whose held-out RMS or angle is far from the
  others' (robust z-score on the median absolute deviation) and above an absolute floor is flagged
  ``outlier``;
* **duplicates**: two pairs whose camera planes are nearly the same (same pose recorded twice); the later
  one is flagged ``duplicate``.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt

from thermomap.acquisition.dataset import Dataset, DatasetPair
from thermomap.calib.dataset_solve import PosePlanes, calibrate_pairs, min_pairs_needed
from thermomap.camera import Intrinsics, camera_from_intrinsics
from thermomap.errors import CalibrationError
from thermomap.geometry import Plane, Transform

__all__ = [
    "PairCheck",
    "VerifyResult",
    "VerifyThresholds",
    "check_pairs",
    "lidar_rings",
    "pair_status",
    "reprojection_rms_px",
    "robust_z",
    "verify_dataset",
]

logger = logging.getLogger(__name__)

FloatArray = npt.NDArray[np.float64]

#: VLP-16 beam elevations: -15° to +15° in 2° steps.
VLP16_FIRST_RING_DEG = -15.0
VLP16_RING_STEP_DEG = 2.0
_MAD_TO_SIGMA = 1.4826


@dataclass(frozen=True)
class VerifyThresholds:
    """When a check flags a pair.

    Attributes
    ----------
    max_plane_rms_m
        Largest RMS of a plane's LiDAR points about their own plane (a VLP-16 has ~1-2 cm range noise).
    min_points
        Fewest LiDAR points on a plane.
    min_rings
        Fewest VLP-16 rings crossing a plane (3 make a plane's tilt observable in both directions).
    max_reprojection_px
        Largest pattern reprojection RMS, pixels.
    outlier_z
        Robust z-score (median / 1.4826 MAD) above which a pair's held-out residual is an outlier.
    min_outlier_rms_m, min_outlier_angle_deg
        Absolute floors: a pair is an outlier only if its held-out RMS or normal angle also exceeds these
        (keeps a set of uniformly good pairs, whose MAD is tiny, from flagging noise).
    max_consistent_excess_m
        The other pairs agree without a pair when each one's excess RMS (its point-to-plane RMS beyond its
        own plane-fit scatter) under their solution is at most this.
    duplicate_angle_deg, duplicate_distance_m
        Two pairs whose camera planes differ by less than both are duplicates.
    """

    max_plane_rms_m: float = 0.03
    min_points: int = 30
    min_rings: int = 3
    max_reprojection_px: float = 1.0
    outlier_z: float = 3.5
    min_outlier_rms_m: float = 0.02
    min_outlier_angle_deg: float = 2.0
    max_consistent_excess_m: float = 0.005
    duplicate_angle_deg: float = 0.5
    duplicate_distance_m: float = 0.01


@dataclass(frozen=True)
class PairCheck:
    """The checks of one pair.

    Attributes
    ----------
    pair_id
        The pair's id.
    status
        ``valid`` or ``rejected`` (from ``dataset.yml``; a pair without one is valid).
    plane_rms_m, points, rings
        Per plane: RMS about the own fit (metres), point count, VLP-16 ring count.
    reprojection_rms_px
        Pattern reprojection RMS (pixels), NaN without pattern points.
    calib_rms_m, calib_angle_deg
        Point-to-plane RMS (metres) and worst LiDAR-vs-camera normal angle (degrees) under the provisional
        calibration of all valid pairs; NaN when it could not be solved or the pair was not in it.
    heldout_rms_m, heldout_angle_deg
        The same under the calibration without this pair; NaN when the others cannot be solved alone.
    loo_rotation_deg, loo_translation_m
        How much the calibration moves when this pair is left out (its influence).
    z_score
        The larger robust z-score of the held-out RMS and angle (or of the in-fit ones without held-out).
    duplicate_of
        The earlier pair this one duplicates, or None.
    flags
        Names of the checks that failed (empty: the pair looks good).
    """

    pair_id: str
    status: str
    plane_rms_m: tuple[float, ...]
    points: tuple[int, ...]
    rings: tuple[int, ...]
    reprojection_rms_px: float
    calib_rms_m: float = math.nan
    calib_angle_deg: float = math.nan
    heldout_rms_m: float = math.nan
    heldout_angle_deg: float = math.nan
    loo_rotation_deg: float = math.nan
    loo_translation_m: float = math.nan
    z_score: float = math.nan
    duplicate_of: str | None = None
    flags: list[str] = field(default_factory=list)

    def as_dict(self) -> dict[str, Any]:
        """Plain values (NaN becomes None), for JSON."""

        def plain(v: Any) -> Any:
            if isinstance(v, float):
                return v if math.isfinite(v) else None
            if isinstance(v, tuple | list):
                return [plain(x) for x in v]
            return v

        return {k: plain(v) for k, v in self.__dict__.items()}


@dataclass(frozen=True)
class VerifyResult:
    """The checks of a dataset.

    Attributes
    ----------
    checks
        One per pair, in the manifest's order.
    T_cam_lidar
        The provisional calibration (all valid pairs), or None when it could not be solved.
    calibration_note
        Why there is no provisional calibration, or "".
    thresholds
        What the flags were judged against.
    """

    checks: tuple[PairCheck, ...]
    T_cam_lidar: Transform | None
    calibration_note: str
    thresholds: VerifyThresholds

    @property
    def flagged(self) -> list[str]:
        return [c.pair_id for c in self.checks if c.flags]

    def summary(self) -> str:
        """One line: pairs, flagged pairs by flag, the provisional calibration's state."""
        counts: dict[str, int] = {}
        for c in self.checks:
            for f in c.flags:
                counts[f] = counts.get(f, 0) + 1
        flags = ", ".join(f"{n} {name}" for name, n in sorted(counts.items())) or "none"
        rejected = sum(c.status == "rejected" for c in self.checks)
        calib = "provisional calibration solved" if self.T_cam_lidar is not None else self.calibration_note
        return f"{len(self.checks)} pairs ({rejected} rejected), {len(self.flagged)} flagged; flags: {flags}; {calib}"


def pair_status(entry: dict[str, Any]) -> str:
    """A manifest entry's status: ``rejected`` if so marked, else ``valid``."""
    return "rejected" if entry.get("status") == "rejected" else "valid"


def lidar_rings(points_lidar: npt.ArrayLike) -> npt.NDArray[np.int64]:
    """VLP-16 ring index (0 = lowest beam) of points from their elevation angle.

    Parameters
    ----------
    points_lidar
        (N, 3) points in the LiDAR frame, metres.

    Returns
    -------
    (N,) ring indices 0..15 (clipped).
    """
    P = _check_points(points_lidar, "points_lidar")
    elevation_deg = np.degrees(np.arctan2(P[:, 2], np.hypot(P[:, 0], P[:, 1])))
    ring = np.rint((elevation_deg - VLP16_FIRST_RING_DEG) / VLP16_RING_STEP_DEG)
    return np.clip(ring, 0, 15).astype(np.int64)


def reprojection_rms_px(
    intrinsics: Intrinsics,
    T_cam_target: npt.ArrayLike,
    object_points_m: npt.ArrayLike,
    image_points_px: npt.ArrayLike,
) -> float:
    """RMS distance (pixels) between detected image points and the object points projected under a pose.

    Parameters
    ----------
    intrinsics
        The camera.
    T_cam_target
        (4, 4) target pose in the camera frame.
    object_points_m
        (N, 3) pattern points in the target frame, metres.
    image_points_px
        (N, 2) detected ``(u, v)``, pixels.

    Returns
    -------
    The RMS, or NaN when no point projects.
    """
    T = np.asarray(T_cam_target, dtype=np.float64)
    if T.shape != (4, 4):
        raise ValueError(f"T_cam_target must have shape (4, 4), got {T.shape}")
    obj = _check_points(object_points_m, "object_points_m")
    uv = np.asarray(image_points_px, dtype=np.float64)
    if uv.shape != (obj.shape[0], 2):
        raise ValueError(f"image_points_px must have shape ({obj.shape[0]}, 2), got {uv.shape}")
    projected, ok = camera_from_intrinsics(intrinsics).project(obj @ T[:3, :3].T + T[:3, 3])
    if not ok.any():
        return math.nan
    return float(np.sqrt(np.mean(np.sum((projected[ok] - uv[ok]) ** 2, axis=1))))


def robust_z(values: npt.ArrayLike) -> FloatArray:
    """Robust z-scores ``(x - median) / (1.4826 MAD)`` of the finite values (NaN stays NaN).

    A zero MAD (all values alike) gives 0 for values at the median and +inf above it.
    """
    x = np.asarray(values, dtype=np.float64)
    if x.ndim != 1:
        raise ValueError(f"values must have shape (N,), got {x.shape}")
    finite = np.isfinite(x)
    out = np.full(x.shape, np.nan)
    if not finite.any():
        return out
    med = float(np.median(x[finite]))
    mad = _MAD_TO_SIGMA * float(np.median(np.abs(x[finite] - med)))
    dev = x[finite] - med
    with np.errstate(divide="ignore", invalid="ignore"):
        out[finite] = np.where(dev == 0.0, 0.0, dev / mad) if mad > 0 else np.where(dev > 0, np.inf, 0.0)
    return out


def _check_points(points: npt.ArrayLike, name: str) -> FloatArray:
    P = np.asarray(points, dtype=np.float64)
    if P.ndim != 2 or P.shape[1] != 3:
        raise ValueError(f"{name} must have shape (N, 3), got {P.shape}")
    return P


def _residuals(planes: PosePlanes, T: Transform) -> tuple[float, float]:
    """Point-to-plane RMS (m) and worst normal angle (deg) of a pair under ``T_cam_lidar``."""
    sq: list[FloatArray] = []
    worst = 0.0
    for j in range(planes.num_planes):
        n_cam = planes.normals_cam[j]
        p_cam = T.apply(planes.points_lidar[j])
        sq.append((p_cam @ n_cam - planes.distances_cam_m[j]) ** 2)
        n_lidar_in_cam = Plane.from_points(p_cam).normal
        cos = abs(float(n_lidar_in_cam @ n_cam))
        worst = max(worst, math.degrees(math.acos(min(1.0, cos))))
    return float(np.sqrt(np.mean(np.concatenate(sq)))), worst


def _solve(pairs: Sequence[PosePlanes]) -> Transform | None:
    # Equal plane weights, not the calibration's uncertainty weighting: with a gross outlier among the
    # pairs, the camera-plane noise level the weighted solve estimates from the residuals grows and
    # spreads the outlier over the other pairs, which is what these checks must not do.
    try:
        return calibrate_pairs(pairs, weighting="planes", extra_camera_noise=False).T_cam_lidar
    except (CalibrationError, ValueError) as err:
        logger.info("provisional calibration of %d pairs failed: %s", len(pairs), err)
        return None


def _duplicates(pairs: Sequence[DatasetPair], th: VerifyThresholds) -> dict[str, str]:
    """Later pair id -> earlier pair id for pairs whose camera planes all nearly coincide."""
    out: dict[str, str] = {}
    if not pairs:
        return out
    g = min(p.planes.num_planes for p in pairs)
    normals = np.stack([p.planes.normals_cam[:g] for p in pairs])  # (P, G, 3)
    dists = np.stack([p.planes.distances_cam_m[:g] for p in pairs])  # (P, G)
    cos = np.clip(np.einsum("agk,bgk->abg", normals, normals), -1.0, 1.0)
    angle = np.degrees(np.arccos(cos)).max(axis=2)
    offset = np.abs(dists[:, None, :] - dists[None, :, :]).max(axis=2)
    close = (angle < th.duplicate_angle_deg) & (offset < th.duplicate_distance_m)
    close &= np.triu(np.ones_like(close), k=1).astype(bool)
    for a, b in zip(*np.nonzero(close), strict=True):
        pid = pairs[int(b)].pair_id
        out.setdefault(pid, pairs[int(a)].pair_id)
    return out


def check_pairs(
    pairs: Sequence[DatasetPair],
    intrinsics: Intrinsics,
    pattern: Sequence[dict[str, Any] | None],
    thresholds: VerifyThresholds | None = None,
    *,
    with_leave_one_out: bool = True,
) -> VerifyResult:
    """Run every check on a dataset's pairs.

    Parameters
    ----------
    pairs
        The dataset's pairs (rejected ones are checked but left out of the provisional calibration).
    intrinsics
        The camera.
    pattern
        Per pair, its ``pattern_points`` mapping (``image_points_px``, ``object_points_m``), or None.
    thresholds
        When to flag.
    with_leave_one_out
        Also solve without each pair (held-out residuals, influence); P extra solves.

    Returns
    -------
    VerifyResult
    """
    th = thresholds or VerifyThresholds()
    if len(pattern) != len(pairs):
        raise ValueError(f"pattern must hold one entry per pair ({len(pairs)}), got {len(pattern)}")
    base: list[dict[str, Any]] = []
    for pair, pat in zip(pairs, pattern, strict=True):
        rms, counts, rings = [], [], []
        for points in pair.planes.points_lidar:
            rms.append(Plane.from_points(points).fit_rms(points))
            counts.append(int(points.shape[0]))
            rings.append(int(np.unique(lidar_rings(points)).size))
        reproj = math.nan
        if pat and pat.get("image_points_px") is not None and pat.get("object_points_m") is not None:
            reproj = reprojection_rms_px(
                intrinsics, pair.T_cam_target, pat["object_points_m"], pat["image_points_px"]
            )
        flags = []
        if max(rms) > th.max_plane_rms_m:
            flags.append("plane_rms")
        if min(counts) < th.min_points:
            flags.append("few_points")
        if min(rings) < th.min_rings:
            flags.append("few_rings")
        if math.isfinite(reproj) and reproj > th.max_reprojection_px:
            flags.append("reprojection")
        base.append(
            {
                "pair_id": pair.pair_id,
                "status": pair_status(pair.entry),
                "plane_rms_m": tuple(rms),
                "points": tuple(counts),
                "rings": tuple(rings),
                "reprojection_rms_px": reproj,
                "flags": flags,
            }
        )

    valid = [i for i, b in enumerate(base) if b["status"] == "valid"]
    planes = [pairs[i].planes for i in valid]
    note = ""
    T_all = None
    need = min_pairs_needed(max((p.num_planes for p in planes), default=1))
    if len(planes) < need:
        note = f"no provisional calibration: {len(planes)} valid pair(s), need {need}"
    else:
        T_all = _solve(planes)
        if T_all is None:
            note = "no provisional calibration: the solve failed (see the log)"
    if T_all is not None:
        own = [float(np.sqrt(np.mean(np.square(base[i]["plane_rms_m"])))) for i in valid]
        for i, pp in zip(valid, planes, strict=True):
            base[i]["calib_rms_m"], base[i]["calib_angle_deg"] = _residuals(pp, T_all)
        rest_excess: dict[int, float] = {}
        if with_leave_one_out and len(planes) - 1 >= need:
            for k, i in enumerate(valid):
                rest = planes[:k] + planes[k + 1 :]
                T_k = _solve(rest)
                if T_k is None:
                    continue
                base[i]["heldout_rms_m"], base[i]["heldout_angle_deg"] = _residuals(planes[k], T_k)
                base[i]["loo_rotation_deg"] = math.degrees(T_k.rotation_angle_to(T_all))
                base[i]["loo_translation_m"] = T_k.translation_distance_to(T_all)
                rest_own = own[:k] + own[k + 1 :]
                rest_excess[k] = max(
                    _excess(_residuals(p, T_k)[0], o) for p, o in zip(rest, rest_own, strict=True)
                )
        _flag_outliers([base[i] for i in valid], own, rest_excess, th)

    dups = _duplicates(pairs, th)
    for b in base:
        if b["pair_id"] in dups:
            b["duplicate_of"] = dups[b["pair_id"]]
            b["flags"].append("duplicate")
    return VerifyResult(tuple(PairCheck(**b) for b in base), T_all, note, th)


def _excess(rms_m: float, own_rms_m: float) -> float:
    """The part of a point-to-plane RMS not explained by the points' own scatter about their plane."""
    return math.sqrt(max(rms_m * rms_m - own_rms_m * own_rms_m, 0.0)) if math.isfinite(rms_m) else math.nan


def _flag_outliers(
    rows: list[dict[str, Any]], own: list[float], rest_excess: dict[int, float], th: VerifyThresholds
) -> None:
    """Flag the pairs that disagree with the others (see ``docs/verify.md``).

    A pair is an outlier when it is the one whose removal leaves the others in the best agreement, they
    then agree (each one's excess RMS at most ``max_consistent_excess_m``) and it does not (its held-out excess RMS or normal
    angle above the floors). When that cannot be tested (the pair is indispensable, or no single removal
    makes the rest agree) the joint solution's excess RMS and angle are judged by a robust z-score.
    """
    joint = np.array([_excess(r["calib_rms_m"], o) for r, o in zip(rows, own, strict=True)])
    held = np.array([_excess(r.get("heldout_rms_m", math.nan), o) for r, o in zip(rows, own, strict=True)])
    z_joint = np.fmax(robust_z(joint), robust_z(np.array([r["calib_angle_deg"] for r in rows])))
    z_held = np.fmax(robust_z(held), robust_z(np.array([r.get("heldout_angle_deg", math.nan) for r in rows])))
    single: set[int] = set()
    if rest_excess:
        best = min(rest_excess, key=lambda k: rest_excess[k])
        logger.debug("excess of the rest without each pair: %s", rest_excess)
        if rest_excess[best] <= th.max_consistent_excess_m and (
            held[best] > th.min_outlier_rms_m or rows[best]["heldout_angle_deg"] > th.min_outlier_angle_deg
        ):
            single.add(best)
    explained = bool(single)
    for k, r in enumerate(rows):
        r["z_score"] = float(z_held[k]) if math.isfinite(z_held[k]) else float(z_joint[k])
        if k in single:
            r["flags"].append("outlier")
        elif not explained and k not in rest_excess:
            far = joint[k] > th.min_outlier_rms_m or r["calib_angle_deg"] > th.min_outlier_angle_deg
            if far and z_joint[k] > th.outlier_z:
                r["flags"].append("outlier")


def verify_dataset(
    dataset: Dataset,
    pattern: Sequence[dict[str, Any] | None],
    thresholds: VerifyThresholds | None = None,
    *,
    with_leave_one_out: bool = True,
) -> VerifyResult:
    """:func:`check_pairs` on a read dataset (``pattern`` as read from each pair's ``pattern_points``)."""
    return check_pairs(
        dataset.pairs, dataset.intrinsics, pattern, thresholds, with_leave_one_out=with_leave_one_out
    )
