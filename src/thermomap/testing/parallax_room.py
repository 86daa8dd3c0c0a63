"""A room with a hot panel seen past a pillar and a pipe close to the sensors, with exact ground truth.

Every surface is a black body (n = 1: emissivity 1 at every angle, no reflections), so the temperature a
camera pixel shows is the surface temperature and the truth of every LiDAR point is its surface's
texture temperature. The rig is the simulator's: the camera ~10 cm above the LiDAR, with a random
extrinsic of a few degrees and centimetres.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
from scipy.ndimage import maximum_filter, minimum_filter

from thermomap.camera import CameraModel, Intrinsics, PinholeCamera
from thermomap.geometry import Transform, so3_exp
from thermomap.radiometry import DEFAULT_CONSTANTS
from thermomap.sim.lidar import VLP16
from thermomap.sim.materials import Material
from thermomap.sim.primitives import Box, Cylinder, Rectangle
from thermomap.sim.rig import R_CAM_LIDAR_NOMINAL
from thermomap.sim.scene import Scene
from thermomap.sim.textures import Texture
from thermomap.sim.thermal import render_thermal

Array = npt.NDArray[np.float64]
BLACK = Material("black", n=1.0, k=0.0, lidar_reflectivity=0.5)

PANEL_X_M = 4.0
PIPE_X_M = 1.3


def _box(
    lo: tuple[float, float, float], hi: tuple[float, float, float], textures: Texture | tuple[Texture, ...]
) -> Box:
    pose = np.eye(4)
    pose[:3, 3] = lo
    return Box(tuple(h - low for low, h in zip(lo, hi, strict=True)), textures, pose)  # type: ignore[arg-type]


def parallax_scene() -> Scene:
    """The room: walls 295 K, floor 294 K; panel 322-336 K at 4 m; pillar 299 K and pipe 303 K in front."""
    wall, floor = Texture(0, 295.0), Texture(0, 294.0)
    room = _box((-3.0, -4.0, -0.75), (7.5, 4.0, 2.4), (wall, wall, wall, wall, floor, wall))
    ey, ez = np.array([0.0, 1.0, 0.0]), np.array([0.0, 0.0, 1.0])
    panel = Rectangle.from_corner(
        [PANEL_X_M, -1.6, -0.55], ey, ez, (3.0, 1.8), Texture.gradient(0, 322.0, 336.0, 3.0, along=0)
    )
    pillar = _box((1.45, 0.25, -0.75), (1.75, 0.55, 2.4), Texture(0, 299.0))
    pipe_pose = np.eye(4)
    pipe_pose[:3, :3] = np.column_stack([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])  # axis along +y
    pipe_pose[:3, 3] = (PIPE_X_M, -1.3, 0.33)
    pipe = Cylinder(0.06, 1.4, Texture(0, 303.0), pipe_pose)
    body_pose = np.eye(4)
    body_pose[:3, 3] = (2.6, -0.9, -0.75)
    body = Cylinder(0.2, 1.75, Texture(0, 307.0), body_pose)
    crate = _box((2.0, 0.6, -0.75), (2.6, 1.4, -0.25), Texture(0, 297.0))
    return Scene([room, panel, pillar, pipe, body, crate], 295.0, (BLACK,))


@dataclass(frozen=True)
class ParallaxCase:
    """One synchronised scan and frame of :func:`parallax_scene`, with the truth of every point.

    ``points_lidar`` are the measured (noisy) points, ``truth_k`` their surfaces' temperatures; the masks
    come from exact ray casts: ``in_image`` (the measured point projects into the image with the true
    calibration), ``seen`` (the camera's ray to the true point first meets the point's own surface),
    ``hidden`` (in the image but not seen) and ``smooth`` (the frame varies by less than 1 K within 2 px
    of the point's pixel).
    """

    scene: Scene
    camera: CameraModel
    T_cam_lidar: Transform
    T_world_lidar: Transform
    frame_k: Array
    points_lidar: Array
    ring: npt.NDArray[np.uint16]
    truth_k: Array
    in_image: npt.NDArray[np.bool_]
    seen: npt.NDArray[np.bool_]
    hidden: npt.NDArray[np.bool_]
    smooth: npt.NDArray[np.bool_]


def make_case(
    rng: np.random.Generator,
    scene: Scene,
    camera: CameraModel,
    T_cam_lidar: Transform,
    T_world_lidar: Transform | None = None,
) -> ParallaxCase:
    """Scan and render ``scene`` from the rig at ``T_world_lidar`` and work out the truth."""
    T_wl = T_world_lidar or Transform.identity()
    T_world_cam = T_wl @ T_cam_lidar.inverse()
    render = render_thermal(scene, camera, T_world_cam.matrix, DEFAULT_CONSTANTS, rng, reflections=False)
    scan = VLP16().scan(scene, T_wl.matrix, rng=rng)
    points = scan.points_lidar.astype(np.float64)
    true_world = T_wl.apply(scan.true_points_lidar)
    truth = scene.cast(T_wl.t, true_world - T_wl.t).temperature_k
    uv, ok = camera.project(T_cam_lidar.apply(points))
    in_image = ok & camera.in_image(uv)
    to_point = true_world - T_world_cam.t
    hits = scene.cast(T_world_cam.t, to_point)
    own = (hits.primitive_id == scan.primitive_id) & (
        np.abs(hits.t - np.linalg.norm(to_point, axis=1)) < 0.01
    )
    frame = render.noisy_k
    local_range = maximum_filter(frame, size=5) - minimum_filter(frame, size=5)
    col = np.clip(np.rint(np.nan_to_num(uv[:, 0])), 0, camera.width - 1).astype(np.intp)
    row = np.clip(np.rint(np.nan_to_num(uv[:, 1])), 0, camera.height - 1).astype(np.intp)
    return ParallaxCase(
        scene=scene,
        camera=camera,
        T_cam_lidar=T_cam_lidar,
        T_world_lidar=T_wl,
        frame_k=frame,
        points_lidar=points,
        ring=scan.ring,
        truth_k=truth,
        in_image=in_image,
        seen=in_image & own,
        hidden=in_image & ~own,
        smooth=local_range[row, col] < 1.0,
    )


def small_camera() -> PinholeCamera:
    """A 320×240 camera with mild distortion (fast renders for multi-frame tests)."""
    K = np.array([[400.0, 0.0, 161.0], [0.0, 401.0, 118.5], [0.0, 0.0, 1.0]])
    return PinholeCamera(Intrinsics("pinhole", K, np.array([-0.08, 0.12, 0.0005, -0.0004, 0.0]), 320, 240))


def random_rig(rng: np.random.Generator) -> Transform:
    """A LiDAR→camera transform near the standard mount (camera looking along the LiDAR's +x), ~3° off."""
    return Transform(
        so3_exp(np.deg2rad(3.0) * rng.normal(size=3)) @ R_CAM_LIDAR_NOMINAL, np.array([0.02, 0.1, -0.03])
    )


def random_cloud(rng: np.random.Generator, n: int, inf_rows: int = 0) -> npt.NDArray[np.float64]:
    """(n, 3) points: two thirds in front of the camera (+x of the LiDAR, within ~35°), the rest all around;
    4 rows NaN and ``inf_rows`` rows with an infinite y."""
    points = rng.normal(size=(n, 3)) * rng.uniform(0.5, 10.0, size=(n, 1))
    front = 2 * n // 3
    points[:front] = np.column_stack([np.ones(front), rng.uniform(-0.7, 0.7, (front, 2))])
    points[:front] *= rng.uniform(1.0, 10.0, (front, 1))
    points[rng.choice(n, 4, replace=False)] = np.nan
    if inf_rows:
        points[rng.choice(n, inf_rows, replace=False), 1] = np.inf
    return points
