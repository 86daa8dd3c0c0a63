"""Temperature mapping: projection with occlusion handling, colour maps and multi-frame fusion."""

from __future__ import annotations

from thermomap.mapping.mesh import MeshOptions, RangeImage, Silhouettes, triangulate_rings, vertex_normals
from thermomap.mapping.occlusion import OcclusionConfig
from thermomap.mapping.project import COUNT_KEYS, MappingResult, map_temperatures
from thermomap.mapping.sampling import sample_bilinear

__all__ = [
    "COUNT_KEYS",
    "MappingResult",
    "MeshOptions",
    "OcclusionConfig",
    "RangeImage",
    "Silhouettes",
    "map_temperatures",
    "sample_bilinear",
    "triangulate_rings",
    "vertex_normals",
]
