"""Runs of whole stages over recordings: reading inputs, calling the algorithms, writing outputs.

Unlike the algorithm packages, pipelines may use :mod:`thermomap.io`; the CLI calls one pipeline
function per subcommand.
"""

from thermomap.pipeline.emissivity import (
    EmissivityRunOptions,
    EmissivityRunResult,
    correct_temperatures,
    emissivity_from_frames,
    plate_mask,
    plate_pose_from_markers,
)
from thermomap.pipeline.lidar_corrections import (
    RingOffsetCorrector,
    correct_ring_offsets,
    ring_offset_corrector,
)
from thermomap.pipeline.mapping import MapRunOptions, MapRunResult, map_recording

__all__ = [
    "EmissivityRunOptions",
    "EmissivityRunResult",
    "MapRunOptions",
    "MapRunResult",
    "RingOffsetCorrector",
    "correct_ring_offsets",
    "correct_temperatures",
    "emissivity_from_frames",
    "map_recording",
    "plate_mask",
    "plate_pose_from_markers",
    "ring_offset_corrector",
]
