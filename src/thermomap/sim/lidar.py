"""A Velodyne VLP-16 (Puck) simulator: exact ray casting of its 16 × 1800 firings per revolution.

Geometry and timing follow the VLP-16 user manual: 16 lasers at elevations −15° … +15° in steps of
2°, fired one every 2.304 µs in the order −15°, +1°, −13°, +3°, … (laser id 0 … 15); a column of
16 firings per azimuth step. The ``ring`` of a point is the laser's rank by elevation, as
``velodyne_pointcloud`` publishes it (ring 0 at −15°, ring 15 at +15°).

Frames: the LiDAR frame is REP-103 (``x`` forward, ``y`` left, ``z`` up). Azimuth 0 points along
``+x`` and the head turns clockwise seen from above (towards ``−y``), as a real VLP-16. A firing at
time ``t`` after the scan start looks along azimuth ``start + 2π·rotation_hz·t``.

Each return is the exact distance to the nearest surface plus white Gaussian range noise along the
ray (plus, if given, a constant range offset per laser, as real lasers have up to a few cm); rays that hit nothing, or whose measured range is outside ``[min_range_m, max_range_m]``, give
no point. ``intensity`` is the calibrated reflectivity a VLP-16 reports for diffuse targets,
``100 · ρ · cos θ`` (``ρ`` the material's Lambertian reflectance at 905 nm, ``θ`` the incidence
angle); beam divergence, multiple returns and specular glints are not modelled.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from thermomap.sim.poses import PoseLike, check_pose
from thermomap.sim.scene import Scene
from thermomap.types import PointCloud

__all__ = ["VLP16", "VLP16_ELEVATIONS_DEG", "VLP16_FIRING_INTERVAL_S", "ScanResult"]

FloatArray = npt.NDArray[np.float64]
PoseSource = PoseLike | Callable[[float], PoseLike]

VLP16_ELEVATIONS_DEG: tuple[float, ...] = (-15, 1, -13, 3, -11, 5, -9, 7, -7, 9, -5, 11, -3, 13, -1, 15)
VLP16_FIRING_INTERVAL_S = 2.304e-6


@dataclass(frozen=True)
class ScanResult:
    """One revolution of returns, in firing order (column by column, laser id within a column).

    Attributes
    ----------
    points_lidar
        (N, 3) float32 measured points in the LiDAR frame at each firing's time, metres.
    ring
        (N,) uint16 ring index (0 = lowest beam).
    time
        (N,) float32 seconds since the scan start (``stamp_ns``).
    intensity
        (N,) float32 calibrated reflectivity, 0-100.
    true_points_lidar
        (N, 3) float64 noiseless points on the surfaces, same frame as ``points_lidar``.
    primitive_id
        (N,) index of the scene primitive each point lies on.
    azimuth_rad
        (N,) azimuth of each firing, radians, clockwise from ``+x``.
    stamp_ns
        Scan start time, integer nanoseconds.
    """

    points_lidar: npt.NDArray[np.float32]
    ring: npt.NDArray[np.uint16]
    time: npt.NDArray[np.float32]
    intensity: npt.NDArray[np.float32]
    true_points_lidar: FloatArray
    primitive_id: npt.NDArray[np.intp]
    azimuth_rad: FloatArray
    stamp_ns: int = 0

    def __len__(self) -> int:
        return int(self.ring.shape[0])

    def to_point_cloud(self, frame_id: str = "velodyne") -> PointCloud:
        """The cloud as ``velodyne_pointcloud`` publishes it: ``x y z intensity ring time``."""
        return PointCloud(
            self.points_lidar.astype(np.float64),
            {"intensity": self.intensity, "ring": self.ring, "time": self.time},
            self.stamp_ns,
            frame_id,
        )


@dataclass(frozen=True)
class VLP16:
    """A VLP-16's beam geometry, timing and range noise.

    Attributes
    ----------
    elevations_deg
        Laser elevations in firing order (laser id 0 first), degrees.
    azimuth_step_deg
        Azimuth between consecutive columns (0.2° at 10 Hz).
    range_noise_m
        Standard deviation of the range noise (the manual's ±3 cm is about 2σ).
    max_range_m, min_range_m
        Returns outside this range are dropped.
    rotation_hz
        Revolutions per second.
    firing_interval_s
        Time between two consecutive lasers of a column.
    range_offsets_m
        Constant range offset of every laser, firing order (laser id 0 first), metres, added to every
        measured range (measured = true + offset + noise); empty (default): none.
    start_azimuth_deg
        Azimuth of the sweep's first column (where the driver cuts the revolution into clouds), degrees
        clockwise from ``+x``; 0 (default) starts at the front, 180 behind.
    """

    elevations_deg: tuple[float, ...] = VLP16_ELEVATIONS_DEG
    azimuth_step_deg: float = 0.2
    range_noise_m: float = 0.015
    max_range_m: float = 100.0
    min_range_m: float = 0.4
    rotation_hz: float = 10.0
    firing_interval_s: float = VLP16_FIRING_INTERVAL_S
    range_offsets_m: tuple[float, ...] = ()
    start_azimuth_deg: float = 0.0

    def __post_init__(self) -> None:
        elevations = tuple(float(e) for e in self.elevations_deg)
        if not elevations or not all(-90.0 < e < 90.0 for e in elevations):
            raise ValueError(f"elevations_deg must be angles in (-90, 90), got {self.elevations_deg!r}")
        object.__setattr__(self, "elevations_deg", elevations)
        offsets = tuple(float(o) for o in self.range_offsets_m)
        if offsets and (len(offsets) != len(elevations) or not all(math.isfinite(o) for o in offsets)):
            raise ValueError(
                f"range_offsets_m must hold {len(elevations)} finite values (one per laser) or none, "
                f"got {self.range_offsets_m!r}"
            )
        object.__setattr__(self, "range_offsets_m", offsets)
        n_az = 360.0 / self.azimuth_step_deg if self.azimuth_step_deg > 0 else math.nan
        if not (math.isfinite(n_az) and abs(n_az - round(n_az)) < 1e-9):
            raise ValueError(f"azimuth_step_deg must divide 360°, got {self.azimuth_step_deg}")
        if not (
            self.rotation_hz > 0 and self.range_noise_m >= 0 and 0 <= self.min_range_m < self.max_range_m
        ):
            raise ValueError("need rotation_hz > 0, range_noise_m >= 0 and 0 <= min_range_m < max_range_m")
        if not 0 <= self.firing_interval_s * len(elevations) <= self.column_period_s:
            raise ValueError(
                f"{len(elevations)} firings of {self.firing_interval_s} s do not fit in a column of "
                f"{self.column_period_s} s"
            )

    @property
    def n_lasers(self) -> int:
        return len(self.elevations_deg)

    @property
    def n_azimuths(self) -> int:
        """Columns per revolution (1800 for 0.2°)."""
        return round(360.0 / self.azimuth_step_deg)

    @property
    def column_period_s(self) -> float:
        """Time between two columns, seconds."""
        return self.azimuth_step_deg / (360.0 * self.rotation_hz)

    @property
    def rings(self) -> npt.NDArray[np.uint16]:
        """(L,) ring index of each laser id: its rank by elevation (0 for the lowest beam)."""
        ranks = np.empty(self.n_lasers, dtype=np.uint16)
        ranks[np.argsort(self.elevations_deg, kind="stable")] = np.arange(self.n_lasers, dtype=np.uint16)
        return ranks

    def firing_times_s(self) -> FloatArray:
        """(n_azimuths, L) firing time of every laser of every column, seconds since the scan start."""
        columns = np.arange(self.n_azimuths)[:, None] * self.column_period_s
        return np.asarray(
            columns + np.arange(self.n_lasers)[None, :] * self.firing_interval_s, dtype=np.float64
        )

    def beam_directions(self, azimuth_rad: npt.ArrayLike, laser: npt.ArrayLike) -> FloatArray:
        """(N, 3) unit beam directions in the LiDAR frame for azimuths (clockwise from +x) and laser ids."""
        az = np.asarray(azimuth_rad, dtype=np.float64)
        elev = np.radians(np.asarray(self.elevations_deg))[np.asarray(laser, dtype=np.intp)]
        c = np.cos(elev)
        return np.stack([c * np.cos(az), -c * np.sin(az), np.sin(elev)], axis=-1)

    def scan(
        self,
        scene: Scene,
        T_world_lidar: PoseSource,
        stamp_ns: int = 0,
        rng: np.random.Generator | None = None,
    ) -> ScanResult:
        """Simulate one revolution starting at azimuth 0.

        Parameters
        ----------
        scene
            The scene.
        T_world_lidar
            (4, 4) pose of the LiDAR in the world (``p_world = R p_lidar + t``), or a callable
            ``time_s -> pose`` (seconds since ``stamp_ns``) for a sensor that moves during the sweep;
            it is evaluated once per column (within a column the 16 firings span 37 µs).
        stamp_ns
            Scan start time, integer nanoseconds.
        rng
            Random generator for the range noise; required when ``range_noise_m > 0``.

        Returns
        -------
        ScanResult
            The returns; each point is expressed in the LiDAR frame at its own firing time (no
            motion compensation, as the real driver).
        """
        if self.range_noise_m > 0 and rng is None:
            raise ValueError("rng is required when range_noise_m > 0")
        n_az, n_l = self.n_azimuths, self.n_lasers
        times = self.firing_times_s()  # (n_az, L)
        azimuth = 2.0 * np.pi * self.rotation_hz * times + math.radians(self.start_azimuth_deg)
        laser = np.broadcast_to(np.arange(n_l), (n_az, n_l))
        d_lidar = self.beam_directions(azimuth.ravel(), laser.ravel())  # (N, 3), column-major order
        if callable(T_world_lidar):
            column_t = times[:, 0]
            poses = np.stack([check_pose(T_world_lidar(float(t)), "T_world_lidar(t)") for t in column_t])
            R = np.repeat(poses[:, :3, :3], n_l, axis=0)  # (N, 3, 3)
            origins = np.repeat(poses[:, :3, 3], n_l, axis=0)
            d_world = np.einsum("nij,nj->ni", R, d_lidar)
        else:
            T = check_pose(T_world_lidar, "T_world_lidar")
            origins = T[:3, 3].copy()
            d_world = d_lidar @ T[:3, :3].T
        hits = scene.cast(origins, d_world, packet_size=256)
        range_m = hits.t
        noise = (
            rng.normal(0.0, self.range_noise_m, range_m.shape) if rng is not None else np.zeros(range_m.shape)
        )
        measured = range_m + noise
        if self.range_offsets_m:
            measured = measured + np.asarray(self.range_offsets_m)[laser.ravel()]
        keep = hits.hit & (measured >= self.min_range_m) & (measured <= self.max_range_m)
        cos_incidence = np.clip(-np.einsum("ij,ij->i", d_world[keep], hits.normal[keep]), 0.0, 1.0)
        reflectivity = np.array([m.lidar_reflectivity for m in scene.materials])[hits.material_id[keep]]
        rings = np.broadcast_to(self.rings, (n_az, n_l)).ravel()
        return ScanResult(
            points_lidar=(measured[keep, None] * d_lidar[keep]).astype(np.float32),
            ring=rings[keep].astype(np.uint16),
            time=times.ravel()[keep].astype(np.float32),
            intensity=(100.0 * reflectivity * cos_incidence).astype(np.float32),
            true_points_lidar=range_m[keep, None] * d_lidar[keep],
            primitive_id=hits.primitive_id[keep],
            azimuth_rad=azimuth.ravel()[keep],
            stamp_ns=int(stamp_ns),
        )
