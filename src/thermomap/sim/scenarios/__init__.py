"""The simulator's scenarios; their names are contract (``thermomap simulate NAME``)."""

from thermomap.sim.scenarios.calibration import CalibrationOptions, simulate_calibration
from thermomap.sim.scenarios.drive import DriveOptions, simulate_drive
from thermomap.sim.scenarios.intrinsics import IntrinsicsOptions, simulate_intrinsics
from thermomap.sim.scenarios.oxidised import OxidisedPlateOptions, simulate_oxidised_plate
from thermomap.sim.scenarios.scene import SceneOptions, simulate_scene
from thermomap.sim.scenarios.surfaces import SurfaceOptions, simulate_surfaces

__all__ = [
    "CalibrationOptions",
    "DriveOptions",
    "IntrinsicsOptions",
    "OxidisedPlateOptions",
    "SceneOptions",
    "SurfaceOptions",
    "simulate_calibration",
    "simulate_drive",
    "simulate_intrinsics",
    "simulate_oxidised_plate",
    "simulate_scene",
    "simulate_surfaces",
]
