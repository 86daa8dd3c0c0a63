"""The compiled kernels against plain NumPy/OpenCV versions of the same rules."""

from __future__ import annotations

import numpy as np
import pytest

from thermomap.reflection import EnvelopeRemover, ReflectionPipeline
from thermomap.reflection._kernels import threshold_map, window_blobs
from thermomap.reflection.markers import _blobs
from thermomap.reflection.remover import edge_threshold, expected_min_normal
from thermomap.testing.reflection_frames import plate_homography, render, target


def test_envelope_is_the_sliding_fmin_over_the_window() -> None:
    rng = np.random.default_rng(11)
    window, frames = 5, 17  # more than three blocks of the van Herk scheme
    stack = rng.normal(300.0, 1.0, (frames, 6, 7)).astype(np.float32)
    stack[rng.random(stack.shape) < 0.1] = np.nan  # pixels not seen in some frames
    stack[:, 0, 0] = np.nan  # never seen
    remover = EnvelopeRemover(window=window, netd_k=0.03, threshold_k=0.5, edge_px=0.0, tolerance_px=0)
    for t in range(frames):
        step = remover.update(stack[t])
        n = min(t + 1, window)
        with np.errstate(invalid="ignore"):
            low = np.fmin.reduce(stack[t + 1 - n : t + 1], axis=0)
        expected = low - np.float32(expected_min_normal(n) * 0.03)
        np.testing.assert_allclose(step.background_k, expected, rtol=0, atol=1e-4, equal_nan=True)
        with np.errstate(invalid="ignore"):
            assert np.array_equal(step.mask, stack[t] - step.background_k > 0.5)
        assert np.array_equal(
            step.corrected_k, np.where(step.mask, step.background_k, stack[t]), equal_nan=True
        )


def test_threshold_map_matches_opencv_sobel() -> None:
    rng = np.random.default_rng(12)
    b = np.full((40, 50), 296.0, dtype=np.float32)
    b[:, 20:26] = 315.0  # a sharp stripe
    b += rng.normal(0, 0.03, b.shape).astype(np.float32)
    out = np.empty_like(b)
    threshold_map(b, 0.15, 0.5, out)
    np.testing.assert_allclose(out, edge_threshold(b, 0.15, 0.5), rtol=0, atol=1e-3)
    b[10, 10] = np.nan  # unseen: threshold_k there, finite neighbours
    threshold_map(b, 0.15, 0.5, out)
    assert out[10, 10] == pytest.approx(0.15) and np.isfinite(out).all()


def test_window_blobs_match_connected_components() -> None:
    rng = np.random.default_rng(13)
    window = rng.normal(296.0, 0.03, (60, 70)).astype(np.float32)
    v, u = np.mgrid[:60, :70]
    window[(u - 20) ** 2 + (v - 25) ** 2 < 36] = 315.0  # a disc
    window[(u - 50.3) ** 2 / 2 + (v - 40.6) ** 2 < 20] = 312.0  # an ellipse
    window[5:7, 30:68] = 315.0  # a stroke: not marker-like
    centres, areas = window_blobs(window, 305.0, 6)
    ref_centres, ref_areas = _blobs(window, 305.0)
    assert len(centres) == 2
    np.testing.assert_allclose(centres, ref_centres, atol=1e-9)
    np.testing.assert_array_equal(areas, ref_areas)


def test_back_warp_agrees_with_opencv_remap() -> None:
    rng = np.random.default_rng(14)
    t = target()
    pipe = ReflectionPipeline(t, EnvelopeRemover(window=6))
    for k in range(8):
        res = pipe.process(
            render(t, plate_homography(shift_px=2.0 * k), rng, blob_xy_m=(0.12 + 0.03 * k, 0.42))
        )
        assert res is not None
    assert pipe.registration is not None and res.mask.sum() > 500
    both = np.dstack([res.step.mask.astype(np.float32), res.step.background_k])
    patch, (rs, cs) = pipe.registration.from_reference(both, res.H_img_plate)
    cv_mask = np.zeros_like(res.mask)
    with np.errstate(invalid="ignore"):
        cv_mask[rs, cs] = (patch[..., 0] > 0.5) & np.isfinite(patch[..., 1])
    # OpenCV samples at 1/32 px: the masks differ at most on a thin rim.
    assert (cv_mask != res.mask).sum() < 0.02 * res.mask.sum()
    both_set = cv_mask & res.mask
    fill = np.zeros(res.mask.shape, dtype=np.float32)
    fill[rs, cs] = patch[..., 1]
    diff = np.abs(res.corrected_k[both_set] - fill[both_set])
    assert np.median(diff) < 1e-3 and diff.max() < 0.5  # OpenCV: 1/32 px steps, tape edges 20 K/px
