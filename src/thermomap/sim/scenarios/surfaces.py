"""Scenarios ``reflection`` and ``emissivity``: a heated, low-emissivity aluminium plate seen from many angles.

The plate (``marked_plate`` target) is bare rolled aluminium (ε ≈ 0.04 along the normal) carrying
four high-emissivity duct-tape corner markers (for registration) and taped shapes (a triangle, a
square and a circle, as in the seed's Fig. 7/16). It stands 2.5 m in front of the rig's start,
facing it, in a room whose walls, floor and ceiling are at a uniform ambient.

``reflection``: a can of hot water (~350 K) stands in the plate's specular direction; the camera
moves sideways and turns to keep the plate in view, so the can's reflection slides over the plate.
Truth: per frame the reflection-free image (the same frame rendered without the can) and the
reflection mask (where the can changes the apparent temperature by more than ``mask_threshold_k``).

``emissivity``: no can; the camera circles the plate at 1.5 m so that the viewing angle grows from
~0° to ~70° over ``frames`` frames. Truth: the plate-frame material and temperature rasters, the
per-frame camera poses and viewing angles at the plate centre.

``reflection-fine``: a deliberately different reflection recording: a landscape plate with five larger
markers in another layout and finely textured tape (stripes 8 mm wide, printed block letters of
6 mm strokes, :func:`fine_marked_plate`); the camera approaches the plate while sliding sideways, so
the reflections change size, and besides the hot can a cold bottle (~255 K, as a cold window or sky
would be) is mirrored in the metal: a cold reflection. Truth as for ``reflection`` (the clean frame is
rendered without either object).

Both record the LiDAR (10 Hz) as well, so the plate plane can come from the 3D data.
"""

from __future__ import annotations

import math
import re
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from thermomap.camera import camera_from_intrinsics
from thermomap.geometry import Transform
from thermomap.sim.lidar import VLP16
from thermomap.sim.materials import DEFAULT_MATERIALS, Material
from thermomap.sim.parallel import parallel_map
from thermomap.sim.primitives import Cylinder, Primitive
from thermomap.sim.recording import Recording
from thermomap.sim.rig import Lens, Rig, lens_intrinsics, random_T_cam_lidar
from thermomap.sim.scenarios.common import (
    MATERIAL,
    Room,
    look_rotation,
    noisy_frame,
    render,
    target_primitives,
)
from thermomap.sim.scene import Scene
from thermomap.sim.textures import Texture
from thermomap.targets import CircleShape, MarkedPlateTarget, PolygonShape

__all__ = ["Orbit", "SurfaceOptions", "fine_marked_plate", "marked_plate", "simulate_surfaces"]

PLATE_CENTRE_WORLD = np.array([2.5, 0.0, 0.3])


@dataclass(frozen=True)
class SurfaceOptions:
    lens: Lens = "smokebot"
    frames: int = 60
    plate_temperature_k: float = 317.0
    tape_temperature_k: float = 316.0
    ambient_k: float = 295.0
    can_temperature_k: float = 350.0
    max_angle_deg: float = 70.0
    mask_threshold_k: float = 0.25
    cold_temperature_k: float = 255.0


def marked_plate() -> MarkedPlateTarget:
    """The original SmokeBot reflective plate: 0.56 × 0.70 m aluminium, four corner markers, three taped shapes."""
    markers = np.array([[0.05, 0.05], [0.51, 0.05], [0.51, 0.65], [0.05, 0.65]])
    shapes = (
        PolygonShape(np.array([[0.10, 0.30], [0.26, 0.30], [0.18, 0.16]]), stroke_m=0.025, name="triangle"),
        PolygonShape(
            np.array([[0.32, 0.16], [0.46, 0.16], [0.46, 0.30], [0.32, 0.30]]), stroke_m=0.025, name="square"
        ),
        CircleShape((0.28, 0.50), 0.18, stroke_m=0.025, name="circle"),
    )
    return MarkedPlateTarget((0.56, 0.70), markers, 0.05, "hot", shapes)


# 3×5 block letters, one string per row ("#": a tape cell).
_FONT = {
    "T": ("###", ".#.", ".#.", ".#.", ".#."),
    "H": ("#.#", "#.#", "###", "#.#", "#.#"),
    "E": ("###", "#..", "##.", "#..", "###"),
    "R": ("##.", "#.#", "##.", "#.#", "#.#"),
    "M": ("#.#", "###", "###", "#.#", "#.#"),
    "O": ("###", "#.#", "#.#", "#.#", "###"),
}


def _text_shapes(text: str, origin_m: tuple[float, float], cell_m: float) -> list[PolygonShape]:
    """Block letters as filled tape rectangles (one per run of cells in a row), ``cell_m`` per cell."""
    shapes = []
    x0, y0 = origin_m
    for k, letter in enumerate(text):
        for row, line in enumerate(_FONT[letter]):
            for m in re.finditer(r"#+", line):
                xa = x0 + (4 * k + m.start()) * cell_m
                xb = x0 + (4 * k + m.end()) * cell_m
                ya, yb = y0 + row * cell_m, y0 + (row + 1) * cell_m
                corners = np.array([[xa, ya], [xb, ya], [xb, yb], [xa, yb]])
                shapes.append(PolygonShape(corners, name=f"text {letter}"))
    return shapes


def fine_marked_plate() -> MarkedPlateTarget:
    """A 0.64 × 0.50 m aluminium plate with five 70 mm markers, tape stripes and printed letters.

    Unlike :func:`marked_plate`: landscape, five markers (not a rectangle), larger, and tape with fine
    texture: six stripes 8 mm wide 8 mm apart, the word ``THERMO`` in 6 mm strokes, and a stroked
    square with 10 mm tape.
    """
    markers = np.array([[0.06, 0.06], [0.58, 0.06], [0.58, 0.44], [0.06, 0.44], [0.32, 0.06]])
    stripes = [
        PolygonShape(
            np.array([[0.12, y], [0.30, y], [0.30, y + 0.008], [0.12, y + 0.008]]), name=f"stripe {i}"
        )
        for i, y in enumerate(0.14 + 0.016 * np.arange(6))
    ]
    square = PolygonShape(
        np.array([[0.40, 0.16], [0.52, 0.16], [0.52, 0.28], [0.40, 0.28]]), stroke_m=0.010, name="square"
    )
    text = _text_shapes("THERMO", (0.16, 0.34), 0.006)
    return MarkedPlateTarget((0.64, 0.50), markers, 0.07, "hot", (*stripes, square, *text))


def _plate_pose(target: MarkedPlateTarget) -> Transform:
    """Plate frame (x right, y down, z into the plate) facing the rig: its z along world +x."""
    R = np.column_stack([[0.0, -1.0, 0.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0]])
    w, h = target.plate_size_m
    return Transform(R, PLATE_CENTRE_WORLD - R @ np.array([w / 2, h / 2, 0.0]))


def _camera_looking_at(position: np.ndarray, target_point: np.ndarray) -> Transform:
    return Transform(look_rotation(target_point - position, np.array([0.0, 0.0, -1.0])), position)


@dataclass(frozen=True)
class Orbit:
    """The ``emissivity`` camera path: a circle of ``radius_m`` about the plate centre, ``height_m``
    above it, turning towards the plate's ``+x`` (``side = 1``) or ``-x`` (``side = -1``) edge."""

    radius_m: float = 1.5
    height_m: float = 0.05
    side: float = 1.0


def simulate_surfaces(
    kind: str,
    options: SurfaceOptions,
    seed: int,
    progress: object = None,
    *,
    target: MarkedPlateTarget | None = None,
    materials: Sequence[Material] = DEFAULT_MATERIALS,
    orbit: Orbit = Orbit(),
) -> Recording:
    """Simulate ``reflection``, ``reflection-fine`` or ``emissivity``.

    ``target``, ``materials`` and ``orbit`` change the recording (defaults: :func:`marked_plate`, the
    simulator's materials, the 1.5 m orbit): the plate's metal and tape are the materials at the
    indices of ``bare_aluminium`` and ``duct_tape`` in the default table.
    """
    if kind not in ("reflection", "emissivity", "reflection-fine"):
        raise ValueError(f"kind must be 'reflection', 'reflection-fine' or 'emissivity', got {kind!r}")
    rng = np.random.default_rng(seed)
    intr = lens_intrinsics(options.lens)
    rig = Rig(intr, random_T_cam_lidar(rng))
    if target is None:
        target = fine_marked_plate() if kind == "reflection-fine" else marked_plate()
    T_world_plate = _plate_pose(target)
    room = Room(temperature_k=options.ambient_k, floor_temperature_k=options.ambient_k)
    static: list[Primitive] = room.primitives() + target_primitives(
        target, T_world_plate, options.plate_temperature_k, options.tape_temperature_k
    )
    centre = PLATE_CENTRE_WORLD
    n_out = -T_world_plate.R[:, 2]  # plate normal towards the rig (world -x)
    side = T_world_plate.R[:, 0]  # plate x axis (world -y)
    n = options.frames
    if kind == "emissivity":
        angles = np.radians(np.linspace(0.0, options.max_angle_deg, n))
        around = np.cos(angles)[:, None] * n_out + orbit.side * np.sin(angles)[:, None] * side
        positions = centre + orbit.radius_m * around
        positions[:, 2] += orbit.height_m  # a little above the centre: the camera does not see itself head-on
        can: list[Primitive] = []
    elif kind == "reflection-fine":
        # The camera slides 1.4 m sideways while approaching from 2.0 m to 1.2 m (the reflections
        # change size on the plate as it comes closer); the hot can below and a cold bottle above
        # the mirror direction of the path's middle, 1.0 m from the plate.
        s = np.linspace(-0.7, 0.7, n)
        dist = np.linspace(2.0, 1.2, n)
        a = math.radians(30)
        positions = centre + dist[:, None] * (math.cos(a) * n_out + math.sin(a) * side) + s[:, None] * side
        mirror_dir = math.cos(a) * n_out - math.sin(a) * side
        can_pose = np.eye(4)
        can_pose[:3, 3] = centre + 1.0 * mirror_dir + np.array([0.0, 0.0, -0.17])
        cold_pose = np.eye(4)
        cold_pose[:3, 3] = centre + 1.0 * mirror_dir + np.array([0.0, 0.0, 0.10])
        can = [
            Cylinder(0.06, 0.12, Texture(MATERIAL["wall_paint"], options.can_temperature_k), can_pose),
            Cylinder(0.05, 0.10, Texture(MATERIAL["wall_paint"], options.cold_temperature_k), cold_pose),
        ]
    else:
        # The camera slides 1.0 m sideways, 1.6 m from the plate at ~25-45°; the can stands at the
        # mirror position of the path's middle, 0.7 m from the plate.
        s = np.linspace(-0.5, 0.5, n)
        base = centre + 1.6 * (math.cos(math.radians(35)) * n_out + math.sin(math.radians(35)) * side)
        positions = base + s[:, None] * side
        mirror_dir = math.cos(math.radians(35)) * n_out - math.sin(math.radians(35)) * side
        can_pose = np.eye(4)
        can_pose[:3, 3] = centre + 0.7 * mirror_dir + np.array([0.0, 0.0, -0.2])
        can = [Cylinder(0.05, 0.16, Texture(MATERIAL["wall_paint"], options.can_temperature_k), can_pose)]
    T_world_cams = [_camera_looking_at(p, centre) for p in positions]

    image_stamps = rig.clock.image_stamps_ns((n - 1) / rig.clock.image_rate_hz, rng)[:n]
    camera = camera_from_intrinsics(intr)
    with_can = Scene(static + can, room.temperature_k, materials)
    without_can = Scene(static, room.temperature_k, materials)
    total = 2 * n if can else n

    def job(i: int) -> tuple[np.ndarray, np.ndarray | None, np.ndarray]:
        T = T_world_cams[i]
        local = np.random.default_rng(i)
        out = render(with_can, camera, rig, T, local)
        clean = render(without_can, camera, rig, T, local).apparent_k if can else None
        return out.apparent_k, clean, out.material_id.astype(np.int16)

    def tick(done: int, _total: int) -> None:
        if callable(progress):
            progress(done * (2 if can else 1), total)

    results = parallel_map(job, n, progress=tick)
    frames = [noisy_frame(r[0], rig, int(st), rng) for r, st in zip(results, image_stamps, strict=True)]

    # LiDAR at 10 Hz on its own clock, along the same path (camera poses interpolated in time).
    lidar = VLP16()
    duration_s = (int(image_stamps[-1]) - int(image_stamps[0])) / 1e9
    cloud_stamps = rig.clock.cloud_stamps_ns(max(duration_s - 1.0 / lidar.rotation_hz, 0.0), rng)
    T_cam_lidar = rig.T_cam_lidar
    clouds = []
    for stamp in cloud_stamps:
        i = int(np.clip(np.searchsorted(image_stamps, stamp) - 1, 0, n - 2))
        alpha = float(np.clip((stamp - image_stamps[i]) / (image_stamps[i + 1] - image_stamps[i]), 0.0, 1.0))
        T_world_lidar = T_world_cams[i].interpolate(T_world_cams[i + 1], alpha) @ T_cam_lidar
        clouds.append(
            lidar.scan(with_can, T_world_lidar.matrix, int(stamp), rng).to_point_cloud(rig.cloud_frame_id)
        )

    T_cam_plate = np.stack([(T.inverse() @ T_world_plate).matrix for T in T_world_cams])
    view_angle = np.array(
        [
            math.degrees(math.acos(np.clip(np.dot(n_out, (p - centre) / np.linalg.norm(p - centre)), -1, 1)))
            for p in positions
        ]
    )
    # Plate-frame truth rasters at 2 mm.
    w, h = target.plate_size_m
    xs = (np.arange(int(w / 0.002)) + 0.5) * 0.002
    ys = (np.arange(int(h / 0.002)) + 0.5) * 0.002
    gx, gy = np.meshgrid(xs, ys)
    taped = target.painted_mask(np.column_stack([gx.ravel(), gy.ravel()])).reshape(gx.shape)
    rec = Recording(kind, seed, rig, images=frames, clouds=clouds, target=target)
    rec.truth = {
        "options": options.__dict__,
        "orbit": orbit.__dict__,
        "plate": {
            "T_world_plate": T_world_plate.matrix,
            "temperature_k": options.plate_temperature_k,
            "tape_temperature_k": options.tape_temperature_k,
            "metal": materials[MATERIAL["bare_aluminium"]].name,
            "dielectric": materials[MATERIAL["duct_tape"]].name,
            "raster_m": 0.002,
        },
        "ambient_k": options.ambient_k,
        "materials": {
            m: {"n": mat.n, "k": mat.k, "specularity": mat.specularity}
            for m, mat in ((x.name, x) for x in with_can.materials)
        },
    }
    arrays = {
        "image_stamps_ns": image_stamps,
        "cloud_stamps_ns": np.asarray(cloud_stamps),
        "T_cam_plate_images": T_cam_plate,
        "T_world_cam_images": np.stack([T.matrix for T in T_world_cams]),
        "viewing_angle_deg_centre": view_angle,
        "plate_taped": taped,
        "plate_temperature_k": np.where(
            taped, options.tape_temperature_k, options.plate_temperature_k
        ).astype(np.float32),
        "material_id_images": np.stack([r[2] for r in results]).astype(np.int8),
    }
    if can:
        clean = np.stack([r[1] for r in results if r[1] is not None]).astype(np.float32)
        raw = np.stack([r[0] for r in results]).astype(np.float32)
        arrays["clean_k_images"] = clean
        arrays["reflection_mask_images"] = np.abs(raw - clean) > options.mask_threshold_k
        rec.truth["can"] = {"temperature_k": options.can_temperature_k, "T_world_can": can_pose}
        if kind == "reflection-fine":
            rec.truth["cold"] = {"temperature_k": options.cold_temperature_k, "T_world_cold": cold_pose}
    rec.arrays = arrays
    return rec
