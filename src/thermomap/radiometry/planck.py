"""The camera's signal model: temperature <-> signal, the two-source mixture, counts <-> kelvin.

A microbolometer camera's output signal for a black body at temperature ``T`` follows the
Planck-like form used by FLIR (Martiny et al., 1996; the seed's equations 7-8, with FLIR's offset):

.. math::  S(T) = \\frac{R}{\\exp(B / T) - F} - O, \\qquad R = R_1 / R_2,

where ``B = c_2 / λ_eff`` (``c_2 = 14388 µm·K``, so ``B ≈ 1430 K`` is an effective wavelength of
about 10 µm, the centre of a 7.5-14 µm band), ``F`` (≈ 1) corrects the shape for the band width and
``O`` is an offset in signal units. FLIR stores ``R1, R2, B, F, O`` in every radiometric file as
``PlanckR1``, ``PlanckR2``, ``PlanckB``, ``PlanckF``, ``PlanckO``; the inverse used by their tools is
``T = B / ln(R / (S + O) + F)``.

Signal is linear in radiance, so a surface of emissivity ``ε`` that reflects its surroundings gives
(seed, equation 6)

.. math::  S = ε\\,S(T_{obj}) + (1 - ε)\\,S(T_{refl}),

and a camera set to ``ε = 1`` reports the apparent temperature ``S^{-1}`` of that mixture. The
offset ``O`` cancels in any such mixture, because the weights sum to one.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Mapping
from dataclasses import dataclass
from os import PathLike
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
import yaml

from thermomap.errors import InputError
from thermomap.types import DEFAULT_KELVIN_PER_COUNT

FloatArray = npt.NDArray[np.float64]
_UINT16_MAX = np.iinfo(np.uint16).max


@dataclass(frozen=True)
class PlanckConstants:
    """Camera constants of the signal model ``S = R / (exp(B / T) - F) - O``.

    Attributes
    ----------
    R
        Gain, ``R1 / R2`` in FLIR's metadata, in signal units (> 0).
    B
        ``c2 / λ_eff`` in kelvin (> 0); 1428 K is an effective wavelength of 10.1 µm.
    F
        Band-shape correction, dimensionless (>= 0, FLIR cameras use 1 to 2).
    O
        Offset in signal units.

    Notes
    -----
    The defaults are typical of a 7.5-14 µm FLIR A-series microbolometer (A655sc, the seed's
    camera) with ``R2`` folded into ``R``. The signal scale is arbitrary: only ``B`` and ``F``
    change the shape of the curve, and every algorithm here works in ratios of signals.
    """

    R: float = 16671.0
    B: float = 1428.0
    F: float = 1.0
    O: float = -176.0  # noqa: E741 (FLIR's name for the offset)

    def __post_init__(self) -> None:
        for name in ("R", "B", "F", "O"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, numbers.Real) or not math.isfinite(value):
                raise ValueError(f"Planck constant {name} must be a finite number, got {value!r}")
            object.__setattr__(self, name, float(value))
        if self.R <= 0 or self.B <= 0:
            raise ValueError(f"Planck constants R and B must be positive, got R={self.R}, B={self.B}")
        if self.F < 0:
            raise ValueError(f"Planck constant F must be >= 0, got F={self.F}")


DEFAULT_CONSTANTS = PlanckConstants()


def signal_from_temperature(
    temperature_k: npt.ArrayLike, constants: PlanckConstants = DEFAULT_CONSTANTS
) -> FloatArray:
    """Return the camera signal of a black body.

    Parameters
    ----------
    temperature_k
        Temperatures in kelvin, any shape.
    constants
        Camera constants.

    Returns
    -------
    numpy.ndarray
        Signal, same shape as ``temperature_k``; NaN where the temperature is not positive or NaN.
    """
    T = np.asarray(temperature_k, dtype=np.float64)
    c = constants
    with np.errstate(divide="ignore", over="ignore", invalid="ignore"):
        S = c.R / (np.exp(c.B / T) - c.F) - c.O
    return np.asarray(np.where(T > 0, S, np.nan), dtype=np.float64)


def signal_derivative(
    temperature_k: npt.ArrayLike, constants: PlanckConstants = DEFAULT_CONSTANTS
) -> FloatArray:
    """Return ``dS/dT`` in signal units per kelvin (NaN where the temperature is not positive).

    Useful to turn a noise in kelvin into a noise in signal (NETD) and for Jacobians.
    """
    T = np.asarray(temperature_k, dtype=np.float64)
    c = constants
    with np.errstate(divide="ignore", over="ignore", invalid="ignore"):
        e = np.exp(c.B / T)
        dS = c.R * c.B * e / (T * T * (e - c.F) ** 2)
    return np.asarray(np.where(T > 0, dS, np.nan), dtype=np.float64)


def temperature_from_signal(
    signal: npt.ArrayLike, constants: PlanckConstants = DEFAULT_CONSTANTS
) -> FloatArray:
    """Invert :func:`signal_from_temperature` exactly: ``T = B / ln(R / (S + O) + F)``.

    Parameters
    ----------
    signal
        Signal values, any shape.
    constants
        Camera constants.

    Returns
    -------
    numpy.ndarray
        Temperature in kelvin, same shape; NaN for signals outside the invertible range
        (``S + O <= 0``, or ``R / (S + O) + F <= 1``, which can happen only when ``F > 1``).
    """
    S = np.asarray(signal, dtype=np.float64)
    c = constants
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        x = c.R / (S + c.O) + c.F
        T = c.B / np.log(x)
    valid = (S + c.O > 0) & (x > 1) & np.isfinite(T)
    return np.asarray(np.where(valid, T, np.nan), dtype=np.float64)


def apparent_temperature(
    object_temperature_k: npt.ArrayLike,
    reflected_temperature_k: npt.ArrayLike,
    emissivity: npt.ArrayLike,
    constants: PlanckConstants = DEFAULT_CONSTANTS,
) -> FloatArray:
    """Return what a camera set to ``ε = 1`` reports for a grey surface that reflects its surroundings.

    Parameters
    ----------
    object_temperature_k
        True surface temperature in kelvin.
    reflected_temperature_k
        Temperature of the black body seen in the specular direction, in kelvin.
    emissivity
        Directional emissivity in [0, 1].
    constants
        Camera constants.

    Returns
    -------
    numpy.ndarray
        ``S⁻¹(ε·S(T_obj) + (1 − ε)·S(T_refl))`` in kelvin, broadcast over the three inputs.

    Raises
    ------
    ValueError
        If an emissivity is outside [0, 1].
    """
    eps = np.asarray(emissivity, dtype=np.float64)
    if np.any((eps < 0) | (eps > 1)):
        raise ValueError(f"emissivity must lie in [0, 1], got values in [{np.nanmin(eps)}, {np.nanmax(eps)}]")
    S_obj = signal_from_temperature(object_temperature_k, constants)
    S_refl = signal_from_temperature(reflected_temperature_k, constants)
    S = eps * S_obj + (1.0 - eps) * S_refl
    return temperature_from_signal(S, constants)


def kelvin_from_counts(
    counts: npt.ArrayLike, kelvin_per_count: float = DEFAULT_KELVIN_PER_COUNT
) -> FloatArray:
    """Return kelvin from temperature-linear counts (``mono16``): ``counts × kelvin_per_count``."""
    _check_scale(kelvin_per_count)
    return np.asarray(counts, dtype=np.float64) * kelvin_per_count


def counts_from_kelvin(
    temperature_k: npt.ArrayLike, kelvin_per_count: float = DEFAULT_KELVIN_PER_COUNT
) -> npt.NDArray[np.uint16]:
    """Quantise kelvin to temperature-linear ``mono16`` counts.

    Values are rounded to the nearest count and clipped to [0, 65535]; NaN becomes 0 (no data),
    which at 0.01 K/count means everything hotter than 655.35 K saturates.
    """
    _check_scale(kelvin_per_count)
    T = np.asarray(temperature_k, dtype=np.float64)
    counts = np.clip(np.rint(np.nan_to_num(T / kelvin_per_count, nan=0.0)), 0, _UINT16_MAX)
    return counts.astype(np.uint16)


def _check_scale(kelvin_per_count: float) -> None:
    if not (math.isfinite(kelvin_per_count) and kelvin_per_count > 0):
        raise ValueError(f"kelvin_per_count must be a positive number, got {kelvin_per_count!r}")


def constants_to_dict(constants: PlanckConstants) -> dict[str, float]:
    """Return the constants as ``{R, B, F, O}``, the YAML layout :func:`load_constants` reads."""
    return {"R": constants.R, "B": constants.B, "F": constants.F, "O": constants.O}


def constants_from_dict(data: Mapping[str, Any]) -> PlanckConstants:
    """Build constants from ``{R, B, F, O}``, or FLIR's ``{R1, R2, B, F, O}`` (``R = R1 / R2``).

    ``F`` defaults to 1 and ``O`` to 0 when absent. Keys are case-insensitive and may carry FLIR's
    ``Planck`` prefix (``PlanckR1``). A top-level ``planck:`` mapping is also accepted.

    Raises
    ------
    ValueError
        If a key is unknown, a value is not a number, or ``R`` is given twice or not at all.
    """
    if set(data) == {"planck"} and isinstance(data["planck"], Mapping):
        data = data["planck"]
    values: dict[str, float] = {}
    for key, raw in data.items():
        name = str(key).lower().removeprefix("planck")
        if name not in {"r", "r1", "r2", "b", "f", "o"}:
            raise ValueError(f"unknown Planck constant {key!r} (expected R or R1/R2, B, F, O)")
        if isinstance(raw, bool) or not isinstance(raw, numbers.Real):
            raise ValueError(f"Planck constant {key!r} must be a number, got {raw!r}")
        values[name] = float(raw)
    if "r" in values and ("r1" in values or "r2" in values):
        raise ValueError("give either R or R1 and R2, not both")
    if "r" not in values:
        if "r1" not in values:
            raise ValueError("missing Planck constant R (or R1 and R2)")
        r2 = values.get("r2", 1.0)
        if r2 == 0:
            raise ValueError("Planck constant R2 must not be zero")
        values["r"] = values["r1"] / r2
    if "b" not in values:
        raise ValueError("missing Planck constant B")
    return PlanckConstants(R=values["r"], B=values["b"], F=values.get("f", 1.0), O=values.get("o", 0.0))


def read_yaml_mapping(path: Path, what: str, shape: str) -> Mapping[str, Any]:
    """The YAML mapping in ``path``; ``what`` and ``shape`` name it in the errors.

    Raises
    ------
    InputError
        If the file cannot be read, is not YAML, or does not hold a mapping (``"<what> must be <shape>"``).
    """
    try:
        data = yaml.safe_load(path.read_text(encoding="utf-8"))
    except OSError as err:
        raise InputError(f"cannot read {what}: {err.strerror or err}", path) from err
    except yaml.YAMLError as err:
        raise InputError(f"not valid YAML: {err}", path) from err
    if not isinstance(data, Mapping):
        raise InputError(f"{what} must be {shape}", path)
    return data


def load_constants(path: str | PathLike[str]) -> PlanckConstants:
    """Read camera constants from a small YAML file (see :func:`constants_from_dict` for the keys).

    Raises
    ------
    InputError
        If the file is missing, is not YAML, or does not hold valid constants.
    """
    p = Path(path)
    data = read_yaml_mapping(p, "camera constants", "a YAML mapping with keys R, B, F, O")
    try:
        return constants_from_dict(data)
    except ValueError as err:
        raise InputError(str(err), p) from err
