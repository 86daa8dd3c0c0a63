"""Whether an intrinsic calibration can be trusted: the error on views left out, and plausibility checks.

A fit's own RMS says how well the model fits the views it was fitted to; it cannot tell a user without
ground truth whether the model predicts other views. :func:`held_out_errors` splits the views into
``folds`` groups, calibrates on all groups but one, and measures each left-out view against the model
fitted without it (its pose alone is fitted, with ``solvePnP``): the RMS over every left-out corner is
the *held-out error*, a pixel figure comparable to the fit RMS (it is larger; much larger says the
model is over-fitted or the views disagree).

:func:`trust_problems` lists what makes a calibration implausible, each as one short reason: a fit RMS
or a held-out error over the limits of :class:`TrustLimits`, a focal length or principal point whose σ
is a large fraction of the value or of the image, too little of the image covered by the views'
corners, too few views, a principal point outside the image.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np
import numpy.typing as npt

from thermomap.calib.intrinsic import IntrinsicResult, calibrate_intrinsics, reprojection_residuals
from thermomap.camera.intrinsics import Intrinsics
from thermomap.errors import CalibrationError

__all__ = ["HeldOut", "TrustLimits", "coverage_fraction", "held_out_errors", "trust_problems"]

logger = logging.getLogger(__name__)

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True)
class HeldOut:
    """Result of :func:`held_out_errors`.

    Attributes
    ----------
    rms_px
        RMS reprojection error over every corner of every left-out view, pixels (NaN: not measured).
    per_view_rms_px
        (V,) each view's RMS error when it was left out, pixels (NaN where its pose could not be found).
    folds
        Number of folds.
    """

    rms_px: float
    per_view_rms_px: FloatArray
    folds: int


def _pose_of(intrinsics: Intrinsics, obj: FloatArray, img: FloatArray) -> npt.NDArray[np.float64] | None:
    """T_cam_target of one view under ``intrinsics`` (4×4), or None when OpenCV finds no pose."""
    try:
        if intrinsics.model == "fisheye":
            normalised = cv2.fisheye.undistortPoints(
                img.reshape(-1, 1, 2), intrinsics.K, intrinsics.dist.reshape(-1, 1)
            )
            ok, rvec, tvec = cv2.solvePnP(obj, normalised.reshape(-1, 2), np.eye(3), None)
        else:
            ok, rvec, tvec = cv2.solvePnP(obj, img, intrinsics.K, intrinsics.dist)
    except cv2.error:
        return None
    if not ok:
        return None
    T = np.eye(4)
    T[:3, :3] = cv2.Rodrigues(rvec)[0]
    T[:3, 3] = np.asarray(tvec, dtype=np.float64).reshape(3)
    return T


def held_out_errors(
    image_points: Sequence[npt.ArrayLike],
    object_points: npt.ArrayLike,
    result: IntrinsicResult,
    *,
    folds: int = 5,
) -> HeldOut:
    """The k-fold held-out reprojection error of a calibration (module docstring).

    Parameters
    ----------
    image_points
        The views the calibration used, each (N, 2) pixels, in the order of ``result.per_view_rms_px``.
    object_points
        (N, 3) target points.
    result
        The calibration of all these views (its model, size and solution seed each fold's fit).
    folds
        Groups of views (views ``i``, ``i + folds``, ... form group ``i``); at most one per view.
    """
    images = [np.asarray(p, dtype=np.float64) for p in image_points]
    obj = np.asarray(object_points, dtype=np.float64)
    n = len(images)
    k = min(folds, n)
    per_view = np.full(n, np.nan)
    if k < 2 or n - int(np.ceil(n / k)) < 3:
        return HeldOut(float("nan"), per_view, k)
    intr = result.intrinsics
    squares: list[FloatArray] = []
    for fold in range(k):
        test = list(range(fold, n, k))
        train = [i for i in range(n) if i % k != fold]
        try:
            fit = calibrate_intrinsics(
                [images[i] for i in train],
                obj,
                (intr.width, intr.height),
                model=intr.model,
                initial=intr,
                min_views=3,
                max_rejected_fraction=0.0,
            )
        except CalibrationError as err:
            logger.info("held-out fold %d: %s", fold, err)
            continue
        for i in test:
            T = _pose_of(fit.intrinsics, obj, images[i])
            if T is None:
                continue
            try:
                residual = reprojection_residuals(fit.intrinsics, T, obj, images[i])
            except cv2.error as err:
                logger.info("held-out view %d: %s", i, " ".join(str(err).split()))
                continue
            per_view[i] = float(np.sqrt(np.mean(np.sum(residual**2, axis=1))))
            squares.append(np.sum(residual**2, axis=1))
    rms = float(np.sqrt(np.mean(np.concatenate(squares)))) if squares else float("nan")
    return HeldOut(rms, per_view, k)


def coverage_fraction(
    image_points: Sequence[npt.ArrayLike], image_size: tuple[int, int], cells: tuple[int, int] = (8, 6)
) -> float:
    """Fraction of the image's ``cells`` grid (columns, rows) in which some view has a corner."""
    width, height = image_size
    cols, rows = cells
    hit = np.zeros((rows, cols), dtype=bool)
    for points in image_points:
        uv = np.asarray(points, dtype=np.float64).reshape(-1, 2)
        cu = np.clip(((uv[:, 0] + 0.5) * cols / width).astype(int), 0, cols - 1)
        cv = np.clip(((uv[:, 1] + 0.5) * rows / height).astype(int), 0, rows - 1)
        hit[cv, cu] = True
    return float(hit.mean())


@dataclass(frozen=True)
class TrustLimits:
    """What a calibration must meet to be written without ``--accept-poor``.

    Attributes
    ----------
    max_rms_px
        Largest fit RMS, pixels (sub-pixel corners on a good board give 0.02–0.7 px).
    max_held_out_px
        Largest held-out error, pixels.
    max_focal_sigma
        Largest σ of ``fx``/``fy`` as a fraction of the value.
    max_centre_sigma
        Largest σ of ``cx``/``cy`` as a fraction of the image's width/height.
    min_coverage
        Smallest fraction of the image's 8 × 6 cells holding a corner of some view.
    min_views
        Fewest views used.
    """

    max_rms_px: float = 1.0
    max_held_out_px: float = 1.5
    max_focal_sigma: float = 0.02
    max_centre_sigma: float = 0.03
    min_coverage: float = 0.3
    min_views: int = 6


def trust_problems(
    result: IntrinsicResult,
    image_points: Sequence[npt.ArrayLike],
    held_out: HeldOut | None,
    limits: TrustLimits | None = None,
) -> list[str]:
    """The reasons a calibration is not to be trusted (empty when it passes every check)."""
    lim = limits or TrustLimits()
    intr = result.intrinsics
    problems: list[str] = []
    if not result.rms_px <= lim.max_rms_px:
        problems.append(f"fit RMS {result.rms_px:.2f} px > {lim.max_rms_px:g} px")
    if held_out is not None and np.isfinite(held_out.rms_px) and held_out.rms_px > lim.max_held_out_px:
        problems.append(f"held-out error {held_out.rms_px:.2f} px > {lim.max_held_out_px:g} px")
    for name, value in (("fx", intr.fx), ("fy", intr.fy)):
        sigma = result.std_of(name)
        if not sigma <= lim.max_focal_sigma * abs(value):
            problems.append(f"σ({name}) {sigma:.3g} px is over {100 * lim.max_focal_sigma:g} % of {name}")
    for name, side in (("cx", intr.width), ("cy", intr.height)):
        sigma = result.std_of(name)
        if not sigma <= lim.max_centre_sigma * side:
            problems.append(f"σ({name}) {sigma:.3g} px is over {100 * lim.max_centre_sigma:g} % of the image")
    if not (-0.5 <= intr.cx <= intr.width - 0.5 and -0.5 <= intr.cy <= intr.height - 0.5):
        problems.append(f"principal point ({intr.cx:.0f}, {intr.cy:.0f}) px outside the image")
    coverage = coverage_fraction(image_points, (intr.width, intr.height))
    if coverage < lim.min_coverage:
        problems.append(
            f"the views cover {100 * coverage:.0f} % of the image (< {100 * lim.min_coverage:g} %)"
        )
    if len(result.used) < lim.min_views:
        problems.append(f"{len(result.used)} views used (< {lim.min_views})")
    return problems
