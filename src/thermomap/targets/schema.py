"""``target.yml``: one YAML document describing one calibration target (user reference: ``docs/targets.md``).

Three types::

    type: plate                      # heated plate with a checkerboard (the single-plane target)
    plate_size_m: [0.56, 0.70]       # width along x, height along y
    pattern: {kind: checkerboard, inner_corners: [7, 9], square_m: 0.06, origin_m: [0.10, 0.08]}

    type: trihedron                  # three mutually orthogonal heated faces meeting at a concave corner
    face_size_m: 0.60
    pattern: {kind: circles_symmetric, grid: [4, 4], spacing_m: 0.08, diameter_m: 0.04,
              origin_m: [0.14, 0.14]}

    type: marked_plate               # aluminium plate with high-emissivity markers (reflection/emissivity)
    plate_size_m: [0.56, 0.70]
    marker_diameter_m: 0.04
    markers_m: [[0.04, 0.04], [0.52, 0.04], [0.52, 0.66], [0.04, 0.66]]   # (M >= 4, 2) centres
    polarity: hot                    # optional; markers look hot on a heated aluminium plate
    marker_shape: {kind: ellipse, axes_m: [0.06, 0.035], angle_deg: 0}   # optional, instead of the diameter
    shapes:                          # optional further high-emissivity areas
      - {kind: polygon, name: triangle, vertices_m: [[0.1, 0.3], [0.25, 0.3], [0.175, 0.17]], stroke_m: 0.02}
      - {kind: circle, name: ring, centre_m: [0.4, 0.25], diameter_m: 0.12, stroke_m: 0.02}

A pattern's ``kind`` is ``checkerboard`` (``inner_corners: [cols, rows]``, ``square_m``) or
``circles_symmetric`` / ``circles_asymmetric`` (``grid: [cols, rows]``, ``spacing_m``,
``diameter_m``); ``origin_m`` is the first inner corner / circle centre (omitted: the pattern
is centred on its plate or face) and ``polarity`` is ``cold`` (default) or ``hot``. A shape's
``stroke_m`` is the width of a tape stripe along its outline; without it the shape is filled.
A ``marker_shape`` is ``{kind: circle, diameter_m}``, ``{kind: ellipse, axes_m: [a, b]}`` (its two full
axes, ``a`` along ``x``) or ``{kind: square, side_m}``, each with an optional ``angle_deg`` (rotation from
``x`` towards ``y``); with it ``marker_diameter_m`` may be left out (it then is the diameter of the circle
holding one marker, which keeps markers from touching); without it markers are discs of ``marker_diameter_m``.
Sizes are in metres and must be positive; unknown keys are errors (they are usually typos);
patterns, circles, markers and shapes must lie wholly on their plate or face.
"""

from __future__ import annotations

import contextlib
import math
import os
import tempfile
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any, NoReturn, TypeVar, cast

import numpy as np
import yaml

from thermomap.errors import InputError
from thermomap.limits import check_yaml_depth
from thermomap.targets.patterns import (
    CIRCLE_GRID_KINDS,
    CheckerboardPattern,
    CircleGridKind,
    CircleGridPattern,
    Polarity,
)
from thermomap.targets.plate import (
    CircleShape,
    MarkedPlateTarget,
    MarkerShape,
    PlateTarget,
    PolygonShape,
    Shape,
)
from thermomap.targets.trihedron import TrihedronTarget

__all__ = ["Target", "load_target", "load_target_as", "save_target", "target_from_dict", "target_to_dict"]

Target = PlateTarget | TrihedronTarget | MarkedPlateTarget
PathLike = str | os.PathLike[str]
_T = TypeVar("_T")

_TARGET_KEYS = {
    "plate": ({"type", "plate_size_m", "pattern"}, set()),
    "trihedron": ({"type", "face_size_m", "pattern"}, set()),
    "marked_plate": (
        {"type", "plate_size_m", "markers_m"},
        {"marker_diameter_m", "marker_shape", "polarity", "shapes"},
    ),
}
_PATTERN_KEYS = {
    "checkerboard": ({"kind", "inner_corners", "square_m"}, {"origin_m", "polarity"}),
    "circles_symmetric": ({"kind", "grid", "spacing_m", "diameter_m"}, {"origin_m", "polarity"}),
    "circles_asymmetric": ({"kind", "grid", "spacing_m", "diameter_m"}, {"origin_m", "polarity"}),
}
_MARKER_KEYS = {
    "circle": ({"kind", "diameter_m"}, {"angle_deg"}),
    "ellipse": ({"kind", "axes_m"}, {"angle_deg"}),
    "square": ({"kind", "side_m"}, {"angle_deg"}),
}
_SHAPE_KEYS = {
    "polygon": ({"kind", "vertices_m"}, {"stroke_m", "name"}),
    "circle": ({"kind", "centre_m", "diameter_m"}, {"stroke_m", "name"}),
}


def _is_number(value: object) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


_MAX_SIZE_M = 100.0  # the largest size a target's description may give, metres


class _Reader:
    """Typed access to one mapping of a target description; every problem is an InputError."""

    def __init__(self, data: object, where: str, source: PathLike | None) -> None:
        self.where = where
        self.source = source
        if not isinstance(data, Mapping):
            self.fail(f"must be a mapping, got {type(data).__name__}")
        self.data: Mapping[str, Any] = data

    def fail(self, problem: str) -> NoReturn:
        prefix = f"{self.where}: " if self.where else ""
        raise InputError(f"{prefix}{problem}", self.source)

    def check_keys(self, schema: Mapping[str, tuple[set[str], set[str]]], selector: str) -> None:
        name = self.data.get(selector)
        if not isinstance(name, str) or name not in schema:
            self.fail(f"unknown {selector} {name!r} (expected one of {', '.join(schema)})")
        required, optional = schema[name]
        missing = sorted(required - set(self.data))
        if missing:
            self.fail(f"missing key(s) {', '.join(missing)} for {selector} {name}")
        unknown = sorted(set(self.data) - required - optional, key=str)
        if unknown:
            allowed = ", ".join(sorted(required | optional))
            self.fail(f"unknown key(s) {', '.join(map(str, unknown))} for {name} (allowed: {allowed})")

    def number(self, key: str, *, positive: bool = True) -> float:
        value = self.data[key]
        if not _is_number(value):
            self.fail(f"{key} must be a finite number, got {value!r}")
        if positive and value <= 0:
            self.fail(f"{key} must be positive, got {value!r}")
        if positive and value > _MAX_SIZE_M:
            self.fail(f"{key} must be at most {_MAX_SIZE_M:g} m, got {value!r}")
        return float(value)

    def numbers(self, key: str, count: int | None, *, positive: bool = False) -> list[float]:
        value = self.data[key]
        ok = isinstance(value, list) and (count is None or len(value) == count)
        if not (ok and all(_is_number(v) for v in value)):
            shape = f"[{', '.join(['x'] * count)}]" if count else "a list"
            self.fail(f"{key} must be {shape} of numbers, got {value!r}")
        if positive and any(v <= 0 for v in value):
            self.fail(f"{key} must be positive, got {value!r}")
        if positive and any(v > _MAX_SIZE_M for v in value):
            self.fail(f"{key} must be at most {_MAX_SIZE_M:g} m, got {value!r}")
        return [float(v) for v in value]

    def counts(self, key: str) -> tuple[int, int]:
        value = self.data[key]
        if not (
            isinstance(value, list)
            and len(value) == 2
            and all(isinstance(v, int) and not isinstance(v, bool) for v in value)
        ):
            self.fail(f"{key} must be [cols, rows] in integers, got {value!r}")
        if min(value) < 2:
            self.fail(f"{key} must be at least [2, 2], got {value!r}")
        return int(value[0]), int(value[1])

    def points(self, key: str, min_count: int) -> np.ndarray[Any, np.dtype[np.float64]]:
        value = self.data[key]
        rows = value if isinstance(value, list) else None
        pairs_ok = rows is not None and all(isinstance(r, list) and len(r) == 2 for r in rows)
        if rows is None or not pairs_ok or len(rows) < min_count:
            self.fail(f"{key} must be a list of at least {min_count} [x, y] pairs, got {value!r}")
        if not all(_is_number(v) for r in rows for v in r):
            self.fail(f"{key} must hold finite numbers, got {value!r}")
        return np.asarray(rows, dtype=np.float64)

    def polarity(self, default: Polarity) -> Polarity:
        value = self.data.get("polarity", default)
        if value not in ("cold", "hot"):
            self.fail(f"polarity must be cold or hot, got {value!r}")
        return cast(Polarity, value)

    def build(self, factory: Callable[[], _T]) -> _T:
        """Run a dataclass constructor, turning its ValueError into an InputError."""
        try:
            return factory()
        except ValueError as err:
            self.fail(str(err))


def _centred_origin(extent_size: tuple[float, float], space: tuple[float, float]) -> tuple[float, float]:
    """First point's position that centres a pattern of size ``extent_size`` whose first point is at 0."""
    return ((space[0] - extent_size[0]) / 2, (space[1] - extent_size[1]) / 2)


def _checkerboard(reader: _Reader, space: tuple[float, float]) -> CheckerboardPattern:
    inner = reader.counts("inner_corners")
    square = reader.number("square_m")
    polarity = reader.polarity("cold")
    if "origin_m" in reader.data:
        x, y = reader.numbers("origin_m", 2)
    else:  # the inner corners span (n - 1) squares: centre that span
        x, y = _centred_origin(((inner[0] - 1) * square, (inner[1] - 1) * square), space)
    return reader.build(lambda: CheckerboardPattern(inner, square, (x, y), polarity))


def _circle_grid(reader: _Reader, kind: CircleGridKind, space: tuple[float, float]) -> CircleGridPattern:
    grid = reader.counts("grid")
    spacing = reader.number("spacing_m")
    diameter = reader.number("diameter_m")
    polarity = reader.polarity("cold")
    if "origin_m" in reader.data:
        x, y = reader.numbers("origin_m", 2)
        origin = (x, y)
    else:
        at_zero = reader.build(lambda: CircleGridPattern(kind, grid, spacing, diameter))
        x_min, y_min, x_max, y_max = at_zero.extent_m()
        r = diameter / 2
        origin = _centred_origin((x_max - x_min - 2 * r, y_max - y_min - 2 * r), space)
    return reader.build(lambda: CircleGridPattern(kind, grid, spacing, diameter, origin, polarity))


def _pattern(
    reader: _Reader, space: tuple[float, float], expected: tuple[str, ...], owner: str
) -> CheckerboardPattern | CircleGridPattern:
    sub = _Reader(reader.data["pattern"], "pattern", reader.source)
    sub.check_keys(_PATTERN_KEYS, "kind")
    kind = sub.data["kind"]
    if kind not in expected:
        sub.fail(f"a {owner} target needs a {' or '.join(expected)} pattern, got {kind}")
    if kind == "checkerboard":
        return _checkerboard(sub, space)
    return _circle_grid(sub, cast(CircleGridKind, kind), space)


def _shape(data: object, index: int, source: PathLike | None) -> Shape:
    reader = _Reader(data, f"shapes[{index}]", source)
    reader.check_keys(_SHAPE_KEYS, "kind")
    stroke = reader.number("stroke_m") if "stroke_m" in reader.data else None
    name = reader.data.get("name", "")
    if not isinstance(name, str):
        reader.fail(f"name must be a string, got {name!r}")
    if reader.data["kind"] == "polygon":
        vertices = reader.points("vertices_m", 3)
        return reader.build(lambda: PolygonShape(vertices, stroke, name))
    centre = reader.numbers("centre_m", 2)
    diameter = reader.number("diameter_m")
    return reader.build(lambda: CircleShape((centre[0], centre[1]), diameter, stroke, name))


def _marker_shape(data: object, source: PathLike | None) -> MarkerShape:
    reader = _Reader(data, "marker_shape", source)
    reader.check_keys(_MARKER_KEYS, "kind")
    kind = reader.data["kind"]
    angle = reader.number("angle_deg", positive=False) if "angle_deg" in reader.data else 0.0
    if kind == "ellipse":
        a, b = reader.numbers("axes_m", 2, positive=True)
    else:
        a = b = reader.number("diameter_m" if kind == "circle" else "side_m")
    return reader.build(lambda: MarkerShape(kind, (a, b), angle))


def _markers(reader: _Reader, source: PathLike | None) -> tuple[float, MarkerShape | None]:
    """``marker_diameter_m`` and ``marker_shape`` of a marked plate: at least one of them."""
    shape = _marker_shape(reader.data["marker_shape"], source) if "marker_shape" in reader.data else None
    if "marker_diameter_m" in reader.data:
        return reader.number("marker_diameter_m"), shape
    if shape is None:
        reader.fail("missing key(s) marker_diameter_m or marker_shape for type marked_plate")
    return shape.enclosing_diameter_m, shape


def target_from_dict(data: Mapping[str, Any], source: PathLike | None = None) -> Target:
    """Build a target from its ``target.yml`` mapping (see the module docstring for the schema).

    Parameters
    ----------
    data
        The parsed YAML mapping.
    source
        File the mapping came from; InputError messages name it.

    Raises
    ------
    InputError
        Unknown ``type`` or ``kind``, missing or unknown keys, values of the wrong type,
        non-positive sizes, a pattern, circle, marker or shape that does not fit on its plate/face.
    """
    reader = _Reader(data, "", source)
    reader.check_keys(_TARGET_KEYS, "type")
    kind = reader.data["type"]
    if kind == "trihedron":
        face = reader.number("face_size_m")
        grid = _pattern(reader, (face, face), CIRCLE_GRID_KINDS, "trihedron")
        assert isinstance(grid, CircleGridPattern)
        return reader.build(lambda: TrihedronTarget(face, grid))
    width, height = reader.numbers("plate_size_m", 2, positive=True)
    if kind == "plate":
        board = _pattern(reader, (width, height), ("checkerboard",), "plate")
        assert isinstance(board, CheckerboardPattern)
        return reader.build(lambda: PlateTarget((width, height), board))
    markers = reader.points("markers_m", 4)
    diameter, marker_shape = _markers(reader, source)
    polarity = reader.polarity("hot")
    shapes_data = reader.data.get("shapes", [])
    if not isinstance(shapes_data, list):
        reader.fail(f"shapes must be a list, got {type(shapes_data).__name__}")
    shapes = tuple(_shape(item, i, source) for i, item in enumerate(shapes_data))
    return reader.build(
        lambda: MarkedPlateTarget((width, height), markers, diameter, polarity, shapes, marker_shape)
    )


def _pattern_to_dict(pattern: CheckerboardPattern | CircleGridPattern) -> dict[str, Any]:
    if isinstance(pattern, CheckerboardPattern):
        out: dict[str, Any] = {
            "kind": "checkerboard",
            "inner_corners": list(pattern.inner_corners),
            "square_m": pattern.square_m,
        }
    else:
        out = {
            "kind": pattern.kind,
            "grid": list(pattern.grid),
            "spacing_m": pattern.spacing_m,
            "diameter_m": pattern.diameter_m,
        }
    out["origin_m"] = list(pattern.origin_m)
    out["polarity"] = pattern.polarity
    return out


def _shape_to_dict(shape: Shape) -> dict[str, Any]:
    out: dict[str, Any] = {"kind": shape.kind}
    if shape.name:
        out["name"] = shape.name
    if isinstance(shape, PolygonShape):
        out["vertices_m"] = shape.vertices_m.tolist()
    else:
        out["centre_m"] = list(shape.centre_m)
        out["diameter_m"] = shape.diameter_m
    if shape.stroke_m is not None:
        out["stroke_m"] = shape.stroke_m
    return out


def _marker_shape_to_dict(shape: MarkerShape) -> dict[str, Any]:
    out: dict[str, Any] = {"kind": shape.kind}
    if shape.kind == "ellipse":
        out["axes_m"] = list(shape.axes_m)
    else:
        out["diameter_m" if shape.kind == "circle" else "side_m"] = shape.axes_m[0]
    out["angle_deg"] = shape.angle_deg
    return out


def target_to_dict(target: Target) -> dict[str, Any]:
    """The ``target.yml`` mapping of ``target``: plain lists, floats and strings, optional keys included."""
    if isinstance(target, TrihedronTarget):
        return {
            "type": "trihedron",
            "face_size_m": target.face_size_m,
            "pattern": _pattern_to_dict(target.pattern),
        }
    out: dict[str, Any] = {"type": target.type, "plate_size_m": list(target.plate_size_m)}
    if isinstance(target, PlateTarget):
        out["pattern"] = _pattern_to_dict(target.pattern)
        return out
    out["marker_diameter_m"] = target.marker_diameter_m
    if target.marker_shape is not None:
        out["marker_shape"] = _marker_shape_to_dict(target.marker_shape)
    out["markers_m"] = target.markers_m.tolist()
    out["polarity"] = target.polarity
    if target.shapes:
        out["shapes"] = [_shape_to_dict(shape) for shape in target.shapes]
    return out


def load_target(path: PathLike) -> Target:
    """Read a ``target.yml`` file holding exactly one YAML document.

    Raises
    ------
    InputError
        Unreadable file, invalid YAML (with its line), no document or several, or any
        problem :func:`target_from_dict` finds; the message names the file.
    """
    try:
        text = Path(path).read_text(encoding="utf-8-sig")
    except (OSError, UnicodeDecodeError) as err:
        raise InputError(f"cannot read: {err}", path) from err
    check_yaml_depth(text, path)
    try:
        documents = [doc for doc in yaml.safe_load_all(text) if doc is not None]
    except yaml.YAMLError as err:
        mark = getattr(err, "problem_mark", None)
        where = f" at line {mark.line + 1}" if mark is not None else ""
        problem = getattr(err, "problem", None) or str(err)
        raise InputError(f"not valid YAML{where}: {' '.join(str(problem).split())}", path) from err
    except RecursionError as err:
        raise InputError("not valid YAML: nested too deeply", path) from err
    if len(documents) != 1:
        raise InputError(f"a target file holds exactly one YAML document, found {len(documents)}", path)
    return target_from_dict(documents[0], source=path)


TargetKind = TypeVar("TargetKind", bound=PlateTarget | TrihedronTarget | MarkedPlateTarget)


def load_target_as(target: Target | PathLike, kinds: tuple[type[TargetKind], ...], needs: str) -> TargetKind:
    """``target`` itself, or the one its file holds, if it is one of ``kinds``.

    Parameters
    ----------
    target
        A target, or the path of its ``target.yml``.
    kinds
        The target types the caller can use.
    needs
        The refusal's start, e.g. ``"acquire needs a plate or trihedron"`` (``" target, got …"`` follows).

    Raises
    ------
    InputError
        The file is bad (see :func:`load_target`), or the target is of another type; the message names
        the file.
    """
    loaded: Target
    if isinstance(target, (PlateTarget, TrihedronTarget, MarkedPlateTarget)):
        loaded, where = target, None
    else:
        loaded, where = load_target(target), target
    if not isinstance(loaded, kinds):
        raise InputError(f"{needs} target, got {loaded.type}", where)
    return loaded


def save_target(path: PathLike, target: Target) -> None:
    """Write ``target`` as a one-document ``target.yml``, atomically (temporary file, then rename)."""
    text = yaml.safe_dump(target_to_dict(target), sort_keys=False, default_flow_style=None)
    destination = Path(path)
    destination.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp_name = tempfile.mkstemp(prefix=f".{destination.stem}.", suffix=".tmp", dir=destination.parent)
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as handle:
            handle.write(text)
        umask = os.umask(0)
        os.umask(umask)
        Path(tmp_name).chmod(0o666 & ~umask)  # mkstemp makes files private (0o600)
        Path(tmp_name).replace(destination)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            Path(tmp_name).unlink()
        raise
