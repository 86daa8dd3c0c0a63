"""The envelope's mask on finely textured tape under registration error, and cold reflections.

Reference-view frames of :func:`~thermomap.sim.scenarios.surfaces.fine_marked_plate` (stripes and
letters of 2-3 px, 20 K above the metal) shifted by a random sub-pixel registration error per frame,
with a moving warm (or cold) Gaussian reflection: the Done-when measures on synthetic truth.
"""

from __future__ import annotations

import functools

import cv2
import numpy as np
import pytest
from scipy.ndimage import maximum_filter, minimum_filter

from thermomap.reflection import EnvelopeRemover, score_removal
from thermomap.reflection.remover import expected_min_normal
from thermomap.sim.scenarios.surfaces import fine_marked_plate
from thermomap.targets import PolygonShape

M_PER_PX = 0.0025  # 256 × 200 reference pixels for the 0.64 × 0.50 m plate
FRAMES, WARM = 36, 14


@functools.cache
def _texture() -> np.ndarray:
    """The plate's tape drawn 4× finer (OpenCV, 1/16 px vertices), then area-averaged (a pixel integrates)."""
    target = fine_marked_plate()
    s = M_PER_PX / 4
    w, h = target.plate_size_m
    fine = np.zeros((round(h / s), round(w / s)), np.uint8)
    to_px = 16 / s  # cv2 shift=4: vertices in 1/16 px
    for c in target.markers_m:
        centre = tuple(int(v) for v in np.rint(c * to_px))
        cv2.circle(fine, centre, int(target.marker_diameter_m / 2 * to_px), 1, -1, cv2.LINE_8, 4)
    for shape in target.shapes:
        assert isinstance(shape, PolygonShape)
        pts = [np.rint(shape.vertices_m * to_px).astype(np.int32)]
        if shape.stroke_m is None:
            cv2.fillPoly(fine, pts, 1, cv2.LINE_8, 4)
        else:
            cv2.polylines(fine, pts, True, 1, round(shape.stroke_m / s), cv2.LINE_8, 4)
    kelvin = np.where(fine > 0, 316.0, 296.0).astype(np.float32)
    return cv2.resize(kelvin, (kelvin.shape[1] // 4, kelvin.shape[0] // 4), interpolation=cv2.INTER_AREA)


def _sequence(sign: float, jitter_px: float, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """(raw, clean) frames: the texture shifted by up to ``jitter_px``, a reflection of ±30 K crossing it."""
    rng = np.random.default_rng(seed)
    texture = _texture()
    rows, cols = texture.shape
    v, u = np.mgrid[:rows, :cols]
    raw, clean = [], []
    for t in range(FRAMES):
        dx, dy = rng.uniform(-jitter_px, jitter_px, 2)
        A = np.array([[1.0, 0.0, dx], [0.0, 1.0, dy]])
        surface = cv2.warpAffine(
            texture, A, (cols, rows), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT
        )
        blob = 30.0 * np.exp(-((u - 30 - 7.0 * t) ** 2 + (v - 70) ** 2) / (2 * 7.0**2))
        clean.append(surface)
        raw.append(surface + sign * blob + rng.normal(0, 0.03, surface.shape))
    return np.stack(raw).astype(np.float32), np.stack(clean).astype(np.float32)


def _run(remover: EnvelopeRemover, raw: np.ndarray) -> np.ndarray:
    return np.stack([remover.update(f).corrected_k for f in raw])


def _far_change(out: np.ndarray, raw: np.ndarray, true_mask: np.ndarray) -> np.ndarray:
    """Per frame, the largest change outside the true mask dilated by 2 px."""
    kernel = np.ones((5, 5), np.uint8)
    far = [
        np.abs(o - r)[cv2.dilate(m.astype(np.uint8), kernel) == 0].max()
        for o, r, m in zip(out, raw, true_mask, strict=True)
    ]
    return np.array(far)


JITTER_PX = 0.1  # registration error of each frame, reference px (the markers': 0.10-0.12 px)


@pytest.fixture(scope="module")
def warm() -> tuple[np.ndarray, np.ndarray]:
    return _sequence(1.0, JITTER_PX, seed=3)


def test_fine_texture_under_registration_error_is_left_alone(warm: tuple[np.ndarray, np.ndarray]) -> None:
    raw, clean = warm
    true_mask = np.abs(raw - clean) > 0.25
    out = _run(EnvelopeRemover(window=12), raw)
    score = score_removal(out[WARM:], raw[WARM:], clean[WARM:], true_mask[WARM:])
    assert score.reduction >= 0.9  # measured 0.95
    assert score.added_outside_k <= 0.1  # measured 0.009 K
    assert (_far_change(out[WARM:], raw[WARM:], true_mask[WARM:]) <= 0.5).all()  # measured 0.40 K


def test_pixel_by_pixel_envelope_fires_on_the_texture(warm: tuple[np.ndarray, np.ndarray]) -> None:
    """Without the spatial tolerance the same frames change the tape's edges far from the reflection."""
    raw, clean = warm
    true_mask = np.abs(raw - clean) > 0.25
    out = _run(EnvelopeRemover(window=12, tolerance_px=0), raw)
    assert _far_change(out[WARM:], raw[WARM:], true_mask[WARM:]).max() > 0.5  # measured 0.93 K


@pytest.mark.parametrize("polarity", ["cold", "both"])
def test_cold_reflection_removed(polarity: str) -> None:
    raw, clean = _sequence(-1.0, JITTER_PX, seed=4)
    true_mask = np.abs(raw - clean) > 0.25
    out = _run(EnvelopeRemover(window=12, polarity=polarity), raw)  # type: ignore[arg-type]
    score = score_removal(out[WARM:], raw[WARM:], clean[WARM:], true_mask[WARM:])
    # measured: cold 0.93, both 0.89 (the mean, which picks the envelope, is pulled by the blob)
    assert score.reduction >= (0.9 if polarity == "cold" else 0.85)
    assert score.added_outside_k <= 0.1  # measured 0.009 K (both: 0.04 K)


def test_warm_polarity_does_not_remove_a_cold_reflection() -> None:
    raw, clean = _sequence(-1.0, JITTER_PX, seed=4)
    out = _run(EnvelopeRemover(window=12), raw)
    score = score_removal(out[WARM:], raw[WARM:], clean[WARM:], np.abs(raw - clean)[WARM:] > 0.25)
    assert score.reduction < 0.5


def test_two_sided_envelope_matches_numpy() -> None:
    """Background, mask and fill against sliding fmin/fmax, the exponential mean and square filters."""
    rng = np.random.default_rng(11)
    window, frames, threshold = 5, 13, 0.5
    stack = rng.normal(300.0, 1.0, (frames, 9, 11)).astype(np.float32)
    r = EnvelopeRemover(window=window, netd_k=0.03, threshold_k=threshold, edge_px=0.0, polarity="both")
    mean = stack[0].astype(np.float64)
    alpha = 2 / (window + 1)
    agree = []
    for t in range(frames):
        step = r.update(stack[t])
        mean = mean + alpha * (stack[t] - mean) if t else mean
        n = min(t + 1, window)
        bias = expected_min_normal(n) * 0.03
        low = stack[t + 1 - n : t + 1].min(0) - bias
        high = stack[t + 1 - n : t + 1].max(0) + bias
        cold = (high - mean) < (mean - low)
        np.testing.assert_allclose(step.background_k, np.where(cold, high, low), rtol=0, atol=1e-4)
        x = stack[t]
        off = np.where(cold, mean - x > threshold, x - mean > threshold)  # both: firm ones off the mean
        loose = np.where(cold, high - x > threshold, x - low > threshold)
        sure = off & np.where(
            cold,
            minimum_filter(high, 5, mode="nearest") - x > threshold,
            x - maximum_filter(low, 5, mode="nearest") > threshold,
        )
        expected = loose & maximum_filter(sure, 5, mode="constant")
        agree.append(np.mean(step.mask == expected))  # float32 vs float64 ties may differ
        assert np.array_equal(step.corrected_k, np.where(step.mask, step.background_k, x))
    assert min(agree) > 0.98
