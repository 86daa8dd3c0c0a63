from __future__ import annotations

import logging

import numpy as np
import pytest
from matplotlib import colormaps

from thermomap.mapping.colormap import NAN_RGB, colorize, colormap_lut, unpack_rgb

RNG_SEED = 3  # seeds the rng fixture of tests/conftest.py


def test_fixed_range_maps_ends_and_clips() -> None:
    rgb, used = colorize(np.array([280.0, 290.0, 300.0, 310.0, 295.0]), (290.0, 300.0))
    assert used == (290.0, 300.0)
    lut = colormap_lut()
    colours = unpack_rgb(rgb)
    np.testing.assert_array_equal(colours[[0, 1]], lut[[0, 0]])  # below the range: the low end
    np.testing.assert_array_equal(colours[[2, 3]], lut[[255, 255]])
    np.testing.assert_array_equal(colours[4], lut[128])  # 295 K → 127.5 → 128 (half up)
    assert rgb.dtype == np.uint32


def test_lut_is_matplotlibs_inferno_and_gets_lighter() -> None:
    lut = colormap_lut("inferno")
    expected = np.rint(colormaps["inferno"](np.linspace(0.0, 1.0, 256))[:, :3] * 255)
    np.testing.assert_array_equal(lut, expected)
    luma = lut @ np.array([0.2126, 0.7152, 0.0722])
    assert np.all(np.diff(luma) > -0.5)  # perceptual: lightness grows with temperature
    assert not lut.flags.writeable
    with pytest.raises(ValueError, match="unknown colour map"):
        colormap_lut("no-such-map")


def test_auto_range_uses_robust_percentiles(
    rng: np.random.Generator, caplog: pytest.LogCaptureFixture
) -> None:
    t = rng.normal(300.0, 2.0, 10_000)
    t[:20] = 5000.0  # a few wild values must not stretch the range
    t[20:40] = np.nan
    with caplog.at_level(logging.INFO, logger="thermomap.mapping.colormap"):
        rgb, (lo, hi) = colorize(t)
    finite = t[np.isfinite(t)]
    np.testing.assert_allclose((lo, hi), np.percentile(finite, [1.0, 99.0]))
    assert 290.0 < lo < 300.0 < hi < 310.0
    assert "colour range" in caplog.text and f"{lo:.2f}" in caplog.text
    assert np.all(rgb[20:40] == NAN_RGB) and not np.any(rgb[40:] == NAN_RGB)
    _, (lo5, hi5) = colorize(t, percentiles=(5.0, 95.0))
    assert lo < lo5 < hi5 < hi


def test_nan_only_constant_and_bad_input() -> None:
    rgb, used = colorize(np.full(3, np.nan))
    assert np.all(rgb == NAN_RGB) and np.isnan(used).all()
    rgb, used = colorize(np.full(4, 300.0))
    assert used == (299.5, 300.5)  # a flat range is widened
    np.testing.assert_array_equal(unpack_rgb(rgb), np.tile(colormap_lut()[128], (4, 1)))
    np.testing.assert_array_equal(unpack_rgb([NAN_RGB, 0x0A0B0C]), [[128, 128, 128], [10, 11, 12]])
    with pytest.raises(ValueError, match=r"\(N,\)"):
        colorize(np.zeros((2, 2)))
    with pytest.raises(ValueError, match="lo <= hi"):
        colorize(np.zeros(2), (300.0, 290.0))
    with pytest.raises(ValueError, match="percentiles"):
        colorize(np.zeros(2), percentiles=(90.0, 10.0))
