"""Calibration patterns: a checkerboard and symmetric/asymmetric circle grids, in their plane's coordinates.

A pattern lives on a plane with 2D coordinates ``(x, y)`` in metres: for a plate, the
plate frame (origin at the top-left corner, ``x`` right, ``y`` down); for a trihedron face,
the face's (first, second) axes. Points are returned as ``(N, 3)`` with ``z = 0``, row-major
in the order OpenCV returns detections: first along the columns of the first row.

``polarity`` says how the painted elements (circles; for a checkerboard, the squares of the
colour of the top-left square) look in a thermal image: ``cold`` (the default, low-emissivity
aluminium paint on a heated high-emissivity surface) or ``hot``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar, Literal

import numpy as np
import numpy.typing as npt

__all__ = ["CheckerboardPattern", "CircleGridKind", "CircleGridPattern", "Polarity", "check_points_xy"]

Polarity = Literal["cold", "hot"]
CircleGridKind = Literal["circles_symmetric", "circles_asymmetric"]
POLARITIES: tuple[Polarity, ...] = ("cold", "hot")
CIRCLE_GRID_KINDS: tuple[CircleGridKind, ...] = ("circles_symmetric", "circles_asymmetric")


def check_points_xy(points_xy_m: npt.ArrayLike) -> npt.NDArray[np.float64]:
    """Validate plane coordinates: ``(N, 2)`` (or one ``(2,)`` point) as float64, else ``ValueError``."""
    points = np.asarray(points_xy_m, dtype=np.float64)
    if points.ndim == 1 and points.shape == (2,):
        points = points.reshape(1, 2)
    if points.ndim != 2 or points.shape[1] != 2:
        raise ValueError(f"points_xy_m must have shape (N, 2), got {points.shape}")
    return points


def _count_pair(value: tuple[int, int], name: str) -> tuple[int, int]:
    pair = tuple(value)
    if len(pair) != 2 or not all(isinstance(v, (int, np.integer)) and not isinstance(v, bool) for v in pair):
        raise ValueError(f"{name} must be two integers (cols, rows), got {value!r}")
    cols, rows = int(pair[0]), int(pair[1])
    if cols < 2 or rows < 2:
        raise ValueError(f"{name} must be at least (2, 2), got ({cols}, {rows})")
    return cols, rows


def _point_pair(value: tuple[float, float], name: str) -> tuple[float, float]:
    pair = tuple(float(v) for v in value)
    if len(pair) != 2 or not all(math.isfinite(v) for v in pair):
        raise ValueError(f"{name} must be two finite numbers (x, y), got {value!r}")
    return pair[0], pair[1]


def positive(value: float, name: str) -> float:
    """``value`` as a float if it is finite and > 0, else ``ValueError`` naming it."""
    number = float(value)
    if not (math.isfinite(number) and number > 0):
        raise ValueError(f"{name} must be a positive number, got {value!r}")
    return number


def _check_polarity(value: str) -> None:
    if value not in POLARITIES:
        raise ValueError(f"polarity must be 'cold' or 'hot', got {value!r}")


def _grid_points(cols: int, rows: int, x_m: npt.ArrayLike, y_m: npt.ArrayLike) -> npt.NDArray[np.float64]:
    points = np.zeros((rows * cols, 3))
    points[:, 0] = np.reshape(x_m, -1)
    points[:, 1] = np.reshape(y_m, -1)
    return points


@dataclass(frozen=True)
class CheckerboardPattern:
    """A checkerboard described by its inner corners, as OpenCV detects it.

    Attributes
    ----------
    inner_corners
        ``(cols, rows)``: inner corners along ``x`` and along ``y`` (OpenCV's ``patternSize``);
        the board has ``(cols + 1) × (rows + 1)`` squares.
    square_m
        Square side in metres.
    origin_m
        ``(x, y)`` of the first inner corner in the plane's coordinates, metres.
    polarity
        ``cold`` or ``hot``: how the squares of the top-left square's colour appear.
    """

    kind: ClassVar[str] = "checkerboard"

    inner_corners: tuple[int, int]
    square_m: float
    origin_m: tuple[float, float] = (0.0, 0.0)
    polarity: Polarity = "cold"

    def __post_init__(self) -> None:
        object.__setattr__(self, "inner_corners", _count_pair(self.inner_corners, "inner_corners"))
        object.__setattr__(self, "square_m", positive(self.square_m, "square_m"))
        object.__setattr__(self, "origin_m", _point_pair(self.origin_m, "origin_m"))
        _check_polarity(self.polarity)

    @property
    def n_points(self) -> int:
        """Number of inner corners."""
        return self.inner_corners[0] * self.inner_corners[1]

    def object_points(self) -> npt.NDArray[np.float64]:
        """(cols·rows, 3) inner corners in metres, ``z = 0``, row-major (columns first)."""
        cols, rows = self.inner_corners
        col, row = np.meshgrid(np.arange(cols), np.arange(rows))
        x0, y0 = self.origin_m
        return _grid_points(cols, rows, x0 + col * self.square_m, y0 + row * self.square_m)

    def extent_m(self) -> tuple[float, float, float, float]:
        """``(x_min, y_min, x_max, y_max)`` of the whole board including its outer squares, metres."""
        cols, rows = self.inner_corners
        x0, y0 = self.origin_m
        s = self.square_m
        return (x0 - s, y0 - s, x0 + cols * s, y0 + rows * s)

    def painted_mask(self, points_xy_m: npt.ArrayLike) -> npt.NDArray[np.bool_]:
        """(N,) True where a point lies on a square of the top-left square's colour.

        Parameters
        ----------
        points_xy_m
            (N, 2) plane coordinates in metres. Points off the board are False.
        """
        points = check_points_xy(points_xy_m)
        x_min, y_min, x_max, y_max = self.extent_m()
        col = np.floor((points[:, 0] - x_min) / self.square_m)
        row = np.floor((points[:, 1] - y_min) / self.square_m)
        x, y = points[:, 0], points[:, 1]
        inside = (x >= x_min) & (x < x_max) & (y >= y_min) & (y < y_max)
        return np.asarray(inside & ((col + row) % 2 == 0), dtype=np.bool_)


@dataclass(frozen=True)
class CircleGridPattern:
    """A grid of circles as OpenCV's ``findCirclesGrid`` detects it.

    Attributes
    ----------
    kind
        ``circles_symmetric``: centres at ``origin + (j·s, i·s)``; ``circles_asymmetric``: at
        ``origin + ((2j + i mod 2)·s, i·s)`` (OpenCV's layout: each row offset by half a pitch,
        nearest neighbours ``s·√2`` apart), for column ``j`` and row ``i``.
    grid
        ``(cols, rows)``: circles per row and number of rows (OpenCV's ``patternSize``).
    spacing_m
        ``s`` above, metres.
    diameter_m
        Circle diameter, metres; circles must not touch.
    origin_m
        ``(x, y)`` of the first circle's centre in the plane's coordinates, metres.
    polarity
        ``cold`` (the default) or ``hot``: how the circles appear against the surface.
    """

    kind: CircleGridKind
    grid: tuple[int, int]
    spacing_m: float
    diameter_m: float
    origin_m: tuple[float, float] = (0.0, 0.0)
    polarity: Polarity = "cold"

    def __post_init__(self) -> None:
        if self.kind not in CIRCLE_GRID_KINDS:
            raise ValueError(f"kind must be one of {', '.join(CIRCLE_GRID_KINDS)}, got {self.kind!r}")
        object.__setattr__(self, "grid", _count_pair(self.grid, "grid"))
        object.__setattr__(self, "spacing_m", positive(self.spacing_m, "spacing_m"))
        object.__setattr__(self, "diameter_m", positive(self.diameter_m, "diameter_m"))
        object.__setattr__(self, "origin_m", _point_pair(self.origin_m, "origin_m"))
        _check_polarity(self.polarity)
        if self.diameter_m >= self.neighbour_distance_m:
            raise ValueError(
                f"circles of diameter {self.diameter_m} m overlap: nearest centres are "
                f"{self.neighbour_distance_m:.4g} m apart in a {self.kind} grid of spacing {self.spacing_m} m"
            )

    @property
    def n_points(self) -> int:
        """Number of circles."""
        return self.grid[0] * self.grid[1]

    @property
    def neighbour_distance_m(self) -> float:
        """Distance between nearest circle centres, metres."""
        return self.spacing_m * (math.sqrt(2.0) if self.kind == "circles_asymmetric" else 1.0)

    def object_points(self) -> npt.NDArray[np.float64]:
        """(cols·rows, 3) circle centres in metres, ``z = 0``, row-major (columns first)."""
        cols, rows = self.grid
        col, row = np.meshgrid(np.arange(cols), np.arange(rows))
        x_steps = 2 * col + row % 2 if self.kind == "circles_asymmetric" else col
        x0, y0 = self.origin_m
        return _grid_points(cols, rows, x0 + x_steps * self.spacing_m, y0 + row * self.spacing_m)

    def extent_m(self) -> tuple[float, float, float, float]:
        """``(x_min, y_min, x_max, y_max)`` covered by the circles (centres ± radius), metres."""
        centres = self.object_points()
        r = self.diameter_m / 2
        low = centres[:, :2].min(axis=0) - r
        high = centres[:, :2].max(axis=0) + r
        return (float(low[0]), float(low[1]), float(high[0]), float(high[1]))

    def painted_mask(self, points_xy_m: npt.ArrayLike) -> npt.NDArray[np.bool_]:
        """(N,) True where a point lies inside a circle; ``points_xy_m`` is (N, 2) in metres."""
        points = check_points_xy(points_xy_m)
        r2 = (self.diameter_m / 2) ** 2
        mask = np.zeros(points.shape[0], dtype=np.bool_)
        for centre in self.object_points()[:, :2]:  # a few dozen circles; vectorised over points
            mask |= np.sum((points - centre) ** 2, axis=1) <= r2
        return mask
