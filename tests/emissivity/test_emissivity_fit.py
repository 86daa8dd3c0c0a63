"""The constrained multi-view fit against the truth of synthetic plate stacks
(:mod:`thermomap.testing.emissivity_plate`)."""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt
import pytest
from scipy.ndimage import binary_erosion

from thermomap.emissivity import (
    DIELECTRIC,
    METAL,
    UNKNOWN,
    FitOptions,
    correct_emissivity,
    determination,
    estimate_ambient,
    fit_constrained,
    fit_per_pixel,
)
from thermomap.errors import CalibrationError
from thermomap.testing.emissivity_plate import make_stack

BORDER_PX = 2  # pixels this close to another material or the plate edge are not scored


def _interior(labels: npt.NDArray[np.int8], label: int) -> npt.NDArray[np.bool_]:
    return np.asarray(binary_erosion(labels == label, iterations=BORDER_PX))


def _within(result_k: np.ndarray, truth_k: np.ndarray, where: np.ndarray, tol_k: float) -> float:
    return float(np.mean(np.abs(result_k[where] - truth_k[where]) <= tol_k))


@pytest.fixture(scope="module")
def with_contact(plate_stack: object) -> object:
    s = plate_stack
    return correct_emissivity(
        s.apparent_k, s.theta_rad, mask=s.plate, options=FitOptions(contact_sigma_k=1.0)
    )  # type: ignore[attr-defined]


def test_constrained_fit_meets_the_targets_with_thermal_contact(
    plate_stack: object, with_contact: object
) -> None:
    """Classified from the data, then corrected: metal within 2 K, dielectric within 0.5 K."""
    s, r = plate_stack, with_contact
    metal, tape = _interior(s.labels, METAL), _interior(s.labels, DIELECTRIC)  # type: ignore[attr-defined]
    assert np.mean(r.labels[s.plate] == s.labels[s.plate]) >= 0.98  # type: ignore[attr-defined]
    assert _within(r.corrected_k, s.truth_k, metal, 2.0) >= 0.9  # type: ignore[attr-defined]
    assert _within(r.corrected_k, s.truth_k, tape, 0.5) >= 0.99  # type: ignore[attr-defined]
    # the uncorrected metal reads about 21 K too cold (the seed: 297 K on a 317 K plate)
    assert np.median(s.truth_k[metal] - r.apparent_k[metal]) > 15.0  # type: ignore[attr-defined]
    assert r.ambient_k == pytest.approx(295.0, abs=3 * r.sigma_ambient_k + 1e-3)
    assert r.material(METAL).normal_emissivity == pytest.approx(0.040, rel=0.15)
    assert r.material(DIELECTRIC).normal_emissivity == pytest.approx(0.958, abs=0.01)
    assert r.noise_k == pytest.approx(0.03, rel=0.05)
    assert r.converged


def test_radiometry_alone_leaves_bare_metal_uncertain_and_says_so(plate_stack: object) -> None:
    """Without a scene constraint, ε_n of bare metal trades against T_amb: the σ must show it."""
    s = plate_stack
    r = fit_constrained(s.apparent_k, s.theta_rad, s.labels, mask=s.plate)  # type: ignore[attr-defined]
    metal, tape = _interior(s.labels, METAL), _interior(s.labels, DIELECTRIC)  # type: ignore[attr-defined]
    assert _within(r.corrected_k, s.truth_k, tape, 0.5) >= 0.99  # type: ignore[attr-defined]
    err = np.median(r.corrected_k[metal] - s.truth_k[metal])  # type: ignore[attr-defined]
    sigma = np.median(r.sigma_k[metal])
    assert abs(err) <= 3 * sigma
    assert sigma > 1.0 and sigma > 10 * np.median(r.sigma_noise_k[metal])  # shared, not pixel noise
    # far better than the camera's reading all the same
    assert abs(err) < 0.5 * np.median(s.truth_k[metal] - r.apparent_k[metal])  # type: ignore[attr-defined]
    verdict = determination(r)
    assert not verdict["metal"]["determined"] and verdict["metal"]["median_sigma_k"] > 1.0
    fixes = " ".join(verdict["metal"]["would_determine_it"])
    assert "thermal contact" in fixes and "ambient" in fixes and "oblique" in fixes
    assert verdict["dielectric"]["determined"]


def test_a_known_reflected_temperature_pins_the_metal(plate_stack: object) -> None:
    s = plate_stack
    opts = FitOptions(ambient_k=295.0, ambient_sigma_k=0.002)
    r = fit_constrained(s.apparent_k, s.theta_rad, s.labels, mask=s.plate, options=opts)  # type: ignore[attr-defined]
    metal = _interior(s.labels, METAL)  # type: ignore[attr-defined]
    assert _within(r.corrected_k, s.truth_k, metal, 2.0) >= 0.9  # type: ignore[attr-defined]
    assert np.median(r.sigma_k[metal]) < 1.0
    assert all(v["determined"] for v in determination(r, opts).values())


def test_a_contradicted_constraint_is_reported() -> None:
    """A known ambient 3 K off what the views show: the fit cannot honour it, and says so."""
    s = make_stack(np.random.default_rng(8), width=64, height=48, n_views=30)
    opts = FitOptions(ambient_k=298.0, ambient_sigma_k=0.01)
    r = fit_constrained(s.apparent_k, s.theta_rad, s.labels, mask=s.plate, options=opts)
    verdict = determination(r, opts)
    assert not verdict["metal"]["determined"]
    assert not verdict["dielectric"]["determined"], verdict


def test_uncertainties_are_honest() -> None:
    """Per-pixel errors scale with σ_noise; region-wide errors with the shared part, over 6 noise draws."""
    z_pixel, z_shared = [], []
    for seed in range(6):
        s = make_stack(np.random.default_rng(seed), width=64, height=48)
        opts = FitOptions(ambient_k=295.0, ambient_sigma_k=0.002)
        r = fit_constrained(s.apparent_k, s.theta_rad, s.labels, mask=s.plate, options=opts)
        metal = _interior(s.labels, METAL)
        e = r.corrected_k[metal] - s.truth_k[metal]
        z_pixel.append((e - np.median(e)) / r.sigma_noise_k[metal])
        shared = np.sqrt(np.median(r.sigma_k[metal] ** 2 - r.sigma_noise_k[metal] ** 2))
        z_shared.append(np.median(e) / shared)
    assert np.std(np.concatenate(z_pixel)) == pytest.approx(1.0, abs=0.1)
    assert np.all(np.abs(z_shared) < 3.0)
    assert 0.3 < math.sqrt(np.mean(np.square(z_shared))) < 1.7


def test_per_pixel_baseline_fails_on_bare_metal() -> None:
    """The seed's per-pixel {n, k, T_obj, T_amb} fit, measured on the same data as the constrained fit."""
    s = make_stack(np.random.default_rng(5), width=64, height=48)
    base = fit_per_pixel(s.apparent_k, s.theta_rad, s.labels, mask=s.plate, max_iter=30)
    ours = fit_constrained(
        s.apparent_k, s.theta_rad, s.labels, mask=s.plate, options=FitOptions(contact_sigma_k=1.0)
    )
    metal = _interior(s.labels, METAL)
    tape = s.labels == DIELECTRIC
    assert _within(base.temperature_k, s.truth_k, tape, 0.5) >= 0.8  # dielectric: fine
    base_metal = _within(base.temperature_k, s.truth_k, metal, 2.0)
    assert base_metal < 0.5 < _within(ours.corrected_k, s.truth_k, metal, 2.0)
    assert np.all(np.isnan(base.temperature_k[s.labels == UNKNOWN]))
    # its own covariance admits the metal is undetermined
    assert np.median(base.sigma_k[metal]) > 5.0


def test_missing_views_and_unknown_pixels(rng: np.random.Generator) -> None:
    s = make_stack(rng, width=64, height=48, n_views=40)
    T = s.apparent_k.copy()
    drop = rng.random(T.shape) < 0.2  # a fifth of the views lost at random
    T[drop] = np.nan
    labels = s.labels.copy()
    labels[10:14, 20:30] = UNKNOWN
    r = fit_constrained(T, s.theta_rad, labels, mask=s.plate, options=FitOptions(contact_sigma_k=1.0))
    assert np.all(np.isnan(r.corrected_k[labels == UNKNOWN]))
    assert np.all(r.n_views[s.plate] == np.isfinite(T[:, s.plate]).sum(axis=0))
    metal = _interior(labels, METAL)
    assert _within(r.corrected_k, s.truth_k, metal, 2.0) >= 0.9


def test_ambient_estimate_and_bad_inputs(plate_stack: object) -> None:
    s = plate_stack
    T_amb = estimate_ambient(s.apparent_k, s.theta_rad, s.labels, s.plate)  # type: ignore[attr-defined]
    assert T_amb == pytest.approx(295.0, abs=0.5)  # a starting point, not the answer
    with pytest.raises(ValueError, match="labels must have the pixel shape"):
        fit_constrained(s.apparent_k, s.theta_rad, s.labels[:-1])  # type: ignore[attr-defined]
    with pytest.raises(CalibrationError, match="no metal or dielectric"):
        fit_constrained(s.apparent_k, s.theta_rad, np.zeros_like(s.labels))  # type: ignore[attr-defined]
    with pytest.raises(ValueError, match="netd_k"):
        FitOptions(netd_k=0.0)
    with pytest.raises(ValueError, match="contact_sigma_k"):
        FitOptions(contact_sigma_k=-1.0)
