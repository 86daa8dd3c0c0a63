"""thermomap: thermal camera + 3D LiDAR calibration and 3D surface-temperature mapping."""

from thermomap._version import __version__
from thermomap.errors import (
    CalibrationError,
    DegenerateError,
    InputError,
    ThermomapError,
)

__all__ = [
    "CalibrationError",
    "DegenerateError",
    "InputError",
    "ThermomapError",
    "__version__",
]
