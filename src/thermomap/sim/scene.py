"""Scenes of textured primitives and their exact, vectorised nearest-hit ray casting.

A scene is a list of primitives (:class:`Rectangle`, :class:`Disc`, :class:`Box`, :class:`Cylinder`,
possibly nested in :class:`Group`), an ambient temperature (what rays that escape the scene see) and
a material table. Each primitive has a 4×4 pose ``T_world_local`` and one :class:`Texture` per face:
two vectorised callables of the surface coordinates ``(s, t)`` in metres that give the material
index and the surface temperature in kelvin. Local frames and surface coordinates are described in
:mod:`thermomap.sim.raycast`.

:meth:`Scene.cast` loops over primitives, never over rays: each primitive is intersected with all
candidate rays at once (rays are culled in packets, see :func:`~thermomap.sim.raycast.packet_bounds`),
then surface coordinates, normals and textures are evaluated once per winning ray.
"""

from __future__ import annotations

import dataclasses
import math
from abc import ABC, abstractmethod
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from typing import TypeVar

import numpy as np
import numpy.typing as npt

from thermomap.geometry import Transform
from thermomap.sim import raycast
from thermomap.sim.materials import DEFAULT_MATERIALS, Material

__all__ = [
    "Box",
    "Cylinder",
    "Disc",
    "Group",
    "Hits",
    "PoseLike",
    "Primitive",
    "Rectangle",
    "Scene",
    "Texture",
    "check_pose",
    "check_rays",
    "disc_mask",
    "polygon_mask",
    "polyline_mask",
    "rectangle_mask",
]

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.intp]
BoolArray = npt.NDArray[np.bool_]
FaceArray = npt.NDArray[np.int8]
SurfaceFn = Callable[[FloatArray, FloatArray], npt.ArrayLike]
MaskFn = Callable[[FloatArray, FloatArray], npt.ArrayLike]
PoseLike = npt.ArrayLike | Transform
_GATHER_BELOW = 0.6  # candidate fraction below which rays are gathered rather than all tested
P = TypeVar("P", bound="Primitive")


def check_pose(pose: PoseLike, name: str = "pose") -> FloatArray:
    """Return ``pose`` (a 4×4 array or a :class:`~thermomap.geometry.Transform`) as a read-only (4, 4) array.

    Raises
    ------
    ValueError
        If the shape is not (4, 4), the last row is not ``[0, 0, 0, 1]`` or the rotation block is
        not orthonormal with determinant +1 (to 1e-9).
    """
    T = pose.matrix if isinstance(pose, Transform) else np.array(pose, dtype=np.float64)
    if T.shape != (4, 4):
        raise ValueError(f"{name} must be a (4, 4) transform, got shape {T.shape}")
    if not np.all(np.isfinite(T)):
        raise ValueError(f"{name} must be finite")
    if not np.allclose(T[3], [0.0, 0.0, 0.0, 1.0], atol=1e-12):
        raise ValueError(f"{name} must have last row [0, 0, 0, 1], got {T[3]}")
    R = T[:3, :3]
    if not np.allclose(R.T @ R, np.eye(3), atol=1e-9) or np.linalg.det(R) < 0:
        raise ValueError(f"{name} rotation block must be orthonormal with det +1")
    T.setflags(write=False)
    return T


def _identity() -> FloatArray:
    return np.eye(4)


# ---------------------------------------------------------------------------------------------- textures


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


# -------------------------------------------------------------------------------------------- primitives


class Primitive(ABC):
    """A solid or surface with a pose ``T_world_local`` and one texture per face."""

    pose: FloatArray

    @property
    @abstractmethod
    def n_faces(self) -> int:
        """Number of faces (texture slots)."""

    @abstractmethod
    def texture_for(self, face: int) -> Texture:
        """Texture of one face."""

    @abstractmethod
    def bounding_spheres_local(self) -> tuple[FloatArray, FloatArray]:
        """Centres (K, 3) and radii (K,) in metres of spheres that together enclose the primitive (local frame)."""

    @abstractmethod
    def intersect_local(self, o: FloatArray, d: FloatArray, t_min: float) -> FloatArray:
        """Ray parameters (M,), inf on a miss, of local rays ``o`` (3, M or 1), ``d`` (3, M)."""

    @abstractmethod
    def surface_local(self, p: FloatArray) -> tuple[FaceArray, FloatArray, FloatArray, FloatArray]:
        """Face, surface coordinates ``s``, ``t`` (M,) and outward normals (3, M) at local hit points ``p``."""

    def moved(self: P, T_world_world: PoseLike) -> P:
        """Return the primitive moved rigidly: its pose becomes ``T_world_world @ pose``."""
        return dataclasses.replace(self, pose=check_pose(T_world_world) @ self.pose)  # type: ignore[type-var]

    def placed(self: P, pose: PoseLike) -> P:
        """Return the primitive with another pose ``T_world_local``."""
        return dataclasses.replace(self, pose=pose)  # type: ignore[type-var]


def _check_positive(**values: float) -> None:
    for name, value in values.items():
        if not (math.isfinite(value) and value > 0):
            raise ValueError(f"{name} must be a positive length in metres, got {value!r}")


def _check_sides(sides: str) -> None:
    if sides not in ("both", "+z", "-z"):
        raise ValueError(f"sides must be 'both', '+z' or '-z', got {sides!r}")


@dataclass(frozen=True)
class Rectangle(Primitive):
    """A planar rectangle ``[0, w] × [0, h]`` in its local ``z = 0`` plane, its corner at the local origin.

    Attributes
    ----------
    size_m
        ``(w, h)`` along the local ``x`` and ``y`` axes, in metres.
    texture
        Surface texture over ``(s, t) = (x, y)`` in metres.
    pose
        (4, 4) ``T_world_local``.
    sides
        ``"both"``, or only visible from the ``"+z"`` or ``"-z"`` half-space.
    """

    size_m: tuple[float, float]
    texture: Texture = field(default_factory=Texture)
    pose: FloatArray = field(default_factory=_identity)
    sides: raycast.Sides = "both"

    def __post_init__(self) -> None:
        w, h = (float(x) for x in self.size_m)
        _check_positive(width=w, height=h)
        _check_sides(self.sides)
        object.__setattr__(self, "size_m", (w, h))
        object.__setattr__(self, "pose", check_pose(self.pose))

    @classmethod
    def from_corner(
        cls,
        origin: npt.ArrayLike,
        axis_s: npt.ArrayLike,
        axis_t: npt.ArrayLike,
        size_m: tuple[float, float],
        texture: Texture | None = None,
        sides: raycast.Sides = "both",
    ) -> Rectangle:
        """Build from a corner (3,), orthonormal in-plane axes ``s`` and ``t`` (3,) and a size in metres."""
        a = np.asarray(axis_s, dtype=np.float64).reshape(3)
        b = np.asarray(axis_t, dtype=np.float64).reshape(3)
        pose = np.eye(4)
        pose[:3, 0], pose[:3, 1], pose[:3, 2] = a, b, np.cross(a, b)
        pose[:3, 3] = np.asarray(origin, dtype=np.float64).reshape(3)
        return cls(size_m, texture or Texture(), pose, sides)

    @property
    def n_faces(self) -> int:
        return 1

    def texture_for(self, face: int) -> Texture:
        return self.texture

    def bounding_spheres_local(self) -> tuple[FloatArray, FloatArray]:
        w, h = self.size_m
        return raycast.box_spheres((0.0, 0.0, 0.0), (w, h, 0.0))

    def intersect_local(self, o: FloatArray, d: FloatArray, t_min: float) -> FloatArray:
        return raycast.intersect_rectangle(o, d, self.size_m[0], self.size_m[1], self.sides, t_min)

    def surface_local(self, p: FloatArray) -> tuple[FaceArray, FloatArray, FloatArray, FloatArray]:
        return raycast.surface_planar(p)


@dataclass(frozen=True)
class Disc(Primitive):
    """A disc of ``radius_m`` centred at the local origin in the local ``z = 0`` plane; coords ``(x, y)``."""

    radius_m: float
    texture: Texture = field(default_factory=Texture)
    pose: FloatArray = field(default_factory=_identity)
    sides: raycast.Sides = "both"

    def __post_init__(self) -> None:
        _check_positive(radius_m=self.radius_m)
        _check_sides(self.sides)
        object.__setattr__(self, "pose", check_pose(self.pose))

    @property
    def n_faces(self) -> int:
        return 1

    def texture_for(self, face: int) -> Texture:
        return self.texture

    def bounding_spheres_local(self) -> tuple[FloatArray, FloatArray]:
        return np.zeros((1, 3)), np.array([float(self.radius_m)])

    def intersect_local(self, o: FloatArray, d: FloatArray, t_min: float) -> FloatArray:
        return raycast.intersect_disc(o, d, self.radius_m, self.sides, t_min)

    def surface_local(self, p: FloatArray) -> tuple[FaceArray, FloatArray, FloatArray, FloatArray]:
        return raycast.surface_planar(p)


@dataclass(frozen=True)
class Box(Primitive):
    """The six faces of the box ``[0, sx] × [0, sy] × [0, sz]`` in its local frame.

    Face ``2i`` lies at ``x_i = 0``, face ``2i + 1`` at ``x_i = size_i``; see :mod:`thermomap.sim.raycast`
    for their surface coordinates. Seen from inside, a box is a room.

    Attributes
    ----------
    size_m
        ``(sx, sy, sz)`` in metres.
    textures
        One texture for every face, or six (in face order).
    pose
        (4, 4) ``T_world_local``.
    """

    size_m: tuple[float, float, float]
    textures: Texture | tuple[Texture, ...] = field(default_factory=Texture)
    pose: FloatArray = field(default_factory=_identity)

    def __post_init__(self) -> None:
        size = tuple(float(x) for x in self.size_m)
        if len(size) != 3:
            raise ValueError(f"size_m must hold 3 lengths, got {self.size_m!r}")
        _check_positive(sx=size[0], sy=size[1], sz=size[2])
        textures = (self.textures,) * 6 if isinstance(self.textures, Texture) else tuple(self.textures)
        if len(textures) != 6:
            raise ValueError(f"a box needs 1 or 6 textures, got {len(textures)}")
        object.__setattr__(self, "size_m", size)
        object.__setattr__(self, "textures", textures)
        object.__setattr__(self, "pose", check_pose(self.pose))

    @property
    def n_faces(self) -> int:
        return 6

    def texture_for(self, face: int) -> Texture:
        textures = self.textures
        assert isinstance(textures, tuple)
        return textures[face]

    def bounding_spheres_local(self) -> tuple[FloatArray, FloatArray]:
        return raycast.box_spheres((0.0, 0.0, 0.0), self.size_m)

    def intersect_local(self, o: FloatArray, d: FloatArray, t_min: float) -> FloatArray:
        return raycast.intersect_box(o, d, np.asarray(self.size_m), t_min)

    def surface_local(self, p: FloatArray) -> tuple[FaceArray, FloatArray, FloatArray, FloatArray]:
        return raycast.surface_box(p, np.asarray(self.size_m))


@dataclass(frozen=True)
class Cylinder(Primitive):
    """A finite cylinder about the local ``z`` axis, ``z ∈ [0, height_m]``, optionally closed by caps.

    Face 0 is the lateral surface with coords ``(r·φ, z)``; faces 1 and 2 are the caps at ``z = 0``
    and ``z = height_m`` with coords ``(x, y)``. ``cap_texture`` defaults to ``texture``.
    """

    radius_m: float
    height_m: float
    texture: Texture = field(default_factory=Texture)
    pose: FloatArray = field(default_factory=_identity)
    cap_texture: Texture | None = None
    caps: bool = True

    def __post_init__(self) -> None:
        _check_positive(radius_m=self.radius_m, height_m=self.height_m)
        object.__setattr__(self, "pose", check_pose(self.pose))

    @property
    def n_faces(self) -> int:
        return 3

    def texture_for(self, face: int) -> Texture:
        if face == 0 or self.cap_texture is None:
            return self.texture
        return self.cap_texture

    def bounding_spheres_local(self) -> tuple[FloatArray, FloatArray]:
        k = min(16, max(1, math.ceil(self.height_m / (2.0 * self.radius_m))))
        z = self.height_m * (np.arange(k) + 0.5) / k
        centres = np.column_stack([np.zeros(k), np.zeros(k), z])
        return centres, np.full(k, math.hypot(self.radius_m, self.height_m / (2 * k)))

    def intersect_local(self, o: FloatArray, d: FloatArray, t_min: float) -> FloatArray:
        return raycast.intersect_cylinder(o, d, self.radius_m, self.height_m, self.caps, t_min)

    def surface_local(self, p: FloatArray) -> tuple[FaceArray, FloatArray, FloatArray, FloatArray]:
        return raycast.surface_cylinder(p, self.radius_m, self.height_m)


@dataclass(frozen=True)
class Group:
    """Primitives placed together: a target, a piece of furniture. ``pose`` is applied to every member.

    ``group.placed(T)`` puts the same object at another pose without rebuilding it.
    """

    members: tuple[Primitive | Group, ...]
    pose: FloatArray = field(default_factory=_identity)

    def __post_init__(self) -> None:
        object.__setattr__(self, "members", tuple(self.members))
        object.__setattr__(self, "pose", check_pose(self.pose))

    def flatten(self) -> list[Primitive]:
        """Return the members with the group pose composed into theirs."""
        out: list[Primitive] = []
        for member in self.members:
            if isinstance(member, Group):
                out.extend(m.placed(self.pose @ m.pose) for m in member.flatten())
            else:
                out.append(member.placed(self.pose @ member.pose))
        return out

    def placed(self, pose: PoseLike) -> Group:
        """Return the group at another pose ``T_world_group``."""
        return Group(self.members, check_pose(pose))

    def moved(self, T_world_world: PoseLike) -> Group:
        """Return the group moved rigidly: its pose becomes ``T_world_world @ pose``."""
        return Group(self.members, check_pose(T_world_world) @ self.pose)


# ----------------------------------------------------------------------------------------------- casting


@dataclass(frozen=True)
class Hits:
    """Nearest intersections of N rays with a scene.

    Attributes
    ----------
    t
        (N,) distance along the (unit) ray in metres; inf where nothing is hit.
    primitive_id
        (N,) index into ``Scene.primitives``; -1 where nothing is hit.
    face_id
        (N,) face of that primitive; -1 where nothing is hit.
    point
        (N, 3) world hit points in metres; NaN where nothing is hit.
    normal
        (N, 3) unit surface normals turned to face the incoming ray; NaN where nothing is hit.
    material_id
        (N,) index into ``Scene.materials``; -1 where nothing is hit.
    temperature_k
        (N,) true surface temperature in kelvin; NaN where nothing is hit.
    surface_coords
        (N, 2) surface coordinates ``(s, t)`` in metres; NaN where nothing is hit.
    """

    t: FloatArray
    primitive_id: IntArray
    face_id: npt.NDArray[np.int8]
    point: FloatArray
    normal: FloatArray
    material_id: IntArray
    temperature_k: FloatArray
    surface_coords: FloatArray

    @property
    def hit(self) -> BoolArray:
        """(N,) True where a surface was hit."""
        return np.asarray(np.isfinite(self.t), dtype=np.bool_)

    def __len__(self) -> int:
        return int(self.t.shape[0])

    @classmethod
    def concatenate(cls, parts: Sequence[Hits]) -> Hits:
        """Join the hits of consecutive ray batches (keeping the (N, k) arrays transposed views)."""

        def cat(name: str) -> npt.NDArray[np.generic]:
            arrays = [getattr(p, name) for p in parts]
            if arrays[0].ndim == 2:
                return np.asarray(np.concatenate([a.T for a in arrays], axis=1).T)
            return np.asarray(np.concatenate(arrays))

        return cls(*(cat(f.name) for f in dataclasses.fields(cls)))  # type: ignore[arg-type]


def check_rays(origins: npt.ArrayLike, directions: npt.ArrayLike) -> tuple[FloatArray, FloatArray]:
    """Validate rays; return origins (3, N) or (3, 1) and unit directions (3, N), coordinate-major.

    Raises
    ------
    ValueError
        If ``directions`` is not (N, 3), ``origins`` is neither (3,) nor (N, 3), or a direction is
        zero or not finite.
    """
    d = np.asarray(directions, dtype=np.float64)
    if d.ndim != 2 or d.shape[1] != 3:
        raise ValueError(f"directions must have shape (N, 3), got {d.shape}")
    o = np.asarray(origins, dtype=np.float64)
    if o.shape == (3,):
        o_cm = np.ascontiguousarray(o.reshape(3, 1))
    elif o.shape == d.shape:
        o_cm = np.ascontiguousarray(o.T)
    else:
        raise ValueError(f"origins must have shape (3,) or {d.shape} like directions, got {o.shape}")
    norm = np.linalg.norm(d, axis=1)
    if not np.all(np.isfinite(norm) & (norm > 0)) or not np.all(np.isfinite(o)):
        raise ValueError("ray directions must be finite and non-zero, origins finite")
    return o_cm, np.ascontiguousarray((d / norm[:, None]).T)


class Scene:
    """Textured primitives, an ambient temperature and a material table.

    Parameters
    ----------
    primitives
        Primitives and groups; groups are flattened, so ``primitive_id`` indexes :attr:`primitives`.
    ambient_temperature_k
        Black-body temperature seen by rays that leave the scene (sky, far surroundings), kelvin.
    materials
        The table textures index into.
    """

    def __init__(
        self,
        primitives: Iterable[Primitive | Group],
        ambient_temperature_k: float = 293.15,
        materials: Sequence[Material] = DEFAULT_MATERIALS,
    ) -> None:
        flat: list[Primitive] = []
        for item in primitives:
            if isinstance(item, Group):
                flat.extend(item.flatten())
            elif isinstance(item, Primitive):
                flat.append(item)
            else:
                raise TypeError(f"scene members must be primitives or groups, got {type(item).__name__}")
        if not (math.isfinite(ambient_temperature_k) and ambient_temperature_k > 0):
            raise ValueError(f"ambient_temperature_k must be positive, got {ambient_temperature_k!r}")
        if not materials:
            raise ValueError("a scene needs at least one material")
        self.primitives: tuple[Primitive, ...] = tuple(flat)
        self.ambient_temperature_k = float(ambient_temperature_k)
        self.materials: tuple[Material, ...] = tuple(materials)
        self._rotation = [p.pose[:3, :3] for p in flat]
        self._translation = [p.pose[:3, 3:4] for p in flat]
        self._aligned = [bool(np.array_equal(R, np.eye(3))) for R in self._rotation]
        spheres = [p.bounding_spheres_local() for p in flat]
        self._sphere_centres = [
            c @ R.T + t[:, 0] for R, t, (c, _) in zip(self._rotation, self._translation, spheres, strict=True)
        ]
        self._sphere_radii = [np.asarray(r, dtype=np.float64) for _, r in spheres]
        self._all_centres = np.concatenate(self._sphere_centres) if flat else np.zeros((0, 3))
        self._all_radii = np.concatenate(self._sphere_radii) if flat else np.zeros(0)
        counts = [len(r) for r in self._sphere_radii]
        self._starts = np.concatenate([[0], np.cumsum(counts)[:-1]]).astype(np.intp)
        planar = [i for i, p in enumerate(flat) if isinstance(p, (Rectangle, Disc))]
        self._planar = np.array(planar, dtype=np.intp)
        self._plane_normals = np.array([flat[i].pose[:3, 2] for i in planar]).reshape(-1, 3)
        self._plane_points = np.array([flat[i].pose[:3, 3] for i in planar]).reshape(-1, 3)

    def __repr__(self) -> str:
        return (
            f"Scene({len(self.primitives)} primitives, ambient {self.ambient_temperature_k:.2f} K, "
            f"{len(self.materials)} materials)"
        )

    def with_primitives(self, primitives: Iterable[Primitive | Group]) -> Scene:
        """Return a scene with other primitives and the same ambient temperature and materials."""
        return Scene(primitives, self.ambient_temperature_k, self.materials)

    def cast(
        self,
        origins: npt.ArrayLike,
        directions: npt.ArrayLike,
        *,
        t_min_m: float = 0.0,
        packet_size: int = 256,
    ) -> Hits:
        """Return the nearest hit of every ray.

        Parameters
        ----------
        origins
            (N, 3) ray origins in world metres, or (3,) for rays sharing one origin.
        directions
            (N, 3) directions (normalised here).
        t_min_m
            Hits at or closer than this distance are ignored (use a small value for rays that start
            on a surface).
        packet_size
            Rays are culled in consecutive groups of this size; order rays coherently (image tiles)
            for speed. The result does not depend on it.

        Returns
        -------
        Hits
            Nearest intersections; normals face the incoming rays.
        """
        o, d = check_rays(origins, directions)
        return self.cast_columns(o, d, t_min_m=t_min_m, packet_size=packet_size)

    def cast_columns(
        self, origins: FloatArray, directions: FloatArray, *, t_min_m: float = 0.0, packet_size: int = 256
    ) -> Hits:
        """:meth:`cast` for coordinate-major rays, without validation (the renderers' fast path).

        Parameters
        ----------
        origins
            (3, N) origins, or (3, 1) for rays sharing one origin, world metres.
        directions
            (3, N) *unit* directions.

        Returns
        -------
        Hits
            As :meth:`cast`; its (N, k) arrays are transposed views of C-contiguous (k, N) arrays,
            so ``hits.point.T`` is coordinate-major again without a copy.
        """
        o, d = origins, directions
        n = d.shape[1]
        best_t = np.full(n, np.inf)
        best_id = np.full(n, -1, dtype=np.intp)
        if n and self.primitives:
            bounds = raycast.packet_bounds(o, d, min(n, max(1, int(packet_size))))
            shared_origin = o.shape[1] == 1
            candidates = raycast.packets_near_spheres(
                bounds, self._all_centres, self._all_radii, self._starts
            )
            if self._planar.size:
                crossing = raycast.packets_crossing_planes(bounds, self._plane_normals, self._plane_points)
                candidates[:, self._planar] &= crossing
            for pid, prim in enumerate(self.primitives):
                packets = candidates[:, pid]
                if not packets.any():
                    continue
                idx = bounds.ray_indices(packets) if packets.mean() < _GATHER_BELOW else slice(None)
                if isinstance(idx, slice):
                    o_l, d_l = self._to_local(pid, o, d)
                    t = prim.intersect_local(o_l, d_l, t_min_m)
                    closer = t < best_t
                    np.copyto(best_t, t, where=closer)
                    best_id[closer] = pid
                else:
                    o_sel = o if shared_origin else np.take(o, idx, axis=1)
                    o_l, d_l = self._to_local(pid, o_sel, np.take(d, idx, axis=1))
                    t = prim.intersect_local(o_l, d_l, t_min_m)
                    closer = t < np.take(best_t, idx)
                    win = idx[closer]
                    best_t[win] = t[closer]
                    best_id[win] = pid
        return self._assemble(o, d, best_t, best_id)

    def _to_local(self, pid: int, o: FloatArray, d: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Points ``o`` and directions ``d`` (3, M) in the local frame of primitive ``pid``."""
        o_rel = o - self._translation[pid]
        if self._aligned[pid]:
            return o_rel, d
        R_t = self._rotation[pid].T
        return R_t @ o_rel, R_t @ d

    def _assemble(self, o: FloatArray, d: FloatArray, t: FloatArray, pid: IntArray) -> Hits:
        n = t.shape[0]
        hit = np.isfinite(t)
        face = np.full(n, -1, dtype=np.int8)
        normal = np.full((3, n), np.nan)
        coords = np.full((2, n), np.nan)
        material = np.full(n, -1, dtype=np.intp)
        temperature = np.full(n, np.nan)
        point = o + np.where(hit, t, np.nan) * d
        if hit.any():
            small = pid.astype(np.int16) if len(self.primitives) < 32767 else pid  # radix sort
            order = np.argsort(small, kind="stable")
            bounds = np.searchsorted(pid, np.arange(len(self.primitives) + 1), sorter=order)
            for prim_id in range(len(self.primitives)):
                idx = order[bounds[prim_id] : bounds[prim_id + 1]]
                if idx.size:
                    self._surface(prim_id, idx, point, d, face, normal, coords, material, temperature)
        return Hits(t, pid, face, point.T, normal.T, material, temperature, coords.T)

    def _surface(
        self,
        pid: int,
        idx: IntArray,
        point: FloatArray,
        d: FloatArray,
        face: FaceArray,
        normal: FloatArray,
        coords: FloatArray,
        material: IntArray,
        temperature: FloatArray,
    ) -> None:
        prim = self.primitives[pid]
        d_sel = np.take(d, idx, axis=1)
        p_local, _ = self._to_local(pid, np.take(point, idx, axis=1), d_sel[:, :0])
        faces, s, tt, n_local = prim.surface_local(p_local)
        n_world = n_local if self._aligned[pid] else self._rotation[pid] @ n_local
        n_world *= np.where(np.einsum("ij,ij->j", n_world, d_sel) > 0, -1.0, 1.0)
        normal[:, idx] = n_world
        coords[0, idx] = s
        coords[1, idx] = tt
        face[idx] = faces
        for f in range(prim.n_faces):
            m = faces == f if prim.n_faces > 1 else slice(None)
            sub = idx[m]
            if sub.size == 0:
                continue
            texture = prim.texture_for(f)
            mat = texture.material_at(s[m], tt[m])
            if mat.min() < 0 or mat.max() >= len(self.materials):
                raise ValueError(
                    f"primitive {pid} face {f}: material index out of range [0, {len(self.materials)}), "
                    f"got values in [{mat.min()}, {mat.max()}]"
                )
            temps = texture.temperature_at(s[m], tt[m])
            if not np.all(temps > 0):  # also catches NaN
                raise ValueError(f"primitive {pid} face {f}: surface temperatures must be positive kelvin")
            material[sub] = mat
            temperature[sub] = temps
