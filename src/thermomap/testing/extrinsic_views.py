"""Synthetic plate and trihedron observations for the extrinsic LiDAR→camera calibration, with known truth.

Used by the calibration tests and ``bench/bench_extrinsic.py``.

Noise assumed (a 640×480 thermal camera, f ≈ 800 px, checkerboard corners detected to ≈ 0.1–0.15 px: a
``cv2.solvePnP`` simulation of the 7×9 × 60 mm pattern at 1.5–3.5 m gives normal errors of 0.07–0.3° (total
angle) and centroid offset errors of 0.25–1.3 mm): camera-plane tilt σ = 0.1° about each in-plane axis and
offset σ = 1 mm at the plate centre. LiDAR (VLP-16): 16 rings 2° apart from −15° to +15°, 0.2° azimuth
steps, 1.5 cm range noise along the ray, 3 % stray points (0.05–0.4 m behind the target along the ray, as mixed
returns from the background).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from thermomap.calib import PlaneObservation
from thermomap.geometry import Transform, so3_exp
from thermomap.sim.rig import R_CAM_LIDAR_NOMINAL  # LiDAR (x forward, z up) -> camera (z forward, y down)

Array = npt.NDArray[np.float64]

VLP16_ELEVATIONS_RAD = np.radians(np.arange(-15.0, 15.1, 2.0))
VLP16_AZIMUTH_STEP_RAD = np.radians(0.2)
PLATE_SIZE_M = (0.56, 0.70)
TRIHEDRON_FACE_M = 0.60


@dataclass(frozen=True)
class Noise:
    """Noise levels of a synthetic set."""

    range_m: float = 0.015
    cam_tilt_rad: float = float(np.radians(0.1))
    cam_offset_m: float = 0.001
    outlier_fraction: float = 0.03
    scans: int = 1


EXACT = Noise(range_m=0.0, cam_tilt_rad=0.0, cam_offset_m=0.0, outlier_fraction=0.0)


def true_transform(rng: np.random.Generator) -> Transform:
    """Camera ~10 cm above the LiDAR looking forward, a few degrees and centimetres off nominal."""
    R = so3_exp(rng.normal(scale=np.radians(2.0), size=3)) @ R_CAM_LIDAR_NOMINAL
    camera_in_lidar = np.array([0.05, 0.0, 0.10]) + rng.normal(scale=0.02, size=3)
    return Transform(R, -R @ camera_in_lidar)


def _cast_rays(
    rng: np.random.Generator,
    faces: list[tuple[Array, Array, Array, float, float]],
    noise: Noise,
) -> list[Array]:
    """Intersect VLP-16 rays with rectangles ``(origin, axis_u, axis_v, size_u, size_v)``; first hit wins.

    Returns the noisy points of each face (LiDAR frame), with stray points injected.
    """
    corners = np.concatenate([[o, o + su * u, o + sv * v, o + su * u + sv * v] for o, u, v, su, sv in faces])
    az = np.arctan2(corners[:, 1], corners[:, 0])
    # Each revolution fires at azimuths shifted by a random fraction of the step.
    steps = np.arange(az.min() - 0.01, az.max() + 0.01, VLP16_AZIMUTH_STEP_RAD)
    azimuths = np.concatenate([steps + rng.uniform(0, VLP16_AZIMUTH_STEP_RAD) for _ in range(noise.scans)])
    el, a = np.meshgrid(VLP16_ELEVATIONS_RAD, azimuths, indexing="ij")
    rays = np.stack([np.cos(el) * np.cos(a), np.cos(el) * np.sin(a), np.sin(el)], axis=-1).reshape(-1, 3)
    best = np.full(rays.shape[0], np.inf)
    owner = np.full(rays.shape[0], -1)
    for f, (o, u, v, su, sv) in enumerate(faces):
        n = np.cross(u, v)
        with np.errstate(divide="ignore", invalid="ignore"):
            s = (o @ n) / (rays @ n)
        p = rays * s[:, None] - o
        inside = (s > 0) & (np.abs(p @ u - su / 2) <= su / 2) & (np.abs(p @ v - sv / 2) <= sv / 2)
        hit = inside & (s < best)
        best[hit] = s[hit]
        owner[hit] = f
    out = []
    for f in range(len(faces)):
        idx = np.flatnonzero(owner == f)
        s = best[idx] + rng.normal(scale=noise.range_m, size=idx.size)
        stray = rng.random(idx.size) < noise.outlier_fraction
        s[stray] += rng.uniform(0.05, 0.4, stray.sum())  # mixed returns from the background behind
        out.append(rays[idx] * s[:, None])
    return out


def _camera_plane(
    rng: np.random.Generator, T: Transform, normal_lidar: Array, centre_lidar: Array, noise: Noise
) -> tuple[Array, float]:
    """The camera's estimate of a plane: tilted about and shifted at the target centre (PnP-like)."""
    n = T.R @ normal_lidar
    c = T.apply(centre_lidar)
    tilt = rng.normal(scale=noise.cam_tilt_rad, size=3)
    tilt -= (tilt @ n) * n
    n_est = so3_exp(tilt) @ n
    c_est = c + rng.normal(scale=noise.cam_offset_m) * n
    return n_est, float(n_est @ c_est)


def _random_orientation(rng: np.random.Generator, facing: Array, max_tilt_deg: float) -> Array:
    """Rotation whose third column points along ``facing`` tilted by up to ``max_tilt_deg`` (any roll)."""
    z = facing / np.linalg.norm(facing)
    x = np.cross([0.0, 0.0, 1.0], z)
    x /= np.linalg.norm(x)
    R0 = np.column_stack([x, np.cross(z, x), z])
    tilt = np.radians(rng.uniform(-max_tilt_deg, max_tilt_deg, 2))
    roll = np.radians(rng.uniform(-30.0, 30.0))
    out: Array = R0 @ so3_exp([tilt[0], tilt[1], roll])
    return out


def make_plate_observations(
    rng: np.random.Generator,
    T_cam_lidar: Transform,
    num_poses: int = 15,
    noise: Noise = Noise(),
    max_tilt_deg: float = 35.0,
    min_points: int = 60,
    facing: Array | None = None,
) -> list[PlaneObservation]:
    """Plates 0.56 × 0.70 m at 1.5–3.5 m with varied orientations, seen by a VLP-16 and the camera.

    The plate normals point away from the sensors, tilted by up to ``max_tilt_deg`` from the line of sight
    (or from ``facing``, LiDAR frame, when given: then all plates face the same way).
    """
    obs: list[PlaneObservation] = []
    while len(obs) < num_poses:
        rng_m = rng.uniform(1.5, 3.5)
        az, el = rng.uniform(-0.35, 0.35), rng.uniform(-0.08, 0.08)
        centre = rng_m * np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
        R = _random_orientation(rng, centre if facing is None else facing, max_tilt_deg)
        u, v, n = R[:, 0], R[:, 1], R[:, 2]
        su, sv = PLATE_SIZE_M
        (points,) = _cast_rays(rng, [(centre - su / 2 * u - sv / 2 * v, u, v, su, sv)], noise)
        if points.shape[0] < min_points:
            continue
        n_c, d_c = _camera_plane(rng, T_cam_lidar, n, centre, noise)
        obs.append(PlaneObservation(n_c, d_c, points, pair_id=f"plate{len(obs):02d}"))
    return obs


def make_trihedron_observations(
    rng: np.random.Generator,
    T_cam_lidar: Transform,
    num_poses: int = 15,
    noise: Noise = Noise(),
    min_points: int = 30,
) -> list[PlaneObservation]:
    """Trihedra (three orthogonal 0.6 m faces meeting in a concave corner) at 1.5–3.5 m."""
    obs: list[PlaneObservation] = []
    pose = 0
    while pose < num_poses:
        rng_m = rng.uniform(1.5, 3.5)
        az, el = rng.uniform(-0.3, 0.3), rng.uniform(-0.1, 0.1)
        corner = rng_m * np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
        # The corner's inner diagonal (1, 1, 1)/√3 points back at the sensors, spun and tilted at random.
        R_face = _random_orientation(rng, -corner, 12.0)
        diag = np.ones(3) / np.sqrt(3.0)
        x = np.cross(diag, [0.0, 0.0, 1.0])
        x /= np.linalg.norm(x)
        B = np.column_stack([x, np.cross(diag, x), diag])  # maps (1,1,1)/√3 to the third axis
        R_lt = R_face @ B.T @ so3_exp([0.0, 0.0, 0.0]) @ so3_exp(diag * rng.uniform(-0.5, 0.5))
        X, Y, Z = R_lt[:, 0], R_lt[:, 1], R_lt[:, 2]
        a = TRIHEDRON_FACE_M
        faces = [(corner, X, Y, a, a), (corner, Y, Z, a, a), (corner, Z, X, a, a)]
        clouds = _cast_rays(rng, faces, noise)
        if min(c.shape[0] for c in clouds) < min_points:
            continue
        for j, ((_, u, v, su, sv), points) in enumerate(zip(faces, clouds, strict=True)):
            normal = np.cross(u, v)
            n_c, d_c = _camera_plane(rng, T_cam_lidar, normal, corner + su / 2 * u + sv / 2 * v, noise)
            obs.append(PlaneObservation(n_c, d_c, points, pair_id=f"tri{pose:02d}", plane_id=j))
        pose += 1
    return obs


def perturbed(T: Transform, rng: np.random.Generator, angle_deg: float, shift_m: float) -> Transform:
    """``T`` moved by a random rotation of ``angle_deg`` and a random translation of ``shift_m``."""
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    shift = rng.normal(size=3)
    shift *= shift_m / np.linalg.norm(shift)
    return Transform(so3_exp(np.radians(angle_deg) * axis) @ T.R, T.t + shift)


def errors(estimate: Transform, truth: Transform) -> tuple[float, float]:
    """(rotation error in degrees, translation error in metres)."""
    return float(np.degrees(estimate.rotation_angle_to(truth))), estimate.translation_distance_to(truth)
