"""Thermal preprocessing: radiometric values kept, robust stretch, polarity, 8-bit pictures."""

from __future__ import annotations

import numpy as np
import pytest

from thermomap.detect.preprocess import (
    apply_polarity,
    as_gray,
    check_gray_image,
    prepare,
    robust_range,
    stretch,
    to_uint8,
)
from thermomap.types import ThermalFrame

RNG_SEED = 20261213  # seeds the rng fixture of tests/conftest.py


def low_contrast_frame(rng: np.random.Generator) -> ThermalFrame:
    """A mono16 frame whose whole scene spans 120 counts (1.2 K) around 30 000 counts (300 K)."""
    counts = 30000 + np.zeros((60, 80))
    counts[20:40, 30:60] += 120.0  # a warm patch
    counts += rng.normal(0.0, 2.0, counts.shape)
    return ThermalFrame(np.rint(counts).astype(np.uint16), "mono16", 5, "cam")


def test_as_gray_keeps_16_bit_values_and_leaves_the_frame_untouched(rng: np.random.Generator) -> None:
    frame = low_contrast_frame(rng)
    before = frame.image.copy()
    gray = as_gray(frame)
    assert gray.dtype == np.float32 and gray.shape == (60, 80)
    np.testing.assert_array_equal(gray, before.astype(np.float32))  # no clipping, no scaling
    np.testing.assert_array_equal(frame.image, before)
    gray[0, 0] = -1.0
    assert frame.image[0, 0] == before[0, 0]


def test_as_gray_colour_float_and_nan() -> None:
    colour = np.zeros((4, 5, 3), np.uint8)
    colour[..., 0], colour[..., 1], colour[..., 2] = 30, 60, 90
    np.testing.assert_allclose(as_gray(colour), 60.0)
    kelvin = np.full((4, 5), 300.0, np.float32)
    kelvin[1, 2] = np.nan
    kelvin[0, 0] = 310.0
    gray = as_gray(kelvin)
    assert np.isfinite(gray).all() and gray[1, 2] == 300.0 and gray[0, 0] == 310.0


@pytest.mark.parametrize(
    ("image", "fragment"),
    [
        (np.zeros((4,)), "shape (H, W)"),
        (np.zeros((4, 4, 2)), "got (4, 4, 2)"),
        (np.zeros((1, 4)), "at least 2x2"),
        (np.array([["a", "b"], ["c", "d"]]), "dtype"),
    ],
)
def test_check_gray_image_rejects_bad_arrays(image: np.ndarray, fragment: str) -> None:
    with pytest.raises(ValueError, match="image") as info:
        check_gray_image(image)
    assert fragment in str(info.value)


def test_robust_range_ignores_outliers_and_handles_flat_images() -> None:
    ramp = np.tile(np.arange(1000.0), (10, 1))
    ramp[0, 0] = 1e6  # a hot dead pixel
    low, high = robust_range(ramp, 1.0, 99.0)
    assert 5.0 < low < 15.0 and 985.0 < high < 995.0
    assert robust_range(np.full((8, 8), 7.0)) == (7.0, 8.0)
    with pytest.raises(ValueError, match="percentiles"):
        robust_range(ramp, 60.0, 40.0)


def test_stretch_spreads_a_narrow_16_bit_range_over_unit_interval(rng: np.random.Generator) -> None:
    frame = low_contrast_frame(rng)
    unit = stretch(as_gray(frame))
    assert unit.min() == 0.0 and unit.max() == 1.0
    # the warm patch and the background are far apart after the stretch (an 8-bit cast first is flat)
    assert unit[25:35, 35:55].mean() - unit[:15, :25].mean() > 0.8
    assert np.ptp(np.clip(frame.image, 0, 255).astype(np.uint8)) == 0
    np.testing.assert_allclose(stretch(np.array([[0.0, 5.0], [10.0, 20.0]]), (0.0, 10.0)), [[0, 0.5], [1, 1]])
    with pytest.raises(ValueError, match="high > low"):
        stretch(np.zeros((2, 2)), (1.0, 1.0))


def test_stretch_is_monotonic(rng: np.random.Generator) -> None:
    values = rng.uniform(100.0, 200.0, (20, 20))
    unit = stretch(values)
    order = np.argsort(values, axis=None)
    assert np.all(np.diff(unit.reshape(-1)[order]) >= 0)


def test_polarity_makes_the_base_bright() -> None:
    unit = np.array([[0.2, 0.9]], np.float32)
    np.testing.assert_array_equal(apply_polarity(unit, "cold"), unit)
    np.testing.assert_allclose(apply_polarity(unit, "hot"), [[0.8, 0.1]], atol=1e-7)
    with pytest.raises(ValueError, match="polarity"):
        apply_polarity(unit, "warm")  # type: ignore[arg-type]


def test_to_uint8_rounds_and_clahe_raises_local_contrast(rng: np.random.Generator) -> None:
    np.testing.assert_array_equal(to_uint8(np.array([[0.0, 0.5, 1.0, 2.0]])), [[0, 128, 255, 255]])
    faint = 0.5 + 0.02 * rng.standard_normal((128, 128))
    faint[:, 64:] += 0.03
    plain, equalised = to_uint8(faint), to_uint8(faint, clahe=True, tile_px=32)
    assert equalised.dtype == np.uint8
    assert np.std(equalised.astype(float)) > 2.0 * np.std(plain.astype(float))


def test_prepare_is_consistent(rng: np.random.Generator) -> None:
    frame = low_contrast_frame(rng)
    prepared = prepare(frame)
    low, high = prepared.value_range
    np.testing.assert_allclose(prepared.unit, np.clip((prepared.gray - low) / (high - low), 0, 1), atol=1e-6)
    hot_bright = prepared.detection_u8("cold")
    cold_bright = prepared.detection_u8("hot")
    assert hot_bright[30, 45] > hot_bright[5, 5] and cold_bright[30, 45] < cold_bright[5, 5]
