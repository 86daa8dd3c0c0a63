"""Plate sets scanned by a VLP-16 with known per-laser range offsets, for the ring-offset calibration.

The plates are scanned by :class:`thermomap.sim.lidar.VLP16` (exact ray casting, 1.5 cm range noise)
with known per-laser offsets; the camera planes carry a small PnP-like error. Offsets are only determined
up to the gauge (no common offset, no linear trend in elevation over the points), so
:func:`gauge_free_truth` draws the truth free of that trend: ±1 cm per ring minus its count-weighted line
in elevation. Used by the ring-offset tests of ``thermomap.calib`` and of ``thermomap calibrate``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from thermomap.calib import PlaneObservation
from thermomap.calib.ring_offsets import VLP16_RING_ELEVATIONS_DEG
from thermomap.geometry import Transform, so3_exp
from thermomap.sim.lidar import VLP16
from thermomap.sim.primitives import Rectangle
from thermomap.sim.rig import R_CAM_LIDAR_NOMINAL
from thermomap.sim.scene import Scene

Array = npt.NDArray[np.float64]
PLATE_SIZE_M = (0.8, 1.0)
ELEVATIONS = np.array(VLP16_RING_ELEVATIONS_DEG)


@dataclass(frozen=True)
class PlateSet:
    """Plane observations, the rings of their points (the clouds' ring field) and the truth."""

    observations: list[PlaneObservation]
    rings: list[npt.NDArray[np.intp]]
    T_true: Transform
    offsets_by_ring_m: Array


def simulate_plates(
    rng: np.random.Generator,
    offsets_by_ring_m: npt.ArrayLike,
    num_plates: int = 16,
    cam_offset_m: float = 0.002,
    cam_tilt_rad: float = 0.002,
) -> PlateSet:
    """Plates 0.8 × 1.0 m at 1.5–3.5 m, centres from −9° to +9° elevation, tilted up to 35°, one scan each.

    The same ``rng`` state gives the same plates, rays and noise whatever the offsets.
    """
    R = so3_exp(rng.normal(scale=np.radians(2.0), size=3)) @ R_CAM_LIDAR_NOMINAL
    T = Transform(R, -R @ (np.array([0.05, 0.0, 0.10]) + rng.normal(scale=0.02, size=3)))
    truth = np.asarray(offsets_by_ring_m, dtype=np.float64)
    lidar = VLP16(range_offsets_m=tuple(float(v) for v in truth[VLP16().rings]))
    obs: list[PlaneObservation] = []
    rings: list[npt.NDArray[np.intp]] = []
    for k, height in enumerate(np.linspace(-0.16, 0.16, num_plates)):
        range_m = rng.uniform(1.5, 3.5)
        az, el = rng.uniform(-0.4, 0.4), height + rng.uniform(-0.02, 0.02)
        centre = range_m * np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
        facing = centre / np.linalg.norm(centre)
        n = so3_exp(rng.normal(size=3) * np.radians(20.0)) @ facing
        if n @ facing < np.cos(np.radians(35.0)):
            n = facing
        u = np.cross(n, [0.0, 0.0, 1.0])
        u /= np.linalg.norm(u)
        v = np.cross(n, u)
        su, sv = PLATE_SIZE_M
        plate = Rectangle.from_corner(centre - su / 2 * u - sv / 2 * v, u, v, (su, sv))
        scan = lidar.scan(Scene([plate]), np.eye(4), rng=rng)
        n_c = T.R @ n
        d_c = float(n @ centre + n_c @ T.t)
        obs.append(
            PlaneObservation(
                so3_exp(cam_tilt_rad * rng.normal(size=3)) @ n_c,
                d_c + cam_offset_m * float(rng.normal()),
                scan.points_lidar.astype(np.float64),
                pair_id=f"plate{k:02d}",
                sigma_cam_m=cam_offset_m,
                sigma_cam_rad=cam_tilt_rad,
            )
        )
        rings.append(scan.ring.astype(np.intp))
    return PlateSet(obs, rings, T, truth)


def gauge_free_truth(rng: np.random.Generator, plates: PlateSet, amplitude_m: float = 0.01) -> Array:
    """±``amplitude_m`` per ring minus its least-squares line in elevation weighted by the point counts."""
    counts = np.bincount(np.concatenate(plates.rings), minlength=ELEVATIONS.size).astype(np.float64)
    raw = amplitude_m * rng.choice([-1.0, 1.0], ELEVATIONS.size)
    V = np.column_stack([np.ones(ELEVATIONS.size), ELEVATIONS]) * np.sqrt(counts)[:, None]
    coef = np.linalg.lstsq(V, raw * np.sqrt(counts), rcond=None)[0]
    out: Array = raw - np.column_stack([np.ones(ELEVATIONS.size), ELEVATIONS]) @ coef
    return out
