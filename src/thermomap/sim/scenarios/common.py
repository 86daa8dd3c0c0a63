"""Building blocks shared by the scenarios: target primitives, rooms, pose timelines, frame rendering."""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import cv2
import numpy as np
import numpy.typing as npt

from thermomap.camera import CameraModel, Intrinsics, camera_from_intrinsics
from thermomap.geometry import Transform, so3_exp
from thermomap.radiometry import counts_from_kelvin
from thermomap.sim.materials import DEFAULT_MATERIALS, material_index
from thermomap.sim.parallel import parallel_map
from thermomap.sim.primitives import Primitive, Rectangle
from thermomap.sim.rig import Rig
from thermomap.sim.scene import Scene
from thermomap.sim.textures import Texture
from thermomap.sim.thermal import RenderResult, render_thermal
from thermomap.targets import MarkedPlateTarget, PlateTarget, Target, TrihedronTarget
from thermomap.types import ThermalFrame

__all__ = [
    "MATERIAL",
    "PoseTimeline",
    "Room",
    "noisy_frame",
    "target_primitives",
]

FloatArray = npt.NDArray[np.float64]

MATERIAL = {m.name: material_index(DEFAULT_MATERIALS, m.name) for m in DEFAULT_MATERIALS}


def _painted_texture(
    painted: Callable[[FloatArray], npt.NDArray[np.bool_]],
    paint: int,
    base: int,
    temperature_k: float,
    paint_temperature_k: float | None = None,
) -> Texture:
    def mask_at(s: FloatArray, t: FloatArray) -> npt.NDArray[np.bool_]:
        return painted(np.column_stack([np.ravel(s), np.ravel(t)])).reshape(np.shape(s))

    def material(s: FloatArray, t: FloatArray) -> npt.NDArray[np.intp]:
        return np.where(mask_at(s, t), paint, base).astype(np.intp)

    if paint_temperature_k is None:
        return Texture(material, temperature_k)
    hot = float(paint_temperature_k)

    def temperature(s: FloatArray, t: FloatArray) -> FloatArray:
        return np.where(mask_at(s, t), hot, temperature_k)

    return Texture(material, temperature)


def target_primitives(
    target: Target,
    T_world_target: Transform,
    temperature_k: float,
    paint_temperature_k: float | None = None,
) -> list[Primitive]:
    """The target's faces as scene primitives, placed at ``T_world_target``.

    Plate and trihedron: heated high-emissivity PVC with a low-emissivity aluminium-paint pattern
    (``polarity: hot`` swaps the two). Marked plate: bare aluminium with high-emissivity duct-tape
    markers and shapes. ``paint_temperature_k`` gives the pattern its own temperature (tape on a
    heated plate is a little cooler than the plate); by default it is the plate's.
    """
    R, t = T_world_target.R, T_world_target.t
    if isinstance(target, PlateTarget | MarkedPlateTarget):
        if isinstance(target, MarkedPlateTarget):
            paint, base = MATERIAL["duct_tape"], MATERIAL["bare_aluminium"]
        else:
            paint, base = MATERIAL["aluminium_paint"], MATERIAL["pvc"]
            if target.pattern.polarity == "hot":
                paint, base = base, paint
        texture = _painted_texture(target.painted_mask, paint, base, temperature_k, paint_temperature_k)
        return [Rectangle.from_corner(t, R[:, 0], R[:, 1], target.plate_size_m, texture)]
    if isinstance(target, TrihedronTarget):
        paint, base = MATERIAL["aluminium_paint"], MATERIAL["pvc"]
        if target.pattern.polarity == "hot":
            paint, base = base, paint
        texture = _painted_texture(target.pattern.painted_mask, paint, base, temperature_k)
        faces: list[Primitive] = []
        for face in range(3):
            T_face = T_world_target @ Transform.from_matrix(target.face_transform(face))
            size = (target.face_size_m, target.face_size_m)
            faces.append(Rectangle.from_corner(T_face.t, T_face.R[:, 0], T_face.R[:, 1], size, texture))
        return faces
    raise TypeError(f"no primitives for target {type(target).__name__}")


@dataclass(frozen=True)
class Room:
    """An axis-aligned room in the world frame (world = the LiDAR frame of the rig at rest).

    ``x`` from ``x_min`` to ``x_max``, ``y`` from ``y_min`` to ``y_max``, floor at ``floor_z`` and
    ceiling at ``ceiling_z``; walls, floor and ceiling are painted (ε ≈ 0.95) at ``temperature_k``.
    """

    x_min: float = -3.0
    x_max: float = 7.5
    y_min: float = -4.0
    y_max: float = 4.0
    floor_z: float = -0.75
    ceiling_z: float = 2.4
    temperature_k: float = 295.0
    floor_temperature_k: float = 294.0

    def primitives(self) -> list[Primitive]:
        wall = Texture(MATERIAL["wall_paint"], self.temperature_k)
        floor = Texture(MATERIAL["wall_paint"], self.floor_temperature_k)
        x0, x1, y0, y1, z0, z1 = self.x_min, self.x_max, self.y_min, self.y_max, self.floor_z, self.ceiling_z
        ex, ey, ez = np.eye(3)
        return [
            Rectangle.from_corner([x0, y0, z0], ex, ey, (x1 - x0, y1 - y0), floor),  # floor
            Rectangle.from_corner([x0, y0, z1], ex, ey, (x1 - x0, y1 - y0), wall),  # ceiling
            Rectangle.from_corner([x1, y0, z0], ey, ez, (y1 - y0, z1 - z0), wall),  # front wall
            Rectangle.from_corner([x0, y0, z0], ey, ez, (y1 - y0, z1 - z0), wall),  # back wall
            Rectangle.from_corner([x0, y0, z0], ex, ez, (x1 - x0, z1 - z0), wall),  # right wall
            Rectangle.from_corner([x0, y1, z0], ex, ez, (x1 - x0, z1 - z0), wall),  # left wall
        ]


def _smoothstep(x: float) -> float:
    x = min(max(x, 0.0), 1.0)
    return x * x * (3.0 - 2.0 * x)


@dataclass(frozen=True)
class PoseTimeline:
    """Static poses held for ``hold_s`` each, joined by smooth moves of ``move_s``.

    Time 0 is the start of the first hold. During a move the pose follows the SE(3) geodesic with a
    smoothstep profile (zero velocity at both ends), as a person carrying a target would.
    """

    poses: Sequence[Transform]
    hold_s: float
    move_s: float

    @property
    def duration_s(self) -> float:
        n = len(self.poses)
        return n * self.hold_s + (n - 1) * self.move_s

    def at(self, t_s: float) -> tuple[Transform, int]:
        """Pose at time ``t_s`` and the index of the static pose (-1 while moving)."""
        period = self.hold_s + self.move_s
        i = min(int(t_s // period), len(self.poses) - 1)
        local = t_s - i * period
        if local <= self.hold_s or i == len(self.poses) - 1:
            return self.poses[i], i
        alpha = _smoothstep((local - self.hold_s) / self.move_s)
        return self.poses[i].interpolate(self.poses[i + 1], alpha), -1

    def static_intervals_s(self) -> list[tuple[float, float]]:
        period = self.hold_s + self.move_s
        return [(i * period, i * period + self.hold_s) for i in range(len(self.poses))]


def random_rotation(rng: np.random.Generator, max_deg: Sequence[float]) -> FloatArray:
    """Rotation about the local x, y, z axes by uniform angles within ``±max_deg``."""
    angles = np.deg2rad([rng.uniform(-m, m) for m in max_deg])
    return (
        so3_exp(np.array([angles[0], 0, 0]))
        @ so3_exp(np.array([0, angles[1], 0]))
        @ so3_exp(np.array([0, 0, angles[2]]))
    )


def render(
    scene: Scene,
    camera: CameraModel,
    rig: Rig,
    T_world_cam: Transform,
    rng: np.random.Generator,
    *,
    fast: bool = False,
) -> RenderResult:
    """Noiseless-and-noisy render of one frame with the rig's camera settings.

    ``fast`` renders one sample per pixel (moving frames, whose detail the motion smears anyway).
    """
    return render_thermal(
        scene,
        camera,
        T_world_cam.matrix,
        rig.constants,
        rng,
        supersample=1 if fast else rig.supersample,
        blur_sigma_px=rig.blur_sigma_px,
        netd_k=rig.netd_k,
        kelvin_per_count=rig.kelvin_per_count,
    )


def render_sequence(
    poses: Sequence[tuple[Transform, int]],
    scene_at: Callable[[Transform], Scene],
    camera_at: Callable[[Transform], Transform],
    rig: Rig,
    progress: Callable[[int, int], None] | None = None,
) -> list[FloatArray]:
    """Noiseless apparent-temperature images for a sequence of ``(T_target_or_rig, static_index)``.

    Static frames (index >= 0) are rendered once per index at full quality and shared; moving
    frames are rendered at half resolution without supersampling and upsampled, which stands in
    for the smear of a moving microbolometer (time constant ~10 ms). Renders run on all cores.
    """
    intr = rig.intrinsics
    camera = camera_from_intrinsics(intr)
    half_camera = camera_from_intrinsics(half_resolution(intr))
    jobs: list[tuple[Transform, bool]] = []
    job_of_static: dict[int, int] = {}
    job_of_frame: list[int] = []
    for T, index in poses:
        if index >= 0 and index in job_of_static:
            job_of_frame.append(job_of_static[index])
            continue
        if index >= 0:
            job_of_static[index] = len(jobs)
        job_of_frame.append(len(jobs))
        jobs.append((T, index < 0))

    def job(i: int) -> FloatArray:
        T, fast = jobs[i]
        rng = np.random.default_rng(i)  # only the renderer's own noisy image uses it; we add noise later
        if not fast:
            return render(scene_at(T), camera, rig, camera_at(T), rng).apparent_k
        small = render(scene_at(T), half_camera, rig, camera_at(T), rng, fast=True).apparent_k
        return np.asarray(cv2.resize(small, (intr.width, intr.height), interpolation=cv2.INTER_LINEAR))

    rendered = parallel_map(job, len(jobs), progress=progress)
    return [rendered[j] for j in job_of_frame]


def noisy_frame(apparent_k: FloatArray, rig: Rig, stamp_ns: int, rng: np.random.Generator) -> ThermalFrame:
    """A fresh ``mono16`` frame from a noiseless apparent-temperature image: NETD noise, quantisation."""
    noisy = apparent_k + rng.normal(0.0, rig.netd_k, apparent_k.shape)
    counts = counts_from_kelvin(noisy, rig.kelvin_per_count)
    return ThermalFrame(counts, "mono16", stamp_ns, rig.image_frame_id, rig.kelvin_per_count)


def half_resolution(intr: Intrinsics) -> Intrinsics:
    """The same lens on a sensor of half the resolution (pixel-centre convention kept)."""
    K = intr.K.copy()
    K[:2, :] /= 2.0
    K[0, 2] = (intr.K[0, 2] + 0.5) / 2 - 0.5
    K[1, 2] = (intr.K[1, 2] + 0.5) / 2 - 0.5
    return Intrinsics(intr.model, K, intr.dist, intr.width // 2, intr.height // 2)


def look_rotation(forward: FloatArray, down_hint: FloatArray) -> FloatArray:
    """Rotation whose z axis is ``forward`` and whose y axis is as close as possible to ``down_hint``."""
    z = forward / np.linalg.norm(forward)
    x = np.cross(down_hint, z)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    return np.column_stack([x, y, z])


def elevation_deg(points_lidar: FloatArray) -> FloatArray:
    return np.rad2deg(np.arctan2(points_lidar[:, 2], np.hypot(points_lidar[:, 0], points_lidar[:, 1])))


def rings_between(lo_deg: float, hi_deg: float) -> int:
    """VLP-16 rings (every 2° from −15° to +15°) with elevation strictly inside (lo, hi)."""
    rings = np.arange(-15.0, 15.1, 2.0)
    return int(np.count_nonzero((rings > lo_deg) & (rings < hi_deg)))


def in_image(camera: CameraModel, points_cam: FloatArray, margin_px: float) -> bool:
    uv, valid = camera.project(points_cam)
    return bool(valid.all() and camera.in_image(uv, margin_px=margin_px).all())


def angle_deg(a: FloatArray, b: FloatArray) -> float:
    c = float(np.dot(a, b) / (np.linalg.norm(a) * np.linalg.norm(b)))
    return math.degrees(math.acos(min(1.0, max(-1.0, c))))
