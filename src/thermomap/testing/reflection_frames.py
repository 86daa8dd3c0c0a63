"""Synthetic marked-plate frames with a known homography (fast; no simulator)."""

from __future__ import annotations

import cv2
import numpy as np
import numpy.typing as npt

from thermomap.sim.scenarios.surfaces import marked_plate
from thermomap.targets import MarkedPlateTarget

PLATE_K, TAPE_K, ROOM_K = 296.0, 315.0, 295.0
_RASTERS: dict[tuple[int, float], tuple[MarkedPlateTarget, npt.NDArray[np.float32]]] = {}


def plate_raster(target: MarkedPlateTarget, m_per_px: float = 0.001) -> npt.NDArray[np.float32]:
    """The plate's clean temperatures on a ``m_per_px`` grid (cached per target object: ~0.4 s each)."""
    key = (id(target), m_per_px)
    if key not in _RASTERS or _RASTERS[key][0] is not target:
        _RASTERS[key] = (target, _raster(target, m_per_px))
    raster: npt.NDArray[np.float32] = _RASTERS[key][1].copy()
    return raster


def _raster(target: MarkedPlateTarget, m_per_px: float) -> npt.NDArray[np.float32]:
    w, h = target.plate_size_m
    gx, gy = np.meshgrid(np.arange(0, w, m_per_px) + m_per_px / 2, np.arange(0, h, m_per_px) + m_per_px / 2)
    painted = target.painted_mask(np.column_stack([gx.ravel(), gy.ravel()])).reshape(gx.shape)
    return np.where(painted, TAPE_K, PLATE_K).astype(np.float32)


def render(
    target: MarkedPlateTarget,
    H_img_plate: npt.NDArray[np.float64],
    rng: np.random.Generator,
    *,
    blob_xy_m: tuple[float, float] | None = None,
    blob_k: float = 30.0,
    noise_k: float = 0.03,
    size: tuple[int, int] = (640, 480),
) -> npt.NDArray[np.float32]:
    """A frame of the plate seen through ``H_img_plate`` (metres → pixels), with an optional warm
    reflection (Gaussian, 3 cm) on the bare metal at ``blob_xy_m``."""
    s = 0.001
    raster = plate_raster(target, s)
    if blob_xy_m is not None:
        hh, ww = raster.shape
        gx, gy = np.meshgrid((np.arange(ww) + 0.5) * s, (np.arange(hh) + 0.5) * s)
        blob = blob_k * np.exp(-((gx - blob_xy_m[0]) ** 2 + (gy - blob_xy_m[1]) ** 2) / (2 * 0.03**2))
        raster = raster + np.where(raster < TAPE_K - 1, blob, 0.04 * blob).astype(np.float32)
    A = np.array([[s, 0, 0.5 * s], [0, s, 0.5 * s], [0, 0, 1.0]])
    H = H_img_plate @ A
    plate = cv2.warpPerspective(raster, H, size, flags=cv2.INTER_AREA, borderValue=np.nan)
    image = np.where(np.isfinite(plate), plate, ROOM_K)
    return (image + rng.normal(0, noise_k, image.shape)).astype(np.float32)


def plate_homography(shift_px: float = 0.0, tilt: float = 0.0) -> npt.NDArray[np.float64]:
    """Plate metres → pixels: ~400 px/m, mild perspective."""
    return np.array([[400.0, 10.0, 200.0 + shift_px], [5.0, 390.0, 100.0], [tilt, 0.0, 1.0]])


_TARGET = marked_plate()


def target() -> MarkedPlateTarget:
    """The simulator's marked plate (one shared object, so its raster is computed once)."""
    return _TARGET
