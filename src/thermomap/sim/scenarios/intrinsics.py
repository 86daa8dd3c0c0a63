"""Scenario ``intrinsics``: a heated checkerboard plate at ~25 poses covering the image, camera only.

The plate is held still at each pose for ``hold_s`` and carried to the next in ``move_s``; moving
frames are smeared (they are rendered at half resolution, about the smear of a microbolometer's
~10 ms time constant at walking speed) and must be skipped by view selection. A few poses are
deliberately bad: the board cut by the image edge, the board too far away (too small), and a
stretch with no board at all; the truth marks every frame's kind.

With ``snapshots`` the recording holds one still frame per pose, ``snapshot_period_s`` apart (1 Hz by
default), as a user saving one image per board pose records it: no frame is moving and no pose is
held for more than one frame.

What real thermal recordings have besides, each an option: a coded marker (a 4 × 4-bit square of duct
tape, 2.4 squares wide) over the board's centre on every ``marker_every``-th pose, extra poses with the
board half out of the image (``half_out``), the plate heated unevenly (``heating_gradient_k`` from its
left edge to its right), vignetting (the image's corners ``vignetting_k`` colder than its centre) and
8-bit frames from an automatic gain (``auto_gain``: each frame stretched from its own 1st–99th
percentile with a gain and an offset that change from frame to frame, as FLIR Lepton/Boson JPEGs are).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np
import numpy.typing as npt

from thermomap.camera import Intrinsics, camera_from_intrinsics
from thermomap.geometry import Transform
from thermomap.sim.primitives import Primitive, Rectangle
from thermomap.sim.recording import Recording
from thermomap.sim.rig import Lens, Rig, lens_intrinsics, random_T_cam_lidar
from thermomap.sim.scenarios.common import (
    MATERIAL,
    PoseTimeline,
    Room,
    in_image,
    noisy_frame,
    random_rotation,
    render_sequence,
    target_primitives,
)
from thermomap.sim.scene import Scene
from thermomap.sim.textures import Texture
from thermomap.targets import CheckerboardPattern, PlateTarget
from thermomap.types import ThermalFrame

__all__ = ["IntrinsicsOptions", "simulate_intrinsics"]

KINDS = ("full", "full+marker", "cut", "small", "absent")
FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]


@dataclass(frozen=True)
class IntrinsicsOptions:
    lens: Lens = "smokebot"
    poses: int = 25
    hold_s: float = 0.4
    move_s: float = 0.2
    plate_temperature_k: float = 318.0
    board: str = "default"  # "default" (7×9, 60 mm) or "small" (5×6, 45 mm)
    snapshots: bool = False  # one still frame per pose, snapshot_period_s apart
    snapshot_period_s: float = 1.0
    marker_every: int = 0  # a coded marker over the board's centre on every n-th pose (0: none)
    half_out: int = 0  # extra poses with the board half out of the image
    heating_gradient_k: float = 0.0  # plate temperature rise from its left edge to its right
    vignetting_k: float = 0.0  # image corners this much colder than the centre
    auto_gain: bool = False  # 8-bit frames, each from its own stretch (gain/offset changing per frame)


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


def _coded_marker(
    target: PlateTarget, rng: np.random.Generator
) -> tuple[Callable[[FloatArray, FloatArray], BoolArray], Callable[[FloatArray, FloatArray], BoolArray]]:
    """Masks (plate coordinates, metres) of a coded square over the board's centre, 2.4 squares wide.

    The square (first mask) is aluminium paint; its border and its 4 × 4 code bits (second mask) duct tape.
    """
    centre = target.object_points()[:, :2].mean(axis=0)
    side = 2.4 * target.pattern.square_m
    bits = rng.integers(0, 2, (6, 6)).astype(bool)
    bits[0, :] = bits[-1, :] = bits[:, 0] = bits[:, -1] = True  # the marker's solid border

    def cells(s: FloatArray, t: FloatArray) -> tuple[npt.NDArray[np.intp], npt.NDArray[np.intp], BoolArray]:
        i = np.floor((np.asarray(t) - centre[1] + side / 2) / side * 6).astype(np.intp)
        j = np.floor((np.asarray(s) - centre[0] + side / 2) / side * 6).astype(np.intp)
        return i, j, (i >= 0) & (i < 6) & (j >= 0) & (j < 6)

    def square(s: FloatArray, t: FloatArray) -> BoolArray:
        return cells(s, t)[2]

    def code(s: FloatArray, t: FloatArray) -> BoolArray:
        i, j, inside = cells(s, t)
        return np.asarray(inside & bits[np.clip(i, 0, 5), np.clip(j, 0, 5)], dtype=np.bool_)

    return square, code


def _plate_primitives(
    target: PlateTarget,
    T: Transform,
    options: IntrinsicsOptions,
    marker: tuple[
        Callable[[FloatArray, FloatArray], BoolArray], Callable[[FloatArray, FloatArray], BoolArray]
    ]
    | None,
) -> list[Primitive]:
    """The plate with the options' uneven heating and, when given, a coded marker of duct tape on it."""
    prims = target_primitives(target, T, options.plate_temperature_k)
    if marker is None and options.heating_gradient_k == 0.0:
        return prims
    plate = prims[0]
    assert isinstance(plate, Rectangle)
    texture = plate.texture
    width = target.plate_size_m[0]
    if options.heating_gradient_k != 0.0:
        base_k, rise = options.plate_temperature_k, options.heating_gradient_k

        def temperature(s: FloatArray, t: FloatArray) -> FloatArray:
            return np.asarray(
                base_k + rise * (np.asarray(s, dtype=np.float64) / width - 0.5), dtype=np.float64
            )

        texture = Texture(texture.material, temperature)
    if marker is not None:
        texture = texture.overlay(marker[0], MATERIAL["aluminium_paint"]).overlay(
            marker[1], MATERIAL["duct_tape"]
        )
    return [replace(plate, texture=texture), *prims[1:]]


def _vignetted(apparent_k: FloatArray, drop_k: float) -> FloatArray:
    if drop_k == 0.0:
        return apparent_k
    height, width = apparent_k.shape
    v, u = np.mgrid[0:height, 0:width]
    r2 = ((u - (width - 1) / 2) ** 2 + (v - (height - 1) / 2) ** 2) / (
        ((width - 1) / 2) ** 2 + ((height - 1) / 2) ** 2
    )
    return np.asarray(apparent_k - drop_k * r2, dtype=np.float64)


def _auto_gain(frame: ThermalFrame, rng: np.random.Generator) -> ThermalFrame:
    """An 8-bit frame as a camera's automatic gain makes it: its own 1st–99th percentile, jittered."""
    counts = frame.image.astype(np.float64)
    low, high = np.percentile(counts, [1.0, 99.0])
    span = max(high - low, 1.0) * rng.uniform(0.85, 1.15)
    offset = low + rng.uniform(-0.08, 0.08) * span
    gray = np.clip(np.rint(255.0 * (counts - offset) / span), 0, 255).astype(np.uint8)
    return ThermalFrame(gray, "mono8", frame.stamp_ns, frame.frame_id)


def _half_out_poses(
    target: PlateTarget, intr: Intrinsics, n: int, rng: np.random.Generator
) -> list[Transform]:
    """``n`` poses with the board's centre on an image edge (left, top, right, bottom in turn)."""
    camera = camera_from_intrinsics(intr)
    extent = max(target.plate_size_m)
    edges = [(0.0, 0.5), (0.5, 0.0), (1.0, 0.5), (0.5, 1.0)]
    poses = []
    for k in range(n):
        fu, fv = edges[k % 4]
        uv = np.array([[fu * (intr.width - 1), fv * (intr.height - 1)]])
        ray = camera.unproject(uv)[0]
        R = random_rotation(rng, (15.0, 15.0, 10.0))
        distance = intr.fx * extent / (rng.uniform(0.4, 0.6) * intr.height)
        poses.append(Transform(R, ray * distance - R @ target.centre_point()))
    return poses


def simulate_intrinsics(options: IntrinsicsOptions, seed: int, progress: object = None) -> Recording:
    rng = np.random.default_rng(seed)
    intr = lens_intrinsics(options.lens)
    rig = Rig(intr, random_T_cam_lidar(rng))
    target = board_target(options.board)
    poses_cam, kinds = _sample_poses(target, intr, options.poses, rng)
    if options.half_out:
        extra = _half_out_poses(target, intr, options.half_out, rng)
        for k, T in enumerate(extra):
            at = (k + 1) * len(poses_cam) // (len(extra) + 1)
            poses_cam.insert(at, T)
            kinds.insert(at, "cut")
    marker = _coded_marker(target, rng) if options.marker_every else None
    covered = [bool(marker is not None and i % options.marker_every == 0) for i in range(len(poses_cam))]
    kinds = [
        f"{kind}+marker" if cover and kind == "full" else kind
        for kind, cover in zip(kinds, covered, strict=True)
    ]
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

    cover_of = {id(T): covered[i] for i, T in enumerate(poses_cam)}

    def scene_at(T: Transform) -> Scene:
        on = marker if cover_of.get(id(T), False) else None
        return Scene(room_prims + _plate_primitives(target, T, options, on), room.temperature_k)

    tick = progress if callable(progress) else None
    apparent = render_sequence(frame_poses, scene_at, lambda _T: T_world_cam, rig, tick)
    frames = [
        noisy_frame(_vignetted(a, options.vignetting_k), rig, int(s), rng)
        for a, s in zip(apparent, stamps, strict=True)
    ]
    if options.auto_gain:
        frames = [_auto_gain(f, rng) for f in frames]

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
        "image_kind": frame_kind.astype("U16"),
        "T_cam_target_images": T_cam_target,
        "object_points": target.object_points(),
    }
    return rec
