"""Checkerboard detection on synthetic thermal frames with exact corners: accuracy, polarity, order."""

from __future__ import annotations

from typing import Literal

import cv2
import numpy as np
import numpy.typing as npt
import pytest

from thermomap.detect.checkerboard import (
    detect_checkerboard,
    orient_corners,
    refine_corners,
    square_sizes_px,
)
from thermomap.detect.preprocess import prepare
from thermomap.geometry import so3_exp
from thermomap.targets import CheckerboardPattern, PlateTarget

SIZE = (240, 180)  # width, height
K = np.array([[260.0, 0.0, 119.5], [0.0, 260.0, 89.5], [0.0, 0.0, 1.0]])
T_BACKGROUND_K, T_PAINT_K, T_BASE_K = 295.0, 301.0, 316.0


RNG_SEED = 31  # seeds the rng fixture of tests/conftest.py


def homography(
    plate: PlateTarget, roll_deg: float, tilt_deg: tuple[float, float], distance_m: float
) -> npt.NDArray[np.float64]:
    """Plate (x, y) in metres -> pixels for a plate centred on the optical axis, turned and tilted."""
    R = so3_exp(np.radians([tilt_deg[0], tilt_deg[1], 0.0])) @ so3_exp(np.radians([0.0, 0.0, roll_deg]))
    t = np.array([0.0, 0.0, distance_m]) - R @ plate.centre_point()
    return K @ np.column_stack([R[:, 0], R[:, 1], t])


def project(H: npt.NDArray[np.float64], xy: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
    p = np.column_stack([xy, np.ones(len(xy))]) @ H.T
    return p[:, :2] / p[:, 2:]


def render(
    plate: PlateTarget,
    H: npt.NDArray[np.float64],
    rng: np.random.Generator,
    *,
    blur_px: float = 0.7,
    noise_k: float = 0.03,
    hot: bool = False,
    samples: int = 6,
) -> npt.NDArray[np.uint16]:
    """A mono16 frame (0.01 K/count) of the plate: jittered supersampling, Gaussian blur, NETD noise."""
    width, height = SIZE
    v, u = np.mgrid[0:height, 0:width]
    grid = (np.arange(samples) + 0.5) / samples - 0.5
    du, dv = (a.reshape(-1) for a in np.meshgrid(grid, grid))
    jitter = rng.uniform(-0.5 / samples, 0.5 / samples, (2, u.size, du.size))
    su = u.reshape(-1, 1) + du + jitter[0]
    sv = v.reshape(-1, 1) + dv + jitter[1]
    p = np.stack([su, sv, np.ones_like(su)], axis=-1) @ np.linalg.inv(H).T
    xy = (p[..., :2] / p[..., 2:]).reshape(-1, 2)
    w, h = plate.plate_size_m
    on_plate = (
        (xy[:, 0] >= 0) & (xy[:, 0] <= w) & (xy[:, 1] >= 0) & (xy[:, 1] <= h) & (p[..., 2].reshape(-1) > 0)
    )
    painted = plate.painted_mask(xy)
    paint, base = (T_BASE_K, T_PAINT_K) if hot else (T_PAINT_K, T_BASE_K)
    kelvin = (
        np.where(on_plate, np.where(painted, paint, base), T_BACKGROUND_K).reshape(u.size, -1).mean(axis=1)
    )
    kelvin = cv2.GaussianBlur(kelvin.reshape(height, width), (0, 0), blur_px)
    kelvin = kelvin + rng.normal(0.0, noise_k, kelvin.shape)
    return np.rint(kelvin / 0.01).astype(np.uint16)


def plate_of(inner: tuple[int, int], square_m: float = 0.05) -> PlateTarget:
    cols, rows = inner
    pattern = CheckerboardPattern(inner, square_m, (1.6 * square_m, 1.4 * square_m))
    return PlateTarget(((cols + 2.2) * square_m, (rows + 2.2) * square_m), pattern)


def truth_corners(plate: PlateTarget, H: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
    return project(H, plate.object_points()[:, :2])


def test_corners_are_accurate_and_beat_corner_subpix(rng: np.random.Generator) -> None:
    plate = plate_of((7, 5))
    errors, baseline = [], []
    for roll, tilt, distance in [
        (8.0, (25.0, -10.0), 0.75),
        (-15.0, (-5.0, 35.0), 0.85),
        (3.0, (0.0, 0.0), 0.9),
    ]:
        H = homography(plate, roll, tilt, distance)
        image = render(plate, H, rng)
        truth = truth_corners(plate, H)
        found = detect_checkerboard(image, (7, 5), polarity="cold")
        plain = detect_checkerboard(image, (7, 5), polarity="cold", refine=False)
        assert found is not None and plain is not None
        assert found.square_px > 9.0 and found.refined.all()
        errors.append(np.linalg.norm(found.corners_uv - truth, axis=1))
        baseline.append(np.linalg.norm(plain.corners_uv - truth, axis=1))
    rms = float(np.sqrt(np.mean(np.concatenate(errors) ** 2)))
    rms_subpix = float(np.sqrt(np.mean(np.concatenate(baseline) ** 2)))
    assert rms < 0.04, rms
    assert rms < 0.6 * rms_subpix, (rms, rms_subpix)


def test_fitted_blur_and_contrast_are_physical(rng: np.random.Generator) -> None:
    plate = plate_of((7, 5))
    H = homography(plate, 0.0, (10.0, 5.0), 0.8)
    for blur in (0.6, 1.2):
        found = detect_checkerboard(
            render(plate, H, rng, blur_px=blur, noise_k=0.01), (7, 5), polarity="cold"
        )
        assert found is not None
        # the pixel footprint (a 1 px box) adds 1/12 px² to the optics' variance
        assert found.blur_sigma_px == pytest.approx(np.hypot(blur, np.sqrt(1 / 12)), abs=0.1)
        assert found.contrast == pytest.approx((T_BASE_K - T_PAINT_K) / 0.01, rel=0.05)


def test_hot_pattern_and_auto_polarity(rng: np.random.Generator) -> None:
    plate = plate_of((7, 5))
    H = homography(plate, 5.0, (20.0, 0.0), 0.8)
    truth = truth_corners(plate, H)
    image = render(plate, H, rng, hot=True)
    for polarity in ("hot", "auto"):
        found = detect_checkerboard(image, (7, 5), polarity=polarity)
        assert found is not None and found.polarity == "hot"
        assert np.abs(found.corners_uv - truth).max() < 0.15


def test_low_contrast_16_bit_frame_is_found(rng: np.random.Generator) -> None:
    plate = plate_of((7, 5))
    H = homography(plate, -4.0, (15.0, 10.0), 0.8)
    image = render(plate, H, rng, noise_k=0.02)
    faint = (30000 + (image.astype(np.int64) - int(image.min())) // 20).astype(np.uint16)  # ~1 K span
    assert int(np.ptp(faint)) < 120
    found = detect_checkerboard(faint, (7, 5), polarity="cold")
    assert found is not None
    assert np.abs(found.corners_uv - truth_corners(plate, H)).max() < 0.3


def test_colour_rule_orders_an_upside_down_board(rng: np.random.Generator) -> None:
    """5 x 4 inner corners: a half turn changes the top-left square's colour, so colour decides."""
    plate = plate_of((5, 4), 0.06)
    H = homography(plate, 180.0 + 12.0, (15.0, 0.0), 0.8)
    truth = truth_corners(plate, H)
    image = render(plate, H, rng)
    found = detect_checkerboard(image, (5, 4), polarity="cold")
    assert found is not None and found.orientation_rule == "colour"
    assert np.abs(found.corners_uv - truth).max() < 0.15  # first corner where the board's really is
    upright = detect_checkerboard(image, (5, 4), polarity="auto")
    assert upright is not None and upright.orientation_rule == "upright"
    assert np.abs(upright.corners_uv - truth[::-1]).max() < 0.15  # taken as upright: order reversed
    assert upright.polarity == "hot"  # in that order the top-left square is a base (hot) square


def test_upright_rule_for_a_symmetric_board(rng: np.random.Generator) -> None:
    """7 x 5 inner corners: a half turn keeps the colours, so the board is taken as upright."""
    plate = plate_of((7, 5))
    for roll, reversed_order in ((35.0, False), (180.0 - 20.0, True)):
        H = homography(plate, roll, (10.0, -10.0), 0.8)
        truth = truth_corners(plate, H)
        found = detect_checkerboard(render(plate, H, rng), (7, 5), polarity="cold")
        assert found is not None and found.orientation_rule == "upright"
        expected = truth[::-1] if reversed_order else truth
        assert np.abs(found.corners_uv - expected).max() < 0.15
        assert found.corners_uv[-1, 0] > found.corners_uv[0, 0]  # first corner on the left


def test_orient_corners_of_a_square_board() -> None:
    """A square board has four symmetric orders; the one whose rows run right wins."""
    n = 4
    col, row = np.meshgrid(np.arange(n), np.arange(n))
    upright = np.column_stack([20.0 + 10 * col.ravel(), 30.0 + 10 * row.ravel()])
    turned = np.rot90(upright.reshape(n, n, 2), 1).reshape(-1, 2)  # rows now run down the image
    unit = np.full((80, 80), 0.5, np.float32)
    oriented = orient_corners(turned, (n, n), unit, "auto")
    np.testing.assert_array_equal(oriented.corners_uv, upright)
    np.testing.assert_array_equal(turned[oriented.order], upright)
    assert oriented.rule == "upright"


def test_absent_and_cut_boards_give_none(rng: np.random.Generator) -> None:
    plate = plate_of((7, 5))
    blank = render(plate, homography(plate, 0.0, (0.0, 0.0), -5.0), rng)  # plate behind the camera
    assert int(np.ptp(blank)) < 50
    assert detect_checkerboard(blank, (7, 5)) is None
    H = homography(plate, 0.0, (0.0, 0.0), 0.8)
    shift = np.array([[1.0, 0.0, 110.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])  # half the board off the image
    assert detect_checkerboard(render(plate, shift @ H, rng), (7, 5)) is None


def test_8_bit_colour_and_kelvin_inputs(rng: np.random.Generator) -> None:
    plate = plate_of((7, 5))
    H = homography(plate, 10.0, (-20.0, 10.0), 0.8)
    counts = render(plate, H, rng)
    truth = truth_corners(plate, H)
    unit = prepare(counts).unit
    grey = np.rint(unit * 255).astype(np.uint8)
    inputs = [grey, np.dstack([grey, grey, grey]), counts.astype(np.float32) * np.float32(0.01)]
    for image in inputs:
        found = detect_checkerboard(image, (7, 5), polarity="cold")
        assert found is not None
        assert np.abs(found.corners_uv - truth).max() < 0.2


def test_square_sizes_px() -> None:
    col, row = np.meshgrid(np.arange(3), np.arange(2))
    corners = np.column_stack([12.0 * col.ravel(), 5.0 * row.ravel()])
    np.testing.assert_allclose(square_sizes_px(corners, (3, 2)), 5.0)
    corners[:, 1] *= 4.0
    np.testing.assert_allclose(square_sizes_px(corners, (3, 2)), 12.0)


Bad = Literal["corners", "shape", "polarity", "upsample", "image"]


@pytest.mark.parametrize(
    ("case", "fragment"),
    [
        ("corners", "inner_corners"),
        ("shape", "corners_uv must have shape (35, 2)"),
        ("polarity", "polarity"),
        ("upsample", "upsample"),
        ("image", "image must have shape (H, W)"),
    ],
)
def test_bad_arguments(case: Bad, fragment: str) -> None:
    image = np.zeros((40, 50), np.uint16)
    with pytest.raises(ValueError) as info:
        if case == "corners":
            detect_checkerboard(image, (1, 5))
        elif case == "shape":
            refine_corners(image, np.zeros((34, 2)), (7, 5))
        elif case == "polarity":
            detect_checkerboard(image, (7, 5), polarity="warm")  # type: ignore[arg-type]
        elif case == "upsample":
            detect_checkerboard(image, (7, 5), upsample=0.5)
        else:
            refine_corners(np.zeros((4, 5, 3)), np.zeros((35, 2)), (7, 5))
    assert fragment in str(info.value)


# -------------------------------------------------------------------------------------- grid checks
def _ideal_grid(cols: int = 5, rows: int = 4, step: float = 12.0, origin: float = 20.0) -> np.ndarray:
    u, v = np.meshgrid(np.arange(cols) * step + origin, np.arange(rows) * step + origin)
    return np.column_stack([u.ravel(), v.ravel()]).astype(np.float64)


def test_grid_checks_drop_impossible_grids() -> None:
    from thermomap.detect.checkerboard import grid_problem

    size = (120, 100)
    grid = _ideal_grid()
    assert grid_problem(grid, (5, 4), size) is None
    below = grid.copy()
    below[-1, 1] = 100.4  # a corner below the image (cornerSubPix would raise on it)
    assert grid_problem(below, (5, 4), size) == "outside the image"
    crossed = grid.copy().reshape(4, 5, 2)
    crossed[-1] = crossed[-1, ::-1]  # the last row reversed: a self-intersecting outline
    assert grid_problem(crossed.reshape(-1, 2), (5, 4), size) in (
        "not convex",
        "rows or columns not monotonic",
    )
    jumped = grid.copy()
    jumped[7] += [0.0, 7.0]  # one corner half a square off its row
    assert grid_problem(jumped, (5, 4), size) == "inconsistent squares"
    # a smooth (distortion-like) bend is accepted
    bent = grid + np.column_stack([np.zeros(20), 0.002 * (grid[:, 0] - 44.0) ** 2])
    assert grid_problem(bent, (5, 4), size) is None


def test_an_opencv_error_in_the_search_is_a_counted_drop(monkeypatch: pytest.MonkeyPatch) -> None:
    import cv2

    from thermomap.detect import checkerboard

    def failing(*_args: object, **_kwargs: object) -> None:
        raise cv2.error("simulated failure")

    monkeypatch.setattr(checkerboard.cv2, "findChessboardCornersSB", failing)
    reasons: list[str] = []
    image = np.full((60, 80), 30000, np.uint16)
    assert checkerboard.detect_checkerboard(image, (5, 4), on_reject=reasons.append) is None
    assert len(reasons) == 1 and reasons[0].startswith("OpenCV failed")
