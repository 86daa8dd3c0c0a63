"""Scenarios ``plate`` and ``trihedron``: a heated calibration target at static poses in a cluttered room.

The rig stands still (world frame = the LiDAR frame); a person carries the target through
``poses`` static poses 1.5-3.5 m away, holding each for ``hold_s`` and moving to the next in
``move_s``. Clouds and images taken during the moves must not yield valid pairs; the truth says
which stamps are static. The room (floor, walls, ceiling) and two pieces of furniture are clutter
that a segmentation must reject without a crop box.

Per cloud, the target's pose is taken at the time the LiDAR's beams sweep over it (its azimuth),
so a moving target is where it really was when it was scanned.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from thermomap.camera import camera_from_intrinsics
from thermomap.geometry import Plane, Transform
from thermomap.sim.lidar import VLP16
from thermomap.sim.primitives import Box, Primitive
from thermomap.sim.recording import Recording
from thermomap.sim.rig import Lens, Rig, lens_intrinsics, random_T_cam_lidar
from thermomap.sim.scenarios.common import (
    MATERIAL,
    PoseTimeline,
    Room,
    angle_deg,
    in_image,
    look_rotation,
    noisy_frame,
    random_rotation,
    render_sequence,
    target_primitives,
)
from thermomap.sim.scene import Scene
from thermomap.sim.textures import Texture
from thermomap.targets import CheckerboardPattern, CircleGridPattern, PlateTarget, Target, TrihedronTarget

__all__ = ["CalibrationOptions", "default_target", "simulate_calibration"]


@dataclass(frozen=True)
class CalibrationOptions:
    lens: Lens = "smokebot"
    poses: int = 15
    hold_s: float = 1.0
    move_s: float = 0.6
    min_distance_m: float = 1.5
    max_distance_m: float = 3.5
    target_temperature_k: float = 318.0
    rotation_sigma_deg: float = 3.0
    translation_offset_m: float = 0.02


def default_target(kind: str) -> Target:
    """The example targets of ``docs/targets.md``."""
    if kind == "plate":
        return PlateTarget((0.56, 0.70), CheckerboardPattern((7, 9), 0.06, (0.10, 0.08)))
    if kind == "trihedron":
        return TrihedronTarget(0.60, CircleGridPattern("circles_symmetric", (4, 4), 0.08, 0.04, (0.14, 0.14)))
    raise ValueError(f"no default target for {kind!r}")


def _furniture(room: Room) -> list[Primitive]:
    wood = Texture(MATERIAL["fabric"], room.temperature_k - 0.5)
    table = np.eye(4)
    table[:3, 3] = [4.2, -3.2, room.floor_z]
    cabinet = np.eye(4)
    cabinet[:3, 3] = [5.5, 2.6, room.floor_z]
    return [Box((1.2, 0.7, 0.75), wood, table), Box((0.6, 1.0, 1.9), wood, cabinet)]


def _face_corners(target: Target) -> list[np.ndarray]:
    if isinstance(target, TrihedronTarget):
        return [target.face_corner_points(f) for f in range(3)]
    assert isinstance(target, PlateTarget)
    return [target.corner_points()]


def _target_planes(target: Target) -> list[Plane]:
    """The target's planes (front faces, normals towards the sensors) in the target frame."""
    if isinstance(target, TrihedronTarget):
        return [Plane(*target.face_plane(f)) for f in range(3)]
    assert isinstance(target, PlateTarget)
    return [Plane(*target.plane())]


def _pose_candidate(target: Target, ray: np.ndarray, distance: float, rng: np.random.Generator) -> Transform:
    if isinstance(target, TrihedronTarget):
        # Concave corner towards the sensors: the trihedron's diagonal (1, 1, 1) points back at the camera.
        diagonal = np.ones(3) / math.sqrt(3.0)
        R_view = look_rotation(-ray, np.array([0.0, 1.0, 0.0]))  # z axis towards the camera
        R_diag = look_rotation(diagonal, np.array([0.0, 0.0, -1.0]))  # target frame: diag -> z
        spin = random_rotation(rng, (15.0, 15.0, 180.0))
        R = R_view @ spin @ R_diag.T
        corner = ray * distance
        return Transform(R, corner)
    assert isinstance(target, PlateTarget)
    R = random_rotation(rng, (35.0, 40.0, 20.0))
    return Transform(R, ray * distance - R @ target.centre_point())


def _sample_poses(
    target: Target,
    rig: Rig,
    scene_static: list[Primitive],
    options: CalibrationOptions,
    rng: np.random.Generator,
) -> list[Transform]:
    """Static target poses in the camera frame that both sensors see well."""
    camera = camera_from_intrinsics(rig.intrinsics)
    lidar = VLP16(range_noise_m=0.0)
    T_lidar_cam = rig.T_lidar_cam
    room = Room()
    poses: list[Transform] = []
    intr = rig.intrinsics
    attempts = 0
    while len(poses) < options.poses:
        attempts += 1
        if attempts > 200 * options.poses:
            raise RuntimeError("could not place the target; widen the distance range")
        uv = np.array([[rng.uniform(0.15, 0.85) * intr.width, rng.uniform(0.2, 0.8) * intr.height]])
        ray = camera.unproject(uv)[0]
        distance = rng.uniform(options.min_distance_m, options.max_distance_m)
        T = _pose_candidate(target, ray, distance, rng)
        faces = [T.apply(c) for c in _face_corners(target)]
        if not all(in_image(camera, f, margin_px=8.0) for f in faces):
            continue
        if any(T_lidar_cam.apply(f)[:, 2].min() < room.floor_z + 0.15 for f in faces):
            continue
        planes = [p.transformed(T) for p in _target_planes(target)]
        # Each face seen at less than 70° from its normal by the camera.
        if any(
            angle_deg(p.normal, T.apply(c).mean(axis=0)) > 70.0
            for p, c in zip(planes, _face_corners(target), strict=True)
        ):
            continue
        # Each face must be hit by at least 3 rings (4 for the plate) with enough points.
        T_world_target = T_lidar_cam @ T
        prims = target_primitives(target, T_world_target, options.target_temperature_k)
        scan = lidar.scan(Scene(prims), np.eye(4))
        need_rings = 4 if isinstance(target, PlateTarget) else 3
        ok = True
        for pid in range(len(prims)):
            on = scan.primitive_id == pid
            if np.unique(scan.ring[on]).size < need_rings or on.sum() < 40:
                ok = False
        if ok:
            poses.append(T)
    return poses


def _target_azimuth_time_s(target_centre_lidar: np.ndarray, rotation_hz: float) -> float:
    """When a VLP-16 sweep starting at azimuth 0 (clockwise from +x) passes over a point."""
    azimuth = (-math.atan2(target_centre_lidar[1], target_centre_lidar[0])) % (2 * math.pi)
    return azimuth / (2 * math.pi * rotation_hz)


def simulate_calibration(
    kind: str, options: CalibrationOptions, seed: int, progress: object = None
) -> Recording:
    """Simulate the ``plate`` or ``trihedron`` scenario."""
    rng = np.random.default_rng(seed)
    intr = lens_intrinsics(options.lens)
    rig = Rig(intr, random_T_cam_lidar(rng, options.rotation_sigma_deg, options.translation_offset_m))
    target = default_target(kind)
    room = Room()
    static_prims = room.primitives() + _furniture(room)
    poses_cam = _sample_poses(target, rig, static_prims, options, rng)
    timeline = PoseTimeline(poses_cam, options.hold_s, options.move_s)
    T_lidar_cam = rig.T_lidar_cam
    lidar = VLP16()
    centre_target = np.mean(np.vstack(_face_corners(target)), axis=0)

    def scene_at(T_cam_target: Transform) -> Scene:
        prims = target_primitives(target, T_lidar_cam @ T_cam_target, options.target_temperature_k)
        return Scene(static_prims + prims, room.temperature_k)

    image_stamps = rig.clock.image_stamps_ns(timeline.duration_s, rng)
    cloud_stamps = rig.clock.cloud_stamps_ns(timeline.duration_s - 1.0 / rig.clock.cloud_rate_hz, rng)
    t0 = int(image_stamps[0])
    total = len(image_stamps) + len(cloud_stamps)
    done = 0

    frame_poses = [timeline.at((int(stamp) - t0) / 1e9) for stamp in image_stamps]
    image_pose_index = np.array([i for _, i in frame_poses], dtype=np.int64)
    T_cam_target_images = np.stack([T.matrix for T, _ in frame_poses])

    def tick(done: int, _total: int) -> None:
        if callable(progress):
            progress(done, total)

    apparent = render_sequence(frame_poses, scene_at, lambda _T: T_lidar_cam, rig, tick)
    frames = [noisy_frame(a, rig, int(s), rng) for a, s in zip(apparent, image_stamps, strict=True)]
    done = len(image_stamps)

    clouds = []
    cloud_pose_index = np.empty(len(cloud_stamps), dtype=np.int64)
    T_lidar_target_clouds = np.empty((len(cloud_stamps), 4, 4))
    for k, stamp in enumerate(cloud_stamps):
        T_guess, _ = timeline.at((int(stamp) - t0) / 1e9)
        dt_s = _target_azimuth_time_s((T_lidar_cam @ T_guess).apply(centre_target), lidar.rotation_hz)
        T, i = timeline.at((int(stamp) - t0) / 1e9 + dt_s)
        # A scan is static only if the target did not move during the whole sweep.
        _, i_end = timeline.at((int(stamp) - t0) / 1e9 + 1.0 / lidar.rotation_hz)
        _, i_start = timeline.at((int(stamp) - t0) / 1e9)
        cloud_pose_index[k] = i if (i >= 0 and i_start == i and i_end == i) else -1
        T_lidar_target_clouds[k] = (T_lidar_cam @ T).matrix
        scan = lidar.scan(scene_at(T), np.eye(4), int(stamp), rng)
        clouds.append(scan.to_point_cloud(rig.cloud_frame_id))
        done += 1
        if callable(progress):
            progress(done, total)

    planes_cam = [[p.transformed(T) for p in _target_planes(target)] for T in poses_cam]
    rec = Recording(kind, seed, rig, images=frames, clouds=clouds, target=target)
    rec.truth = {
        "options": options.__dict__,
        "target_temperature_k": options.target_temperature_k,
        "poses": [
            {
                "index": i,
                "T_cam_target": T.matrix,
                "planes_cam": [{"normal": p.normal, "distance_m": p.distance} for p in planes],
                "planes_lidar": [
                    {"normal": q.normal, "distance_m": q.distance}
                    for q in (p.transformed(T_lidar_cam) for p in planes)
                ],
            }
            for i, (T, planes) in enumerate(zip(poses_cam, planes_cam, strict=True))
        ],
        "static_intervals_ns": [
            [t0 + int(a * 1e9), t0 + int(b * 1e9)] for a, b in timeline.static_intervals_s()
        ],
    }
    rec.arrays = {
        "image_stamps_ns": image_stamps,
        "image_pose_index": image_pose_index,
        "T_cam_target_images": T_cam_target_images,
        "cloud_stamps_ns": cloud_stamps,
        "cloud_pose_index": cloud_pose_index,
        "T_lidar_target_clouds": T_lidar_target_clouds,
        "T_cam_target_poses": np.stack([T.matrix for T in poses_cam]),
    }
    return rec
