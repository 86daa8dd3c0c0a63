from __future__ import annotations

import numpy as np
import pytest

from thermomap.reflection import (
    AverageRemover,
    EnvelopeRemover,
    ReflectionPipeline,
    make_remover,
    score_removal,
)
from thermomap.testing.reflection_frames import plate_homography, render, target


def _sequence(rng: np.random.Generator, frames: int, speed_px: float) -> tuple[np.ndarray, np.ndarray]:
    """Reference-view frames: a flat surface with a sharp-edged stripe, and a moving warm blob."""
    rows, cols = 60, 200
    clean = np.full((rows, cols), 296.0)
    clean[:, 100:110] = 315.0
    v, u = np.mgrid[:rows, :cols]
    raw = []
    for t in range(frames):
        blob = 20.0 * np.exp(-((u - 20 - speed_px * t) ** 2 + (v - 30) ** 2) / (2 * 5.0**2))
        raw.append(clean + blob + rng.normal(0, 0.03, clean.shape))
    return np.stack(raw), np.broadcast_to(clean, (frames, rows, cols))


@pytest.mark.parametrize(
    ("remover", "min_reduction"),
    [(EnvelopeRemover(window=12), 0.9), (AverageRemover(w_fast=0.5, w_slow=0.2), 0.7)],
)
def test_moving_reflection_removed(remover: EnvelopeRemover | AverageRemover, min_reduction: float) -> None:
    rng = np.random.default_rng(7)
    raw, clean = _sequence(rng, 40, speed_px=6.0)
    out = np.stack([remover.update(f).corrected_k for f in raw])
    true_mask = raw - clean > 0.25
    score = score_removal(out[10:], raw[10:], clean[10:], true_mask[10:])
    assert score.reduction > min_reduction
    assert score.added_outside_k < 0.1


def test_static_reflection_is_a_known_limit() -> None:
    rng = np.random.default_rng(8)
    raw, clean = _sequence(rng, 30, speed_px=0.0)
    remover = EnvelopeRemover(window=12)
    out = np.stack([remover.update(f).corrected_k for f in raw])
    score = score_removal(out, raw, clean, raw - clean > 0.25)
    assert score.reduction < 0.1  # nothing to subtract when the reflection never moves


def test_paper_update_rule_exact() -> None:
    r = AverageRemover(w_fast=0.5, w_slow=0.25, threshold_k=1.0, edge_px=0.0)
    r.update(np.zeros((2, 2)))
    step = r.update(np.array([[4.0, 0.0], [0.0, 0.0]]))
    # avg1 = 2 at the changed pixel; |4 - 2| > 1: masked, avg2 keeps 0 there
    assert step.mask.tolist() == [[True, False], [False, False]]
    assert step.corrected_k[0, 0] == 0.0 and step.background_k[0, 0] == 0.0
    step = r.update(np.array([[0.0, 1.2], [0.0, 0.0]]))
    # pixel (0,1): avg1 = 0.6, |1.2 - 0.6| < 1: not masked, avg2 = 0.25·1.2
    assert not step.mask[0, 1] and step.background_k[0, 1] == pytest.approx(0.3)


def test_envelope_is_unbiased_on_noise() -> None:
    rng = np.random.default_rng(9)
    r = EnvelopeRemover(window=16, netd_k=0.03)
    for _ in range(16):
        step = r.update(300.0 + rng.normal(0, 0.03, (50, 50)))
    assert abs(float(step.background_k.mean()) - 300.0) < 0.005
    assert step.mask.mean() < 0.001


def test_bad_parameters_and_shapes() -> None:
    with pytest.raises(ValueError, match="w_fast"):
        AverageRemover(w_fast=0.0)
    with pytest.raises(ValueError, match="window"):
        EnvelopeRemover(window=1)
    with pytest.raises(ValueError, match="method"):
        make_remover("median")  # type: ignore[arg-type]
    r = EnvelopeRemover()
    r.update(np.zeros((4, 5)))
    with pytest.raises(ValueError, match=r"\(4, 5\).*\(5, 4\)"):
        r.update(np.zeros((5, 4)))


def test_pipeline_keeps_untouched_pixels_exact() -> None:
    rng = np.random.default_rng(10)
    t = target()
    pipe = ReflectionPipeline(t, EnvelopeRemover(window=10))
    raws, cleans, outs = [], [], []
    for k in range(16):
        H = plate_homography(shift_px=3.0 * k)
        x = 0.12 + 0.025 * k
        raw = render(t, H, rng, blob_xy_m=(x, 0.42), blob_k=25.0)
        clean = render(t, H, np.random.default_rng(0), noise_k=0.0)
        res = pipe.process(raw)
        assert res is not None
        raws.append(raw), cleans.append(clean), outs.append(res.corrected_k)
        assert np.array_equal(res.corrected_k[~res.mask], raw[~res.mask])
    raw_a, clean_a, out_a = np.stack(raws), np.stack(cleans), np.stack(outs)
    score = score_removal(out_a[8:], raw_a[8:], clean_a[8:], (raw_a - clean_a > 0.25)[8:])
    assert score.reduction > 0.8
    assert score.added_outside_k < 0.1
