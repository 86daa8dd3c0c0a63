"""FLIR's radiometric conversion in full: camera constants, atmosphere, external window, object.

A FLIR camera stores, with every radiometric image, the raw detector signal of each pixel and what is
needed to turn it into an object temperature: the camera's Planck constants ``R1, R2, B, F, O``, the
five constants of its atmospheric model ``α1, α2, β1, β2, X`` and the object parameters set on the
camera (emissivity, object distance, reflected apparent temperature, atmospheric temperature,
relative humidity, and an external optics window's temperature and transmission).

**Signal.** A black body at ``T`` gives the signal ``S(T) = R1 / (R2 (exp(B / T) − F)) − O``
(:func:`thermomap.radiometry.planck.signal_from_temperature` with ``R = R1 / R2``).

**Atmosphere.** Water vapour in mmHg from the relative humidity ``h`` (0-1) and the air temperature
``t`` in °C, ``H = h · exp(1.5587 + 0.06939 t − 0.00027816 t² + 0.00000068455 t³)``; a path of length
``L`` transmits

.. math::  τ(L) = X e^{-\\sqrt{L} (α_1 + β_1 \\sqrt{H})} + (1 - X) e^{-\\sqrt{L} (α_2 + β_2 \\sqrt{H})}.

The window sits half-way along the object distance ``d``: the object-to-window and window-to-camera
paths each transmit ``τ₁ = τ₂ = τ(d / 2)``.

**Measurement.** What reaches the detector is the object's emission and the reflection of its
surroundings, attenuated by the first air path, the window (transmission ``τ_w``, emitting at
``T_w``, not reflecting) and the second air path, plus the air's own emission on both paths:

.. math::

   S_m = τ_2 τ_w τ_1 [ε S(T_{obj}) + (1 - ε) S(T_{refl})] + τ_2 τ_w (1 - τ_1) S(T_{atm})
         + τ_2 (1 - τ_w) S(T_w) + (1 - τ_2) S(T_{atm}),

which :func:`object_signal` solves for ``S(T_obj)`` and :func:`temperature_from_raw` inverts with
``T = B / ln(R1 / (R2 (S + O)) + F)``. These are the formulas of FLIR's documentation as written out
by Minkina & Dudzik (*Infrared Thermography: Errors and Uncertainties*, 2009) and used by ExifTool's
documentation, Thermimage, flirpy and flyr. With ``ε = 1``, ``d = 0`` and ``τ_w = 1`` it is the
plain Planck inversion.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Mapping
from dataclasses import asdict, dataclass, fields, replace
from os import PathLike
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from thermomap.errors import InputError
from thermomap.limits import MIN_FLIR_SIGNAL_GAIN
from thermomap.radiometry.planck import (
    PlanckConstants,
    read_yaml_mapping,
    signal_from_temperature,
    temperature_from_signal,
)

__all__ = [
    "Atmosphere",
    "CameraConstants",
    "FlirModel",
    "FlirSettings",
    "ObjectParameters",
    "atmospheric_transmission",
    "flir_model_from_dict",
    "flir_model_to_dict",
    "load_flir_model",
    "load_flir_settings",
    "object_signal",
    "raw_from_temperature",
    "temperature_from_raw",
    "water_vapour_mmhg",
]

FloatArray = npt.NDArray[np.float64]
FlirSettings = Mapping[str, Mapping[str, float]]
"""Values that replace some stored in a FLIR file: ``{"object": {"emissivity": 0.95}, ...}``."""
_ZERO_C_K = 273.15


def _finite(owner: str, name: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, numbers.Real) or not math.isfinite(float(value)):
        raise ValueError(f"{owner} {name} must be a finite number, got {value!r}")
    return float(value)


@dataclass(frozen=True)
class CameraConstants:
    """A FLIR camera's Planck constants, as stored in its files (``PlanckR1`` ... ``PlanckO``).

    ``S(T) = R1 / (R2 (exp(B / T) − F)) − O``; ``R1 / R2`` and ``B`` must be positive, ``F >= 0``.
    """

    R1: float
    R2: float = 1.0
    B: float = 1428.0
    F: float = 1.0
    O: float = 0.0  # noqa: E741 (FLIR's name for the offset)

    def __post_init__(self) -> None:
        for f in fields(self):
            object.__setattr__(self, f.name, _finite("Planck constant", f.name, getattr(self, f.name)))
        if not (self.R1 > 0 and self.R2 > 0 and self.B > 0 and self.F >= 0):
            raise ValueError(
                "Planck constants R1, R2 and B must be positive and F >= 0 for the Planck inversion "
                f"to be defined, got R1={self.R1:g}, R2={self.R2:g}, B={self.B:g}, F={self.F:g}"
            )

    @property
    def planck(self) -> PlanckConstants:
        """The same curve as :class:`~thermomap.radiometry.planck.PlanckConstants` (``R = R1 / R2``)."""
        return PlanckConstants(R=self.R1 / self.R2, B=self.B, F=self.F, O=self.O)


@dataclass(frozen=True)
class Atmosphere:
    """The five constants of FLIR's atmospheric transmission model (``AtmosphericTransAlpha1`` ... ``X``).

    The defaults are the values FLIR cameras store (the same in both sample files and in most cameras).
    """

    alpha1: float = 0.006569
    alpha2: float = 0.012620
    beta1: float = -0.002276
    beta2: float = -0.006670
    x: float = 1.9

    def __post_init__(self) -> None:
        for f in fields(self):
            object.__setattr__(self, f.name, _finite("atmospheric constant", f.name, getattr(self, f.name)))


@dataclass(frozen=True)
class ObjectParameters:
    """The object parameters set on the camera (or afterwards in FLIR's software).

    Attributes
    ----------
    emissivity
        Of the object, in (0, 1].
    distance_m
        Object distance in metres (>= 0); 0 means no air in between.
    reflected_k
        Reflected apparent temperature, kelvin.
    atmosphere_k
        Air temperature, kelvin.
    relative_humidity
        0 to 1.
    window_k
        External optics window temperature, kelvin.
    window_transmission
        External optics window transmission in (0, 1]; 1 means no window.
    """

    emissivity: float = 1.0
    distance_m: float = 0.0
    reflected_k: float = 293.15
    atmosphere_k: float = 293.15
    relative_humidity: float = 0.5
    window_k: float = 293.15
    window_transmission: float = 1.0

    def __post_init__(self) -> None:
        for f in fields(self):
            object.__setattr__(self, f.name, _finite("object parameter", f.name, getattr(self, f.name)))
        checks = (
            (0 < self.emissivity <= 1, "emissivity must lie in (0, 1]"),
            (self.distance_m >= 0, "distance_m must be >= 0"),
            (0 <= self.relative_humidity <= 1, "relative_humidity must lie in [0, 1]"),
            (0 < self.window_transmission <= 1, "window_transmission must lie in (0, 1]"),
            (
                min(self.reflected_k, self.atmosphere_k, self.window_k) > 0,
                "reflected_k, atmosphere_k and window_k must be positive (kelvin)",
            ),
        )
        for ok, message in checks:
            if not ok:
                raise ValueError(f"{message}, got {self!r}")


@dataclass(frozen=True)
class FlirModel:
    """Everything FLIR's conversion needs: the camera, the atmosphere's constants and the object parameters."""

    camera: CameraConstants
    atmosphere: Atmosphere = Atmosphere()
    object: ObjectParameters = ObjectParameters()

    def with_object(self, **changes: float) -> FlirModel:
        """A copy with some object parameters changed (``emissivity=1.0``, ``distance_m=10``, ...)."""
        return replace(self, object=replace(self.object, **changes))


def water_vapour_mmhg(relative_humidity: float, air_k: float) -> float:
    """Partial pressure of water vapour in mmHg at relative humidity 0-1 and air temperature ``air_k``."""
    t = air_k - _ZERO_C_K
    return relative_humidity * math.exp(1.5587 + 0.06939 * t - 0.00027816 * t**2 + 0.00000068455 * t**3)


def atmospheric_transmission(
    length_m: float, relative_humidity: float, air_k: float, atmosphere: Atmosphere = Atmosphere()
) -> float:
    """Transmission ``τ(L)`` of an air path of ``length_m`` metres (see the module docstring)."""
    root_h = math.sqrt(water_vapour_mmhg(relative_humidity, air_k))
    root_l = math.sqrt(max(length_m, 0.0))
    a = atmosphere
    return a.x * math.exp(-root_l * (a.alpha1 + a.beta1 * root_h)) + (1.0 - a.x) * math.exp(
        -root_l * (a.alpha2 + a.beta2 * root_h)
    )


def _terms(model: FlirModel) -> tuple[float, float]:
    """``(gain, offset)`` with ``S_m = gain · S(T_obj) + offset``; ValueError when the gain is not positive."""
    o, planck = model.object, model.camera.planck
    tau = atmospheric_transmission(o.distance_m / 2.0, o.relative_humidity, o.atmosphere_k, model.atmosphere)
    tw = o.window_transmission
    s_refl, s_atm, s_win = (
        float(signal_from_temperature(t, planck)) for t in (o.reflected_k, o.atmosphere_k, o.window_k)
    )
    gain = tau * tw * tau * o.emissivity
    offset = (
        tau * tw * tau * (1.0 - o.emissivity) * s_refl
        + tau * tw * (1.0 - tau) * s_atm
        + tau * (1.0 - tw) * s_win
        + (1.0 - tau) * s_atm
    )
    if not (0.0 < tau <= 1.0 + 1e-12):
        raise ValueError(
            f"the atmospheric model gives a transmission of {tau:.3g} over {o.distance_m / 2:g} m "
            f"(humidity {o.relative_humidity:g}, air {o.atmosphere_k:g} K): outside (0, 1], the model does "
            "not hold for these settings"
        )
    if not (math.isfinite(gain) and gain >= MIN_FLIR_SIGNAL_GAIN and math.isfinite(offset)):
        raise ValueError(
            f"the object's signal cannot be recovered: emissivity x transmissions = {gain:.3g}, below "
            f"{MIN_FLIR_SIGNAL_GAIN:g} (atmospheric transmission {tau * tau:.3g} over {o.distance_m:g} m, "
            f"window {tw:g})"
        )
    return gain, offset


def object_signal(raw: npt.ArrayLike, model: FlirModel) -> FloatArray:
    """The signal the object alone would give, ``S(T_obj)``, from the measured raw signal."""
    gain, offset = _terms(model)
    return np.asarray((np.asarray(raw, dtype=np.float64) - offset) / gain, dtype=np.float64)


def temperature_from_raw(raw: npt.ArrayLike, model: FlirModel) -> FloatArray:
    """Object temperature in kelvin from raw signal with FLIR's full conversion.

    Returns NaN where the Planck inversion is undefined (the object signal at or below ``−O``).

    Raises
    ------
    ValueError
        If emissivity and transmissions leave no object signal to recover.
    """
    return temperature_from_signal(object_signal(raw, model), model.camera.planck)


def raw_from_temperature(temperature_k: npt.ArrayLike, model: FlirModel) -> FloatArray:
    """The raw signal (not rounded) a camera with ``model`` measures for an object at ``temperature_k``."""
    gain, offset = _terms(model)
    return np.asarray(gain * signal_from_temperature(temperature_k, model.camera.planck) + offset)


def flir_model_to_dict(model: FlirModel) -> dict[str, dict[str, float]]:
    """``{camera: {R1, R2, B, F, O}, atmosphere: {...}, object: {...}}``, what :func:`load_flir_model` reads."""
    return {
        "camera": asdict(model.camera),
        "atmosphere": asdict(model.atmosphere),
        "object": asdict(model.object),
    }


def _section(data: Mapping[str, Any], name: str, kind: type[Any]) -> dict[str, float]:
    section = data.get(name, {})
    if not isinstance(section, Mapping):
        raise ValueError(f"{name!r} must be a mapping")
    known = {f.name for f in fields(kind)}
    unknown = sorted(str(k) for k in section if k not in known)
    if unknown:
        raise ValueError(
            f"unknown key(s) {', '.join(unknown)} under {name!r} (known: {', '.join(sorted(known))})"
        )
    return dict(section)


def flir_model_from_dict(data: Mapping[str, Any], base: FlirModel | None = None) -> FlirModel:
    """Build a model from the layout of :func:`flir_model_to_dict`; missing keys come from ``base``.

    Without ``base`` the ``camera`` section needs at least ``R1``; the atmosphere and object default to
    :class:`Atmosphere` and :class:`ObjectParameters`.

    Raises
    ------
    ValueError
        Unknown sections or keys, values that are not numbers or out of range, no camera constants.
    """
    unknown = sorted(str(k) for k in data if k not in {"camera", "atmosphere", "object"})
    if unknown:
        raise ValueError(f"unknown section(s) {', '.join(unknown)} (known: camera, atmosphere, object)")
    camera = _section(data, "camera", CameraConstants)
    atmosphere = _section(data, "atmosphere", Atmosphere)
    obj = _section(data, "object", ObjectParameters)
    if base is None:
        if "R1" not in camera:
            raise ValueError("the camera section needs the Planck constants (at least R1, and B)")
        return FlirModel(CameraConstants(**camera), Atmosphere(**atmosphere), ObjectParameters(**obj))
    return FlirModel(
        replace(base.camera, **camera), replace(base.atmosphere, **atmosphere), replace(base.object, **obj)
    )


def load_flir_settings(path: str | PathLike[str]) -> dict[str, dict[str, float]]:
    """Read values to replace in FLIR files' stored models (any sections and keys of :func:`flir_model_to_dict`).

    Raises
    ------
    InputError
        Missing or unreadable file, not YAML, unknown sections or keys, values that are not numbers or
        out of range.
    """
    p = Path(path)
    data = _read_yaml(p)
    try:  # every check is of one value, so any base model shows what the values would do
        flir_model_from_dict(data, base=FlirModel(CameraConstants(R1=1.0)))
    except (TypeError, ValueError) as err:
        raise InputError(str(err), p) from err
    return {str(k): dict(v) for k, v in data.items()}


def _read_yaml(p: Path) -> Mapping[str, Any]:
    return read_yaml_mapping(p, "radiometric settings", "a YAML mapping (camera, atmosphere, object)")


def load_flir_model(path: str | PathLike[str], base: FlirModel | None = None) -> FlirModel:
    """Read a model (or, with ``base``, changes to it) from a YAML file.

    Raises
    ------
    InputError
        Missing or unreadable file, not YAML, or values :func:`flir_model_from_dict` refuses.
    """
    p = Path(path)
    data = _read_yaml(p)
    try:
        return flir_model_from_dict(data, base)
    except (TypeError, ValueError) as err:
        raise InputError(str(err), p) from err
