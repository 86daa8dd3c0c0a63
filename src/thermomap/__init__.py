"""thermomap: thermal camera + 3D LiDAR calibration and 3D surface-temperature mapping."""

from thermomap.errors import (
    CalibrationError,
    DegenerateError,
    InputError,
    ThermomapError,
)

__version__ = "0.1.0"

__all__ = [
    "CalibrationError",
    "DegenerateError",
    "InputError",
    "ThermomapError",
    "__version__",
]
