"""Unit tests of the cloud segmentation pieces: scan lines, outlines, patches, arguments and errors."""

from __future__ import annotations

import numpy as np
import numpy.typing as npt
import pytest
from scipy.spatial import ConvexHull

from thermomap.detect.cloud_outline import (
    bounding_extents,
    convex_hull_2d,
    depth_inside,
    fit_rectangle,
    polygon_area,
)
from thermomap.detect.cloud_patches import PatchOptions, grow_patches
from thermomap.detect.cloud_planes import AmbiguousTargetError, find_plates, segment_plate
from thermomap.detect.cloud_rectangles import RectangleCriteria, check_criteria
from thermomap.detect.cloud_scan import ScanLineOptions, rings_from_elevation, scan_lines
from thermomap.detect.cloud_trihedron import segment_trihedron
from thermomap.errors import ThermomapError
from thermomap.types import PointCloud

FloatArray = npt.NDArray[np.float64]
Rectangle = tuple[FloatArray, FloatArray, FloatArray, float, float]  # centre, u, v, half_u, half_v


def vlp16_rays(azimuth_deg: tuple[float, float] = (0.0, 360.0)) -> tuple[FloatArray, npt.NDArray[np.uint16]]:
    """Unit ray directions (R, 3) and ring numbers (R,) of one VLP-16 revolution, 0.2° steps."""
    el = np.deg2rad(np.arange(-15.0, 16.0, 2.0))
    az = np.deg2rad(np.arange(azimuth_deg[0], azimuth_deg[1], 0.2))
    E, A = np.meshgrid(el, az, indexing="ij")
    d = np.stack((np.cos(E) * np.cos(A), np.cos(E) * np.sin(A), np.sin(E)), axis=-1).reshape(-1, 3)
    return d, np.repeat(np.arange(16, dtype=np.uint16), az.size)


def scan_rectangles(rects: list[Rectangle], rng: np.random.Generator, noise_m: float = 0.01) -> PointCloud:
    """Rays that hit one of the rectangles (the nearest), with range noise; no return elsewhere."""
    d, ring = vlp16_rays()
    t = np.full(d.shape[0], np.inf)
    for centre, u, v, hu, hv in rects:
        n = np.cross(u, v)
        with np.errstate(divide="ignore", invalid="ignore"):
            tt = (centre @ n) / (d @ n)
        p = d * tt[:, None] - centre
        hit = (tt > 0) & (np.abs(p @ u) <= hu) & (np.abs(p @ v) <= hv)
        t = np.where(hit & (tt < t), tt, t)
    keep = np.isfinite(t)
    t = t[keep] + rng.normal(0.0, noise_m, int(keep.sum()))
    return PointCloud(d[keep] * t[:, None], {"ring": ring[keep]})


def facing_rect(centre: FloatArray, size: tuple[float, float], roll_rad: float = 0.0) -> Rectangle:
    """A rectangle at ``centre`` facing the sensor, rotated in-plane by ``roll_rad``."""
    z = -centre / np.linalg.norm(centre)
    x = np.cross([0.0, 0.0, 1.0], z)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    c, s = np.cos(roll_rad), np.sin(roll_rad)
    return centre, c * x + s * y, -s * x + c * y, size[0] / 2.0, size[1] / 2.0


# --- scan lines --------------------------------------------------------------------------------


def test_scan_lines_break_at_range_jumps_and_keep_surfaces_apart() -> None:
    rng = np.random.default_rng(0)
    near = facing_rect(np.array([2.0, -0.3, 0.0]), (0.6, 0.6))
    far = facing_rect(np.array([3.0, 0.35, 0.0]), (0.6, 0.6))
    cloud = scan_rectangles([near, far], rng)
    scan = scan_lines(cloud)

    near_side = scan.range_m < 2.5
    for a, b in zip(scan.start, scan.stop, strict=True):
        assert near_side[a:b].all() or not near_side[a:b].any()
    np.testing.assert_array_equal(cloud.points[scan.index], scan.points)
    assert np.all(np.diff(scan.ring) >= 0)


def test_scan_lines_split_at_a_fold_without_range_jump() -> None:
    rng = np.random.default_rng(1)
    # Two walls meeting at a concave 90° corner at (3, 0): contiguous in range, a bend in every ring.
    half = 0.6
    left = (np.array([3.0 - half / np.sqrt(2), half / np.sqrt(2), 0.0]),)
    u1 = np.array([1.0, -1.0, 0.0]) / np.sqrt(2)
    u2 = np.array([1.0, 1.0, 0.0]) / np.sqrt(2)
    walls: list[Rectangle] = [
        (left[0], u1, np.array([0.0, 0.0, 1.0]), half, 1.0),
        (
            np.array([3.0 - half / np.sqrt(2), -half / np.sqrt(2), 0.0]),
            u2,
            np.array([0.0, 0.0, 1.0]),
            half,
            1.0,
        ),
    ]
    scan = scan_lines(scan_rectangles(walls, rng, noise_m=0.005))

    side = scan.points[:, 1] > 0.0
    mixed = [np.mean(side[a:b]) for a, b in zip(scan.start, scan.stop, strict=True)]
    # Each piece lies on one wall, up to the point or two at the fold itself.
    counts = scan.stop - scan.start
    assert all(min(m, 1 - m) * n <= 2 for m, n in zip(mixed, counts, strict=True))
    assert scan.piece_count >= 2 * 16 - 4


def test_scan_lines_do_not_cut_a_surface_at_the_azimuth_seam() -> None:
    rng = np.random.default_rng(2)
    behind = facing_rect(np.array([-2.5, 0.0, 0.0]), (0.8, 0.6))  # straddles azimuth ±180°
    scan = scan_lines(scan_rectangles([behind], rng))

    rings = scan.ring[scan.start]
    assert np.unique(rings).size == rings.size  # one piece per ring
    pos = scan.piece_positions(np.arange(scan.piece_count))
    assert np.all(np.diff(scan.azimuth_rad[pos])[np.diff(scan.ring[pos]) == 0] > 0)


def test_rings_from_elevation_match_the_ring_field() -> None:
    rng = np.random.default_rng(3)
    cloud = scan_rectangles([facing_rect(np.array([2.0, 0.0, 0.0]), (1.0, 1.0))], rng)

    np.testing.assert_array_equal(rings_from_elevation(cloud.points), cloud.fields["ring"])
    with_ring = scan_lines(cloud)
    without = scan_lines(PointCloud(cloud.points))
    np.testing.assert_array_equal(with_ring.index, without.index)
    np.testing.assert_array_equal(with_ring.start, without.start)


def test_rings_in_firing_order_are_renumbered_by_elevation() -> None:
    rng = np.random.default_rng(14)
    cloud = scan_rectangles([facing_rect(np.array([2.0, 0.3, 0.0]), (0.61, 0.85), 0.4)], rng)
    # The VLP-16's laser ids interleave low and high beams: 0 = -15°, 1 = +1°, 2 = -13°, ...
    laser_id = np.r_[np.arange(0, 16, 2), np.arange(1, 16, 2)]  # indexed by ring (bottom up)
    firing = cloud.with_fields(ring=laser_id[cloud.fields["ring"]].astype(np.uint16))

    np.testing.assert_array_equal(scan_lines(firing).ring, scan_lines(cloud).ring)
    found = segment_plate(firing, (0.61, 0.85), rng=rng)
    assert found is not None and found.ring_count >= 8


def test_piece_positions_are_the_piece_ranges() -> None:
    rng = np.random.default_rng(4)
    scan = scan_lines(scan_rectangles([facing_rect(np.array([2.0, 0.0, 0.0]), (0.6, 0.6))], rng))
    ids = np.array([2, 0, 5])
    expected = np.concatenate([np.arange(scan.start[k], scan.stop[k]) for k in ids])

    np.testing.assert_array_equal(scan.piece_positions(ids), expected)
    assert scan.piece_positions(np.array([], dtype=np.intp)).size == 0


def test_positions_near_hold_every_point_of_the_sphere() -> None:
    rng = np.random.default_rng(13)
    rects = [
        facing_rect(np.array([2.0 * np.cos(a), 2.0 * np.sin(a), 0.0]), (1.0, 1.0)) for a in (0.0, 2.0, 3.1)
    ]
    scan = scan_lines(scan_rectangles(rects, rng))
    for _ in range(50):
        centre, radius = rng.uniform(-3.0, 3.0, 3), rng.uniform(0.05, 1.5)
        inside = np.flatnonzero(np.linalg.norm(scan.points - centre, axis=1) <= radius)
        near = scan.positions_near(centre, radius)
        assert np.isin(inside, near).all()
        assert near.size < scan.points.shape[0] or np.hypot(*centre[:2]) <= radius


@pytest.mark.parametrize(
    "kwargs",
    [
        {"min_range_m": 5.0, "max_range_m": 1.0},
        {"jump_min_m": 0.0},
        {"smooth_points": 4},
        {"min_piece_points": 1},
    ],
)
def test_scan_line_options_are_validated(kwargs: dict[str, float]) -> None:
    with pytest.raises(ValueError):
        ScanLineOptions(**kwargs)  # type: ignore[arg-type]


def test_bad_ring_field_is_rejected() -> None:
    cloud = PointCloud(np.ones((3, 3)), {"ring": np.array([0.5, 1.0, 2.0])})
    with pytest.raises(ValueError, match="whole numbers"):
        scan_lines(cloud)
    with pytest.raises(ValueError, match="PointCloud"):
        scan_lines(np.ones((3, 3)))  # type: ignore[arg-type]


# --- outlines ----------------------------------------------------------------------------------


def test_convex_hull_matches_qhull_and_rejects_collinear_points() -> None:
    rng = np.random.default_rng(5)
    uv = rng.normal(size=(2000, 2)) * [0.3, 0.1]
    hull = convex_hull_2d(uv)
    assert hull is not None
    reference = uv[ConvexHull(uv).vertices]
    assert {tuple(p) for p in hull} == {tuple(p) for p in reference}
    assert polygon_area(hull) > 0.0  # counter-clockwise
    line = np.stack((np.linspace(0, 1, 50), np.linspace(0, 2, 50)), axis=1)
    assert convex_hull_2d(line) is None
    assert convex_hull_2d(uv[:2]) is None


def test_depth_inside_a_square() -> None:
    square = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])
    points = np.array([[0.5, 0.5], [0.1, 0.5], [0.5, 0.95], [1.2, 0.5], [0.5, -0.3]])

    np.testing.assert_allclose(depth_inside(points, square), [0.5, 0.1, 0.05, -0.2, -0.3])


@pytest.mark.parametrize("roll_deg", [0.0, 30.0, 45.0, 100.0])
def test_fit_rectangle_finds_size_and_rotation(roll_deg: float) -> None:
    w, h = 0.6, 0.85
    corners = np.array([[-w, -h], [w, -h], [w, h], [-w, h]]) / 2.0
    a = np.deg2rad(roll_deg)
    R = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
    hull = corners @ R.T + [0.3, -0.2]

    fit = fit_rectangle(hull, (w, h))
    assert fit.excess_m == pytest.approx(0.0, abs=1e-9)
    assert fit.extent_m == pytest.approx((w, h), abs=1e-9)
    assert np.cos(2.0 * (fit.angle_rad - a)) == pytest.approx(1.0, abs=1e-9)
    too_big = fit_rectangle(hull * 1.5, (w, h))
    assert too_big.excess_m == pytest.approx(0.5 * h, abs=1e-9)


def test_bounding_extents_bound_diameter_and_area() -> None:
    rng = np.random.default_rng(6)
    uv = rng.uniform(-1.0, 1.0, size=(500, 2)) * [0.7, 0.2]
    hull = convex_hull_2d(uv)
    assert hull is not None
    diameter = np.max(np.linalg.norm(hull[:, None] - hull[None], axis=2))
    low, high = bounding_extents(uv)
    assert low <= diameter + 1e-12
    assert low > 0.9 * diameter
    assert high >= polygon_area(hull)


# --- patches -----------------------------------------------------------------------------------


def test_patches_keep_a_plate_and_the_box_below_it_apart() -> None:
    rng = np.random.default_rng(7)
    # A plate and, just below it, a box face 8 cm further back: neighbouring rings, parallel traces.
    plate = facing_rect(np.array([2.5, 0.0, 0.15]), (0.6, 0.3))
    box = facing_rect(np.array([2.58, 0.0, -0.17]), (0.6, 0.3))
    cloud = scan_rectangles([plate, box], rng, noise_m=0.01)
    scan = scan_lines(cloud)
    patches = grow_patches(scan, PatchOptions(min_seed_chord_m=0.3))

    on_plate = scan.points[:, 2] > 0.0
    assert len(patches) == 2
    for patch in patches:
        share = on_plate[patch.positions].mean()
        assert share in (0.0, 1.0)
        assert patch.rms_m < 0.02


def test_patch_options_are_validated() -> None:
    with pytest.raises(ValueError):
        PatchOptions(max_chord_m=0.5, min_seed_chord_m=0.8)
    with pytest.raises(ValueError):
        PatchOptions(piece_rms_m=0.0)
    with pytest.raises(ValueError):
        check_criteria(RectangleCriteria(size_m=(0.6, -1.0)))


# --- plates: arguments, results and errors ------------------------------------------------------


def test_free_standing_plate_at_any_in_plane_rotation() -> None:
    rng = np.random.default_rng(8)
    for roll in (0.0, 0.5, np.pi / 4):
        cloud = scan_rectangles([facing_rect(np.array([2.2, 0.5, 0.0]), (0.61, 0.85), roll)], rng)
        found = segment_plate(cloud, (0.61, 0.85), rng=rng)
        assert found is not None
        assert found.indices.size >= 0.99 * len(cloud)  # every return is on the plate (but 3σ noise)
        assert 0 < found.inner_indices.size < found.indices.size
        assert np.isin(found.inner_indices, found.indices).all()
        assert found.plane.distance > 0.0 and found.plane.normal @ found.centre_m > 0.0


def test_same_seed_same_result() -> None:
    cloud = scan_rectangles(
        [facing_rect(np.array([2.2, -0.4, 0.1]), (0.61, 0.85), 0.3)], np.random.default_rng(9)
    )
    a = segment_plate(cloud, (0.61, 0.85), rng=np.random.default_rng(1))
    b = segment_plate(cloud, (0.61, 0.85), rng=np.random.default_rng(1))
    assert a is not None and b is not None
    np.testing.assert_array_equal(a.indices, b.indices)
    np.testing.assert_array_equal(a.plane.normal, b.plane.normal)


def test_rejections_say_why() -> None:
    rng = np.random.default_rng(10)
    # Its rings are short enough to be grown, its outline is too large for the plate.
    cloud = scan_rectangles([facing_rect(np.array([2.2, 0.0, 0.0]), (0.9, 1.0))], rng)
    search = find_plates(cloud, (0.61, 0.85), rng=rng)

    assert search.candidates == ()
    assert any("larger than the target" in r.reason for r in search.rejections)
    assert "0 candidate(s)" in search.summary()


def test_ambiguity_error_is_a_thermomap_error_with_the_candidates() -> None:
    rng = np.random.default_rng(11)
    plates = [facing_rect(np.array([2.4, y, 0.0]), (0.61, 0.85)) for y in (-0.8, 0.8)]
    with pytest.raises(AmbiguousTargetError) as err:
        segment_plate(scan_rectangles(plates, rng), (0.61, 0.85), rng=rng)
    assert isinstance(err.value, ThermomapError)
    assert len(err.value.candidates) == 2
    assert "score alike" in str(err.value)


def test_empty_and_invalid_clouds() -> None:
    rng = np.random.default_rng(12)
    assert segment_plate(PointCloud(np.zeros((0, 3))), (0.6, 0.8), rng=rng) is None
    assert segment_plate(PointCloud(np.full((10, 3), np.nan)), (0.6, 0.8), rng=rng) is None
    assert segment_trihedron(PointCloud(np.zeros((0, 3))), 0.6, rng=rng) is None


@pytest.mark.parametrize(
    ("size", "kwargs", "match"),
    [
        ((0.6,), {}, "shape"),
        ((0.6, -0.8), {}, "positive"),
        ((0.6, np.nan), {}, "positive"),
        ((0.6, 0.8), {"distance_threshold_m": 0.0}, "distance_threshold_m"),
        ((0.6, 0.8), {"min_coverage": 1.5}, "min_coverage"),
        ((0.6, 0.8), {"ambiguity_ratio": 0.0}, "ambiguity_ratio"),
        ((0.6, 0.8), {"edge_margin_m": -0.1}, "edge_margin_m"),
    ],
)
def test_plate_arguments_are_validated(size: tuple[float, ...], kwargs: dict[str, float], match: str) -> None:
    cloud = PointCloud(np.ones((5, 3)))
    with pytest.raises(ValueError, match=match):
        segment_plate(cloud, size, rng=np.random.default_rng(0), **kwargs)  # type: ignore[arg-type]


def test_rng_must_be_a_generator() -> None:
    with pytest.raises(ValueError, match="Generator"):
        segment_plate(PointCloud(np.ones((5, 3))), (0.6, 0.8), rng=0)  # type: ignore[arg-type]


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"face_size_m": 0.0}, "positive"),
        ({"up": (0.0, 0.0, 0.0)}, "non-zero"),
        ({"up": (0.0, 1.0)}, "shape"),
        ({"orthogonality_tol_rad": 0.0}, "orthogonality_tol_rad"),
    ],
)
def test_trihedron_arguments_are_validated(kwargs: dict[str, object], match: str) -> None:
    args: dict[str, object] = {"face_size_m": 0.6, **kwargs}
    with pytest.raises(ValueError, match=match):
        segment_trihedron(PointCloud(np.ones((5, 3))), rng=np.random.default_rng(0), **args)  # type: ignore[arg-type]
