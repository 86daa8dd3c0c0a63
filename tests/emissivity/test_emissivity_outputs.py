from __future__ import annotations

import cv2
import numpy as np
import pytest
import yaml

from thermomap.emissivity import (
    DIELECTRIC,
    METAL,
    UNKNOWN,
    FitOptions,
    fit_constrained,
    material_image,
    output_arrays,
    render_before_after,
    summary,
)
from thermomap.testing.emissivity_plate import make_stack


@pytest.fixture(scope="module")
def result() -> object:
    s = make_stack(np.random.default_rng(3), width=64, height=48, n_views=30)
    return fit_constrained(
        s.apparent_k, s.theta_rad, s.labels, mask=s.plate, options=FitOptions(contact_sigma_k=1.0)
    )


def test_material_image_uses_the_papers_colours() -> None:
    labels = np.array([[METAL, DIELECTRIC, UNKNOWN]], dtype=np.int8)
    img = material_image(labels)
    assert img.dtype == np.uint8 and img.shape == (1, 3, 3)
    np.testing.assert_array_equal(img[0], [[255, 255, 255], [0, 0, 0], [128, 128, 128]])
    ok, png = cv2.imencode(".png", img)
    assert ok and np.array_equal(cv2.imdecode(png, cv2.IMREAD_COLOR), img)
    with pytest.raises(ValueError, match=r"\(H, W\)"):
        material_image(labels[0])


def test_before_after_shares_one_colour_scale() -> None:
    before = np.full((10, 20), 300.0)
    after = np.full((10, 20), 310.0)
    after[0, 0] = np.nan
    pic = render_before_after(before, after, range_k=(300.0, 310.0), scale=2)
    assert pic.dtype == np.uint8 and pic.shape[1] == 2 * 40 + 4
    top = 22  # title band
    cold, hot, missing = pic[top + 5, 5], pic[top + 5, 44 + 5], pic[top, 44]
    lut = cv2.applyColorMap(np.array([[0, 255]], dtype=np.uint8), cv2.COLORMAP_INFERNO)[0]
    np.testing.assert_array_equal(cold, lut[0])
    np.testing.assert_array_equal(hot, lut[1])
    np.testing.assert_array_equal(missing, [64, 64, 64])
    with pytest.raises(ValueError, match="one shape"):
        render_before_after(before, after[:, :5])
    with pytest.raises(ValueError, match="range_k"):
        render_before_after(before, after, range_k=(310.0, 300.0))
    with pytest.raises(ValueError, match="no finite value"):
        render_before_after(np.full((2, 2), np.nan), np.full((2, 2), np.nan))


def test_output_arrays_keep_kelvin_in_float(result: object, tmp_path: object) -> None:
    arrays = output_arrays(result)  # type: ignore[arg-type]
    assert arrays["corrected_k"].dtype == np.float32 and arrays["sigma_k"].dtype == np.float32
    np.testing.assert_allclose(arrays["corrected_k"], result.corrected_k, rtol=1e-6)  # type: ignore[attr-defined]
    path = f"{tmp_path}/corrected.tiff"
    assert cv2.imwrite(path, arrays["corrected_k"])  # a float TIFF round-trips in kelvin
    back = cv2.imread(path, cv2.IMREAD_UNCHANGED)
    np.testing.assert_array_equal(back, arrays["corrected_k"])
    np.testing.assert_array_equal(arrays["materials"], result.labels)  # type: ignore[attr-defined]
    assert arrays["before_after"].ndim == 3


def test_summary_is_plain_yaml(result: object) -> None:
    data = summary(result)  # type: ignore[arg-type]
    text = yaml.safe_dump(data, sort_keys=False)
    assert yaml.safe_load(text) == data
    assert data["ambient_k"] == pytest.approx(295.0, abs=0.05)
    names = [m["label"] for m in data["materials"]]
    assert names == ["metal", "dielectric"]
    metal = data["classes"]["metal"]
    assert metal["pixels"] == int(np.sum(result.labels == METAL))  # type: ignore[attr-defined]
    assert metal["corrected_k"]["median"] == pytest.approx(316.5, abs=2.0)
    assert metal["apparent_k"]["median"] < 300.0
