"""Scene primitives: rectangles, discs, boxes and cylinders with a pose and a texture per face, and groups.

Each primitive has a 4×4 pose ``T_world_local`` and one :class:`~thermomap.sim.textures.Texture`
per face. It knows its bounding spheres (for packet culling), intersects rays in its local frame and
gives the face, surface coordinates and outward normal at local hit points, through the kernels of
:mod:`thermomap.sim.raycast` (which also describes the local frames and surface coordinates). A
:class:`Group` places several primitives together and is flattened by the scene.
"""

from __future__ import annotations

import dataclasses
import math
from abc import ABC, abstractmethod
from dataclasses import dataclass, field
from typing import TypeVar

import numpy as np
import numpy.typing as npt

from thermomap.sim import raycast
from thermomap.sim.poses import PoseLike, check_pose
from thermomap.sim.textures import Texture

__all__ = ["Box", "Cylinder", "Disc", "Group", "PlanarPrimitive", "Primitive", "Rectangle"]

FloatArray = npt.NDArray[np.float64]
FaceArray = npt.NDArray[np.int8]
P = TypeVar("P", bound="Primitive")


def _identity() -> FloatArray:
    return np.eye(4)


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
    def intersect_local(self, origins: FloatArray, directions: FloatArray, t_min: float) -> FloatArray:
        """Ray parameters (M,), inf on a miss or at ``t <= t_min``, of local rays ``origins`` (3, M or 1), ``directions`` (3, M)."""

    @abstractmethod
    def surface_local(self, points: FloatArray) -> tuple[FaceArray, FloatArray, FloatArray, FloatArray]:
        """Face, surface coordinates ``s``, ``t`` (M,) and outward normals (3, M) at local hit points (3, M)."""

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


class PlanarPrimitive(Primitive):
    """A primitive with a single face in its local ``z = 0`` plane: normal ``+z``, coords ``(x, y)``.

    The scene also culls ray packets against the plane of such primitives
    (:func:`~thermomap.sim.raycast.packets_crossing_planes`).
    """

    texture: Texture
    sides: raycast.Sides

    @property
    def n_faces(self) -> int:
        return 1

    def texture_for(self, face: int) -> Texture:
        return self.texture

    def surface_local(self, points: FloatArray) -> tuple[FaceArray, FloatArray, FloatArray, FloatArray]:
        return raycast.surface_planar(points)


@dataclass(frozen=True)
class Rectangle(PlanarPrimitive):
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

    def bounding_spheres_local(self) -> tuple[FloatArray, FloatArray]:
        w, h = self.size_m
        return raycast.box_spheres((0.0, 0.0, 0.0), (w, h, 0.0))

    def intersect_local(self, origins: FloatArray, directions: FloatArray, t_min: float) -> FloatArray:
        return raycast.intersect_rectangle(
            origins, directions, self.size_m[0], self.size_m[1], self.sides, t_min
        )


@dataclass(frozen=True)
class Disc(PlanarPrimitive):
    """A disc of ``radius_m`` centred at the local origin in the local ``z = 0`` plane; coords ``(x, y)``."""

    radius_m: float
    texture: Texture = field(default_factory=Texture)
    pose: FloatArray = field(default_factory=_identity)
    sides: raycast.Sides = "both"

    def __post_init__(self) -> None:
        _check_positive(radius_m=self.radius_m)
        _check_sides(self.sides)
        object.__setattr__(self, "pose", check_pose(self.pose))

    def bounding_spheres_local(self) -> tuple[FloatArray, FloatArray]:
        return np.zeros((1, 3)), np.array([float(self.radius_m)])

    def intersect_local(self, origins: FloatArray, directions: FloatArray, t_min: float) -> FloatArray:
        return raycast.intersect_disc(origins, directions, self.radius_m, self.sides, t_min)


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

    def intersect_local(self, origins: FloatArray, directions: FloatArray, t_min: float) -> FloatArray:
        return raycast.intersect_box(origins, directions, np.asarray(self.size_m), t_min)

    def surface_local(self, points: FloatArray) -> tuple[FaceArray, FloatArray, FloatArray, FloatArray]:
        return raycast.surface_box(points, np.asarray(self.size_m))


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

    def intersect_local(self, origins: FloatArray, directions: FloatArray, t_min: float) -> FloatArray:
        return raycast.intersect_cylinder(origins, directions, self.radius_m, self.height_m, self.caps, t_min)

    def surface_local(self, points: FloatArray) -> tuple[FaceArray, FloatArray, FloatArray, FloatArray]:
        return raycast.surface_cylinder(points, self.radius_m, self.height_m)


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
