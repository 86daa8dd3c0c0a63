"""Scenario ``drive``: the sensor stack on a robot driving without stopping through the ``scene`` room.

The room and its objects are those of :mod:`thermomap.sim.scenarios.scene`. The robot drives on an
uneven floor: its forward speed and turn rate follow the chosen profile, and the floor pitches and rolls
the stack by up to ~2° (a few bumps a second) and lifts it by a centimetre. The LiDAR (a VLP-16 at 10 Hz)
and the camera (25 Hz) run on their own clocks (offset and jitter, :class:`~thermomap.sim.rig.Clock`);
every LiDAR point is fired at its own time along the moving trajectory and the cloud carries the
per-point time of its driver; ``/tf`` holds ``map`` → ``velodyne`` at 50 Hz.

Profiles (``speed``): ``steady``, constant speed ``speed_mps`` and turn rate ``turn_dps``; ``weave``,
speed swinging between 0.5 and 1.5 m/s and turn rate between ±45 °/s.

Time fields (``time_field``): ``velodyne``, ``time`` float32 seconds after the stamp, stamp at the sweep's
start (the sweep cut behind the robot, so the camera's sector is scanned mid-sweep); ``ouster``, ``t``
uint32 nanoseconds, the stamp at the sweep's last point, the sweep cut in front of the robot.

The camera is a global-shutter exposure at its stamp, with the rig's optical blur (no motion smear is
simulated). Truth per LiDAR point, as for ``scene``: the true and apparent temperature, whether the point
is inside the paired image and whether the camera sees it, for the image nearest to the capture time of
the cloud's points in the camera's sector (``cloud_pair_image``); and per point its capture time.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import cv2
import numpy as np
import numpy.typing as npt
from scipy import ndimage

from thermomap.camera import camera_from_intrinsics
from thermomap.geometry import Transform, so3_exp
from thermomap.io.ros_messages import TransformRecord
from thermomap.radiometry import temperature_from_signal
from thermomap.sim.lidar import VLP16
from thermomap.sim.parallel import parallel_map
from thermomap.sim.recording import Recording
from thermomap.sim.rig import Lens, Rig, lens_intrinsics, random_T_cam_lidar
from thermomap.sim.scenarios.common import Room, half_resolution, noisy_frame, render
from thermomap.sim.scenarios.scene import scene_primitives
from thermomap.sim.scene import Scene
from thermomap.sim.thermal import shade_rays
from thermomap.types import PointCloud

__all__ = ["DriveOptions", "DrivePath", "simulate_drive"]

FloatArray = npt.NDArray[np.float64]
_VISIBLE_TOLERANCE_M = 0.02
_STEP_S = 0.0005  # integration step of the trajectory
_TF_PERIOD_NS = 20_000_000  # 50 Hz
_SMOOTH_K = 1.0  # a point is in a smooth region where the true image varies less than this within 2 px


@dataclass(frozen=True)
class DriveOptions:
    lens: Lens = "smokebot"
    duration_s: float = 2.0
    speed: Literal["steady", "weave"] = "steady"
    speed_mps: float = 1.0
    turn_dps: float = 30.0
    camera_roll_deg: float = 0.0
    time_field: Literal["velodyne", "ouster"] = "velodyne"
    pitch_deg: float = 1.5  # amplitude of the floor's pitch (roll: 2/3 of it)


class DrivePath:
    """The robot's trajectory ``T_map_lidar(t)``: integrated speed and turn rate plus floor pitch and roll."""

    def __init__(self, options: DriveOptions, start: Transform, duration_s: float) -> None:
        self.options = options
        t = np.arange(0.0, duration_s + 0.2, _STEP_S)
        if options.speed == "steady":
            v = np.full_like(t, options.speed_mps)
            w = np.full_like(t, math.radians(options.turn_dps))
        else:
            v = 1.0 + 0.5 * np.sin(2 * np.pi * t / 3.1)
            w = math.radians(45.0) * np.sin(2 * np.pi * t / 2.3 + 0.7)
        yaw = np.concatenate([[0.0], np.cumsum(0.5 * (w[1:] + w[:-1]) * _STEP_S)])
        heading = np.column_stack([np.cos(yaw), np.sin(yaw)])
        xy = np.concatenate(
            [
                [[0.0, 0.0]],
                np.cumsum(0.5 * (v[1:, None] * heading[1:] + v[:-1, None] * heading[:-1]) * _STEP_S, axis=0),
            ]
        )
        self._t, self._yaw, self._xy, self._start = t, yaw, xy, start.matrix

    def matrix(self, t_s: float) -> FloatArray:
        """(4, 4) pose ``T_map_lidar`` at ``t_s`` seconds after the start."""
        t = min(max(float(t_s), 0.0), float(self._t[-1]))
        yaw = float(np.interp(t, self._t, self._yaw))
        x = float(np.interp(t, self._t, self._xy[:, 0]))
        y = float(np.interp(t, self._t, self._xy[:, 1]))
        a = math.radians(self.options.pitch_deg)
        pitch = a * (0.7 * math.sin(2 * math.pi * 1.3 * t) + 0.3 * math.sin(2 * math.pi * 3.7 * t + 1.0))
        roll = (2.0 / 3.0) * a * math.sin(2 * math.pi * 0.9 * t + 0.4)
        z = 0.01 * math.sin(2 * math.pi * 2.1 * t)
        cy, sy, cp, sp, cr, sr = (
            math.cos(yaw),
            math.sin(yaw),
            math.cos(pitch),
            math.sin(pitch),
            math.cos(roll),
            math.sin(roll),
        )
        T = np.eye(4)
        T[:3, :3] = (
            np.array([[cy, -sy, 0.0], [sy, cy, 0.0], [0.0, 0.0, 1.0]])
            @ np.array([[cp, 0.0, sp], [0.0, 1.0, 0.0], [-sp, 0.0, cp]])
            @ np.array([[1.0, 0.0, 0.0], [0.0, cr, -sr], [0.0, sr, cr]])
        )
        T[:3, 3] = [x, y, z]
        return self._start @ T

    def at(self, t_s: float) -> Transform:
        """Pose ``T_map_lidar`` at ``t_s`` seconds after the start."""
        return Transform.from_matrix(self.matrix(t_s))


def _rolled(T_cam_lidar: Transform, roll_deg: float) -> Transform:
    """The camera turned about its optical axis by ``roll_deg``."""
    return Transform(so3_exp(np.array([0.0, 0.0, math.radians(roll_deg)])), np.zeros(3)) @ T_cam_lidar


def simulate_drive(options: DriveOptions, seed: int, progress: object = None) -> Recording:
    if not (0.2 <= options.duration_s <= 200.0):
        raise ValueError(f"duration_s must be in [0.2, 200] s, got {options.duration_s}")
    rng = np.random.default_rng(seed)
    intr = lens_intrinsics(options.lens)
    rig = Rig(intr, _rolled(random_T_cam_lidar(rng), options.camera_roll_deg), supersample=1)
    room = Room()
    prims, names = scene_primitives(room)
    scene = Scene(prims, room.temperature_k)
    ouster = options.time_field == "ouster"
    lidar = VLP16(start_azimuth_deg=0.0 if ouster else 180.0)
    start = Transform(so3_exp(np.array([0.0, 0.0, math.radians(-20.0)])), np.array([-1.5, 0.6, 0.0]))
    path = DrivePath(options, start, options.duration_s)
    T_lidar_cam = rig.T_lidar_cam
    camera = camera_from_intrinsics(intr)
    half_camera = camera_from_intrinsics(half_resolution(intr))
    sweep_s = 1.0 / lidar.rotation_hz

    image_stamps = rig.clock.image_stamps_ns(options.duration_s, rng)
    cloud_starts = rig.clock.cloud_stamps_ns(options.duration_s - sweep_s, rng)
    t0 = int(image_stamps[0])

    def pose(stamp_ns: int) -> Transform:
        return path.at((stamp_ns - t0) / 1e9)

    image_poses = [pose(int(s)) for s in image_stamps]
    total = len(image_stamps) + len(cloud_starts)

    def tick(done: int, _total: int) -> None:
        if callable(progress):
            progress(done, total)

    clouds = []
    offsets = [0]
    truth: dict[str, list[npt.NDArray[np.generic]]] = {
        k: [] for k in ("true", "apparent", "in_image", "visible", "smooth", "primitive", "time")
    }
    pair_image = np.empty(len(cloud_starts), dtype=np.int64)
    pixels: list[tuple[npt.NDArray[np.bool_], FloatArray]] = []
    cloud_stamps = np.empty(len(cloud_starts), dtype=np.int64)
    for k, stamp in enumerate(cloud_starts):
        start_s = (int(stamp) - t0) / 1e9

        def rig_pose(t_s: float, s0: float = start_s) -> npt.NDArray[np.float64]:
            return path.matrix(s0 + t_s)

        scan = lidar.scan(scene, rig_pose, int(stamp), rng)
        times_ns = int(stamp) + np.round(scan.time.astype(np.float64) * 1e9).astype(np.int64)
        fields: dict[str, npt.NDArray[np.generic]] = {"intensity": scan.intensity, "ring": scan.ring}
        if ouster:
            cloud_stamps[k] = int(times_ns.max())
            fields["t"] = (times_ns - int(stamp)).astype(np.uint32)
        else:
            cloud_stamps[k] = int(stamp)
            fields["time"] = scan.time
        clouds.append(
            PointCloud(scan.points_lidar.astype(np.float64), fields, int(cloud_stamps[k]), rig.cloud_frame_id)
        )
        # World positions of the true points, each at its own column's firing time.
        column = np.floor(scan.time / lidar.column_period_s + 1e-6).astype(np.int64)
        columns, which = np.unique(column, return_inverse=True)
        poses = np.stack([path.matrix(start_s + float(c) * lidar.column_period_s) for c in columns])
        R = poses[which, :3, :3]
        origins = poses[which, :3, 3]
        world = np.einsum("nij,nj->ni", R, scan.true_points_lidar) + origins
        hits = scene.cast(origins, world - origins)
        # The paired image: nearest to the capture time of the points the camera's sector holds.
        uv0, ok0 = camera.project(rig.T_cam_lidar.apply(scan.points_lidar.astype(np.float64)))
        sector = ok0 & camera.in_image(np.nan_to_num(uv0, nan=-1.0))
        t_sector = float(np.median(times_ns[sector])) if sector.any() else float(np.median(times_ns))
        j_img = int(np.argmin(np.abs(image_stamps - t_sector)))
        pair_image[k] = j_img
        T_world_cam = image_poses[j_img] @ T_lidar_cam
        uv, valid = camera.project(T_world_cam.inverse().apply(world))
        inside = valid & camera.in_image(np.nan_to_num(uv, nan=-1.0))
        to_point = world - T_world_cam.t
        dist = np.linalg.norm(to_point, axis=1)
        origin = np.broadcast_to(T_world_cam.t, world.shape)
        seen = scene.cast(origin, to_point)
        signal, _ = shade_rays(scene, origin, to_point, rig.constants)
        truth["true"].append(hits.temperature_k)
        truth["apparent"].append(temperature_from_signal(signal, rig.constants))
        truth["in_image"].append(inside)
        truth["visible"].append(inside & (seen.t > dist - _VISIBLE_TOLERANCE_M))
        pixels.append((inside, np.nan_to_num(uv, nan=0.0, posinf=0.0, neginf=0.0)))
        truth["primitive"].append(scan.primitive_id.astype(np.int64))
        truth["time"].append(times_ns)
        offsets.append(offsets[-1] + len(scan))
        tick(k + 1, total)

    # Full quality for the images a cloud is paired with (by capture time, or by the nearest stamp); the
    # others (no cloud needs them) at half resolution, as the ``scene`` scenario renders moving frames.
    needed = set(pair_image.tolist()) | {int(np.argmin(np.abs(image_stamps - s))) for s in cloud_stamps}

    def job(i: int) -> FloatArray:
        T = image_poses[i] @ T_lidar_cam
        if i in needed:
            return render(scene, camera, rig, T, np.random.default_rng(i)).apparent_k
        small = render(scene, half_camera, rig, T, np.random.default_rng(i), fast=True).apparent_k
        return np.asarray(cv2.resize(small, (intr.width, intr.height), interpolation=cv2.INTER_LINEAR))

    apparent = parallel_map(job, len(image_stamps), progress=lambda d, _n: tick(len(cloud_starts) + d, total))
    frames = [noisy_frame(a, rig, int(s), rng) for a, s in zip(apparent, image_stamps, strict=True)]
    for j, (inside, uv) in zip(pair_image, pixels, strict=True):
        local_range = ndimage.maximum_filter(apparent[j], 5) - ndimage.minimum_filter(apparent[j], 5)
        col = np.round(np.clip(uv[:, 0], 0, intr.width - 1)).astype(np.intp)
        row = np.round(np.clip(uv[:, 1], 0, intr.height - 1)).astype(np.intp)
        truth["smooth"].append(inside & (local_range[row, col] < _SMOOTH_K))

    # /tf from the first image to past the last point of the last cloud.
    tf_end = max(int(image_stamps[-1]), int(max(int(t.max()) for t in truth["time"]))) + _TF_PERIOD_NS
    tf_stamps = np.arange(t0, tf_end + 1, _TF_PERIOD_NS)
    transforms = [
        (int(s), [TransformRecord(int(s), "map", rig.cloud_frame_id, pose(int(s)).matrix)]) for s in tf_stamps
    ]
    rec = Recording("drive", seed, rig, images=frames, clouds=clouds, transforms=transforms)
    rec.truth = {
        "options": options.__dict__,
        "objects": {name: {"first_primitive": i} for name, i in names.items()},
        "tf": {"parent": "map", "child": rig.cloud_frame_id, "rate_hz": 1e9 / _TF_PERIOD_NS},
        "lidar": {
            "time_field": "t" if ouster else "time",
            "stamp_at": "end" if ouster else "start",
            "start_azimuth_deg": lidar.start_azimuth_deg,
            "rotation_hz": lidar.rotation_hz,
        },
        "visibility_tolerance_m": _VISIBLE_TOLERANCE_M,
    }
    rec.arrays = {
        "image_stamps_ns": image_stamps,
        "T_map_lidar_images": np.stack([T.matrix for T in image_poses]),
        "cloud_stamps_ns": cloud_stamps,
        "cloud_start_ns": np.asarray(cloud_starts, dtype=np.int64),
        "cloud_pair_image": pair_image,
        "cloud_point_offsets": np.asarray(offsets, dtype=np.int64),
        "point_time_ns": np.concatenate(truth["time"]),
        "point_true_temperature_k": np.concatenate(truth["true"]),
        "point_apparent_temperature_k": np.concatenate(truth["apparent"]),
        "point_in_image": np.concatenate(truth["in_image"]),
        "point_camera_visible": np.concatenate(truth["visible"]),
        "point_smooth": np.concatenate(truth["smooth"]),
        "point_primitive": np.concatenate(truth["primitive"]),
    }
    return rec
