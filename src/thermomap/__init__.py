"""thermomap: thermal camera + 3D LiDAR calibration and 3D surface-temperature mapping.

The whole chain in memory, one function per stage (each also has a ``thermomap`` command)::

    import thermomap

    acquisition = thermomap.acquire("plate.bag", target="target.yml", intrinsics="thermal_intrinsics.yml")
    cal = thermomap.calibrate(acquisition)
    cal.save("calibration_file.yml")
    mapped = thermomap.map_frame(cloud, image, cal)        # mapped.cloud.fields["temperature"], kelvin

Stages: :func:`calibrate_intrinsics`, :func:`acquire` (and :func:`save_dataset`), :func:`verify`,
:func:`calibrate` (and :func:`save_calibration`), :func:`map_frame` / :func:`map_recording`,
:func:`remove_reflections`, :func:`correct_temperatures`, :func:`simulate` (and :func:`save_recording`);
:class:`Calibration` is what calibration returns and every later stage takes. The names load lazily, so
``import thermomap`` stays quick.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

from thermomap import _numba_cache
from thermomap._version import __version__
from thermomap.errors import CalibrationError, DegenerateError, InputError, ThermomapError

_numba_cache.configure()  # before any kernel imports numba: a cache folder it can write, or none

if TYPE_CHECKING:
    from thermomap.io.clouds import read_cloud, write_cloud
    from thermomap.io.images import read_image, write_image
    from thermomap.pipeline.acquire import acquire, save_dataset
    from thermomap.pipeline.calibrate import calibrate, save_calibration
    from thermomap.pipeline.calibration import Calibration
    from thermomap.pipeline.emissivity import correct_temperatures
    from thermomap.pipeline.intrinsics import calibrate_intrinsics, save_intrinsics
    from thermomap.pipeline.mapping import map_frame, map_recording
    from thermomap.pipeline.reflections import remove_reflections
    from thermomap.pipeline.simulate import save_recording, simulate
    from thermomap.pipeline.verify import verify, write_verify_report
    from thermomap.targets import load_target
    from thermomap.types import PointCloud, ThermalFrame

_LAZY = {
    "Calibration": "thermomap.pipeline.calibration",
    "PointCloud": "thermomap.types",
    "ThermalFrame": "thermomap.types",
    "acquire": "thermomap.pipeline.acquire",
    "calibrate": "thermomap.pipeline.calibrate",
    "calibrate_intrinsics": "thermomap.pipeline.intrinsics",
    "correct_temperatures": "thermomap.pipeline.emissivity",
    "load_target": "thermomap.targets",
    "map_frame": "thermomap.pipeline.mapping",
    "map_recording": "thermomap.pipeline.mapping",
    "read_cloud": "thermomap.io.clouds",
    "read_image": "thermomap.io.images",
    "remove_reflections": "thermomap.pipeline.reflections",
    "save_calibration": "thermomap.pipeline.calibrate",
    "save_dataset": "thermomap.pipeline.acquire",
    "save_intrinsics": "thermomap.pipeline.intrinsics",
    "save_recording": "thermomap.pipeline.simulate",
    "simulate": "thermomap.pipeline.simulate",
    "verify": "thermomap.pipeline.verify",
    "write_cloud": "thermomap.io.clouds",
    "write_image": "thermomap.io.images",
    "write_verify_report": "thermomap.pipeline.verify",
}

__all__ = [
    "Calibration",
    "CalibrationError",
    "DegenerateError",
    "InputError",
    "PointCloud",
    "ThermalFrame",
    "ThermomapError",
    "__version__",
    "acquire",
    "calibrate",
    "calibrate_intrinsics",
    "correct_temperatures",
    "load_target",
    "map_frame",
    "map_recording",
    "read_cloud",
    "read_image",
    "remove_reflections",
    "save_calibration",
    "save_dataset",
    "save_intrinsics",
    "save_recording",
    "simulate",
    "verify",
    "write_cloud",
    "write_image",
    "write_verify_report",
]


def __getattr__(name: str) -> Any:
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'thermomap' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_LAZY))
