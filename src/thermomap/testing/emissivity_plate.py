"""Synthetic registered stacks of a heated aluminium plate with duct-tape shapes (the seed's Section 5.2).

The plate (0.56 m × 0.70 m, frame origin at its top-left corner, ``z`` into the plate) turns about
its vertical axis in front of a fixed pinhole camera, so the viewing angle grows from 0 to
``max_deg``; the reference view is the frontal one. Every reference pixel's signal follows the
seed's equation 6 with Fresnel emissivity (bare aluminium ``n = 30, k = 45``, duct tape
``n = 1.5, k = 0.1``, as in the simulator's materials) plus white NETD noise in kelvin. Used by the
emissivity tests and ``bench/bench_emissivity.py``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from thermomap.camera import Intrinsics, PinholeCamera
from thermomap.emissivity import DIELECTRIC, METAL, UNKNOWN, plate_points, viewing_angles_from_poses
from thermomap.radiometry import apparent_temperature, directional_emissivity

Array = npt.NDArray[np.float64]
PLATE_M = (0.56, 0.70)
T_METAL_K, T_TAPE_K, T_AMB_K = 317.0, 316.0, 295.0
METAL_NK, TAPE_NK = (30.0, 45.0), (1.5, 0.1)


@dataclass(frozen=True)
class Stack:
    """A registered stack of views of the plate and its truth (see :func:`make_stack`)."""

    apparent_k: Array  # (F, H, W)
    theta_rad: Array  # (F, H, W)
    labels: npt.NDArray[np.int8]  # true materials, UNKNOWN off the plate
    truth_k: Array  # (H, W) true surface temperature, NaN off the plate
    plate: npt.NDArray[np.bool_]
    camera: PinholeCamera
    poses: Array  # (F, 4, 4) T_cam_plate


def pinhole(width: int, height: int, hfov_deg: float = 45.0) -> PinholeCamera:
    """A distortion-free camera of ``width`` × ``height`` pixels and ``hfov_deg`` horizontal field of view."""
    f = width / 2 / np.tan(np.radians(hfov_deg / 2))
    K = np.array([[f, 0.0, (width - 1) / 2], [0.0, f, (height - 1) / 2], [0.0, 0.0, 1.0]])
    return PinholeCamera(Intrinsics("pinhole", K, np.zeros(5), width, height))


def turning_plate_poses(n_views: int, max_deg: float, distance_m: float = 1.2) -> Array:
    """T_cam_plate of a plate whose centre stays on the optical axis while it turns about its y axis."""
    poses = np.empty((n_views, 4, 4))
    for i, a in enumerate(np.radians(np.linspace(0.0, max_deg, n_views))):
        R = np.array([[np.cos(a), 0.0, np.sin(a)], [0.0, 1.0, 0.0], [-np.sin(a), 0.0, np.cos(a)]])
        poses[i] = np.eye(4)
        poses[i, :3, :3] = R
        poses[i, :3, 3] = np.array([0.0, 0.0, distance_m]) - R @ np.array(
            [PLATE_M[0] / 2, PLATE_M[1] / 2, 0.0]
        )
    return poses


def tape_mask(x: Array, y: Array) -> npt.NDArray[np.bool_]:
    """A ring and two bars of 5 cm tape in plate coordinates (metres)."""
    ring = np.abs(np.hypot(x - 0.28, y - 0.20) - 0.10) < 0.025
    bar1 = (np.abs(x - 0.15) < 0.025) & (y > 0.40) & (y < 0.65)
    bar2 = (np.abs(y - 0.55) < 0.025) & (x > 0.30) & (x < 0.50)
    return np.asarray(ring | bar1 | bar2)


def make_stack(
    rng: np.random.Generator,
    width: int = 160,
    height: int = 120,
    n_views: int = 60,
    max_deg: float = 70.0,
    netd_k: float = 0.03,
    ambient_k: float = T_AMB_K,
) -> Stack:
    """The plate at :data:`T_METAL_K` (tape :data:`T_TAPE_K`, plus a gentle gradient) turning from 0 to
    ``max_deg`` over ``n_views`` views, seen at ``width`` × ``height`` pixels with ``netd_k`` noise."""
    camera = pinhole(width, height)
    poses = turning_plate_poses(n_views, max_deg)
    theta = viewing_angles_from_poses(camera, poses)
    X = plate_points(camera, poses[0])
    x, y = X[..., 0], X[..., 1]
    plate = (x > 0.0) & (x < PLATE_M[0]) & (y > 0.0) & (y < PLATE_M[1])
    labels = np.where(plate, METAL, UNKNOWN).astype(np.int8)
    labels[plate & tape_mask(x, y)] = DIELECTRIC
    truth = np.where(labels == METAL, T_METAL_K, T_TAPE_K) + 0.2 * np.sin(10.0 * x)  # a gentle gradient
    truth[~plate] = np.nan
    n = np.where(labels == METAL, METAL_NK[0], TAPE_NK[0])
    k = np.where(labels == METAL, METAL_NK[1], TAPE_NK[1])
    eps = directional_emissivity(np.nan_to_num(theta), n[None], k[None])
    apparent = apparent_temperature(np.nan_to_num(truth, nan=300.0)[None], ambient_k, eps)
    apparent = apparent + rng.normal(0.0, netd_k, apparent.shape)
    apparent[:, ~plate] = np.nan
    theta[:, ~plate] = np.nan
    return Stack(apparent, theta, labels, truth, plate, camera, poses)
