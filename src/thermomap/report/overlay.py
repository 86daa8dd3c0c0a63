"""LiDAR points projected over a camera image: the quickest visual check of a calibration.

Points are coloured by their range from the LiDAR (near: dark, far: bright, matplotlib's ``turbo``
map by default) and drawn far to near, so that nearer points cover farther ones; the image below is
shown in grey, robustly stretched (thermal frames have a small useful range). Edges of objects are
where a calibration error shows: the points' range steps must sit on the image's edges.
"""

from __future__ import annotations

import os
from typing import Any

import numpy as np
import numpy.typing as npt

from thermomap.camera import CameraModel, Intrinsics, camera_from_intrinsics
from thermomap.geometry import Transform
from thermomap.geometry.checks import check_points
from thermomap.io.images import write_png8
from thermomap.mapping.colormap import colormap_lut
from thermomap.report.framed import ColourBar, framed_picture

__all__ = ["display_gray", "overlay_points", "overlay_range_m", "write_overlay"]

U8Image = npt.NDArray[np.uint8]


def display_gray(image: npt.ArrayLike, percentiles: tuple[float, float] = (1.0, 99.0)) -> U8Image:
    """(H, W) uint8 grey picture of any image: colour averaged, the percentile range stretched to 0..255."""
    arr = np.asarray(image, dtype=np.float64)
    if arr.ndim == 3:
        arr = arr.mean(axis=2)
    if arr.ndim != 2:
        raise ValueError(f"image must have shape (H, W) or (H, W, 3), got {np.shape(image)}")
    finite = arr[np.isfinite(arr)]
    if finite.size == 0:
        return np.zeros(arr.shape, dtype=np.uint8)
    lo, hi = np.percentile(finite, percentiles)
    scale = 255.0 / (hi - lo) if hi > lo else 0.0
    out: U8Image = np.clip((np.nan_to_num(arr, nan=lo) - lo) * scale, 0.0, 255.0).astype(np.uint8)
    return out


def overlay_points(
    image: npt.NDArray[Any],
    points_lidar: npt.ArrayLike,
    T_cam_lidar: Transform,
    camera: CameraModel | Intrinsics,
    *,
    range_m: tuple[float, float] | None = None,
    radius_px: int = 1,
    colormap: str = "turbo",
    marks_px: npt.ArrayLike | None = None,
) -> U8Image:
    """Draw LiDAR points, coloured by range, over an image.

    Parameters
    ----------
    image
        (H, W) or (H, W, 3) frame of the camera, any dtype.
    points_lidar
        (N, 3) points, LiDAR frame, metres.
    T_cam_lidar
        The calibration: ``p_cam = R p_lidar + t``.
    camera
        The camera's intrinsics or model (its size must be the image's).
    range_m
        ``(near, far)`` of the colour scale, metres; default: the 2nd and 98th percentiles of the visible
        points' ranges.
    radius_px
        Each point is a square of side ``2 radius_px + 1`` pixels.
    colormap
        A matplotlib colour map name.
    marks_px
        (M, 2) pixels ``(u, v)`` to mark with white crosses (e.g. the detected pattern points).

    Returns
    -------
    (H, W, 3) uint8 RGB picture. Points behind the camera or outside the image are not drawn.

    Raises
    ------
    ValueError
        On an image whose size differs from the camera's, or points that are not (N, 3).
    """
    cam = camera_from_intrinsics(camera) if isinstance(camera, Intrinsics) else camera
    pixels = np.asarray(image)
    h, w = pixels.shape[:2]
    if (cam.width, cam.height) != (w, h):
        raise ValueError(f"image is {w}x{h} px but the camera is {cam.width}x{cam.height}")
    picture = np.repeat(display_gray(pixels)[:, :, None], 3, axis=2)
    picture = (picture * 0.7).astype(np.uint8)  # dim the background so the colours stand out
    uv, ranges = _in_view(points_lidar, T_cam_lidar, cam)
    col = np.clip(np.rint(uv[:, 0]).astype(np.intp), 0, w - 1)
    row = np.clip(np.rint(uv[:, 1]).astype(np.intp), 0, h - 1)
    if ranges.size:
        near, far = range_m if range_m is not None else _default_range(ranges)
        span = max(far - near, 1e-6)
        lut = colormap_lut(colormap)
        level = np.clip(np.rint((ranges - near) / span * 255.0), 0, 255).astype(np.intp)
        order = np.argsort(-ranges, kind="stable")  # far first: near points drawn last, on top
        col, row, level = col[order], row[order], level[order]
        offsets = np.arange(-radius_px, radius_px + 1)
        du, dv = np.meshgrid(offsets, offsets)
        cc = np.clip(col[:, None] + du.ravel()[None, :], 0, w - 1).ravel()
        rr = np.clip(row[:, None] + dv.ravel()[None, :], 0, h - 1).ravel()
        picture[rr, cc] = lut[np.repeat(level, du.size)]
    if marks_px is not None:
        _marks(picture, np.asarray(marks_px, dtype=np.float64).reshape(-1, 2))
    return picture


def _in_view(
    points_lidar: npt.ArrayLike, T_cam_lidar: Transform, cam: CameraModel
) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]:
    points = check_points(points_lidar, "points_lidar", finite=False)
    points = points[np.isfinite(points).all(axis=1)]
    uv, visible = cam.project(T_cam_lidar.apply(points))
    visible &= np.isfinite(uv).all(axis=1)
    uv, ranges = uv[visible], np.linalg.norm(points[visible], axis=1)
    w, h = cam.width, cam.height
    inside = (uv[:, 0] > -0.5) & (uv[:, 0] < w - 0.5) & (uv[:, 1] > -0.5) & (uv[:, 1] < h - 0.5)
    return uv[inside], ranges[inside]


def _default_range(ranges: npt.NDArray[np.float64]) -> tuple[float, float]:
    near, far = np.percentile(ranges, [2.0, 98.0])
    return float(near), float(far)


def overlay_range_m(
    points_lidar: npt.ArrayLike, T_cam_lidar: Transform, camera: CameraModel | Intrinsics
) -> tuple[float, float] | None:
    """The colour scale :func:`overlay_points` uses by default: ``(near, far)`` metres, or None (no point seen)."""
    cam = camera_from_intrinsics(camera) if isinstance(camera, Intrinsics) else camera
    _, ranges = _in_view(points_lidar, T_cam_lidar, cam)
    return _default_range(ranges) if ranges.size else None


def _marks(picture: U8Image, uv: npt.NDArray[np.float64]) -> None:
    h, w = picture.shape[:2]
    uv = uv[np.isfinite(uv).all(axis=1)]
    col = np.rint(uv[:, 0]).astype(np.intp)
    row = np.rint(uv[:, 1]).astype(np.intp)
    arm = np.arange(-3, 4)
    cc = np.concatenate([col[:, None] + arm, np.repeat(col[:, None], arm.size, axis=1)], axis=1).ravel()
    rr = np.concatenate([np.repeat(row[:, None], arm.size, axis=1), row[:, None] + arm], axis=1).ravel()
    keep = (cc >= 0) & (cc < w) & (rr >= 0) & (rr < h)
    picture[rr[keep], cc[keep]] = 255


def write_overlay(
    path: str | os.PathLike[str],
    picture: U8Image,
    *,
    range_m: tuple[float, float] | None = None,
    title: str | None = None,
    colormap: str = "turbo",
) -> None:
    """Write an :func:`overlay_points` picture as PNG, atomically.

    With ``range_m`` (the colour scale the picture was drawn with) or ``title``, the picture is framed:
    the title above (default: what the colours mean), a colour bar of the range in metres at the right.
    """
    if range_m is None and title is None:
        write_png8(path, picture)
        return
    bar = None if range_m is None else ColourBar(colormap, range_m[0], range_m[1], "range from the LiDAR (m)")
    text = title if title is not None else "LiDAR points over the camera image, coloured by range"
    write_png8(path, framed_picture(picture, text, colour_bar=bar))
