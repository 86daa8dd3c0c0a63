"""The stage pictures read on their own: framed with a title and a colour bar or a legend."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from thermomap.emissivity import DIELECTRIC, METAL, UNKNOWN
from thermomap.io.images import read_image
from thermomap.pipeline.reflections import before_after_picture
from thermomap.report.emissivity_pictures import materials_picture
from thermomap.report.framed import ColourBar, framed_picture, framed_size
from thermomap.report.mapping_pictures import cloud_view_picture
from thermomap.report.overlay import write_overlay
from thermomap.types import PointCloud

H, W = 48, 64


def _ramp() -> np.ndarray:
    return np.tile(np.linspace(0, 255, W).astype(np.uint8)[None, :, None], (H, 1, 3))


def test_framed_picture_has_the_announced_size_and_keeps_the_picture_unscaled() -> None:
    bar = ColourBar("inferno", 300.0, 310.0, "temperature (K)")
    out = framed_picture(_ramp(), "a title", colour_bar=bar)
    assert out.shape == (*framed_size(H, W, colour_bar=bar), 3) and out.dtype == np.uint8
    # the picture sits at the top-left margin, pixel for pixel
    top = out.shape[0] - H - 8
    inner = out[top : top + H, 8 : 8 + W].astype(int)
    assert np.mean(np.abs(inner - _ramp()) <= 2) > 0.95
    # the colour bar at the right is coloured (not only white and black text)
    side = out[:, 8 + W + 8 :].reshape(-1, 3).astype(int)
    assert np.any(np.ptp(side, axis=1) > 60)


def test_framed_picture_legend_and_grey_input() -> None:
    legend = [((255, 0, 0), "red class")]
    out = framed_picture(np.zeros((H, W), np.uint8), "t", legend=legend)
    assert out.shape == (*framed_size(H, W, legend=legend), 3)
    reds = (out[:, :, 0] > 200) & (out[:, :, 1] < 60) & (out[:, :, 2] < 60)
    assert reds[:, 8 + W :].any()
    with pytest.raises(ValueError, match="uint8"):
        framed_picture(np.zeros((H, W)), "t")


def test_before_after_picture_shows_both_frames_on_one_scale() -> None:
    yy, xx = np.mgrid[0:H, 0:W]
    after = 300.0 + xx / W
    before = after + 10.0 * ((xx - 20) ** 2 + (yy - 20) ** 2 < 50)
    out = before_after_picture(before, after)
    bar = ColourBar("inferno", 0.0, 1.0, "K")
    assert out.shape == (*framed_size(H, 2 * W + 6, colour_bar=bar), 3)
    top = out.shape[0] - H - 8
    left, right = out[top : top + H, 8 : 8 + W], out[top : top + H, 8 + W + 6 : 8 + 2 * W + 6]
    assert left.std() > 10 and right.std() > 10
    # the reflection (hot spot, clipped to the scale's top) is in the left panel only
    spot = (slice(top + 20 - 2, top + 20 + 2), slice(8 + 20 - 2, 8 + 20 + 2))
    assert out[spot].mean() > right[18:22, 18:22].mean() + 30


def test_materials_picture_has_a_legend_of_the_classes() -> None:
    labels = np.full((H, W), UNKNOWN, np.uint8)
    labels[:, : W // 3] = METAL
    labels[:, W // 3 : 2 * W // 3] = DIELECTRIC
    out = materials_picture(labels)
    legend = [((0, 0, 0), "a"), ((0, 0, 0), "b"), ((0, 0, 0), "c")]
    assert out.shape == (*framed_size(H, W, legend=legend), 3)
    top = out.shape[0] - H - 8
    panel = out[top : top + H, 8 : 8 + W, 0].astype(int)
    assert np.median(panel[:, 2]) > 240 and np.median(panel[:, W // 2]) < 15
    assert 100 < np.median(panel[:, -3]) < 160
    # the legend's swatches: white and black patches beside the picture
    side = out[:, 8 + W + 8 :, 0]
    assert (side < 15).any() and (side > 240).any()


def test_framed_overlay_is_written_with_a_colour_bar(tmp_path: Path) -> None:
    path = tmp_path / "overlay.png"
    write_overlay(path, _ramp(), range_m=(1.0, 5.0), title="pair 3")
    image = read_image(path).image
    assert image.shape[:2] == framed_size(H, W, colour_bar=ColourBar("turbo", 1.0, 5.0, "m"))
    assert image.std() > 10
    write_overlay(tmp_path / "plain.png", _ramp())  # unframed as before
    assert read_image(tmp_path / "plain.png").image.shape == (H, W, 3)


def test_cloud_view_picture_is_drawn_with_points(tmp_path: Path) -> None:
    rng = np.random.default_rng(0)
    points = rng.uniform([1.0, -3.0, -1.0], [6.0, 3.0, 2.0], size=(2000, 3))
    rgb = np.full(len(points), 0xFF8000, dtype=np.uint32)
    path = cloud_view_picture(tmp_path / "cloud_view.png", PointCloud(points, {"rgb": rgb}), (290.0, 310.0))
    image = read_image(path).image
    assert image.shape[:2] == (450, 1080)
    orange = (image[:, :, 2] > 200) & (image[:, :, 1] > 100) & (image[:, :, 1] < 160) & (image[:, :, 0] < 40)
    assert orange.sum() > 500  # the points (read_image gives BGR: red is channel 2)


def test_mapping_overlay_is_framed_with_a_kelvin_colour_bar(tmp_path: Path) -> None:
    from thermomap.mapping import MappingResult
    from thermomap.report.mapping_pictures import OVERLAY_COLORMAP, overlay_picture

    n = 40
    uv = np.column_stack([np.linspace(2, W - 3, n), np.full(n, H / 2)])
    temperature = np.linspace(300.0, 320.0, n)
    temperature[-5:] = np.nan  # hidden points: no temperature, drawn as x
    occluded = np.zeros(n, bool)
    occluded[-5:] = True
    mapped = MappingResult(
        temperature_k=temperature,
        uv=uv,
        range_m=np.full(n, 3.0),
        in_image=np.ones(n, bool),
        visible=~occluded,
        occluded=occluded,
        cos_incidence=np.ones(n),
    )
    kelvin = 295.0 + np.tile(np.linspace(0.0, 1.0, W), (H, 1))
    image = read_image(overlay_picture(tmp_path / "overlay.png", kelvin, mapped, (300.0, 320.0))).image
    bar = ColourBar(OVERLAY_COLORMAP, 300.0, 320.0, "K")
    assert image.shape[:2] == framed_size(2 * H, 2 * W, colour_bar=bar)
    # the colour bar beside the picture is coloured; the picture holds the coloured points
    side = image[:, 8 + 2 * W + 8 :].reshape(-1, 3).astype(int)
    assert np.any(np.ptp(side, axis=1) > 60)
    top = image.shape[0] - 2 * H - 8
    row = image[top + H, 8 : 8 + 2 * W].astype(int)
    assert np.ptp(row, axis=1).max() > 60
