from __future__ import annotations

import numpy as np
import pytest

from thermomap.reflection import MarkerNotFoundError, MarkerTracker, detect_markers
from thermomap.reflection.markers import check_image_k
from thermomap.targets import MarkedPlateTarget
from thermomap.testing.reflection_frames import plate_homography, render, target


def _project(H: np.ndarray, xy: np.ndarray) -> np.ndarray:
    p = np.column_stack([xy, np.ones(len(xy))]) @ H.T
    return p[:, :2] / p[:, 2:]


def test_detect_markers_subpixel_and_ordered() -> None:
    rng = np.random.default_rng(1)
    t = target()
    H = plate_homography(tilt=0.1)
    found = detect_markers(render(t, H, rng), t)
    truth = _project(H, t.markers_m)
    assert np.abs(found.centres_px - truth).max() < 0.15
    assert found.score > 0.9


def test_detect_markers_ignores_warm_reflection() -> None:
    rng = np.random.default_rng(2)
    t = target()
    H = plate_homography()
    image = render(t, H, rng, blob_xy_m=(0.28, 0.36), blob_k=50.0)
    found = detect_markers(image, t)
    assert np.abs(found.centres_px - _project(H, t.markers_m)).max() < 0.15


def test_detect_markers_upside_down_plate_keeps_marker_order() -> None:
    rng = np.random.default_rng(3)
    t = target()
    w, h = t.plate_size_m
    flip = np.array([[-1.0, 0, w], [0, -1.0, h], [0, 0, 1.0]])  # plate turned by 180°
    H = plate_homography() @ flip
    found = detect_markers(render(t, H, rng), t)
    assert np.abs(found.centres_px - _project(H, t.markers_m)).max() < 0.15


def test_missing_markers_raise() -> None:
    rng = np.random.default_rng(4)
    t = target()
    with pytest.raises(MarkerNotFoundError):
        detect_markers(295.0 + rng.normal(0, 0.03, (480, 640)), t)
    H = plate_homography(shift_px=300.0)  # right markers out of the frame
    with pytest.raises(MarkerNotFoundError):
        detect_markers(render(t, H, rng), t)


def test_tracker_follows_motion_without_full_search() -> None:
    rng = np.random.default_rng(5)
    t = target()
    tracker = MarkerTracker(t)
    for shift in np.linspace(0.0, 40.0, 9):
        H = plate_homography(shift_px=float(shift))
        found = tracker.find(render(t, H, rng))
        assert np.abs(found.centres_px - _project(H, t.markers_m)).max() < 0.15
    assert tracker.full_searches == 1


def test_check_image_k_names_shape() -> None:
    with pytest.raises(ValueError, match=r"\(H, W\).*\(3, 4, 5\)"):
        check_image_k(np.zeros((3, 4, 5)))


def _shaped_target(kind: str) -> MarkedPlateTarget:
    """The simulator's plate layout with ellipse or square markers and taped shapes of its own."""
    from thermomap.targets import MarkerShape

    base = target()
    shape = (
        MarkerShape("ellipse", (0.07, 0.035), 30.0)
        if kind == "ellipse"
        else MarkerShape("square", (0.04, 0.04))
    )
    return MarkedPlateTarget(
        base.plate_size_m, base.markers_m, shape.enclosing_diameter_m, "hot", base.shapes, shape
    )


@pytest.mark.parametrize("kind", ["ellipse", "square"])
def test_detect_and_track_shaped_markers(kind: str) -> None:
    """Ellipse (two axes, rotated) and square markers are found, sub-pixel and in layout order; the
    tracker follows them. A square fills its box, so the round-marker rule alone misses it."""
    rng = np.random.default_rng(11)
    t = _shaped_target(kind)
    H = plate_homography(tilt=0.1)
    found = detect_markers(render(t, H, rng), t)
    assert np.abs(found.centres_px - _project(H, t.markers_m)).max() < 0.25
    assert found.score > 0.9
    tracker = MarkerTracker(t)
    for shift in np.linspace(0.0, 30.0, 4):
        Hs = plate_homography(shift_px=float(shift), tilt=0.1)
        got = tracker.find(render(t, Hs, rng))
        assert np.abs(got.centres_px - _project(Hs, t.markers_m)).max() < 0.3
    assert tracker.full_searches == 1
    if kind != "square":
        return
    as_discs = MarkedPlateTarget(t.plate_size_m, t.markers_m, t.marker_diameter_m, "hot", t.shapes)
    with pytest.raises(MarkerNotFoundError):
        detect_markers(render(t, H, rng), as_discs)
