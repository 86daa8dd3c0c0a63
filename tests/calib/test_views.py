"""View collection and selection on synthetic sequences: still runs, motion, duplicates, blur, size, coverage."""

from __future__ import annotations

import functools

import cv2
import numpy as np
import numpy.typing as npt
import pytest

from thermomap.calib.views import (
    CollectOptions,
    SelectOptions,
    ViewCandidate,
    collect_views,
    select_views,
    view_descriptor,
)
from thermomap.detect.checkerboard import CheckerboardDetection
from thermomap.errors import InputError
from thermomap.types import ThermalFrame

WIDTH, HEIGHT = 320, 240
INNER = (6, 4)


@functools.cache
def board_kelvin(
    origin_px: tuple[float, float], square_px: float, blur_px: float, present: bool
) -> npt.NDArray[np.float64]:
    """Noiseless kelvin image of an axis-aligned board (4x4 supersampled), first inner corner at
    ``origin + one square``."""
    v, u = np.mgrid[0:HEIGHT, 0:WIDTH].astype(np.float64)
    offsets = (np.arange(4) + 0.5) / 4 - 0.5
    kelvin = np.zeros((HEIGHT, WIDTH))
    x_max, y_max = (c + 1 for c in INNER)  # the board has (cols + 1) x (rows + 1) squares
    for du in offsets:
        for dv in offsets:
            x = (u + du - origin_px[0]) / square_px
            y = (v + dv - origin_px[1]) / square_px
            on_plate = (x >= -0.4) & (x <= x_max + 0.4) & (y >= -0.4) & (y <= y_max + 0.4) & present
            painted = ((np.floor(x) + np.floor(y)) % 2 == 0) & (x >= 0) & (x < x_max) & (y >= 0) & (y < y_max)
            kelvin += np.where(on_plate, np.where(painted, 300.0, 315.0), 295.0)
    return np.asarray(cv2.GaussianBlur(kelvin / 16.0, (0, 0), blur_px), dtype=np.float64)


def board_frame(
    rng: np.random.Generator,
    origin_px: tuple[float, float],
    square_px: float,
    blur_px: float = 0.7,
    present: bool = True,
) -> npt.NDArray[np.uint16]:
    """mono16 frame (0.01 K/count) of :func:`board_kelvin` with fresh 0.03 K noise."""
    kelvin = board_kelvin(origin_px, square_px, blur_px, present) + rng.normal(0.0, 0.03, (HEIGHT, WIDTH))
    return np.rint(kelvin * 100.0).astype(np.uint16)


def make_sequence(rng: np.random.Generator) -> tuple[list[ThermalFrame], dict[str, range]]:
    """Still runs A, B, blank, A again, blurred, tiny; moves between A and B; stamps at 25 Hz."""
    pieces: list[tuple[str, list[npt.NDArray[np.uint16]]]] = [
        ("A", [board_frame(rng, (30.0, 40.0), 16.0) for _ in range(6)]),
        ("move", [board_frame(rng, (30.0 + 25 * k, 40.0 + 10 * k), 16.0, blur_px=1.5) for k in range(1, 4)]),
        ("B", [board_frame(rng, (150.0, 90.0), 18.0) for _ in range(7)]),
        ("blank", [board_frame(rng, (0.0, 0.0), 16.0, present=False) for _ in range(5)]),
        ("A2", [board_frame(rng, (31.0, 40.0), 16.0) for _ in range(6)]),
        ("blurred", [board_frame(rng, (100.0, 20.0), 16.0, blur_px=2.6) for _ in range(5)]),
        ("tiny", [board_frame(rng, (200.0, 150.0), 6.0) for _ in range(5)]),
    ]
    frames: list[ThermalFrame] = []
    spans: dict[str, range] = {}
    for name, images in pieces:
        start = len(frames)
        frames += [
            ThermalFrame(im, "mono16", 1_000_000_000 + 40_000_000 * (start + i))
            for i, im in enumerate(images)
        ]
        spans[name] = range(start, len(frames))
    return frames, spans


Sequence = tuple[list[ThermalFrame], dict[str, range]]


@pytest.fixture(scope="module")
def sequence() -> Sequence:
    return make_sequence(np.random.default_rng(11))


@pytest.fixture(scope="module")
def collected(sequence: Sequence) -> list[ViewCandidate]:
    frames, _ = sequence
    return collect_views(frames, INNER, polarity="cold")


def test_collect_splits_still_runs_and_detects_once_per_run(sequence: Sequence) -> None:
    frames, spans = sequence
    calls: list[tuple[int, int]] = []
    views = collect_views(
        iter(frames), INNER, polarity="cold", progress=lambda d, t: calls.append((d, t)), total=len(frames)
    )
    by_first = {v.first_frame: v for v in views}
    assert sum(v.n_frames for v in views) == len(frames)  # every frame once
    for name in ("A", "B", "A2", "blurred", "tiny"):
        span = spans[name]
        view = by_first[span.start]
        assert (view.first_frame, view.last_frame) == (span.start, span.stop - 1), name
        assert view.detection is not None and view.reason is None, name
        assert view.stamp_ns == frames[view.middle_frame].stamp_ns
    moving = [v for v in views if v.reason == "moving"]
    assert len(moving) == 1 and (moving[0].first_frame, moving[0].last_frame) == (
        spans["move"].start,
        spans["move"].stop - 1,
    )
    blank = by_first[spans["blank"].start]
    assert blank.reason == "no board" and blank.n_frames == len(spans["blank"])
    assert calls[-1] == (len(frames), len(frames))
    a = by_first[0].detection
    assert a is not None
    np.testing.assert_allclose(
        a.corners_uv[0], [30.0 + 16.0, 40.0 + 16.0], atol=0.05
    )  # pixel centres at integers


def test_select_rejects_with_reasons(sequence: Sequence, collected: list[ViewCandidate]) -> None:
    _, spans = sequence
    selection = select_views(collected, SelectOptions(min_views=2))
    chosen = {v.first_frame for v in selection.selected}
    reasons = {v.first_frame: v.reason for v in selection.rejected}
    # A and A2 are one pose seen twice (1 px apart): one of them is kept, the other is a duplicate
    twins = {spans["A"].start, spans["A2"].start}
    assert len(chosen & twins) == 1 and spans["B"].start in chosen and len(chosen) == 2
    assert reasons[(twins - chosen).pop()] == "duplicate"
    assert reasons[spans["blurred"].start] == "blurred"
    assert reasons[spans["tiny"].start] == "too small"
    assert reasons[spans["blank"].start] == "no board"
    assert reasons[spans["move"].start] == "moving"
    counts = selection.frame_counts()
    assert counts == {
        "used": len(spans["A"]) + len(spans["B"]),
        "duplicate": len(spans["A2"]),  # A and A2 have the same length
        "blurred": len(spans["blurred"]),
        "too small": len(spans["tiny"]),
        "no board": len(spans["blank"]),
        "moving": len(spans["move"]),
    }
    dropped = selection.with_rejected([0], "outlier")
    assert len(dropped.selected) == 1 and "outlier" in dropped.view_counts()


def test_too_few_views_is_one_clear_input_error(collected: list[ViewCandidate]) -> None:
    with pytest.raises(InputError) as info:
        select_views(collected, SelectOptions(min_views=3))
    message = str(info.value)
    assert "only 2 usable view(s)" in message and "need at least 3" in message
    assert "5 frames no complete board found" in message and "3 frames board moving" in message
    assert "\n" not in message


def synthetic_detection(corners: npt.NDArray[np.float64], square_px: float = 20.0) -> CheckerboardDetection:
    n = corners.shape[0]
    return CheckerboardDetection(
        corners_uv=corners,
        inner_corners=INNER,
        polarity="cold",
        orientation_rule="upright",
        method="sb",
        search_scale=1.0,
        blur_sigma_px=0.7,
        contrast=1500.0,
        square_px=square_px,
        min_square_px=square_px,
        refined=np.ones(n, dtype=np.bool_),
        image_size=(WIDTH, HEIGHT),
    )


def grid_at(u0: float, v0: float, step: float = 10.0) -> npt.NDArray[np.float64]:
    col, row = np.meshgrid(np.arange(INNER[0]), np.arange(INNER[1]))
    return np.column_stack([u0 + step * col.ravel(), v0 + step * row.ravel()]).astype(np.float64)


def test_greedy_selection_prefers_coverage() -> None:
    positions = [(10.0, 10.0), (22.0, 10.0), (10.0, 22.0), (22.0, 22.0), (250.0, 190.0), (140.0, 100.0)]
    views = [
        ViewCandidate(10 * i, 10 * i + 5, 0, synthetic_detection(grid_at(*p)))
        for i, p in enumerate(positions)
    ]
    selection = select_views(views, SelectOptions(min_views=2, max_views=3, min_square_px=5.0))
    chosen = {v.first_frame for v in selection.selected}
    assert {40, 50} <= chosen and len(chosen) == 3
    assert sorted(v.reason or "" for v in selection.rejected) == ["redundant", "redundant", "redundant"]


def test_view_descriptor() -> None:
    square = view_descriptor(synthetic_detection(grid_at(100.0, 80.0)))
    np.testing.assert_allclose(square[:2], [(100 + 25) / WIDTH, (80 + 15) / HEIGHT])
    np.testing.assert_allclose(square[2], np.sqrt(50.0 * 30.0 / (WIDTH * HEIGHT)))
    np.testing.assert_allclose(square[3:], 0.0, atol=1e-12)
    corners = grid_at(100.0, 80.0)
    corners[:, 1] = 95.0 + (corners[:, 1] - 95.0) * (
        1.0 + (125.0 - corners[:, 0]) / 100.0
    )  # left side taller
    tilted = view_descriptor(synthetic_detection(corners))
    assert tilted[3] > 0.3 and abs(tilted[4]) < 1e-9


def test_options_and_frame_sizes_are_checked() -> None:
    with pytest.raises(ValueError, match="min_run_frames"):
        CollectOptions(min_run_frames=5, max_run_frames=3)
    with pytest.raises(ValueError, match="motion_threshold"):
        CollectOptions(motion_threshold=0.0)
    with pytest.raises(ValueError, match="min_views"):
        SelectOptions(min_views=5, max_views=4)
    frames = [np.zeros((20, 30), np.uint16), np.zeros((20, 31), np.uint16)]
    with pytest.raises(InputError, match="frame 1 has shape"):
        collect_views(frames, INNER)


def test_snapshots_are_views_of_their_own() -> None:
    """With ``min_run_frames=1`` (images saved one by one) every differing image is a view."""
    rng = np.random.default_rng(2)
    images = [board_frame(rng, origin, 16.0) for origin in ((30.0, 40.0), (150.0, 90.0), (100.0, 20.0))]
    images.insert(1, images[0].copy())  # the same snapshot saved twice joins its twin
    views = collect_views(images, INNER, polarity="cold", options=CollectOptions(min_run_frames=1))
    assert [(v.first_frame, v.last_frame) for v in views] == [(0, 1), (2, 2), (3, 3)]
    assert all(v.detection is not None and v.reason is None for v in views)
    as_sequence = collect_views(images, INNER, polarity="cold")
    assert [v.reason for v in as_sequence] == ["moving"]  # 3-frame runs needed: one move of 4 frames
