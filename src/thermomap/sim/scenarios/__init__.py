"""The simulator's scenarios; their names are contract (``thermomap simulate NAME``)."""

from thermomap.sim.scenarios.calibration import CalibrationOptions, simulate_calibration
from thermomap.sim.scenarios.intrinsics import IntrinsicsOptions, simulate_intrinsics

__all__ = ["CalibrationOptions", "IntrinsicsOptions", "simulate_calibration", "simulate_intrinsics"]
