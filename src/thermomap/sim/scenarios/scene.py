"""Scenario ``scene``: a room with surfaces of known temperature, the sensor stack moving through it.

What is in the room (world frame ``map``: floor at z = -0.75 m, the rig starts at the origin):

- a hot panel (335 K) 4 m ahead, with a horizontal pipe (1.5 m ahead) and a pillar in front of it,
  close enough to the sensors that parallax hides parts of the panel from the camera that the
  LiDAR sees (the camera sits ~10 cm above the LiDAR);
- a radiator 5 m ahead on the left whose front face runs from 345 K (top) to 320 K (bottom);
- a standing warm person (clothes 304 K, head 307 K) in front of the radiator;
- a cold window (285 K); walls at 295 K, floor at 293.5 K.

The rig stops at ``stops`` viewpoints (held ``hold_s``) and drives between them (``move_s``); its
poses go to ``/tf`` (``map`` → ``velodyne``) at 50 Hz. Truth per LiDAR point of every cloud: the
true surface temperature, the apparent temperature an ideal camera reads there (what mapping can
recover: the camera assumes ε = 1), whether the point is inside the paired (nearest) image, and
whether the camera at that image's time can see it (a ray from the camera centre reaches the point
first).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from thermomap.camera import camera_from_intrinsics
from thermomap.geometry import Transform, so3_exp
from thermomap.io.ros_messages import TransformRecord
from thermomap.radiometry import temperature_from_signal
from thermomap.sim.lidar import VLP16
from thermomap.sim.primitives import Box, Cylinder, Primitive, Rectangle
from thermomap.sim.recording import Recording
from thermomap.sim.rig import Lens, Rig, lens_intrinsics, random_T_cam_lidar
from thermomap.sim.scenarios.common import MATERIAL, PoseTimeline, Room, noisy_frame, render_sequence
from thermomap.sim.scene import Scene
from thermomap.sim.textures import Texture
from thermomap.sim.thermal import shade_rays

__all__ = ["SceneOptions", "scene_primitives", "simulate_scene"]

_VISIBLE_TOLERANCE_M = 0.002


@dataclass(frozen=True)
class SceneOptions:
    lens: Lens = "smokebot"
    stops: int = 3
    hold_s: float = 1.0
    move_s: float = 1.0


def scene_primitives(room: Room) -> tuple[list[Primitive], dict[str, int]]:
    """The room's objects and the index of each named object's first primitive."""
    ex, ey, ez = np.eye(3)
    prims: list[Primitive] = room.primitives()
    names: dict[str, int] = {}

    def add(name: str, items: list[Primitive]) -> None:
        names[name] = len(prims)
        prims.extend(items)

    paint = MATERIAL["wall_paint"]
    add("hot_panel", [Rectangle.from_corner([4.0, -0.4, -0.35], ey, ez, (1.4, 1.1), Texture(paint, 335.0))])
    pipe = np.eye(4)
    pipe[:3, :3] = np.column_stack([ex, ez, -ey])  # local z along world -y
    pipe[:3, 3] = [1.5, 0.9, 0.12]
    add("pipe", [Cylinder(0.05, 1.6, Texture(paint, 297.0), pipe)])
    pillar = np.eye(4)
    pillar[:3, 3] = [2.3, -0.15, room.floor_z]
    add("pillar", [Cylinder(0.14, room.ceiling_z - room.floor_z, Texture(paint, 295.5), pillar, caps=False)])
    radiator_body = np.eye(4)
    radiator_body[:3, 3] = [5.0, 1.0, -0.6]
    add(
        "radiator",
        [
            Rectangle.from_corner(
                [4.999, 1.0, 0.05],
                ey,
                -ez,
                (1.0, 0.65),
                Texture.gradient(paint, 345.0, 320.0, 0.65, along=1),
            ),
            Box((0.12, 1.0, 0.65), Texture(paint, 330.0), radiator_body),
        ],
    )
    body = np.eye(4)
    body[:3, 3] = [3.2, 1.3, room.floor_z]
    head = body.copy()
    head[2, 3] = room.floor_z + 1.5
    add(
        "person",
        [
            Cylinder(0.2, 1.5, Texture(MATERIAL["fabric"], 304.0), body),
            Cylinder(0.1, 0.24, Texture(MATERIAL["skin"], 307.0), head),
        ],
    )
    add(
        "window",
        [Rectangle.from_corner([room.x_max - 0.001, -1.5, 0.4], ey, ez, (1.5, 1.0), Texture(paint, 285.0))],
    )
    return prims, names


def _rig_stops(n: int) -> list[Transform]:
    stops = [((0.0, 0.0, 0.0), 0.0), ((0.35, 0.55, 0.0), -12.0), ((0.6, -0.35, 0.03), 14.0)]
    extra = [((0.15 * i, 0.3 * (-1) ** i, 0.0), 6.0 * (-1) ** i) for i in range(3, n)]
    return [
        Transform(so3_exp(np.array([0.0, 0.0, math.radians(yaw)])), np.array(p))
        for p, yaw in (stops + extra)[:n]
    ]


def simulate_scene(options: SceneOptions, seed: int, progress: object = None) -> Recording:
    rng = np.random.default_rng(seed)
    intr = lens_intrinsics(options.lens)
    rig = Rig(intr, random_T_cam_lidar(rng))
    room = Room()
    prims, names = scene_primitives(room)
    scene = Scene(prims, room.temperature_k)
    timeline = PoseTimeline(_rig_stops(options.stops), options.hold_s, options.move_s)
    T_lidar_cam = rig.T_lidar_cam
    camera = camera_from_intrinsics(intr)
    lidar = VLP16()

    image_stamps = rig.clock.image_stamps_ns(timeline.duration_s, rng)
    cloud_stamps = rig.clock.cloud_stamps_ns(timeline.duration_s - 1.0 / lidar.rotation_hz, rng)
    t0 = int(image_stamps[0])

    def pose(stamp_ns: int) -> tuple[Transform, int]:
        return timeline.at((stamp_ns - t0) / 1e9)

    frame_poses = [pose(int(s)) for s in image_stamps]
    total = len(image_stamps) + len(cloud_stamps)

    def tick(done: int, _total: int) -> None:
        if callable(progress):
            progress(done, total)

    apparent = render_sequence(frame_poses, lambda _T: scene, lambda T: T @ T_lidar_cam, rig, tick)
    frames = [noisy_frame(a, rig, int(s), rng) for a, s in zip(apparent, image_stamps, strict=True)]

    clouds = []
    offsets = [0]
    true_temperature: list[np.ndarray] = []
    in_image: list[np.ndarray] = []
    visible: list[np.ndarray] = []
    primitive: list[np.ndarray] = []
    apparent_truth: list[np.ndarray] = []
    pair_image = np.empty(len(cloud_stamps), dtype=np.int64)
    cloud_static = np.empty(len(cloud_stamps), dtype=bool)
    for k, stamp in enumerate(cloud_stamps):
        start_s = (int(stamp) - t0) / 1e9

        def rig_pose(t_s: float, start: float = start_s) -> np.ndarray:
            return timeline.at(start + t_s)[0].matrix

        scan = lidar.scan(scene, rig_pose, int(stamp), rng)
        clouds.append(scan.to_point_cloud(rig.cloud_frame_id))
        _, i_start = timeline.at(start_s)
        _, i_end = timeline.at(start_s + 1.0 / lidar.rotation_hz)
        cloud_static[k] = i_start >= 0 and i_start == i_end
        # World positions of the true points, each at its own column's firing time.
        column = np.floor(scan.time / lidar.column_period_s + 1e-6).astype(np.int64)
        columns, which = np.unique(column, return_inverse=True)
        poses = [timeline.at(start_s + float(c) * lidar.column_period_s)[0] for c in columns]
        R = np.stack([T.R for T in poses])[which]
        origins = np.stack([T.t for T in poses])[which]
        world = np.einsum("nij,nj->ni", R, scan.true_points_lidar) + origins
        hits = scene.cast(origins, world - origins)
        true_temperature.append(hits.temperature_k)
        primitive.append(scan.primitive_id)
        # The paired image: the nearest in time.
        j_img = int(np.argmin(np.abs(image_stamps - stamp)))
        pair_image[k] = j_img
        T_world_cam = frame_poses[j_img][0] @ T_lidar_cam
        p_cam = T_world_cam.inverse().apply(world)
        uv, valid = camera.project(p_cam)
        inside = valid & camera.in_image(np.nan_to_num(uv, nan=-1.0))
        to_point = world - T_world_cam.t
        dist = np.linalg.norm(to_point, axis=1)
        seen = scene.cast(np.broadcast_to(T_world_cam.t, world.shape), to_point)
        in_image.append(inside)
        visible.append(inside & (seen.t > dist - _VISIBLE_TOLERANCE_M))
        # What an ideal camera (no noise, no blur, ε = 1 assumed) reads along the ray to the point.
        signal, _ = shade_rays(scene, np.broadcast_to(T_world_cam.t, world.shape), to_point, rig.constants)
        apparent_truth.append(temperature_from_signal(signal, rig.constants))
        offsets.append(offsets[-1] + len(scan))
        tick(len(image_stamps) + k + 1, total)

    # /tf from the first image to past the last cloud's sweep (motion compensation needs every point's pose).
    tf_end = max(t0 + int(timeline.duration_s * 1e9), int(cloud_stamps[-1]) + int(1e9 / lidar.rotation_hz))
    tf_stamps = np.arange(t0, tf_end + 20_000_000, 20_000_000)
    transforms = [
        (int(s), [TransformRecord(int(s), "map", rig.cloud_frame_id, pose(int(s))[0].matrix)])
        for s in tf_stamps
    ]
    rec = Recording("scene", seed, rig, images=frames, clouds=clouds, transforms=transforms)
    rec.truth = {
        "options": options.__dict__,
        "objects": {name: {"first_primitive": i} for name, i in names.items()},
        "tf": {"parent": "map", "child": rig.cloud_frame_id, "rate_hz": 50},
        "stops": [{"index": i, "T_map_lidar": T.matrix} for i, T in enumerate(timeline.poses)],
        "visibility_tolerance_m": _VISIBLE_TOLERANCE_M,
    }
    rec.arrays = {
        "image_stamps_ns": image_stamps,
        "image_pose_index": np.array([i for _, i in frame_poses], dtype=np.int64),
        "T_map_lidar_images": np.stack([T.matrix for T, _ in frame_poses]),
        "cloud_stamps_ns": cloud_stamps,
        "cloud_static": cloud_static,
        "cloud_pair_image": pair_image,
        "cloud_point_offsets": np.asarray(offsets, dtype=np.int64),
        "point_true_temperature_k": np.concatenate(true_temperature),
        "point_apparent_temperature_k": np.concatenate(apparent_truth),
        "point_in_image": np.concatenate(in_image),
        "point_camera_visible": np.concatenate(visible),
        "point_primitive": np.concatenate(primitive).astype(np.int64),
    }
    return rec
