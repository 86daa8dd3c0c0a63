"""Radiometry: the camera's Planck signal model, counts <-> kelvin, Fresnel directional emissivity."""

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
    "PlanckConstants",
    "apparent_temperature",
    "constants_from_dict",
    "constants_to_dict",
    "counts_from_kelvin",
    "directional_emissivity",
    "emissivity_from_cos",
    "fresnel_reflectance",
    "kelvin_from_counts",
    "load_constants",
    "normal_emissivity",
    "signal_derivative",
    "signal_from_temperature",
    "temperature_from_signal",
]
