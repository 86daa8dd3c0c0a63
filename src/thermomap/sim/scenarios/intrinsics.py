"""Scenario ``intrinsics``: a heated checkerboard plate at ~25 poses covering the image, camera only.

The plate is held still at each pose for ``hold_s`` and carried to the next in ``move_s``; moving
frames are smeared (they are rendered at half resolution, about the smear of a microbolometer's
~10 ms time constant at walking speed) and must be skipped by view selection. A few poses are
deliberately bad: the board cut by the image edge, the board too far away (too small), and a
stretch with no board at all; the truth marks every frame's kind.

With ``snapshots`` the recording holds one still frame per pose, ``snapshot_period_s`` apart (1 Hz by
default), as a user saving one image per board pose records it: no frame is moving and no pose is
held for more than one frame.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from thermomap.camera import Intrinsics, camera_from_intrinsics
from thermomap.geometry import Transform
from thermomap.sim.recording import Recording
from thermomap.sim.rig import Lens, Rig, lens_intrinsics, random_T_cam_lidar
from thermomap.sim.scenarios.common import (
    PoseTimeline,
    Room,
    in_image,
    noisy_frame,
    random_rotation,
    render_sequence,
    target_primitives,
)
from thermomap.sim.scene import Scene
from thermomap.targets import CheckerboardPattern, PlateTarget

__all__ = ["IntrinsicsOptions", "simulate_intrinsics"]

KINDS = ("full", "cut", "small", "absent")


@dataclass(frozen=True)
class IntrinsicsOptions:
    lens: Lens = "seed"
    poses: int = 25
    hold_s: float = 0.4
    move_s: float = 0.2
    plate_temperature_k: float = 318.0
    board: str = "default"  # "default" (7×9, 60 mm) or "small" (5×6, 45 mm)
    snapshots: bool = False  # one still frame per pose, snapshot_period_s apart
    snapshot_period_s: float = 1.0


def board_target(board: str) -> PlateTarget:
    if board == "default":
        return PlateTarget((0.56, 0.70), CheckerboardPattern((7, 9), 0.06, (0.10, 0.08)))
    if board == "small":
        return PlateTarget((0.40, 0.46), CheckerboardPattern((5, 6), 0.045, (0.065, 0.0775)))
    raise ValueError(f"board must be 'default' or 'small', got {board!r}")


def _sample_poses(
    target: PlateTarget, intr: Intrinsics, n: int, rng: np.random.Generator
) -> tuple[list[Transform], list[str]]:
    """Board poses in the camera frame: a grid of image positions, varied distance and tilt."""
    camera = camera_from_intrinsics(intr)
    width, height = target.plate_size_m
    centre = target.centre_point()
    corners = target.corner_points()
    board_extent = max(width, height)
    f = intr.fx
    n_good = max(n - 4, 1)
    cols = int(np.ceil(np.sqrt(n_good * intr.width / intr.height)))
    rows = int(np.ceil(n_good / cols))
    cells = [(c, r) for r in range(rows) for c in range(cols)][:n_good]
    poses: list[Transform] = []
    kinds: list[str] = []

    def place(uv: tuple[float, float], distance: float, tilt: tuple[float, float, float]) -> Transform:
        ray = camera.unproject(np.array([uv]))[0]
        R = random_rotation(rng, tilt)
        return Transform(R, ray * distance - R @ centre)

    for c, r in cells:
        for _ in range(500):
            # Board centres over the middle 70 % of the image; the board itself reaches the borders.
            u = (0.15 + 0.7 * (c + rng.uniform(0.1, 0.9)) / cols) * intr.width
            v = (0.15 + 0.7 * (r + rng.uniform(0.1, 0.9)) / rows) * intr.height
            # Board filling 30-75 % of the image's shorter side.
            distance = f * board_extent / (rng.uniform(0.3, 0.75) * intr.height)
            T = place((u, v), distance, (40.0, 40.0, 25.0))
            if in_image(camera, T.apply(corners), margin_px=4.0):
                poses.append(T)
                kinds.append("full")
                break
        else:
            raise RuntimeError(f"could not place the board in image cell {(c, r)}")
    # The deliberately bad views.
    cut = place((intr.width - 20.0, intr.height / 2), f * board_extent / (0.6 * intr.height), (10, 10, 5))
    small = place((intr.width / 2, intr.height / 2), f * board_extent / (0.12 * intr.height), (5, 5, 5))
    absent = Transform(np.eye(3), np.array([0.0, -40.0, 3.0]))  # far out of view
    for T, kind in ((cut, "cut"), (small, "small"), (absent, "absent")):
        poses.insert(len(poses) // 2 if kind == "absent" else len(poses), T)
        kinds.insert(len(kinds) // 2 if kind == "absent" else len(kinds), kind)
    return poses, kinds


def simulate_intrinsics(options: IntrinsicsOptions, seed: int, progress: object = None) -> Recording:
    rng = np.random.default_rng(seed)
    intr = lens_intrinsics(options.lens)
    rig = Rig(intr, random_T_cam_lidar(rng))
    target = board_target(options.board)
    poses_cam, kinds = _sample_poses(target, intr, options.poses, rng)
    timeline = PoseTimeline(poses_cam, options.hold_s, options.move_s)
    room = Room()
    # Camera-only scenario: the world is the camera frame; the room is placed around it.
    T_world_cam = Transform.identity()
    T_room_cam = Transform(np.array([[0.0, 0, 1], [-1, 0, 0], [0, -1, 0]]), np.zeros(3))  # cam z -> room x
    T_cam_room = T_room_cam.inverse()
    room_prims = [p.placed(T_cam_room.matrix) for p in room.primitives()]

    if options.snapshots:
        period_ns = round(options.snapshot_period_s * 1e9)
        stamps = rig.clock.start_ns + period_ns * np.arange(len(poses_cam), dtype=np.int64)
        frame_poses = [(T, i) for i, T in enumerate(poses_cam)]
        static_s = [(i * options.snapshot_period_s,) * 2 for i in range(len(poses_cam))]
    else:
        stamps = rig.clock.image_stamps_ns(timeline.duration_s, rng)
        t_s = (stamps - stamps[0]) / 1e9
        frame_poses = [timeline.at(float(t)) for t in t_s]
        static_s = timeline.static_intervals_s()
    pose_index = np.array([i for _, i in frame_poses], dtype=np.int64)
    T_cam_target = np.stack([T.matrix for T, _ in frame_poses])

    def scene_at(T: Transform) -> Scene:
        return Scene(
            room_prims + target_primitives(target, T, options.plate_temperature_k), room.temperature_k
        )

    tick = progress if callable(progress) else None
    apparent = render_sequence(frame_poses, scene_at, lambda _T: T_world_cam, rig, tick)
    frames = [noisy_frame(a, rig, int(s), rng) for a, s in zip(apparent, stamps, strict=True)]

    frame_kind = np.array([kinds[i] if i >= 0 else "moving" for i in pose_index])
    rec = Recording("intrinsics", seed, rig, images=frames, target=target, camera_only=True)
    rec.truth = {
        "options": options.__dict__,
        "poses": [
            {"index": i, "kind": kind, "T_cam_target": T.matrix}
            for i, (T, kind) in enumerate(zip(poses_cam, kinds, strict=True))
        ],
        "static_intervals_ns": [[int(stamps[0] + a * 1e9), int(stamps[0] + b * 1e9)] for a, b in static_s],
    }
    rec.arrays = {
        "image_stamps_ns": stamps,
        "image_pose_index": pose_index,
        "image_kind": frame_kind.astype("U8"),
        "T_cam_target_images": T_cam_target,
        "object_points": target.object_points(),
    }
    return rec
