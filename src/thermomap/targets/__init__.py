"""Calibration targets: patterns, plates, the trihedron and their ``target.yml`` schema."""

from thermomap.targets.patterns import CheckerboardPattern, CircleGridPattern, Polarity
from thermomap.targets.plate import (
    CircleShape,
    MarkedPlateTarget,
    MarkerShape,
    PlateTarget,
    PolygonShape,
    Shape,
)
from thermomap.targets.schema import (
    Target,
    load_target,
    load_target_as,
    save_target,
    target_from_dict,
    target_to_dict,
)
from thermomap.targets.trihedron import TrihedronTarget

__all__ = [
    "CheckerboardPattern",
    "CircleGridPattern",
    "CircleShape",
    "MarkedPlateTarget",
    "MarkerShape",
    "PlateTarget",
    "Polarity",
    "PolygonShape",
    "Shape",
    "Target",
    "TrihedronTarget",
    "load_target",
    "load_target_as",
    "save_target",
    "target_from_dict",
    "target_to_dict",
]
