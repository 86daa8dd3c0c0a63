from __future__ import annotations

import cmath
import math

import numpy as np
import pytest

from thermomap.radiometry import (
    directional_emissivity,
    emissivity_from_cos,
    fresnel_reflectance,
    normal_emissivity,
)


def _reference_reflectance(theta: float, n: float, k: float) -> tuple[float, float]:
    """Scalar Fresnel equations through a complex refraction angle (Snell: sin θt = sin θi / N)."""
    N = complex(n, k)
    theta_t = cmath.asin(math.sin(theta) / N)
    ci, ct = math.cos(theta), cmath.cos(theta_t)
    r_s = (ci - N * ct) / (ci + N * ct)
    r_p = (N * ci - ct) / (N * ci + ct)
    return abs(r_s) ** 2, abs(r_p) ** 2


RNG_SEED = 4242  # seeds the rng fixture of tests/conftest.py


def test_normal_incidence_formula() -> None:
    n = np.array([1.3, 1.55, 4.0, 25.0, 30.0])
    k = np.array([0.0, 0.05, 4.5, 90.0, 45.0])
    expected = 4 * n / ((n + 1) ** 2 + k**2)
    np.testing.assert_allclose(directional_emissivity(0.0, n, k), expected, rtol=1e-13)
    np.testing.assert_allclose(normal_emissivity(n, k), expected, rtol=1e-13)
    R_s, R_p = fresnel_reflectance(0.0, n, k)
    np.testing.assert_allclose(R_s, R_p, rtol=1e-13)  # no plane of incidence along the normal


def test_matches_snell_complex_angle_reference(rng: np.random.Generator) -> None:
    theta = rng.uniform(0.0, np.pi / 2, 300)
    n = np.exp(rng.uniform(np.log(1.1), np.log(40.0), 300))
    k = np.where(rng.random(300) < 0.2, 0.0, np.exp(rng.uniform(np.log(1e-3), np.log(100.0), 300)))
    R_s, R_p = fresnel_reflectance(theta, n, k)
    ref = np.array([_reference_reflectance(t, a, b) for t, a, b in zip(theta, n, k, strict=True)])
    np.testing.assert_allclose(R_s, ref[:, 0], rtol=0, atol=1e-12)
    np.testing.assert_allclose(R_p, ref[:, 1], rtol=0, atol=1e-12)


def test_brewster_angle_of_a_dielectric() -> None:
    n = 1.5
    _, R_p = fresnel_reflectance(math.atan(n), n, 0.0)
    assert R_p == pytest.approx(0.0, abs=1e-15)


def test_grazing_incidence_emits_nothing() -> None:
    for n, k in [(1.5, 0.0), (1.55, 0.05), (4.0, 4.5), (25.0, 90.0)]:
        assert directional_emissivity(np.pi / 2, n, k) == pytest.approx(0.0, abs=1e-12)


def test_dielectric_emissivity_falls_with_angle() -> None:
    theta = np.linspace(0, np.pi / 2, 400)
    eps = directional_emissivity(theta, 1.5, 0.0)
    assert eps[0] == pytest.approx(0.96, abs=1e-12)
    assert np.all(np.diff(eps) < 0)
    assert eps[np.searchsorted(theta, np.radians(60))] > 0.85  # nearly flat up to ~60°


def test_metal_emissivity_peaks_near_grazing_then_falls() -> None:
    # Aluminium at ~10 µm (seed Fig. 4, blue): low along the normal, a peak close to 90°, then 0.
    theta = np.radians(np.linspace(0, 90, 90001))
    eps = directional_emissivity(theta, 25.0, 90.0)
    peak = int(np.argmax(eps))
    assert 85.0 < np.degrees(theta[peak]) < 89.9
    assert eps[peak] > 3 * eps[0]
    assert np.all(np.diff(eps[:peak]) > -1e-15)
    assert np.all(np.diff(eps[peak:]) < 0)
    coarse = directional_emissivity(np.radians(np.arange(1.0, 86.0)), 25.0, 90.0)
    assert np.all(np.diff(coarse) > 0)
    assert eps[0] < 0.02


def test_broadcasting_and_validation() -> None:
    theta = np.radians(np.array([0.0, 30.0, 60.0]))[:, None]
    eps = directional_emissivity(theta, np.array([1.5, 25.0]), np.array([0.0, 90.0]))
    assert eps.shape == (3, 2)
    assert eps[1, 1] == pytest.approx(directional_emissivity(np.radians(30.0), 25.0, 90.0))
    with pytest.raises(ValueError, match=r"\[0, π/2\]"):
        directional_emissivity(2.0, 1.5, 0.0)
    with pytest.raises(ValueError, match="n must be positive"):
        directional_emissivity(0.1, 0.0, 0.0)
    with pytest.raises(ValueError, match="k must be"):
        directional_emissivity(0.1, 1.5, -0.1)
    with pytest.raises(ValueError, match="broadcast"):
        directional_emissivity(np.zeros(3), np.ones(2), 0.0)


def test_emissivity_from_cosine_matches_angle_form(rng: np.random.Generator) -> None:
    c = np.concatenate([[0.0, 1.0], rng.uniform(0, 1, 200)])
    n = rng.uniform(1.2, 40.0, c.size)
    k = rng.uniform(0.0, 90.0, c.size)
    np.testing.assert_allclose(
        emissivity_from_cos(c, n, k), directional_emissivity(np.arccos(c), n, k), atol=1e-13
    )
    with pytest.raises(ValueError, match="cos_theta"):
        emissivity_from_cos(1.5, 1.5, 0.0)
