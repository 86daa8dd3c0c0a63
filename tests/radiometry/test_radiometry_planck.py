from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml

from thermomap.errors import InputError
from thermomap.radiometry import (
    DEFAULT_CONSTANTS,
    PlanckConstants,
    apparent_temperature,
    constants_from_dict,
    constants_to_dict,
    counts_from_kelvin,
    kelvin_from_counts,
    load_constants,
    signal_derivative,
    signal_from_temperature,
    temperature_from_signal,
)

# CODATA exact values
_H = 6.62607015e-34
_C = 299792458.0
_KB = 1.380649e-23


RNG_SEED = 20261  # seeds the rng fixture of tests/conftest.py


@pytest.mark.parametrize(
    "constants",
    [
        DEFAULT_CONSTANTS,
        PlanckConstants(R=21106.77, B=1501.0, F=1.35, O=-7340.0),
        PlanckConstants(F=0.6, O=25.0),
    ],
)
def test_temperature_inverts_signal_exactly(constants: PlanckConstants, rng: np.random.Generator) -> None:
    T = rng.uniform(150.0, 900.0, size=(50, 3))
    S = signal_from_temperature(T, constants)
    assert S.shape == T.shape
    np.testing.assert_allclose(temperature_from_signal(S, constants), T, rtol=1e-12)
    assert np.all(np.diff(signal_from_temperature(np.linspace(150, 900, 200), constants)) > 0)


def test_signal_matches_planck_radiance_at_effective_wavelength() -> None:
    # With F = 1 and O = 0 the model is the Planck law at λ = c2 / B, up to a scale.
    c = PlanckConstants(R=1000.0, B=1428.0, F=1.0, O=0.0)
    wavelength_m = (_H * _C / _KB) / c.B
    T = np.array([250.0, 295.0, 317.0, 350.0, 600.0])
    radiance = 1.0 / (np.exp(_H * _C / (wavelength_m * _KB * T)) - 1.0) / wavelength_m**5
    S = signal_from_temperature(T, c)
    np.testing.assert_allclose(S / S[1], radiance / radiance[1], rtol=1e-12)
    assert 9.5e-6 < wavelength_m < 10.5e-6  # B of a 7.5-14 µm camera is a ~10 µm effective wavelength


def test_wien_form_when_f_is_zero() -> None:
    c = PlanckConstants(R=5000.0, B=1400.0, F=0.0, O=0.0)
    T = np.array([200.0, 300.0, 400.0])
    np.testing.assert_allclose(signal_from_temperature(T, c), 5000.0 * np.exp(-1400.0 / T), rtol=1e-14)


def test_signal_derivative_matches_finite_differences() -> None:
    T = np.array([260.0, 300.0, 340.0])
    h = 1e-4
    numeric = (signal_from_temperature(T + h) - signal_from_temperature(T - h)) / (2 * h)
    np.testing.assert_allclose(signal_derivative(T), numeric, rtol=1e-8)


def test_outside_invertible_range_gives_nan() -> None:
    c = DEFAULT_CONSTANTS
    assert np.isnan(temperature_from_signal(-c.O, c))  # S + O = 0: T would be 0 K
    assert np.isnan(temperature_from_signal(-c.O - 5.0, c))
    assert np.isnan(signal_from_temperature(0.0, c)) and np.isnan(signal_from_temperature(-3.0, c))
    assert np.isnan(signal_from_temperature(np.nan, c)) and np.isnan(temperature_from_signal(np.nan, c))
    # F > 1: the curve has a pole at T = B / ln F; signals beyond it are not reachable
    hot = PlanckConstants(R=100.0, B=1000.0, F=2.0, O=0.0)
    assert np.isnan(temperature_from_signal(-150.0, hot))  # R / S + F = 1.33 > 1 but S + O < 0
    assert np.isfinite(temperature_from_signal(50.0, hot))


def test_constants_are_validated() -> None:
    with pytest.raises(ValueError, match="positive"):
        PlanckConstants(R=-1.0)
    with pytest.raises(ValueError, match="finite"):
        PlanckConstants(B=float("nan"))
    with pytest.raises(ValueError, match="F must be"):
        PlanckConstants(F=-0.5)
    assert PlanckConstants(R=np.int64(16000)).R == 16000.0


def test_apparent_temperature_limits_and_mixture() -> None:
    c = DEFAULT_CONSTANTS
    assert apparent_temperature(317.0, 295.0, 1.0, c) == pytest.approx(317.0, abs=1e-10)
    assert apparent_temperature(317.0, 295.0, 0.0, c) == pytest.approx(295.0, abs=1e-10)
    assert apparent_temperature(305.0, 305.0, 0.3, c) == pytest.approx(305.0, abs=1e-10)
    eps = np.linspace(0, 1, 11)
    T_app = apparent_temperature(317.0, 295.0, eps, c)
    assert np.all(np.diff(T_app) > 0)
    # Radiance is convex in T, so the mixture lies above the linear interpolation in kelvin.
    assert np.all(T_app[1:-1] > 295.0 + eps[1:-1] * 22.0)
    # The offset O cancels in any mixture whose weights sum to one.
    shifted = PlanckConstants(R=c.R, B=c.B, F=c.F, O=c.O + 321.0)
    np.testing.assert_allclose(apparent_temperature(317.0, 295.0, eps, shifted), T_app, rtol=1e-12)


def test_apparent_temperature_broadcasts_and_rejects_bad_emissivity() -> None:
    T_obj = np.array([[300.0], [320.0], [340.0]])
    out = apparent_temperature(T_obj, np.array([280.0, 290.0, 300.0, 310.0]), 0.5)
    assert out.shape == (3, 4)
    assert out[2, 0] == pytest.approx(apparent_temperature(340.0, 280.0, 0.5))
    with pytest.raises(ValueError, match=r"\[0, 1\]"):
        apparent_temperature(300.0, 290.0, 1.2)


def test_counts_round_trip_and_edge_cases(rng: np.random.Generator) -> None:
    T = rng.uniform(200.0, 600.0, size=1000)
    counts = counts_from_kelvin(T)
    assert counts.dtype == np.uint16
    assert np.max(np.abs(kelvin_from_counts(counts) - T)) <= 0.005 + 1e-9
    np.testing.assert_array_equal(
        counts_from_kelvin([293.154, 293.156, 700.0, -4.0, np.nan]), [29315, 29316, 65535, 0, 0]
    )
    np.testing.assert_array_equal(counts_from_kelvin([30.0], kelvin_per_count=0.1), [300])
    assert kelvin_from_counts(np.array([29315], dtype=np.uint16))[0] == pytest.approx(293.15)
    with pytest.raises(ValueError, match="kelvin_per_count"):
        counts_from_kelvin(300.0, kelvin_per_count=0.0)


def test_constants_yaml_round_trip(tmp_path: Path) -> None:
    c = PlanckConstants(R=15432.1, B=1411.5, F=1.2, O=-42.0)
    path = tmp_path / "camera.yml"
    path.write_text(yaml.safe_dump(constants_to_dict(c)), encoding="utf-8")
    assert load_constants(path) == c


def test_constants_flir_keys() -> None:
    c = constants_from_dict(
        {"PlanckR1": 17096.453, "PlanckR2": 0.0125, "PlanckB": 1428, "PlanckF": 1, "PlanckO": -7340}
    )
    assert np.isclose(c.R, 17096.453 / 0.0125, rtol=1e-15)
    assert (c.B, c.F, c.O) == (1428.0, 1.0, -7340.0)
    assert constants_from_dict({"planck": {"R": 2.0, "B": 3.0}}) == PlanckConstants(
        R=2.0, B=3.0, F=1.0, O=0.0
    )
    with pytest.raises(ValueError, match="not both"):
        constants_from_dict({"R": 1.0, "R1": 1.0, "B": 1.0})
    with pytest.raises(ValueError, match="unknown"):
        constants_from_dict({"R": 1.0, "B": 1.0, "gain": 3.0})


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("R: 1000\n", "missing Planck constant B"),
        ("R: [1, 2]\nB: 3\n", "must be a number"),
        ("- 1\n", "mapping"),
        ("R: 1\nB: [\n", "not valid YAML"),
    ],
)
def test_load_constants_errors_name_the_file(tmp_path: Path, text: str, message: str) -> None:
    path = tmp_path / "bad.yml"
    path.write_text(text, encoding="utf-8")
    with pytest.raises(InputError, match=message) as info:
        load_constants(path)
    assert info.value.path == str(path)
    with pytest.raises(InputError, match="cannot read"):
        load_constants(tmp_path / "missing.yml")
