from __future__ import annotations

import numpy as np
import pytest
from scipy.ndimage import binary_erosion

from thermomap.emissivity import (
    DIELECTRIC,
    METAL,
    UNKNOWN,
    classify_materials,
    classify_paper,
    majority_filter,
)
from thermomap.radiometry import apparent_temperature, directional_emissivity
from thermomap.testing.emissivity_plate import make_stack


def _accuracy(labels: np.ndarray, truth: np.ndarray, where: np.ndarray) -> float:
    return float(np.mean(labels[where] == truth[where]))


def test_signs_hot_dielectric_falls_and_hot_metal_rises() -> None:
    """The physics the rules rely on (seed, Fig. 4), checked on the radiometry model."""
    theta = np.radians([0.0, 30.0, 50.0, 70.0])
    metal = apparent_temperature(317.0, 295.0, directional_emissivity(theta, 30.0, 45.0))
    tape = apparent_temperature(316.0, 295.0, directional_emissivity(theta, 1.5, 0.1))
    assert np.all(np.diff(metal) > 0) and np.all(np.diff(tape) < 0)
    assert metal[-1] - metal[0] > 0.3 and tape[0] - tape[-1] > 1.0


def test_robust_classification_is_right_on_98_percent_of_the_plate(plate_stack: object) -> None:
    s = plate_stack
    c = classify_materials(s.apparent_k, s.theta_rad, netd_k=0.03, mask=s.plate)  # type: ignore[attr-defined]
    plate = s.plate  # type: ignore[attr-defined]
    assert _accuracy(c.labels, s.labels, plate) >= 0.98  # type: ignore[attr-defined]
    assert np.all(c.labels[~plate] == UNKNOWN) and np.all(np.isnan(c.score[~plate]))
    # metal scores positive, dielectric negative, both far above the noise
    assert np.median(c.score[s.labels == METAL]) > 20 and np.median(c.score[s.labels == DIELECTRIC]) < -20  # type: ignore[attr-defined]
    np.testing.assert_allclose(np.median(c.noise_k[plate]), 0.03, rtol=0.1)
    assert classify_paper(s.apparent_k, s.theta_rad)[plate].size == plate.sum()  # type: ignore[attr-defined]


def test_robust_rule_beats_the_papers_rule_on_noisy_data(rng: np.random.Generator) -> None:
    """At 0.25 K noise the sum of differences (last − first view) flips; the template fit does not."""
    s = make_stack(rng, width=96, height=72, n_views=40, netd_k=0.25)
    inner = binary_erosion(s.plate, iterations=2)
    paper = classify_paper(s.apparent_k, s.theta_rad)
    robust = classify_materials(s.apparent_k, s.theta_rad, netd_k=0.25, mask=s.plate)
    acc_paper = _accuracy(paper, s.labels, inner)
    acc_robust = _accuracy(robust.labels, s.labels, inner)
    assert acc_robust >= 0.98 and acc_robust > acc_paper + 0.05


def test_paper_rule_is_the_sum_of_consecutive_differences_over_increasing_angle() -> None:
    theta = np.radians([[10.0, 10.0], [50.0, 50.0], [30.0, 30.0], [np.nan, 20.0]])
    T = np.array([[300.0, 300.0], [299.0, 301.0], [301.0, 299.5], [310.0, 300.2]])
    # pixel 0 sorted by angle: 300, 301, 299 -> sum -1 (dielectric); pixel 1: 300, 300.2, 299.5, 301 -> +1
    np.testing.assert_array_equal(classify_paper(T, theta), [DIELECTRIC, METAL])
    np.testing.assert_array_equal(classify_paper(T[:1], theta[:1]), [UNKNOWN, UNKNOWN])  # one view


def test_constant_angle_gives_unknown(rng: np.random.Generator) -> None:
    theta = np.full((30, 50), np.radians(40.0))
    T = 300.0 + rng.normal(0, 0.03, theta.shape)
    c = classify_materials(T, theta, netd_k=0.03)
    assert np.all(c.labels == UNKNOWN)


def test_weak_evidence_is_unknown_and_colder_surfaces_flip(rng: np.random.Generator) -> None:
    theta = np.radians(np.linspace(0.0, 70.0, 40))[:, None].repeat(200, axis=1)
    eps = directional_emissivity(theta, 30.0, 45.0)
    hot = apparent_temperature(317.0, 295.0, eps) + rng.normal(0, 0.03, theta.shape)
    cold = apparent_temperature(280.0, 295.0, eps) + rng.normal(0, 0.03, theta.shape)
    assert np.all(classify_materials(hot, theta, netd_k=0.03).labels == METAL)
    assert np.all(classify_materials(cold, theta, netd_k=0.03, hotter_than_ambient=False).labels == METAL)
    assert np.all(classify_materials(cold, theta, netd_k=0.03).labels == DIELECTRIC)  # wrong assumption
    # a nearly isothermal scene (0.5 K contrast) seen with 0.3 K noise: not enough evidence
    faint = apparent_temperature(295.5, 295.0, eps) + rng.normal(0, 0.3, theta.shape)
    assert np.mean(classify_materials(faint, theta, netd_k=0.3).labels == UNKNOWN) > 0.9


def test_majority_filter_fixes_isolated_pixels_and_respects_the_mask() -> None:
    labels = np.full((9, 9), METAL, dtype=np.int8)
    labels[:, 6:] = DIELECTRIC
    labels[2, 2] = DIELECTRIC
    labels[4, 3] = UNKNOWN
    mask = np.ones((9, 9), dtype=bool)
    mask[8, 8] = False
    labels[8, 8] = METAL
    out = majority_filter(labels, 3, mask)
    assert out[2, 2] == METAL and out[4, 3] == METAL
    assert np.all(out[:, 7:8] == DIELECTRIC) and out[8, 8] == METAL  # outside the mask: untouched
    np.testing.assert_array_equal(out[:, :2], METAL)
    with pytest.raises(ValueError, match="odd"):
        majority_filter(labels, 2)


def test_bad_stacks_are_rejected() -> None:
    with pytest.raises(ValueError, match="theta_rad must have the shape"):
        classify_materials(np.zeros((3, 4)), np.zeros((3, 5)))
    with pytest.raises(ValueError, match=r"\(F, P\) or \(F, H, W\)"):
        classify_materials(np.zeros(3), np.zeros(3))
    with pytest.raises(ValueError, match="netd_k"):
        classify_materials(np.zeros((3, 4)), np.zeros((3, 4)), netd_k=-1.0)
    with pytest.raises(ValueError, match="mask"):
        classify_materials(np.zeros((3, 2, 2)), np.zeros((3, 2, 2)), mask=np.ones((3, 3), dtype=bool))
