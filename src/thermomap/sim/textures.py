"""Surface textures of scene primitives: material and temperature as functions of surface coordinates.

A :class:`Texture` gives, at surface coordinates ``(s, t)`` in metres (see
:mod:`thermomap.sim.raycast` for each primitive's coordinates), the index into the scene's
material table and the surface temperature in kelvin, either as constants or as vectorised
functions. Patterns (a checkerboard, a circle grid, a temperature ramp) are built in; masks
(:func:`rectangle_mask`, :func:`disc_mask`, :func:`polygon_mask`, :func:`polyline_mask`) overlay
tape, paint and decals with :meth:`Texture.overlay`.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

__all__ = [
    "MaskFn",
    "SurfaceFn",
    "Texture",
    "disc_mask",
    "polygon_mask",
    "polyline_mask",
    "rectangle_mask",
]

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.intp]
BoolArray = npt.NDArray[np.bool_]
SurfaceFn = Callable[[FloatArray, FloatArray], npt.ArrayLike]
MaskFn = Callable[[FloatArray, FloatArray], npt.ArrayLike]


@dataclass(frozen=True)
class Texture:
    """Material and temperature over a surface, as constants or vectorised functions of ``(s, t)``.

    Attributes
    ----------
    material
        An index into the scene's material table, or ``f(s, t) -> (M,) int``.
    temperature_k
        A temperature in kelvin, or ``f(s, t) -> (M,) float``.
    """

    material: int | SurfaceFn = 0
    temperature_k: float | SurfaceFn = 293.15

    def material_at(self, s: FloatArray, t: FloatArray) -> IntArray:
        """Material indices (M,) at surface coordinates ``s``, ``t`` (M,) in metres."""
        if callable(self.material):
            return np.array(np.broadcast_to(np.asarray(self.material(s, t), dtype=np.intp), s.shape))
        return np.full(s.shape, int(self.material), dtype=np.intp)

    def temperature_at(self, s: FloatArray, t: FloatArray) -> FloatArray:
        """Surface temperatures (M,) in kelvin at surface coordinates ``s``, ``t`` (M,) in metres."""
        if callable(self.temperature_k):
            return np.array(np.broadcast_to(np.asarray(self.temperature_k(s, t), dtype=np.float64), s.shape))
        return np.full(s.shape, float(self.temperature_k))

    def overlay(self, mask: MaskFn, material: int, temperature_k: float | SurfaceFn | None = None) -> Texture:
        """Return this texture with ``material`` (and optionally another temperature) where ``mask`` holds.

        Tape, paint and decals: ``plate.overlay(polyline_mask(triangle, 0.05), DUCT_TAPE_ID)``.
        """
        base = self

        def material_fn(s: FloatArray, t: FloatArray) -> IntArray:
            inside = np.asarray(mask(s, t), dtype=bool)
            return np.asarray(np.where(inside, material, base.material_at(s, t)), dtype=np.intp)

        if temperature_k is None:
            return Texture(material_fn, base.temperature_k)
        over = Texture(material, temperature_k)

        def temperature_fn(s: FloatArray, t: FloatArray) -> FloatArray:
            inside = np.asarray(mask(s, t), dtype=bool)
            return np.asarray(np.where(inside, over.temperature_at(s, t), base.temperature_at(s, t)))

        return Texture(material_fn, temperature_fn)

    @classmethod
    def checkerboard(
        cls,
        inner_corners: tuple[int, int],
        square_m: float,
        origin_m: tuple[float, float],
        pattern_material: int,
        base_material: int,
        temperature_k: float | SurfaceFn,
    ) -> Texture:
        """A checkerboard of ``(cols + 1) × (rows + 1)`` squares painted on a base material.

        Parameters
        ----------
        inner_corners
            ``(cols, rows)`` inner corners; corner ``(i, j)`` lies at ``origin_m + square_m · (i, j)``.
        square_m
            Square side in metres.
        origin_m
            Surface coordinates of the first inner corner, in metres.
        pattern_material, base_material
            Square ``(0, 0)``, outside the first inner corner, carries ``pattern_material`` and the
            squares alternate from there; around the board is ``base_material``.
        temperature_k
            Surface temperature (paint and base are in thermal contact: contrast comes from emissivity).
        """
        cols, rows = inner_corners
        if cols < 1 or rows < 1 or not square_m > 0:
            raise ValueError(
                f"need inner_corners >= (1, 1) and square_m > 0, got {inner_corners}, {square_m}"
            )
        s0, t0 = origin_m

        def material_fn(s: FloatArray, t: FloatArray) -> IntArray:
            i = np.floor((s - s0) / square_m).astype(np.intp) + 1
            j = np.floor((t - t0) / square_m).astype(np.intp) + 1
            on_board = (i >= 0) & (i <= cols) & (j >= 0) & (j <= rows)
            return np.where(on_board & ((i + j) % 2 == 0), pattern_material, base_material)

        return cls(material_fn, temperature_k)

    @classmethod
    def circle_grid(
        cls,
        grid: tuple[int, int],
        spacing_m: float,
        diameter_m: float,
        origin_m: tuple[float, float],
        pattern_material: int,
        base_material: int,
        temperature_k: float | SurfaceFn,
    ) -> Texture:
        """A grid of ``(cols, rows)`` discs; disc ``(i, j)`` is centred at ``origin_m + spacing_m·(i, j)``."""
        cols, rows = grid
        if cols < 1 or rows < 1 or not 0 < diameter_m < spacing_m:
            raise ValueError(f"need grid >= (1, 1) and 0 < diameter_m < spacing_m, got {grid}, {diameter_m}")
        s0, t0 = origin_m
        r2 = (diameter_m / 2.0) ** 2

        def material_fn(s: FloatArray, t: FloatArray) -> IntArray:
            i = np.clip(np.rint((s - s0) / spacing_m), 0, cols - 1)
            j = np.clip(np.rint((t - t0) / spacing_m), 0, rows - 1)
            ds = s - (s0 + i * spacing_m)
            dt = t - (t0 + j * spacing_m)
            return np.where(ds * ds + dt * dt <= r2, pattern_material, base_material)

        return cls(material_fn, temperature_k)

    @classmethod
    def gradient(
        cls,
        material: int,
        start_k: float,
        end_k: float,
        length_m: float,
        along: int = 0,
        offset_m: float = 0.0,
    ) -> Texture:
        """A linear temperature ramp (a radiator): ``start_k`` at ``offset_m``, ``end_k`` at ``+ length_m``.

        ``along`` selects the coordinate (0 for ``s``, 1 for ``t``); the ramp is clamped beyond its ends.
        """
        if along not in (0, 1) or not length_m > 0:
            raise ValueError(f"need along in (0, 1) and length_m > 0, got {along}, {length_m}")

        def temperature_fn(s: FloatArray, t: FloatArray) -> FloatArray:
            u = np.clip(((s if along == 0 else t) - offset_m) / length_m, 0.0, 1.0)
            return start_k + (end_k - start_k) * u

        return cls(material, temperature_fn)


def rectangle_mask(lo_m: tuple[float, float], hi_m: tuple[float, float]) -> MaskFn:
    """Mask of the axis-aligned rectangle ``lo_m <= (s, t) <= hi_m``."""
    (s0, t0), (s1, t1) = lo_m, hi_m
    return lambda s, t: (s >= s0) & (s <= s1) & (t >= t0) & (t <= t1)


def disc_mask(centre_m: tuple[float, float], radius_m: float, inner_radius_m: float = 0.0) -> MaskFn:
    """Mask of a disc, or of an annulus (a ring of tape) when ``inner_radius_m > 0``."""
    cs, ct = centre_m

    def mask(s: FloatArray, t: FloatArray) -> BoolArray:
        r2 = (s - cs) ** 2 + (t - ct) ** 2
        return (r2 <= radius_m**2) & (r2 >= inner_radius_m**2)

    return mask


def polygon_mask(vertices_m: npt.ArrayLike) -> MaskFn:
    """Mask of the inside of a polygon (even-odd rule); ``vertices_m`` is (V, 2) in surface coordinates."""
    v = np.asarray(vertices_m, dtype=np.float64)
    if v.ndim != 2 or v.shape[1] != 2 or v.shape[0] < 3:
        raise ValueError(f"vertices_m must have shape (V >= 3, 2), got {v.shape}")
    edges = list(zip(v, np.roll(v, -1, axis=0), strict=True))

    def mask(s: FloatArray, t: FloatArray) -> BoolArray:
        inside = np.zeros(np.shape(s), dtype=bool)
        for (s_a, t_a), (s_b, t_b) in edges:  # a loop over the polygon's few edges, not over points
            straddles = (t_a > t) != (t_b > t)
            with np.errstate(divide="ignore", invalid="ignore"):
                s_cross = s_a + (t - t_a) * (s_b - s_a) / (t_b - t_a)
            inside ^= straddles & (s < s_cross)
        return inside

    return mask


def polyline_mask(vertices_m: npt.ArrayLike, width_m: float, closed: bool = True) -> MaskFn:
    """Mask of a strip of ``width_m`` centred on a polyline (tape stuck along a triangle's edges, ...)."""
    v = np.asarray(vertices_m, dtype=np.float64)
    if v.ndim != 2 or v.shape[1] != 2 or v.shape[0] < 2:
        raise ValueError(f"vertices_m must have shape (V >= 2, 2), got {v.shape}")
    ends = np.roll(v, -1, axis=0) if closed else v[1:]
    segments = list(zip(v[: len(ends)], ends, strict=True))
    half2 = (width_m / 2.0) ** 2

    def mask(s: FloatArray, t: FloatArray) -> BoolArray:
        near = np.zeros(np.shape(s), dtype=bool)
        for a, b in segments:
            ab = b - a
            u = np.clip(((s - a[0]) * ab[0] + (t - a[1]) * ab[1]) / float(ab @ ab), 0.0, 1.0)
            near |= (s - a[0] - u * ab[0]) ** 2 + (t - a[1] - u * ab[1]) ** 2 <= half2
        return near

    return mask
