"""Temperature mapping: projection with occlusion handling, colour maps and multi-frame fusion."""

from __future__ import annotations

from thermomap.mapping.colormap import NAN_RGB, colorize, unpack_rgb
from thermomap.mapping.fusion import FusedMap, VoxelMap, observation_weights
from thermomap.mapping.mesh import MeshOptions, RangeImage, triangulate_rings, vertex_normals
from thermomap.mapping.occlusion import OcclusionConfig
from thermomap.mapping.project import (
    COUNT_KEYS,
    MappingResult,
    PointTemperatures,
    lookup_temperatures,
    lookup_temperatures_lean,
    map_temperatures,
    scan_depth_image,
)
from thermomap.mapping.sampling import sample_bilinear
from thermomap.mapping.silhouettes import Silhouettes, find_silhouettes

__all__ = [
    "COUNT_KEYS",
    "NAN_RGB",
    "FusedMap",
    "MappingResult",
    "MeshOptions",
    "OcclusionConfig",
    "PointTemperatures",
    "RangeImage",
    "Silhouettes",
    "VoxelMap",
    "colorize",
    "find_silhouettes",
    "lookup_temperatures",
    "lookup_temperatures_lean",
    "map_temperatures",
    "observation_weights",
    "sample_bilinear",
    "scan_depth_image",
    "triangulate_rings",
    "unpack_rgb",
    "vertex_normals",
]
