"""Intrinsic calibration of a camera from views of a planar target (Zhang's method, via OpenCV).

:func:`calibrate_sequence` is the whole job on an image sequence: still runs and detection
(:func:`~thermomap.calib.views.collect_views`), view selection
(:func:`~thermomap.calib.views.select_views`) and :func:`calibrate_intrinsics`.

:func:`calibrate_intrinsics` runs ``cv2.calibrateCamera`` (pinhole, radial-tangential
``k1 k2 p1 p2 k3``) or ``cv2.fisheye.calibrate`` (equidistant ``k1..k4``, skew fixed at 0), seeded
by an initial guess when one is given, and rejects outlier views one at a time: while the worst
view's RMS reprojection error exceeds ``max(outlier_factor × median, outlier_floor_px)`` and more
than ``min_views`` views remain (and at most ``max_rejected_fraction`` of them have gone), it is
dropped and the calibration rerun.

Standard deviations of the intrinsic parameters come from the Gauss–Newton covariance at the
solution, ``σ² (Jᵀ J)⁻¹`` with ``σ²`` the residual variance (sum of squares over ``2N − p``), the
views' poses eliminated by a Schur complement; the Jacobians are OpenCV's own
(``projectPoints`` / ``fisheye.projectPoints``). Like OpenCV's ``stdDeviationsIntrinsics`` they
assume independent corner errors and so understate the spread when corner errors are correlated
along a view's edges.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, replace
from typing import Any

import cv2
import numpy as np
import numpy.typing as npt

from thermomap.calib import views
from thermomap.camera.intrinsics import CameraModelName, Intrinsics
from thermomap.detect.preprocess import PolarityChoice
from thermomap.errors import CalibrationError, InputError
from thermomap.targets.plate import PlateTarget
from thermomap.types import ThermalFrame

__all__ = [
    "PARAMETER_NAMES",
    "IntrinsicResult",
    "SequenceCalibration",
    "calibrate_intrinsics",
    "calibrate_sequence",
    "reprojection_residuals",
]

logger = logging.getLogger(__name__)

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.intp]

PARAMETER_NAMES: dict[CameraModelName, tuple[str, ...]] = {
    "pinhole": ("fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2", "k3"),
    "fisheye": ("fx", "fy", "cx", "cy", "k1", "k2", "k3", "k4"),
}
_CRITERIA = (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 200, 1e-12)
_MIN_POINTS_PER_VIEW = 4


@dataclass(frozen=True, eq=False)
class IntrinsicResult:
    """An intrinsic calibration.

    Attributes
    ----------
    intrinsics
        The camera: model, ``K``, distortion, image size.
    rms_px
        RMS reprojection error over every corner of the used views, pixels (OpenCV's ``rms``).
    used
        (V,) indices (into the views given) of the views the solution uses, ascending.
    per_view_rms_px
        (V,) RMS reprojection error of each used view, pixels.
    rejected
        (R,) indices of the views rejected as outliers, in the order they were dropped.
    rejected_rms_px
        (R,) their RMS error when they were dropped, pixels.
    std
        (P,) standard deviations of :attr:`parameters`, in the same order (:data:`PARAMETER_NAMES`).
    T_cam_target
        (V, 4, 4) pose of the target in the camera frame for each used view (target units, metres
        for ``target.yml`` boards).
    residuals_px
        The used views' residuals, observed minus projected, each (N_i, 2) pixels.
    """

    intrinsics: Intrinsics
    rms_px: float
    used: IntArray
    per_view_rms_px: FloatArray
    rejected: IntArray
    rejected_rms_px: FloatArray
    std: FloatArray
    T_cam_target: FloatArray
    residuals_px: tuple[FloatArray, ...]

    @property
    def parameter_names(self) -> tuple[str, ...]:
        return PARAMETER_NAMES[self.intrinsics.model]

    @property
    def parameters(self) -> FloatArray:
        """(P,) ``fx, fy, cx, cy`` and the distortion coefficients."""
        intr = self.intrinsics
        return np.concatenate([[intr.fx, intr.fy, intr.cx, intr.cy], intr.dist])

    def std_of(self, name: str) -> float:
        """Standard deviation of one parameter by name (``"fx"``, ``"k1"``, ...)."""
        return float(self.std[self.parameter_names.index(name)])


def _check_views(
    image_points: Sequence[npt.ArrayLike], object_points: npt.ArrayLike | Sequence[npt.ArrayLike]
) -> tuple[list[FloatArray], list[FloatArray]]:
    images = [np.asarray(p, dtype=np.float64) for p in image_points]
    if len(images) == 0:
        raise ValueError("image_points must hold at least one view")
    objects_in = np.asarray(object_points, dtype=np.float64) if not isinstance(object_points, list) else None
    if objects_in is not None and objects_in.ndim == 2:
        objects = [objects_in] * len(images)
    else:
        objects = [np.asarray(p, dtype=np.float64) for p in object_points]  # type: ignore[union-attr]
    if len(objects) != len(images):
        raise ValueError(f"got {len(images)} views of image points but {len(objects)} of object points")
    for i, (img, obj) in enumerate(zip(images, objects, strict=True)):
        if img.ndim != 2 or img.shape[1] != 2:
            raise ValueError(f"image_points[{i}] must have shape (N, 2), got {img.shape}")
        if obj.ndim != 2 or obj.shape[1] != 3:
            raise ValueError(f"object_points[{i}] must have shape (N, 3), got {obj.shape}")
        if img.shape[0] != obj.shape[0] or img.shape[0] < _MIN_POINTS_PER_VIEW:
            raise ValueError(
                f"view {i}: expected matching (N, 2) and (N, 3) with N >= {_MIN_POINTS_PER_VIEW}, "
                f"got {img.shape} and {obj.shape}"
            )
        if not (np.isfinite(img).all() and np.isfinite(obj).all()):
            raise ValueError(f"view {i} holds non-finite points")
    return images, objects


def _pose(rvec: npt.ArrayLike, tvec: npt.ArrayLike) -> FloatArray:
    T = np.eye(4)
    T[:3, :3] = cv2.Rodrigues(np.asarray(rvec, dtype=np.float64).reshape(3))[0]
    T[:3, 3] = np.asarray(tvec, dtype=np.float64).reshape(3)
    return T


def _project(
    model: CameraModelName,
    obj: FloatArray,
    rvec: FloatArray,
    tvec: FloatArray,
    K: FloatArray,
    dist: FloatArray,
) -> tuple[FloatArray, FloatArray]:
    """Projected points (N, 2) and the Jacobian (2N, 6 + P) over (rvec, tvec, fx, fy, cx, cy, dist)."""
    jacobian: FloatArray
    if model == "pinhole":
        uv, jac = cv2.projectPoints(obj.reshape(-1, 1, 3), rvec, tvec, K, dist)
        jacobian = np.asarray(jac, dtype=np.float64)[:, : 10 + dist.size]
    else:
        uv, jac = cv2.fisheye.projectPoints(obj.reshape(-1, 1, 3), rvec, tvec, K, dist)
        raw = np.asarray(jac, dtype=np.float64)
        # fisheye order: fx, fy, cx, cy, k1..k4, rvec, tvec, alpha -> rvec, tvec, fx..k4 (alpha fixed)
        jacobian = np.hstack([raw[:, 8:14], raw[:, 0:8]])
    projected: FloatArray = np.asarray(uv, dtype=np.float64).reshape(-1, 2)
    return projected, jacobian


def reprojection_residuals(
    intrinsics: Intrinsics,
    T_cam_target: npt.ArrayLike,
    object_points: npt.ArrayLike,
    image_points: npt.ArrayLike,
) -> FloatArray:
    """(N, 2) observed minus projected pixels of one view, with OpenCV's projection of the model."""
    T = np.asarray(T_cam_target, dtype=np.float64)
    if T.shape != (4, 4):
        raise ValueError(f"T_cam_target must have shape (4, 4), got {T.shape}")
    obj = np.asarray(object_points, dtype=np.float64)
    img = np.asarray(image_points, dtype=np.float64)
    rvec = np.ascontiguousarray(cv2.Rodrigues(T[:3, :3])[0], dtype=np.float64)
    tvec = np.ascontiguousarray(T[:3, 3].reshape(3, 1))
    uv, _ = _project(intrinsics.model, obj, rvec, tvec, intrinsics.K, intrinsics.dist)
    return img - uv


def _calibrate_once(
    model: CameraModelName,
    objects: list[FloatArray],
    images: list[FloatArray],
    size: tuple[int, int],
    initial: Intrinsics | None,
) -> tuple[float, FloatArray, FloatArray, list[FloatArray], list[FloatArray]]:
    try:
        if model == "pinhole":
            K0 = None if initial is None else np.array(initial.K, dtype=np.float64)
            d0 = None if initial is None else np.array(initial.dist, dtype=np.float64).reshape(-1, 1)
            flags = 0 if initial is None else cv2.CALIB_USE_INTRINSIC_GUESS
            rms, K, dist, rvecs, tvecs = cv2.calibrateCamera(
                [o.astype(np.float32) for o in objects],
                [i.astype(np.float32) for i in images],
                size,
                K0,
                d0,
                flags=flags,
                criteria=_CRITERIA,
            )
        else:
            K1 = np.zeros((3, 3)) if initial is None else np.array(initial.K, dtype=np.float64)
            d1 = (
                np.zeros((4, 1))
                if initial is None
                else np.array(initial.dist, dtype=np.float64).reshape(-1, 1)
            )
            flags = cv2.fisheye.CALIB_RECOMPUTE_EXTRINSIC | cv2.fisheye.CALIB_FIX_SKEW
            if initial is not None:
                flags |= cv2.fisheye.CALIB_USE_INTRINSIC_GUESS
            rms, K, dist, rvecs, tvecs = cv2.fisheye.calibrate(
                [o.reshape(-1, 1, 3) for o in objects],
                [i.reshape(-1, 1, 2) for i in images],
                size,
                K1,
                d1,
                flags=flags,
                criteria=_CRITERIA,
            )
    except cv2.error as err:
        message = " ".join(str(err).split())
        raise CalibrationError(f"OpenCV could not calibrate the {model} model: {message}") from err
    camera: FloatArray = np.asarray(K, dtype=np.float64)
    coefficients: FloatArray = np.asarray(dist, dtype=np.float64).reshape(-1)
    if not (
        np.isfinite(camera).all() and np.isfinite(coefficients).all() and min(camera[0, 0], camera[1, 1]) > 0
    ):
        raise CalibrationError(f"the {model} calibration diverged (K = {camera.tolist()})")
    return (
        float(rms),
        camera,
        coefficients,
        [np.asarray(r, dtype=np.float64).reshape(3, 1) for r in rvecs],
        [np.asarray(t, dtype=np.float64).reshape(3, 1) for t in tvecs],
    )


def _intrinsic_std(
    model: CameraModelName,
    objects: list[FloatArray],
    images: list[FloatArray],
    K: FloatArray,
    dist: FloatArray,
    rvecs: list[FloatArray],
    tvecs: list[FloatArray],
) -> tuple[FloatArray, list[FloatArray]]:
    """Standard deviations of (fx, fy, cx, cy, dist) by the Schur complement, and the residuals."""
    n_intr = 4 + dist.size
    normal = np.zeros((n_intr, n_intr))
    squares, count = 0.0, 0
    residuals = []
    for obj, img, rvec, tvec in zip(objects, images, rvecs, tvecs, strict=True):
        uv, jac = _project(model, obj, rvec, tvec, K, dist)
        residual = img - uv
        residuals.append(residual)
        squares += float(np.sum(residual**2))
        count += residual.size
        pose, intr = jac[:, :6], jac[:, 6:]
        a = intr.T @ intr
        b = intr.T @ pose
        d = pose.T @ pose
        normal += a - b @ np.linalg.solve(d + 1e-12 * np.eye(6), b.T)
    dof = count - n_intr - 6 * len(objects)
    variance = squares / dof if dof > 0 else float("nan")
    try:
        covariance = np.linalg.inv(normal) * variance
        std = np.sqrt(np.clip(np.diag(covariance), 0.0, None))
    except np.linalg.LinAlgError:
        std = np.full(n_intr, np.inf)
    return std, residuals


def calibrate_intrinsics(
    image_points: Sequence[npt.ArrayLike],
    object_points: npt.ArrayLike | Sequence[npt.ArrayLike],
    image_size: tuple[int, int],
    *,
    model: CameraModelName = "pinhole",
    initial: Intrinsics | None = None,
    outlier_factor: float = 3.0,
    outlier_floor_px: float = 0.1,
    min_views: int = 6,
    max_rejected_fraction: float = 0.25,
) -> IntrinsicResult:
    """Calibrate a camera from views of a planar target, rejecting outlier views.

    Parameters
    ----------
    image_points
        Per view, (N_i, 2) detected corners in pixels.
    object_points
        (N, 3) target points (the same for every view, e.g. ``PlateTarget.object_points()``,
        metres, ``z = 0``) or one (N_i, 3) array per view.
    image_size
        ``(width, height)`` in pixels.
    model
        ``"pinhole"`` (5 radial-tangential coefficients) or ``"fisheye"`` (4, equidistant).
    initial
        Initial guess (e.g. from ``initial_intrinsics.yml``); its model must be ``model``. Required
        in practice for strong fisheye lenses; optional for pinhole cameras.
    outlier_factor, outlier_floor_px
        A view is an outlier when its RMS error exceeds both ``outlier_factor`` times the median
        view RMS and ``outlier_floor_px``.
    min_views
        Fewest views kept by outlier rejection (and the fewest accepted at all).
    max_rejected_fraction
        Largest fraction of the views outlier rejection may drop.

    Returns
    -------
    IntrinsicResult

    Raises
    ------
    ValueError
        Malformed points, image size or options.
    CalibrationError
        Fewer than ``min_views`` views, or OpenCV fails or diverges.
    """
    images, objects = _check_views(image_points, object_points)
    width, height = (int(v) for v in image_size)
    if width <= 0 or height <= 0:
        raise ValueError(f"image_size must be positive (width, height), got {image_size}")
    if model not in PARAMETER_NAMES:
        raise ValueError(f"model must be 'pinhole' or 'fisheye', got {model!r}")
    if initial is not None and initial.model != model:
        raise ValueError(f"initial intrinsics are {initial.model}, the calibration is {model}")
    if outlier_factor <= 1 or outlier_floor_px < 0 or not 0 <= max_rejected_fraction < 1 or min_views < 3:
        raise ValueError(
            "need outlier_factor > 1, outlier_floor_px >= 0, 0 <= max_rejected_fraction < 1, min_views >= 3"
        )
    if len(images) < min_views:
        raise CalibrationError(f"{len(images)} views are too few to calibrate (need at least {min_views})")

    used = list(range(len(images)))
    rejected: list[int] = []
    rejected_rms: list[float] = []
    max_rejected = int(np.floor(max_rejected_fraction * len(images)))
    while True:
        objs = [objects[i] for i in used]
        imgs = [images[i] for i in used]
        _, K, dist, rvecs, tvecs = _calibrate_once(model, objs, imgs, (width, height), initial)
        std, residuals = _intrinsic_std(model, objs, imgs, K, dist, rvecs, tvecs)
        per_view = np.array([np.sqrt(np.mean(np.sum(r**2, axis=1))) for r in residuals])
        worst = int(np.argmax(per_view))
        limit = max(outlier_factor * float(np.median(per_view)), outlier_floor_px)
        if per_view[worst] <= limit or len(used) <= min_views or len(rejected) >= max_rejected:
            break
        logger.info(
            "view %d rejected: RMS %.3f px > %.3f px (%.1f x median)",
            used[worst],
            per_view[worst],
            limit,
            per_view[worst] / np.median(per_view),
        )
        rejected.append(used[worst])
        rejected_rms.append(float(per_view[worst]))
        del used[worst]

    intrinsics = Intrinsics(model, K, dist, width, height)
    return IntrinsicResult(
        intrinsics=intrinsics,
        rms_px=float(np.sqrt(np.mean(np.concatenate([np.sum(r**2, axis=1) for r in residuals])))),
        used=np.asarray(used, dtype=np.intp),
        per_view_rms_px=per_view,
        rejected=np.asarray(rejected, dtype=np.intp),
        rejected_rms_px=np.asarray(rejected_rms, dtype=np.float64),
        std=std,
        T_cam_target=np.array([_pose(r, t) for r, t in zip(rvecs, tvecs, strict=True)]),
        residuals_px=tuple(residuals),
    )


@dataclass(frozen=True, eq=False)
class SequenceCalibration:
    """Result of :func:`calibrate_sequence`.

    Attributes
    ----------
    result
        The calibration; ``result.used`` indexes ``selection.selected`` before outlier rejection.
    selection
        The views: ``selected`` are those the calibration used (in the order of
        ``result.per_view_rms_px``), ``rejected`` every other still run or move, with its reason
        (outlier views have reason ``outlier``).
    n_frames
        Frames read.
    snapshots
        Whether the views are single frames (snapshots) rather than still runs.
    """

    result: IntrinsicResult
    selection: views.ViewSelection
    n_frames: int
    snapshots: bool = False


def calibrate_sequence(
    frames: Iterable[ThermalFrame | npt.NDArray[Any]],
    target: PlateTarget,
    *,
    model: CameraModelName = "pinhole",
    initial: Intrinsics | None = None,
    polarity: PolarityChoice | None = None,
    clahe: bool = False,
    collect_options: views.CollectOptions | None = None,
    select_options: views.SelectOptions | None = None,
    progress: views.Progress | None = None,
    total: int = 0,
    snapshot_frames: Callable[[], Iterable[ThermalFrame | npt.NDArray[Any]]] | None = None,
) -> SequenceCalibration:
    """Calibrate a camera from a sequence of frames of a checkerboard plate.

    Parameters
    ----------
    frames
        Frames in time order (all of one size).
    target
        The plate; its pattern gives the board and its polarity.
    model, initial
        As for :func:`calibrate_intrinsics`.
    polarity
        Overrides the target's polarity (``auto`` finds it per view).
    clahe
        Equalise the detector's 8-bit pictures.
    collect_options, select_options
        See :mod:`thermomap.calib.views`.
    progress, total
        ``progress(frames_done, total)`` after every frame.
    snapshot_frames
        The same frames once more, read again: when the sequence holds no still run at all (every
        frame differs from the one before, as snapshots of a board moved between images do), every
        frame of this second reading is a view of its own (``min_run_frames`` 1).

    Raises
    ------
    InputError
        No frame, or fewer usable views than ``select_options.min_views`` (the message says why).
    CalibrationError
        OpenCV fails or diverges.
    """
    if not isinstance(target, PlateTarget):
        raise ValueError(f"target must be a PlateTarget, got {type(target).__name__}")
    pattern = target.pattern
    counted: list[int] = [0]

    def counting() -> Iterable[ThermalFrame | npt.NDArray[Any]]:
        for frame in frames:
            counted[0] += 1
            yield frame

    candidates = views.collect_views(
        counting(),
        pattern.inner_corners,
        polarity=polarity or pattern.polarity,
        options=collect_options,
        clahe=clahe,
        progress=progress,
        total=total,
    )
    if counted[0] == 0:
        raise InputError("no frames to calibrate from")
    snapshots = collect_options is not None and collect_options.min_run_frames == 1
    if snapshot_frames is not None and not snapshots and all(c.reason == "moving" for c in candidates):
        logger.info("no still run in %d frames: every frame is read as a view (snapshots)", counted[0])
        base = collect_options or views.CollectOptions()
        candidates = views.collect_views(
            snapshot_frames(),
            pattern.inner_corners,
            polarity=polarity or pattern.polarity,
            options=replace(base, min_run_frames=1),
            clahe=clahe,
            progress=progress,
            total=total,
        )
        snapshots = True
    select = select_options or views.SelectOptions()
    selection = views.select_views(candidates, select)
    selected: list[views.ViewCandidate] = selection.selected
    image_points = [v.detection.corners_uv for v in selected if v.detection is not None]
    width, height = selected[0].detection.image_size if selected[0].detection is not None else (0, 0)
    result = calibrate_intrinsics(
        image_points,
        pattern.object_points(),
        (width, height),
        model=model,
        initial=initial,
        min_views=max(3, min(select.min_views, len(image_points))),
    )
    return SequenceCalibration(
        result, selection.with_rejected(result.rejected.tolist(), "outlier"), counted[0], snapshots
    )
