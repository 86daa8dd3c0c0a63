"""target.yml: the contract's examples, round trips, the acfr board fixture, and every bad input."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml

from thermomap.errors import InputError
from thermomap.targets import (
    CheckerboardPattern,
    CircleGridPattern,
    CircleShape,
    MarkedPlateTarget,
    PlateTarget,
    PolygonShape,
    Target,
    TrihedronTarget,
    load_target,
    save_target,
    target_from_dict,
    target_to_dict,
)

HERE = Path(__file__).resolve().parent
ACFR_BOARD = HERE / "acfr_board.yml"
ROOT = HERE.parents[1]
DATA = Path(os.environ.get("THERMOMAP_DATA", ROOT.parent / "shared" / "data"))
ACFR = DATA / "acfr-vlp16"

# DESIGN.md's target.yml block, verbatim: two examples in one block.
DESIGN_EXAMPLES = """\
type: plate                      # heated plate with a checkerboard (the single-plane target)
plate_size_m: [0.56, 0.70]       # width along x, height along y
pattern: {kind: checkerboard, inner_corners: [7, 9], square_m: 0.06, origin_m: [0.10, 0.08]}   # origin: first inner corner
---
type: trihedron                  # three mutually orthogonal heated faces meeting at a concave corner
face_size_m: 0.60
pattern: {kind: circles_symmetric, grid: [4, 4], spacing_m: 0.08, diameter_m: 0.04, origin_m: [0.14, 0.14]}   # first circle centre
"""

MARKED_PLATE = """\
type: marked_plate
plate_size_m: [0.56, 0.70]
marker_diameter_m: 0.04
markers_m: [[0.04, 0.04], [0.52, 0.04], [0.52, 0.66], [0.04, 0.66]]
shapes:
  - {kind: polygon, name: triangle, vertices_m: [[0.10, 0.30], [0.25, 0.30], [0.175, 0.17]], stroke_m: 0.02}
  - {kind: polygon, name: square, vertices_m: [[0.32, 0.40], [0.46, 0.40], [0.46, 0.54], [0.32, 0.54]]}
  - {kind: circle, name: circle, centre_m: [0.40, 0.22], diameter_m: 0.12, stroke_m: 0.02}
"""


FIVE_MARKERS = np.array([[0.05, 0.05], [0.25, 0.05], [0.25, 0.25], [0.05, 0.25], [0.15, 0.1]])


def _examples() -> list[Target]:
    return [
        PlateTarget((0.56, 0.70), CheckerboardPattern((7, 9), 0.06, (0.10, 0.08))),
        PlateTarget((0.4, 0.3), CheckerboardPattern((5, 3), 0.05, (0.08, 0.075), polarity="hot")),
        TrihedronTarget(0.6, CircleGridPattern("circles_symmetric", (4, 4), 0.08, 0.04, (0.14, 0.14))),
        TrihedronTarget(0.5, CircleGridPattern("circles_asymmetric", (3, 5), 0.06, 0.05, (0.1, 0.1), "hot")),
        target_from_dict(yaml.safe_load(MARKED_PLATE)),
        MarkedPlateTarget((0.3, 0.3), FIVE_MARKERS, 0.03, polarity="cold"),
    ]


def test_design_examples_parse() -> None:
    plate, trihedron = (
        target_from_dict(doc, source="DESIGN.md") for doc in yaml.safe_load_all(DESIGN_EXAMPLES)
    )
    assert plate == PlateTarget((0.56, 0.70), CheckerboardPattern((7, 9), 0.06, (0.10, 0.08), "cold"))
    expected_grid = CircleGridPattern("circles_symmetric", (4, 4), 0.08, 0.04, (0.14, 0.14), "cold")
    assert trihedron == TrihedronTarget(0.60, expected_grid)


def test_design_block_as_one_file_is_rejected(tmp_path: Path) -> None:
    path = tmp_path / "target.yml"
    path.write_text(DESIGN_EXAMPLES, encoding="utf-8")
    with pytest.raises(InputError, match="exactly one YAML document, found 2") as info:
        load_target(path)
    assert str(path) in str(info.value)


@pytest.mark.parametrize("index", range(6))
def test_save_load_round_trip(tmp_path: Path, index: int) -> None:
    target = _examples()[index]
    path = tmp_path / "sub" / "target.yml"
    save_target(path, target)
    assert sorted(p.name for p in path.parent.iterdir()) == ["target.yml"]  # no temporary file left
    back = load_target(path)
    assert type(back) is type(target) and back == target
    assert target_from_dict(target_to_dict(target)) == target
    assert yaml.safe_load(path.read_text(encoding="utf-8")) == target_to_dict(target)


def test_saving_replaces_an_existing_file(tmp_path: Path) -> None:
    path = tmp_path / "target.yml"
    first, second = _examples()[:2]
    save_target(path, first)
    save_target(path, second)
    assert load_target(path) == second and len(list(tmp_path.iterdir())) == 1


def test_missing_origin_centres_the_pattern() -> None:
    pattern = {"kind": "checkerboard", "inner_corners": [5, 7], "square_m": 0.095}
    plate = target_from_dict({"type": "plate", "plate_size_m": [0.61, 0.85], "pattern": pattern})
    assert isinstance(plate, PlateTarget)
    np.testing.assert_allclose(plate.object_points().mean(axis=0), plate.centre_point(), atol=1e-12)
    for kind in ("circles_symmetric", "circles_asymmetric"):
        pattern = {"kind": kind, "grid": [3, 4], "spacing_m": 0.07, "diameter_m": 0.03}
        tri = target_from_dict({"type": "trihedron", "face_size_m": 0.5, "pattern": pattern})
        assert isinstance(tri, TrihedronTarget)
        x_min, y_min, x_max, y_max = tri.pattern.extent_m()
        assert x_min == pytest.approx(0.5 - x_max) and y_min == pytest.approx(0.5 - y_max)


def test_acfr_board_fixture() -> None:
    board = load_target(ACFR_BOARD)
    assert isinstance(board, PlateTarget)
    assert board.plate_size_m == (0.61, 0.85) and board.pattern.inner_corners == (5, 7)
    points = board.object_points()
    assert points.shape == (35, 3)
    np.testing.assert_allclose(points.mean(axis=0), board.centre_point(), atol=1e-12)  # centred
    x_min, y_min, x_max, y_max = board.pattern.extent_m()
    np.testing.assert_allclose([x_max - x_min, y_max - y_min], [6 * 0.095, 8 * 0.095])
    # 7 inner corners across the 0.61 m width would need 8 squares = 0.76 m: it does not fit.
    swapped = target_to_dict(board)
    swapped["pattern"]["inner_corners"] = [7, 5]
    swapped["pattern"].pop("origin_m")
    with pytest.raises(InputError, match="does not fit"):
        target_from_dict(swapped, source=ACFR_BOARD)


@pytest.mark.skipif(
    not (ACFR / "poses.csv").is_file(), reason=f"real data not found at {ACFR} (set THERMOMAP_DATA)"
)
def test_acfr_board_matches_the_data_set() -> None:
    board = load_target(ACFR_BOARD)
    rows = np.loadtxt(ACFR / "poses.csv", delimiter=",")
    poses = rows[: len(rows) // 19 * 19].reshape(-1, 19, 3)
    camera_corners_m = poses[:, 2:6] / 1000.0  # the authors' board corners in the camera frame, mm
    sides = np.linalg.norm(camera_corners_m - np.roll(camera_corners_m, -1, axis=1), axis=2)
    assert isinstance(board, PlateTarget)
    ours = board.corner_points()
    our_sides = np.linalg.norm(ours - np.roll(ours, -1, axis=0), axis=1)
    np.testing.assert_allclose(
        np.sort(sides, axis=1), np.sort(our_sides)[None].repeat(len(sides), 0), atol=2e-3
    )


@pytest.mark.skipif(
    not (ACFR / "images").is_dir(), reason=f"real data not found at {ACFR} (set THERMOMAP_DATA)"
)
def test_acfr_image_shows_the_fixture_corner_count() -> None:
    cv2 = pytest.importorskip("cv2")
    image = cv2.imread(str(ACFR / "images" / "pose1.png"), cv2.IMREAD_GRAYSCALE)
    small = cv2.resize(image, None, fx=0.5, fy=0.5, interpolation=cv2.INTER_AREA)
    board = load_target(ACFR_BOARD)
    assert isinstance(board, PlateTarget)
    found, corners = cv2.findChessboardCorners(small, board.pattern.inner_corners)
    assert found and corners.reshape(-1, 2).shape == (board.pattern.n_points, 2)
    cols, rows = board.pattern.inner_corners
    assert not cv2.findChessboardCorners(small, (cols + 1, rows + 1))[0]


def _plate(**pattern: Any) -> dict[str, Any]:
    base = {"kind": "checkerboard", "inner_corners": [7, 9], "square_m": 0.06, "origin_m": [0.10, 0.08]}
    base.update(pattern)
    return {
        "type": "plate",
        "plate_size_m": [0.56, 0.70],
        "pattern": {k: v for k, v in base.items() if v is not None},
    }


def _trihedron(**pattern: Any) -> dict[str, Any]:
    base = {
        "kind": "circles_symmetric",
        "grid": [4, 4],
        "spacing_m": 0.08,
        "diameter_m": 0.04,
        "origin_m": [0.14, 0.14],
    }
    base.update(pattern)
    return {
        "type": "trihedron",
        "face_size_m": 0.6,
        "pattern": {k: v for k, v in base.items() if v is not None},
    }


def _marked(**changes: Any) -> dict[str, Any]:
    base: dict[str, Any] = yaml.safe_load(MARKED_PLATE)
    base.update(changes)
    return {k: v for k, v in base.items() if v is not None}


def _one_shape(**shape: Any) -> dict[str, Any]:
    return _marked(shapes=[shape])


BAD_TARGETS = [
    ({"type": "pyramid"}, "unknown type 'pyramid'"),
    ({"plate_size_m": [1, 1]}, "unknown type None"),
    ({**_plate(), "plate_size_m": None}, "plate_size_m"),
    ({**_plate(), "colour": "red"}, "unknown key(s) colour"),
    ({**_plate(), "plate_size_m": [0.56, 0.0]}, "plate_size_m must be positive"),
    ({**_plate(), "plate_size_m": [0.56]}, "plate_size_m must be [x, x]"),
    ({**_plate(), "plate_size_m": [0.56, True]}, "plate_size_m"),
    ({**_plate(), "pattern": "checkerboard"}, "pattern: must be a mapping"),
    (_plate(kind="chessboard"), "unknown kind 'chessboard'"),
    (_plate(square_m=None), "missing key(s) square_m"),
    (_plate(square_mm=60), "unknown key(s) square_mm"),
    (_plate(square_m=-0.06), "square_m must be positive"),
    (_plate(square_m="0.06"), "square_m must be a finite number"),
    (_plate(inner_corners=[7.0, 9.0]), "inner_corners must be [cols, rows] in integers"),
    (_plate(inner_corners=[1, 9]), "at least [2, 2]"),
    (_plate(origin_m=[0.2, 0.08]), "does not fit on the 0.56 x 0.7 m plate"),
    (_plate(origin_m=[0.03, 0.08]), "does not fit"),  # the outer squares hang over the left edge
    (_plate(polarity="warm"), "polarity must be cold or hot"),
    ({**_plate(), "pattern": _trihedron()["pattern"]}, "a plate target needs a checkerboard pattern"),
    ({**_trihedron(), "pattern": _plate()["pattern"]}, "a trihedron target needs a circles_symmetric or"),
    ({**_trihedron(), "face_size_m": 0}, "face_size_m must be positive"),
    (_trihedron(kind="circles_hexagonal"), "unknown kind"),
    (_trihedron(diameter_m=0.08), "overlap"),
    (_trihedron(kind="circles_asymmetric", diameter_m=0.12), "overlap"),
    (_trihedron(origin_m=[0.01, 0.14]), "does not fit on the 0.6 m face"),  # centre on the face, circle not
    (_trihedron(origin_m=[0.14, 0.38]), "does not fit"),
    (_trihedron(grid=[7, 4], origin_m=[0.14, 0.14]), "does not fit"),
    (_marked(markers_m=[[0.04, 0.04], [0.52, 0.04], [0.52, 0.66]]), "at least 4"),
    (_marked(markers_m=[[0.01, 0.04], [0.52, 0.04], [0.52, 0.66], [0.04, 0.66]]), "markers spans"),
    (_marked(markers_m=[[0.04, 0.04], [0.06, 0.04], [0.52, 0.66], [0.04, 0.66]]), "touch"),
    (_marked(markers_m=[[0.04, 0.04], [0.52, 0.04], [0.52, 0.66], [0.04, "x"]]), "finite numbers"),
    (_marked(marker_diameter_m=-0.04), "marker_diameter_m must be positive"),
    (_marked(polarity="bright"), "polarity"),
    (_marked(shapes={"kind": "circle"}), "shapes must be a list"),
    (_one_shape(kind="star", centre_m=[0.2, 0.2]), "shapes[0]: unknown kind 'star'"),
    (_one_shape(kind="circle", centre_m=[0.2, 0.2]), "shapes[0]: missing key(s) diameter_m"),
    (_one_shape(kind="circle", centre_m=[0.5, 0.2], diameter_m=0.2), "shape 0 spans"),
    (_one_shape(kind="circle", centre_m=[0.2, 0.2], diameter_m=0.1, stroke_m=0.2), "stroke_m"),
    (_one_shape(kind="polygon", vertices_m=[[0.1, 0.1], [0.2, 0.2]]), "at least 3"),
    (_one_shape(kind="polygon", vertices_m=[[0.1, 0.1], [0.2, 0.2], [0.3, 0.3]]), "zero area"),
    (_one_shape(kind="polygon", vertices_m=[[0.1, 0.1], [0.2, 0.1], [0.2, 0.3]], name=3), "name"),
    (
        _one_shape(kind="polygon", vertices_m=[[0.1, 0.1], [0.9, 0.1], [0.2, 0.3]], name="big"),
        "shape 0 (big) spans",
    ),
]


@pytest.mark.parametrize(("data", "needle"), BAD_TARGETS)
def test_bad_targets_raise_input_error_naming_the_file(
    tmp_path: Path, data: dict[str, Any], needle: str
) -> None:
    path = tmp_path / "target.yml"
    path.write_text(yaml.safe_dump(data), encoding="utf-8")
    with pytest.raises(InputError) as info:
        load_target(path)
    message = str(info.value)
    assert message.startswith(f"{path}: ") and needle in message


@pytest.mark.parametrize(
    ("text", "needle"),
    [
        ("", "found 0"),
        ("---\n---\n", "found 0"),
        ("- type: plate\n", "must be a mapping"),
        ("type: plate\nplate_size_m: [0.5, 0.5\n", "not valid YAML at line"),
        ("type: [\n", "not valid YAML"),
    ],
)
def test_bad_files_raise_input_error(tmp_path: Path, text: str, needle: str) -> None:
    path = tmp_path / "target.yml"
    path.write_text(text, encoding="utf-8")
    with pytest.raises(InputError) as info:
        load_target(path)
    assert str(path) in str(info.value) and needle in str(info.value)


def test_missing_file_raises_input_error(tmp_path: Path) -> None:
    with pytest.raises(InputError, match="cannot read"):
        load_target(tmp_path / "absent.yml")


def test_marked_plate_reads_its_shapes() -> None:
    target = target_from_dict(yaml.safe_load(MARKED_PLATE))
    assert isinstance(target, MarkedPlateTarget)
    assert target.polarity == "hot" and target.markers_m.shape == (4, 2)
    triangle, square, circle = target.shapes
    assert isinstance(triangle, PolygonShape) and triangle.name == "triangle" and triangle.stroke_m == 0.02
    assert isinstance(square, PolygonShape) and square.stroke_m is None and square.vertices_m.shape == (4, 2)
    assert isinstance(circle, CircleShape) and circle.centre_m == (0.40, 0.22) and circle.diameter_m == 0.12


MARKER_SHAPE_PLATE = """\
type: marked_plate
plate_size_m: [0.56, 0.70]
markers_m: [[0.06, 0.06], [0.50, 0.06], [0.50, 0.64], [0.06, 0.64]]
"""


@pytest.mark.parametrize(
    ("shape", "kind", "axes", "enclosing"),
    [
        ("{kind: circle, diameter_m: 0.05}", "circle", (0.05, 0.05), 0.05),
        ("{kind: ellipse, axes_m: [0.08, 0.04], angle_deg: 30}", "ellipse", (0.08, 0.04), 0.08),
        ("{kind: square, side_m: 0.04}", "square", (0.04, 0.04), 0.04 * 2**0.5),
    ],
)
def test_marker_shapes_read_round_trip_and_paint(
    tmp_path: Path, shape: str, kind: str, axes: tuple[float, float], enclosing: float
) -> None:
    target = target_from_dict(yaml.safe_load(MARKER_SHAPE_PLATE + f"marker_shape: {shape}\n"))
    assert isinstance(target, MarkedPlateTarget)
    assert target.marker.kind == kind and target.marker.axes_m == axes
    assert target.marker_diameter_m == pytest.approx(enclosing)
    save_target(tmp_path / "t.yml", target)
    assert load_target(tmp_path / "t.yml") == target
    # painted area of one marker on a 0.5 mm grid against the shape's own area
    g = np.arange(-0.06, 0.06, 0.0005) + 0.00025
    gx, gy = np.meshgrid(g + 0.06, g + 0.06)
    painted = target.painted_mask(np.column_stack([gx.ravel(), gy.ravel()]))
    assert painted.sum() * 0.0005**2 == pytest.approx(target.marker.area_m2, rel=0.02)
    if kind == "ellipse":  # the long axis turned 30° from x towards y
        c, s = np.cos(np.radians(30)), np.sin(np.radians(30))
        assert target.painted_mask(np.array([[0.06 + 0.039 * c, 0.06 + 0.039 * s]]))[0]
        assert not target.painted_mask(np.array([[0.06 + 0.039 * c, 0.06 - 0.039 * s]]))[0]


@pytest.mark.parametrize(
    ("extra", "needle"),
    [
        ("", "marker_diameter_m or marker_shape"),
        ("marker_shape: {kind: hexagon, side_m: 0.04}", "unknown kind 'hexagon'"),
        ("marker_shape: {kind: ellipse, axes_m: [0.08]}", "axes_m must be [x, x]"),
        ("marker_shape: {kind: square, side_m: -0.04}", "side_m must be positive"),
        ("marker_shape: {kind: square, side_m: 0.04, axes_m: [1, 2]}", "unknown key(s) axes_m"),
        ("marker_diameter_m: 0.03\nmarker_shape: {kind: square, side_m: 0.04}", "enclosing diameter"),
        ("marker_shape: {kind: ellipse, axes_m: [0.2, 0.04]}", "does not fit"),
    ],
)
def test_bad_marker_shapes_raise_input_error(extra: str, needle: str) -> None:
    with pytest.raises(InputError) as err:
        target_from_dict(yaml.safe_load(MARKER_SHAPE_PLATE + extra + "\n"), source="t.yml")
    assert needle in str(err.value) and "t.yml" in str(err.value)
