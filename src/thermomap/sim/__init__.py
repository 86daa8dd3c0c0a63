"""The simulator: scenes, exact ray casting, the thermal camera, the VLP-16, scenarios and ground truth.

See ``docs/simulator.md``. Entry points: :func:`thermomap.sim.scenarios.simulate_calibration`,
``simulate_intrinsics``, ``simulate_scene``, ``simulate_surfaces`` and
:func:`thermomap.sim.recording.write_recording`; building blocks :class:`~thermomap.sim.scene.Scene`,
:func:`~thermomap.sim.thermal.render_thermal` and :class:`~thermomap.sim.lidar.VLP16`.
"""

from thermomap.sim.lidar import VLP16, ScanResult
from thermomap.sim.materials import DEFAULT_MATERIALS, Material
from thermomap.sim.primitives import Box, Cylinder, Disc, Group, Rectangle
from thermomap.sim.rig import Clock, Rig, lens_intrinsics, random_T_cam_lidar
from thermomap.sim.scene import Scene
from thermomap.sim.textures import Texture
from thermomap.sim.thermal import RenderResult, render_thermal

__all__ = [
    "DEFAULT_MATERIALS",
    "VLP16",
    "Box",
    "Clock",
    "Cylinder",
    "Disc",
    "Group",
    "Material",
    "Rectangle",
    "RenderResult",
    "Rig",
    "ScanResult",
    "Scene",
    "Texture",
    "lens_intrinsics",
    "random_T_cam_lidar",
    "render_thermal",
]
