"""The application layer: one function per stage, taking and returning domain objects.

Each stage reads what it needs (a bag, a folder, a file, or the object an earlier stage returned), calls the
algorithm packages and returns its result in memory; a ``save_*`` function beside it writes the stage's
files. The ``thermomap`` command, the ROS nodes, the demo and the benchmarks are clients of this layer; the
top package (``thermomap.calibrate``, ...) re-exports its entry points.
"""

from thermomap.pipeline.acquire import acquire, save_dataset
from thermomap.pipeline.calibrate import SavedCalibration, calibrate, pose_planes, save_calibration
from thermomap.pipeline.calibration import Calibration, CalibrationLike, as_calibration
from thermomap.pipeline.emissivity import EmissivityRunOptions, EmissivityRunResult, correct_temperatures
from thermomap.pipeline.inspect import describe_file
from thermomap.pipeline.intrinsics import (
    IntrinsicsRun,
    SavedIntrinsics,
    calibrate_intrinsics,
    save_intrinsics,
)
from thermomap.pipeline.mapping import MappedFrame, MapRunOptions, MapRunResult, map_frame, map_recording
from thermomap.pipeline.reflections import ReflectionRun, lidar_plate_track, remove_reflections
from thermomap.pipeline.simulate import SCENARIOS, save_recording, simulate
from thermomap.pipeline.verify import Verification, serve_review, verify, write_verify_report

__all__ = [
    "SCENARIOS",
    "Calibration",
    "CalibrationLike",
    "EmissivityRunOptions",
    "EmissivityRunResult",
    "IntrinsicsRun",
    "MapRunOptions",
    "MapRunResult",
    "MappedFrame",
    "ReflectionRun",
    "SavedCalibration",
    "SavedIntrinsics",
    "Verification",
    "acquire",
    "as_calibration",
    "calibrate",
    "calibrate_intrinsics",
    "correct_temperatures",
    "describe_file",
    "lidar_plate_track",
    "map_frame",
    "map_recording",
    "pose_planes",
    "remove_reflections",
    "save_calibration",
    "save_dataset",
    "save_intrinsics",
    "save_recording",
    "serve_review",
    "simulate",
    "verify",
    "write_verify_report",
]
