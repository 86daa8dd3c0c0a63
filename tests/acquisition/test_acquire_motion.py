"""The camera's motion check: changed pixels of the target's region against the frame noise."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from thermomap.acquisition.motion import ChangeOptions, check_roi, image_change

ROI = (100, 80, 260, 200)


RNG_SEED = 3  # seeds the rng fixture of tests/conftest.py


def _board(shift_px: float, rng: np.random.Generator, offset: float = 0.0) -> np.ndarray:
    """A blurred 20 px checkerboard (30000 / 31000 counts) with 3-count noise, shifted by ``shift_px``."""
    v, u = np.mgrid[0:240, 0:320].astype(np.float64)
    squares = ((np.floor((u - 100 - shift_px) / 20) + np.floor((v - 80) / 20)) % 2 == 0) & (
        (u >= 100 + shift_px) & (u < 260 + shift_px) & (v >= 80) & (v < 200)
    )
    counts = np.where(squares, 30000.0, 31000.0)
    blurred = cv2.GaussianBlur(counts, (0, 0), 1.0)
    return np.round(blurred + offset + rng.normal(0.0, 3.0, counts.shape)).astype(np.uint16)


def test_a_still_target_changes_nothing(rng: np.random.Generator) -> None:
    reference = _board(0.0, rng)
    assert image_change(_board(0.0, rng), reference, ROI) < 1e-3


def test_a_flat_field_offset_is_not_motion(rng: np.random.Generator) -> None:
    reference = _board(0.0, rng)
    assert image_change(_board(0.0, rng, offset=40.0), reference, ROI) < 1e-3


@pytest.mark.parametrize("shift_px", [0.3, 1.0, 5.0])
def test_a_moved_target_changes_many_pixels(shift_px: float, rng: np.random.Generator) -> None:
    reference = _board(0.0, rng)
    change = image_change(_board(shift_px, rng), reference, ROI)
    assert change > 0.02
    if shift_px >= 1.0:
        assert change > 0.1


def test_colour_frames_and_a_region_outside_the_change(rng: np.random.Generator) -> None:
    a = _board(0.0, rng)
    b = _board(3.0, rng)
    colour_a = np.repeat((a // 128).astype(np.uint8)[:, :, None], 3, axis=2)
    colour_b = np.repeat((b // 128).astype(np.uint8)[:, :, None], 3, axis=2)
    assert image_change(colour_b, colour_a, ROI) > 0.05
    assert image_change(b, a, (0, 0, 60, 60)) == 0.0  # the board is not in this corner


def test_bad_arguments(rng: np.random.Generator) -> None:
    a = _board(0.0, rng)
    with pytest.raises(ValueError, match="same shape"):
        image_change(a, a[:-1], ROI)
    with pytest.raises(ValueError, match="empty"):
        image_change(a, a, (330, 10, 400, 20))
    with pytest.raises(ValueError, match="positive"):
        ChangeOptions(sigmas=0.0)
    assert check_roi((-5, -5, 999, 999), 320, 240) == (0, 0, 320, 240)
