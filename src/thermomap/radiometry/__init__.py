"""Radiometry: the camera's Planck signal model, counts <-> kelvin, FLIR's full conversion (atmosphere,
external window, object parameters), Fresnel directional emissivity."""

from thermomap.radiometry.flir import (
    Atmosphere,
    CameraConstants,
    FlirModel,
    ObjectParameters,
    atmospheric_transmission,
    load_flir_model,
    raw_from_temperature,
    temperature_from_raw,
)
from thermomap.radiometry.fresnel import (
    directional_emissivity,
    emissivity_from_cos,
    fresnel_reflectance,
    normal_emissivity,
)
from thermomap.radiometry.planck import (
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

__all__ = [
    "DEFAULT_CONSTANTS",
    "Atmosphere",
    "CameraConstants",
    "FlirModel",
    "ObjectParameters",
    "PlanckConstants",
    "apparent_temperature",
    "atmospheric_transmission",
    "constants_from_dict",
    "constants_to_dict",
    "counts_from_kelvin",
    "directional_emissivity",
    "emissivity_from_cos",
    "fresnel_reflectance",
    "kelvin_from_counts",
    "load_constants",
    "load_flir_model",
    "normal_emissivity",
    "raw_from_temperature",
    "signal_derivative",
    "signal_from_temperature",
    "temperature_from_raw",
    "temperature_from_signal",
]
