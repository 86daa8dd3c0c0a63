"""report.overlay: LiDAR points drawn where the calibration projects them, coloured by range."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from thermomap.camera import Intrinsics
from thermomap.geometry import Transform
from thermomap.mapping.colormap import colormap_lut
from thermomap.report.overlay import display_gray, overlay_points, write_overlay

R_NOMINAL = np.array([[0.0, -1.0, 0.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0]])
CAMERA = Intrinsics(
    "pinhole", np.array([[100.0, 0, 79.5], [0, 100.0, 59.5], [0, 0, 1]]), np.zeros(5), 160, 120
)
T = Transform(R_NOMINAL, np.zeros(3))


def test_points_land_where_they_project_coloured_by_range() -> None:
    image = np.full((120, 160), 30000, dtype=np.uint16)
    # Two points straight ahead at 2 m and 6 m, one behind the LiDAR, one far outside the view.
    points = np.array([[2.0, 0.0, 0.0], [6.0, 0.4, 0.0], [-3.0, 0.0, 0.0], [1.0, 50.0, 0.0]])
    picture = overlay_points(image, points, T, CAMERA, range_m=(2.0, 6.0), radius_px=0)
    lut = colormap_lut("turbo")
    np.testing.assert_array_equal(picture[60, 80], lut[0])  # u = 79.5 + 0 → column 80 (rounded), near
    np.testing.assert_array_equal(picture[60, 73], lut[255])  # y = 0.4 at 6 m → u = 79.5 - 6.67, far
    coloured = (picture != picture[0, 0]).any(axis=2)
    assert coloured.sum() == 2  # nothing else drawn: not the point behind, not the one outside


def test_near_points_are_drawn_over_far_ones() -> None:
    image = np.zeros((120, 160), dtype=np.uint16)
    points = np.array([[2.0, 0.0, 0.0], [5.0, 0.0, 0.0]])  # same pixel
    picture = overlay_points(image, points, T, CAMERA, range_m=(2.0, 5.0))
    np.testing.assert_array_equal(picture[60, 80], colormap_lut("turbo")[0])


def test_marks_and_bad_input(tmp_path: Path) -> None:
    image = np.zeros((120, 160, 3), dtype=np.uint8)
    picture = overlay_points(image, np.zeros((0, 3)), T, CAMERA, marks_px=[[40.0, 30.0]])
    assert (picture[30, 37:44] == 255).all() and (picture[27:34, 40] == 255).all()
    path = tmp_path / "overlay.png"
    write_overlay(path, picture)
    back = cv2.imread(str(path))
    assert back is not None and back.shape == (120, 160, 3)
    with pytest.raises(ValueError, match="camera is 160x120"):
        overlay_points(np.zeros((100, 100)), np.zeros((1, 3)), T, CAMERA)
    with pytest.raises(ValueError, match=r"points_lidar must have shape \(N, 3\)"):
        overlay_points(image, np.zeros((4, 2)), T, CAMERA)


def test_display_gray_stretches_a_narrow_range() -> None:
    counts = 30000 + np.arange(100, dtype=np.uint16).reshape(10, 10)
    grey = display_gray(counts)
    assert grey.dtype == np.uint8 and grey.min() == 0 and grey.max() == 255
    assert display_gray(np.full((4, 4), np.nan)).max() == 0
