"""Target geometry in the contract's frames; pattern order checked against OpenCV's detectors."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import cv2
import numpy as np
import pytest
from matplotlib.path import Path as MplPath

from thermomap.targets import (
    CheckerboardPattern,
    CircleGridPattern,
    CircleShape,
    MarkedPlateTarget,
    PlateTarget,
    PolygonShape,
    TrihedronTarget,
    load_target,
)

ACFR_BOARD = Path(__file__).resolve().parent / "acfr_board.yml"
M_PER_PX = 0.002


def _render(
    mask_fn: Callable[[np.ndarray], np.ndarray], width_m: float, height_m: float, border_px: int = 20
) -> np.ndarray:
    """8-bit image of a plane seen head-on at M_PER_PX, painted elements black; pixel centres sampled."""
    cols, rows = round(width_m / M_PER_PX), round(height_m / M_PER_PX)
    u, v = np.meshgrid(np.arange(cols), np.arange(rows))
    xy = np.column_stack([(u.ravel() + 0.5) * M_PER_PX, (v.ravel() + 0.5) * M_PER_PX])
    painted = mask_fn(xy).reshape(rows, cols)
    image = np.where(painted, 0, 255).astype(np.uint8)
    return cv2.copyMakeBorder(
        image, border_px, border_px, border_px, border_px, cv2.BORDER_CONSTANT, value=255
    )


def _to_metres(pixels: np.ndarray, border_px: int = 20) -> np.ndarray:
    return (pixels.reshape(-1, 2) - border_px + 0.5) * M_PER_PX


def _matches_either_direction(detected: np.ndarray, expected: np.ndarray, tol_m: float) -> bool:
    return bool(np.abs(detected - expected).max() < tol_m or np.abs(detected[::-1] - expected).max() < tol_m)


def test_checkerboard_order_and_spacing() -> None:
    pattern = CheckerboardPattern((4, 3), 0.05, (0.1, 0.2))
    points = pattern.object_points()
    assert points.shape == (12, 3) and (points[:, 2] == 0).all()
    np.testing.assert_allclose(points[0], [0.1, 0.2, 0])
    np.testing.assert_allclose(points[1] - points[0], [0.05, 0, 0])  # along the first row first
    np.testing.assert_allclose(points[4] - points[0], [0, 0.05, 0])  # then the next row
    np.testing.assert_allclose(points[-1], [0.1 + 3 * 0.05, 0.2 + 2 * 0.05, 0])
    np.testing.assert_allclose(pattern.extent_m(), (0.05, 0.15, 0.3, 0.35))


def test_rendered_board_is_detected_by_opencv_in_object_point_order() -> None:
    board = load_target(ACFR_BOARD)
    assert isinstance(board, PlateTarget)
    image = _render(board.painted_mask, *board.plate_size_m)
    expected = board.object_points()[:, :2]
    found, corners = cv2.findChessboardCorners(image, board.pattern.inner_corners)
    assert found
    assert _matches_either_direction(_to_metres(corners), expected, 0.75 * M_PER_PX)
    found, corners = cv2.findChessboardCornersSB(image, board.pattern.inner_corners)
    assert found
    assert _matches_either_direction(_to_metres(corners), expected, 0.75 * M_PER_PX)


@pytest.mark.parametrize(
    ("kind", "flag"),
    [
        ("circles_symmetric", cv2.CALIB_CB_SYMMETRIC_GRID),
        ("circles_asymmetric", cv2.CALIB_CB_ASYMMETRIC_GRID),
    ],
)
def test_rendered_circle_grid_is_detected_by_opencv_in_object_point_order(kind: str, flag: int) -> None:
    pattern = CircleGridPattern(kind, (4, 5), 0.05, 0.03, (0.05, 0.05))  # type: ignore[arg-type]
    _, _, x_max, y_max = pattern.extent_m()
    image = _render(pattern.painted_mask, x_max + 0.05, y_max + 0.05)
    found, centres = cv2.findCirclesGrid(image, pattern.grid, flags=flag)
    assert found
    assert _matches_either_direction(_to_metres(centres), pattern.object_points()[:, :2], 0.25 * M_PER_PX)


def test_asymmetric_grid_layout() -> None:
    pattern = CircleGridPattern("circles_asymmetric", (3, 4), 0.1, 0.05)
    points = pattern.object_points()[:, :2]
    np.testing.assert_allclose(points[:3], [[0.0, 0.0], [0.2, 0.0], [0.4, 0.0]])
    np.testing.assert_allclose(points[3:6], np.array([[0.1, 0.1], [0.3, 0.1], [0.5, 0.1]]))
    gaps = np.linalg.norm(points[:, None] - points[None], axis=2) + np.eye(len(points)) * 9
    assert gaps.min() == pytest.approx(pattern.neighbour_distance_m) == pytest.approx(0.1 * np.sqrt(2))


def test_checkerboard_painted_mask_alternates() -> None:
    pattern = CheckerboardPattern((3, 2), 0.1, (0.1, 0.1))
    centres = np.array([[0.05, 0.05], [0.15, 0.05], [0.05, 0.15], [0.15, 0.15], [0.35, 0.25]])
    np.testing.assert_array_equal(pattern.painted_mask(centres), [True, False, False, True, False])
    np.testing.assert_array_equal(
        pattern.painted_mask([[-0.01, 0.05], [0.41, 0.05], [0.05, 0.31]]), [0, 0, 0]
    )
    rng = np.random.default_rng(4)
    samples = rng.uniform([0, 0], [0.4, 0.3], size=(20000, 2))
    assert pattern.painted_mask(samples).mean() == pytest.approx(0.5, abs=0.02)
    with pytest.raises(ValueError, match=r"shape \(N, 2\)"):
        pattern.painted_mask(np.zeros((3, 3)))


def test_plate_corners_centre_and_plane() -> None:
    plate = PlateTarget((0.56, 0.70), CheckerboardPattern((7, 9), 0.06, (0.10, 0.08)))
    np.testing.assert_array_equal(
        plate.corner_points(), [[0, 0, 0], [0.56, 0, 0], [0.56, 0.70, 0], [0, 0.70, 0]]
    )
    np.testing.assert_array_equal(plate.centre_point(), [0.28, 0.35, 0])
    normal, distance = plate.plane()
    np.testing.assert_array_equal(normal, [0, 0, -1])  # z goes into the plate; the sensors are at z < 0
    assert distance == 0.0
    np.testing.assert_allclose(plate.object_points() @ normal, distance)


def test_trihedron_faces() -> None:
    tri = TrihedronTarget(0.6, CircleGridPattern("circles_symmetric", (4, 4), 0.08, 0.04, (0.14, 0.14)))
    expected_normals = {0: [0, 0, 1], 1: [1, 0, 0], 2: [0, 1, 0]}
    first_axes = {0: [1, 0, 0], 1: [0, 1, 0], 2: [0, 0, 1]}
    second_axes = {0: [0, 1, 0], 1: [0, 0, 1], 2: [1, 0, 0]}
    sensor = np.array([1.5, 1.2, 1.8])  # looking into the concave corner from the open octant
    for face in range(3):
        normal, distance = tri.face_plane(face)
        np.testing.assert_array_equal(normal, expected_normals[face])
        assert distance == 0.0
        points = tri.face_object_points(face)
        assert points.shape == (16, 3)
        np.testing.assert_allclose(points @ normal, distance)
        np.testing.assert_allclose(
            points[1] - points[0], 0.08 * np.array(first_axes[face])
        )  # columns: first axis
        np.testing.assert_allclose(
            points[4] - points[0], 0.08 * np.array(second_axes[face])
        )  # rows: second axis
        assert ((sensor - points) @ normal > 0).all()  # the normal points at the sensors
        corners = tri.face_corner_points(face)
        np.testing.assert_allclose(corners[0], 0)
        np.testing.assert_allclose(corners[1], 0.6 * np.array(first_axes[face]))
        np.testing.assert_allclose(corners[2], 0.6 * (np.array(first_axes[face]) + second_axes[face]))
        assert ((corners >= 0) & (corners <= 0.6)).all()
        T = tri.face_transform(face)
        np.testing.assert_allclose(T[:3, :3] @ T[:3, :3].T, np.eye(3))
        assert np.linalg.det(T[:3, :3]) == pytest.approx(1.0)
        np.testing.assert_allclose(tri.pattern.object_points() @ T[:3, :3].T + T[:3, 3], points)
    # The three faces are mutually orthogonal and share only the corner's edges.
    normals = np.array([tri.face_plane(f)[0] for f in range(3)])
    np.testing.assert_allclose(normals @ normals.T, np.eye(3))
    for face in (3, -1, True):
        with pytest.raises(ValueError, match="face must be 0, 1 or 2"):
            tri.face_plane(face)


def test_polygon_contains_matches_matplotlib() -> None:
    rng = np.random.default_rng(13)
    # A non-convex (arrow-like) polygon.
    vertices = np.array([[0.1, 0.1], [0.4, 0.1], [0.4, 0.3], [0.25, 0.18], [0.1, 0.3]])
    polygon = PolygonShape(vertices, name="notch")
    samples = rng.uniform(0.0, 0.5, size=(5000, 2))
    np.testing.assert_array_equal(polygon.contains(samples), MplPath(vertices).contains_points(samples))


def test_stroked_shapes_are_stripes() -> None:
    triangle = PolygonShape(np.array([[0.1, 0.3], [0.3, 0.3], [0.2, 0.1]]), stroke_m=0.02)
    centroid = [[0.2, 0.2333]]
    edge_midpoints = np.array([[0.2, 0.3], [0.25, 0.2], [0.15, 0.2]])
    assert not triangle.contains(centroid).any()
    assert triangle.contains(edge_midpoints).all()
    assert triangle.contains([[0.2, 0.309]]).all() and not triangle.contains([[0.2, 0.311]]).any()
    np.testing.assert_allclose(triangle.extent_m(), (0.09, 0.09, 0.31, 0.31))
    ring = CircleShape((0.3, 0.3), 0.2, stroke_m=0.02)
    distances = np.array([0.0, 0.089, 0.095, 0.105, 0.111])
    points = np.column_stack([0.3 + distances, np.full(5, 0.3)])
    np.testing.assert_array_equal(ring.contains(points), [False, False, True, True, False])
    disc = CircleShape((0.3, 0.3), 0.2)
    np.testing.assert_array_equal(disc.contains(points), [True, True, True, False, False])


def test_marked_plate_geometry() -> None:
    markers = np.array([[0.04, 0.04], [0.52, 0.04], [0.52, 0.66], [0.04, 0.66]])
    square = PolygonShape(np.array([[0.2, 0.3], [0.35, 0.3], [0.35, 0.45], [0.2, 0.45]]), name="square")
    plate = MarkedPlateTarget((0.56, 0.70), markers, 0.04, shapes=(square,))
    assert plate.polarity == "hot"
    np.testing.assert_array_equal(plate.marker_points(), np.column_stack([markers, np.zeros(4)]))
    np.testing.assert_array_equal(plate.corner_points()[2], [0.56, 0.70, 0])
    probes = np.array([[0.04, 0.04], [0.04, 0.061], [0.28, 0.35], [0.28, 0.5], [0.5, 0.3]])
    np.testing.assert_array_equal(plate.painted_mask(probes), [True, False, True, False, False])
    with pytest.raises(ValueError, match="markers_m must have shape"):
        MarkedPlateTarget((0.56, 0.70), markers[:3], 0.04)
    assert plate == MarkedPlateTarget((0.56, 0.70), markers.copy(), 0.04, shapes=(square,))
    assert plate != MarkedPlateTarget((0.56, 0.70), markers, 0.04)
    assert not plate.markers_m.flags.writeable


def test_patterns_validate_their_fields() -> None:
    with pytest.raises(ValueError, match="square_m"):
        CheckerboardPattern((7, 9), 0.0)
    with pytest.raises(ValueError, match="inner_corners"):
        CheckerboardPattern((7,), 0.1)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="polarity"):
        CheckerboardPattern((7, 9), 0.1, polarity="warm")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="kind"):
        CircleGridPattern("circles", (4, 4), 0.1, 0.05)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="overlap"):
        CircleGridPattern("circles_symmetric", (4, 4), 0.1, 0.1)
    with pytest.raises(ValueError, match="CheckerboardPattern"):
        PlateTarget((1.0, 1.0), CircleGridPattern("circles_symmetric", (4, 4), 0.1, 0.05, (0.2, 0.2)))  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="CircleGridPattern"):
        TrihedronTarget(1.0, CheckerboardPattern((3, 3), 0.1, (0.2, 0.2)))  # type: ignore[arg-type]
