"""The scene container and its exact, vectorised nearest-hit ray casting.

A scene is a list of primitives (:mod:`thermomap.sim.primitives`: :class:`Rectangle`,
:class:`Disc`, :class:`Box`, :class:`Cylinder`, possibly nested in :class:`Group`), an ambient
temperature (what rays that escape the scene see) and a material table.

:meth:`Scene.cast` loops over primitives, never over rays: each primitive is intersected with all
candidate rays at once (rays are culled in packets, see :func:`~thermomap.sim.raycast.packet_bounds`),
then surface coordinates, normals and textures are evaluated once per winning ray.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from thermomap.sim import raycast
from thermomap.sim.materials import DEFAULT_MATERIALS, Material
from thermomap.sim.primitives import Group, PlanarPrimitive, Primitive

__all__ = ["Hits", "Scene", "check_rays"]

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.intp]
BoolArray = npt.NDArray[np.bool_]
FaceArray = npt.NDArray[np.int8]
_GATHER_BELOW = 0.6  # candidate fraction below which rays are gathered rather than all tested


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
        planar = [i for i, p in enumerate(flat) if isinstance(p, PlanarPrimitive)]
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

    def _to_local(
        self, primitive_id: int, points: FloatArray, directions: FloatArray
    ) -> tuple[FloatArray, FloatArray]:
        """World ``points`` and ``directions`` (3, M) in the local frame of primitive ``primitive_id``."""
        relative = points - self._translation[primitive_id]
        if self._aligned[primitive_id]:
            return relative, directions
        R_t = self._rotation[primitive_id].T
        return R_t @ relative, R_t @ directions

    def _assemble(
        self, origins: FloatArray, directions: FloatArray, t: FloatArray, primitive_ids: IntArray
    ) -> Hits:
        """The hits of rays (3, N) whose nearest intersections are at ``t`` (N,) on ``primitive_ids`` (N,)."""
        n = t.shape[0]
        hit = np.isfinite(t)
        face = np.full(n, -1, dtype=np.int8)
        normal = np.full((3, n), np.nan)
        coords = np.full((2, n), np.nan)
        material = np.full(n, -1, dtype=np.intp)
        temperature = np.full(n, np.nan)
        point = origins + np.where(hit, t, np.nan) * directions
        if hit.any():
            small = (
                primitive_ids.astype(np.int16) if len(self.primitives) < 32767 else primitive_ids
            )  # radix sort
            order = np.argsort(small, kind="stable")
            bounds = np.searchsorted(primitive_ids, np.arange(len(self.primitives) + 1), sorter=order)
            for prim_id in range(len(self.primitives)):
                rays = order[bounds[prim_id] : bounds[prim_id + 1]]
                if rays.size:
                    self._surface(
                        prim_id, rays, point, directions, face, normal, coords, material, temperature
                    )
        return Hits(t, primitive_ids, face, point.T, normal.T, material, temperature, coords.T)

    def _surface(
        self,
        primitive_id: int,
        rays: IntArray,
        points: FloatArray,
        directions: FloatArray,
        face: FaceArray,
        normal: FloatArray,
        coords: FloatArray,
        material: IntArray,
        temperature: FloatArray,
    ) -> None:
        """Fill face, normal, coords, material and temperature of the ``rays`` (M,) that hit ``primitive_id``.

        ``points`` (3, N) are the world hit points and ``directions`` (3, N) the rays' unit directions;
        the normals are turned to face the incoming rays.
        """
        prim = self.primitives[primitive_id]
        d_sel = np.take(directions, rays, axis=1)
        p_local, _ = self._to_local(primitive_id, np.take(points, rays, axis=1), d_sel[:, :0])
        faces, s, tt, n_local = prim.surface_local(p_local)
        n_world = n_local if self._aligned[primitive_id] else self._rotation[primitive_id] @ n_local
        n_world *= np.where(np.einsum("ij,ij->j", n_world, d_sel) > 0, -1.0, 1.0)
        normal[:, rays] = n_world
        coords[0, rays] = s
        coords[1, rays] = tt
        face[rays] = faces
        for f in range(prim.n_faces):
            m = faces == f if prim.n_faces > 1 else slice(None)
            sub = rays[m]
            if sub.size == 0:
                continue
            texture = prim.texture_for(f)
            mat = texture.material_at(s[m], tt[m])
            if mat.min() < 0 or mat.max() >= len(self.materials):
                raise ValueError(
                    f"primitive {primitive_id} face {f}: material index out of range [0, {len(self.materials)}), "
                    f"got values in [{mat.min()}, {mat.max()}]"
                )
            temps = texture.temperature_at(s[m], tt[m])
            if not np.all(temps > 0):  # also catches NaN
                raise ValueError(
                    f"primitive {primitive_id} face {f}: surface temperatures must be positive kelvin"
                )
            material[sub] = mat
            temperature[sub] = temps
