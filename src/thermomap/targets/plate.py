"""Flat targets: the heated checkerboard plate and the marked plate for reflection/emissivity work.

Plate frame (``docs/targets.md``): origin at the plate's top-left corner, ``x`` to the right, ``y`` down,
``z`` into the plate; the front face is the plane ``z = 0`` and its normal towards the sensors
is ``-z``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import ClassVar, Literal

import numpy as np
import numpy.typing as npt

from thermomap.targets.patterns import CheckerboardPattern, Polarity, check_points_xy, positive

__all__ = [
    "MARKER_KINDS",
    "CircleShape",
    "MarkedPlateTarget",
    "MarkerKind",
    "MarkerShape",
    "PlateTarget",
    "PolygonShape",
    "Shape",
]

_FIT_TOL_M = 1e-9


def _plate_size(value: tuple[float, float]) -> tuple[float, float]:
    pair = tuple(value)
    if len(pair) != 2:
        raise ValueError(f"plate_size_m must be (width, height), got {value!r}")
    return positive(pair[0], "plate width"), positive(pair[1], "plate height")


def _check_fits(
    extent: tuple[float, float, float, float], size: tuple[float, float], what: str, where: str
) -> None:
    x_min, y_min, x_max, y_max = extent
    width, height = size
    if (
        x_min < -_FIT_TOL_M
        or y_min < -_FIT_TOL_M
        or x_max > width + _FIT_TOL_M
        or y_max > height + _FIT_TOL_M
    ):
        raise ValueError(
            f"{what} spans x {x_min:.4g}..{x_max:.4g} m, y {y_min:.4g}..{y_max:.4g} m and does not fit "
            f"on the {width:.4g} x {height:.4g} m {where}"
        )


def _corner_points(width: float, height: float) -> npt.NDArray[np.float64]:
    return np.array([[0.0, 0.0, 0.0], [width, 0.0, 0.0], [width, height, 0.0], [0.0, height, 0.0]])


def _front_plane() -> tuple[npt.NDArray[np.float64], float]:
    return np.array([0.0, 0.0, -1.0]), 0.0


@dataclass(frozen=True)
class PlateTarget:
    """A flat heated plate carrying a checkerboard (the single-plane target).

    Attributes
    ----------
    plate_size_m
        ``(width, height)`` along ``x`` and ``y``, metres.
    pattern
        The checkerboard, in plate coordinates; it must lie wholly on the plate.
    """

    type: ClassVar[str] = "plate"

    plate_size_m: tuple[float, float]
    pattern: CheckerboardPattern

    def __post_init__(self) -> None:
        object.__setattr__(self, "plate_size_m", _plate_size(self.plate_size_m))
        if not isinstance(self.pattern, CheckerboardPattern):
            raise ValueError(f"a plate target needs a CheckerboardPattern, got {type(self.pattern).__name__}")
        _check_fits(self.pattern.extent_m(), self.plate_size_m, "the checkerboard", "plate")

    def corner_points(self) -> npt.NDArray[np.float64]:
        """(4, 3) plate corners in metres: top-left, top-right, bottom-right, bottom-left."""
        return _corner_points(*self.plate_size_m)

    def centre_point(self) -> npt.NDArray[np.float64]:
        """(3,) centre of the plate's front face, metres."""
        return np.array([self.plate_size_m[0] / 2, self.plate_size_m[1] / 2, 0.0])

    def object_points(self) -> npt.NDArray[np.float64]:
        """(N, 3) checkerboard inner corners in the plate frame, in OpenCV's detection order."""
        return self.pattern.object_points()

    def plane(self) -> tuple[npt.NDArray[np.float64], float]:
        """Front face in Hesse form ``n · p = d``: ``n = (0, 0, -1)`` (towards the sensors), ``d = 0``."""
        return _front_plane()

    def painted_mask(self, points_xy_m: npt.ArrayLike) -> npt.NDArray[np.bool_]:
        """(N,) True where plate points (N, 2) in metres lie on the painted squares."""
        return self.pattern.painted_mask(points_xy_m)


@dataclass(frozen=True, eq=False)
class PolygonShape:
    """A polygon on a marked plate: filled, or its outline as a tape stripe.

    Attributes
    ----------
    vertices_m
        (K, 2) vertices in plate coordinates, metres, K ≥ 3, in order around the polygon.
    stroke_m
        Stripe width (centred on the outline), metres; ``None`` for a filled polygon.
    name
        Free label, e.g. ``"triangle"``.
    """

    kind: ClassVar[str] = "polygon"

    vertices_m: npt.NDArray[np.float64]
    stroke_m: float | None = None
    name: str = ""

    def __post_init__(self) -> None:
        vertices = np.array(self.vertices_m, dtype=np.float64)
        if vertices.ndim != 2 or vertices.shape[1] != 2 or vertices.shape[0] < 3:
            raise ValueError(f"polygon vertices_m must have shape (K, 2) with K >= 3, got {vertices.shape}")
        if not np.isfinite(vertices).all():
            raise ValueError("polygon vertices_m must be finite")
        x, y = vertices[:, 0], vertices[:, 1]
        if abs(float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1)))) / 2 <= 1e-12:
            raise ValueError("polygon has zero area")
        vertices.setflags(write=False)
        object.__setattr__(self, "vertices_m", vertices)
        if self.stroke_m is not None:
            object.__setattr__(self, "stroke_m", positive(self.stroke_m, "stroke_m"))

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, PolygonShape):
            return NotImplemented
        return (
            np.array_equal(self.vertices_m, other.vertices_m)
            and self.stroke_m == other.stroke_m
            and self.name == other.name
        )

    __hash__ = None  # type: ignore[assignment]

    def extent_m(self) -> tuple[float, float, float, float]:
        """``(x_min, y_min, x_max, y_max)`` including half the stroke, metres."""
        half = (self.stroke_m or 0.0) / 2
        low = self.vertices_m.min(axis=0) - half
        high = self.vertices_m.max(axis=0) + half
        return (float(low[0]), float(low[1]), float(high[0]), float(high[1]))

    def contains(self, points_xy_m: npt.ArrayLike) -> npt.NDArray[np.bool_]:
        """(N,) True where points (N, 2) in metres lie on the shape (its area, or its stripe)."""
        points = check_points_xy(points_xy_m)
        start = self.vertices_m
        end = np.roll(self.vertices_m, -1, axis=0)
        mask = np.zeros(points.shape[0], dtype=np.bool_)
        for a, b in zip(start, end, strict=True):  # loop over the few edges, vectorised over points
            if self.stroke_m is None:  # even-odd rule
                crosses = (a[1] > points[:, 1]) != (b[1] > points[:, 1])
                with np.errstate(divide="ignore", invalid="ignore"):
                    x_cross = a[0] + (points[:, 1] - a[1]) * (b[0] - a[0]) / (b[1] - a[1])
                mask ^= crosses & (points[:, 0] < x_cross)
            else:
                edge = b - a
                t = np.clip((points - a) @ edge / float(edge @ edge), 0.0, 1.0)
                distance = np.linalg.norm(points - (a + t[:, None] * edge), axis=1)
                mask |= distance <= self.stroke_m / 2
        return mask


@dataclass(frozen=True)
class CircleShape:
    """A disc on a marked plate, or its outline as a tape stripe.

    Attributes
    ----------
    centre_m
        ``(x, y)`` in plate coordinates, metres.
    diameter_m
        Outer diameter of a filled disc, or the diameter of the stripe's centre line, metres.
    stroke_m
        Stripe width, metres; ``None`` for a filled disc.
    name
        Free label.
    """

    kind: ClassVar[str] = "circle"

    centre_m: tuple[float, float]
    diameter_m: float
    stroke_m: float | None = None
    name: str = ""

    def __post_init__(self) -> None:
        centre = tuple(float(v) for v in self.centre_m)
        if len(centre) != 2 or not all(math.isfinite(v) for v in centre):
            raise ValueError(f"circle centre_m must be two finite numbers, got {self.centre_m!r}")
        object.__setattr__(self, "centre_m", centre)
        object.__setattr__(self, "diameter_m", positive(self.diameter_m, "diameter_m"))
        if self.stroke_m is not None:
            stroke = positive(self.stroke_m, "stroke_m")
            if stroke > self.diameter_m:
                raise ValueError(f"circle stroke_m {stroke} exceeds its diameter {self.diameter_m}")
            object.__setattr__(self, "stroke_m", stroke)

    def extent_m(self) -> tuple[float, float, float, float]:
        """``(x_min, y_min, x_max, y_max)`` including half the stroke, metres."""
        reach = self.diameter_m / 2 + (self.stroke_m or 0.0) / 2
        x, y = self.centre_m
        return (x - reach, y - reach, x + reach, y + reach)

    def contains(self, points_xy_m: npt.ArrayLike) -> npt.NDArray[np.bool_]:
        """(N,) True where points (N, 2) in metres lie on the disc or its stripe."""
        points = check_points_xy(points_xy_m)
        distance = np.linalg.norm(points - np.asarray(self.centre_m), axis=1)
        if self.stroke_m is None:
            return np.asarray(distance <= self.diameter_m / 2, dtype=np.bool_)
        return np.asarray(np.abs(distance - self.diameter_m / 2) <= self.stroke_m / 2, dtype=np.bool_)


Shape = PolygonShape | CircleShape


MarkerKind = Literal["circle", "ellipse", "square"]
MARKER_KINDS: tuple[MarkerKind, ...] = ("circle", "ellipse", "square")


@dataclass(frozen=True)
class MarkerShape:
    """The outline of every marker of a marked plate, centred on each marker centre.

    Attributes
    ----------
    kind
        ``circle`` (a disc), ``ellipse`` or ``square`` (filled).
    axes_m
        ``(a, b)`` in metres: the full sizes along the shape's own two axes. A circle's diameter and a
        square's side give ``a == b``; an ellipse has its two axes (``a`` along plate ``x`` before rotation).
    angle_deg
        Rotation of the shape's ``a`` axis from plate ``x`` towards plate ``y``, degrees.
    """

    kind: MarkerKind
    axes_m: tuple[float, float]
    angle_deg: float = 0.0

    def __post_init__(self) -> None:
        if self.kind not in MARKER_KINDS:
            raise ValueError(f"marker kind must be one of {', '.join(MARKER_KINDS)}, got {self.kind!r}")
        pair = tuple(self.axes_m)
        if len(pair) != 2:
            raise ValueError(f"marker axes_m must be two sizes, got {self.axes_m!r}")
        a, b = positive(pair[0], "marker axis"), positive(pair[1], "marker axis")
        if self.kind != "ellipse" and a != b:
            raise ValueError(f"a {self.kind} marker has one size, got axes {a} and {b}")
        object.__setattr__(self, "axes_m", (a, b))
        angle = float(self.angle_deg)
        if not math.isfinite(angle):
            raise ValueError(f"marker angle_deg must be finite, got {self.angle_deg!r}")
        object.__setattr__(self, "angle_deg", angle)

    @classmethod
    def circle(cls, diameter_m: float) -> MarkerShape:
        return cls("circle", (diameter_m, diameter_m))

    @property
    def area_m2(self) -> float:
        """Area of one marker, m²."""
        a, b = self.axes_m
        return a * b if self.kind == "square" else math.pi * a * b / 4

    @property
    def enclosing_diameter_m(self) -> float:
        """Diameter of the smallest circle about the centre that holds the marker, metres."""
        a, b = self.axes_m
        return math.hypot(a, b) if self.kind == "square" else max(a, b)

    @property
    def aspect(self) -> float:
        """Ratio of the longer to the shorter axis (1 for circles and squares)."""
        return max(self.axes_m) / min(self.axes_m)

    def contains(self, offsets_m: npt.NDArray[np.float64]) -> npt.NDArray[np.bool_]:
        """(N,) True where offsets (N, 2) from a marker centre, metres, lie on the marker."""
        c, s = math.cos(math.radians(self.angle_deg)), math.sin(math.radians(self.angle_deg))
        u = offsets_m[:, 0] * c + offsets_m[:, 1] * s
        v = -offsets_m[:, 0] * s + offsets_m[:, 1] * c
        a, b = self.axes_m[0] / 2, self.axes_m[1] / 2
        if self.kind == "square":
            return np.asarray((np.abs(u) <= a) & (np.abs(v) <= b), dtype=np.bool_)
        return np.asarray((u / a) ** 2 + (v / b) ** 2 <= 1.0, dtype=np.bool_)

    def extent_m(self) -> tuple[float, float]:
        """Half sizes ``(along x, along y)`` of the marker's axis-aligned box, metres."""
        c, s = abs(math.cos(math.radians(self.angle_deg))), abs(math.sin(math.radians(self.angle_deg)))
        a, b = self.axes_m[0] / 2, self.axes_m[1] / 2
        if self.kind == "square":
            return (a * c + b * s, a * s + b * c)
        return (math.hypot(a * c, b * s), math.hypot(a * s, b * c))


@dataclass(frozen=True, eq=False)
class MarkedPlateTarget:
    """A low-emissivity (aluminium) plate with high-emissivity markers, for reflection/emissivity work.

    The markers (round tags by default; ellipses or squares with ``marker_shape``) register images of the plate taken from
    different viewing angles; the optional shapes describe further high-emissivity areas
    (the original SmokeBot plate's duct-tape triangle, square and circle) as ground truth for material maps.

    Attributes
    ----------
    plate_size_m
        ``(width, height)`` along ``x`` and ``y``, metres.
    markers_m
        (M, 2) marker centres in plate coordinates, metres; M ≥ 4 (a homography needs four).
    marker_diameter_m
        Marker diameter, metres; markers lie wholly on the plate and do not touch. With
        ``marker_shape``, the diameter of the circle that holds one marker
        (:attr:`MarkerShape.enclosing_diameter_m`, or more).
    polarity
        How the markers appear: ``hot`` by default, since high-emissivity tags on a heated
        aluminium plate look warmer than the plate.
    shapes
        Further high-emissivity areas on the plate.
    marker_shape
        The markers' outline; ``None``: discs of ``marker_diameter_m`` (see :attr:`marker`).
    """

    type: ClassVar[str] = "marked_plate"

    plate_size_m: tuple[float, float]
    markers_m: npt.NDArray[np.float64]
    marker_diameter_m: float
    polarity: Polarity = "hot"
    shapes: tuple[Shape, ...] = field(default=())
    marker_shape: MarkerShape | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "plate_size_m", _plate_size(self.plate_size_m))
        markers = np.array(self.markers_m, dtype=np.float64)
        if markers.ndim != 2 or markers.shape[1] != 2 or markers.shape[0] < 4:
            raise ValueError(f"markers_m must have shape (M, 2) with M >= 4, got {markers.shape}")
        if not np.isfinite(markers).all():
            raise ValueError("markers_m must be finite")
        markers.setflags(write=False)
        object.__setattr__(self, "markers_m", markers)
        diameter = positive(self.marker_diameter_m, "marker_diameter_m")
        object.__setattr__(self, "marker_diameter_m", diameter)
        if self.polarity not in ("cold", "hot"):
            raise ValueError(f"polarity must be 'cold' or 'hot', got {self.polarity!r}")
        if self.marker_shape is not None:
            if not isinstance(self.marker_shape, MarkerShape):
                raise ValueError(f"marker_shape must be a MarkerShape, got {self.marker_shape!r}")
            if diameter < self.marker_shape.enclosing_diameter_m - _FIT_TOL_M:
                raise ValueError(
                    f"marker_diameter_m {diameter} is smaller than the {self.marker_shape.kind} marker's "
                    f"enclosing diameter {self.marker_shape.enclosing_diameter_m:.4g} m"
                )
        reach = np.asarray(self.marker.extent_m())
        low = markers.min(axis=0) - reach
        high = markers.max(axis=0) + reach
        _check_fits((low[0], low[1], high[0], high[1]), self.plate_size_m, "the markers", "plate")
        gaps = np.linalg.norm(markers[:, None, :] - markers[None, :, :], axis=2)
        np.fill_diagonal(gaps, np.inf)
        if gaps.min() <= diameter:
            raise ValueError(
                f"markers of diameter {diameter} m touch: two centres are {gaps.min():.4g} m apart"
            )
        shapes = tuple(self.shapes)
        for index, shape in enumerate(shapes):
            if not isinstance(shape, (PolygonShape, CircleShape)):
                raise ValueError(f"shapes[{index}] must be a PolygonShape or CircleShape, got {shape!r}")
            label = f"shape {index}" + (f" ({shape.name})" if shape.name else "")
            _check_fits(shape.extent_m(), self.plate_size_m, label, "plate")
        object.__setattr__(self, "shapes", shapes)

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, MarkedPlateTarget):
            return NotImplemented
        return (
            self.plate_size_m == other.plate_size_m
            and np.array_equal(self.markers_m, other.markers_m)
            and self.marker_diameter_m == other.marker_diameter_m
            and self.polarity == other.polarity
            and self.shapes == other.shapes
            and self.marker == other.marker
        )

    __hash__ = None  # type: ignore[assignment]

    def corner_points(self) -> npt.NDArray[np.float64]:
        """(4, 3) plate corners in metres: top-left, top-right, bottom-right, bottom-left."""
        return _corner_points(*self.plate_size_m)

    @property
    def marker(self) -> MarkerShape:
        """The markers' outline: ``marker_shape``, or a disc of ``marker_diameter_m``."""
        return self.marker_shape or MarkerShape.circle(self.marker_diameter_m)

    def marker_points(self) -> npt.NDArray[np.float64]:
        """(M, 3) marker centres in the plate frame, metres."""
        return np.column_stack([self.markers_m, np.zeros(len(self.markers_m))])

    def plane(self) -> tuple[npt.NDArray[np.float64], float]:
        """Front face in Hesse form ``n · p = d``: ``n = (0, 0, -1)`` (towards the sensors), ``d = 0``."""
        return _front_plane()

    def painted_mask(self, points_xy_m: npt.ArrayLike) -> npt.NDArray[np.bool_]:
        """(N,) True where plate points (N, 2) in metres lie on a marker or a shape (high emissivity)."""
        points = check_points_xy(points_xy_m)
        marker = self.marker
        mask = np.zeros(points.shape[0], dtype=np.bool_)
        for centre in self.markers_m:
            mask |= marker.contains(points - centre)
        for shape in self.shapes:
            mask |= shape.contains(points)
        return mask
