"""Synthetic cases with known ground truth, for the tests and the benchmarks (not for applications).

Each module builds one kind of case from the simulator or from closed-form geometry, so that a test or a
benchmark can compare what thermomap computes with the truth:

- :mod:`~thermomap.testing.acquire_runs`: simulated calibration recordings acquired through the CLI
  and the library;
- :mod:`~thermomap.testing.emissivity_plate`: registered stacks of a heated plate turning in front of
  the camera;
- :mod:`~thermomap.testing.extrinsic_views`: plate and trihedron observations for the extrinsic solver;
- :mod:`~thermomap.testing.flir_folder`: a folder of FLIR radiometric JPEGs and clouds from a simulation;
- :mod:`~thermomap.testing.plate_dataset`: a plate dataset folder written by hand, with a known extrinsic;
- :mod:`~thermomap.testing.parallax_room`: a room with occluders close to the rig, for the mapping;
- :mod:`~thermomap.testing.reflection_frames`: marked-plate frames with a known homography;
- :mod:`~thermomap.testing.ring_offset_plates`: plates scanned by a VLP-16 with known per-laser range offsets;
- :mod:`~thermomap.testing.ros_wall`: a wall recording for the ROS nodes;
- :mod:`~thermomap.testing.ros_processes`: roscore and the processes of the live ROS tests.

thermomap.testing may import anything in thermomap; nothing in thermomap imports it.
"""

from __future__ import annotations

__all__: list[str] = [
    "acquire_runs",
    "emissivity_plate",
    "extrinsic_views",
    "flir_folder",
    "parallax_room",
    "reflection_frames",
    "ring_offset_plates",
    "ros_processes",
    "ros_wall",
]
