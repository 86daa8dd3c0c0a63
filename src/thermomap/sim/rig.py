"""The simulated sensor stack: a FLIR A655sc-like thermal camera rigidly mounted above a VLP-16.

The ground-truth extrinsic is the usual mounting (camera ~10 cm above the LiDAR, looking forward)
composed with a random rotation of a few degrees and a translation offset of centimetres, so that no
algorithm can guess it from the nominal mounting.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import numpy as np
import numpy.typing as npt

from thermomap.camera import Intrinsics
from thermomap.geometry import Transform, so3_exp
from thermomap.radiometry import PlanckConstants

__all__ = [
    "LENSES",
    "R_CAM_LIDAR_NOMINAL",
    "Clock",
    "Rig",
    "lens_intrinsics",
    "random_T_cam_lidar",
]

Lens = Literal["smokebot", "mild", "fisheye"]
LENSES: tuple[Lens, ...] = ("smokebot", "mild", "fisheye")

# LiDAR x forward / y left / z up  ->  camera x right / y down / z forward.
R_CAM_LIDAR_NOMINAL = np.array([[0.0, -1.0, 0.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0]])
CAMERA_ABOVE_LIDAR_M = np.array([0.03, 0.0, 0.10])  # camera centre in the LiDAR frame (nominal)


def lens_intrinsics(lens: Lens = "smokebot") -> Intrinsics:
    """Intrinsics of the simulated thermal camera (640×480).

    ``smokebot``: the SmokeBot project's example calibration file (FLIR A655sc: fx = fy = 797.8 px, strong
    5-coefficient distortion);
    ``mild``: a longer lens with mild distortion; ``fisheye``: a wide lens in the OpenCV fisheye model.
    """
    if lens == "smokebot":
        K = np.array(
            [
                [797.79318641666737, 0.0, 390.59562691094516],
                [0.0, 797.79318641666737, 283.4601216476961],
                [0, 0, 1],
            ]
        )
        dist = np.array(
            [
                -0.11367139173063034,
                -0.68754577114807203,
                9.9828733379039186e-04,
                6.7004617733327334e-03,
                1.8637294421462314,
            ]
        )
        return Intrinsics("pinhole", K, dist, 640, 480)
    if lens == "mild":
        K = np.array([[905.0, 0.0, 322.5], [0.0, 903.0, 238.0], [0.0, 0.0, 1.0]])
        return Intrinsics("pinhole", K, np.array([-0.08, 0.12, 0.0005, -0.0004, 0.0]), 640, 480)
    if lens == "fisheye":
        K = np.array([[330.0, 0.0, 321.0], [0.0, 329.0, 242.0], [0.0, 0.0, 1.0]])
        return Intrinsics("fisheye", K, np.array([-0.02, 0.004, -0.001, 0.0002]), 640, 480)
    raise ValueError(f"lens must be one of {LENSES}, got {lens!r}")


def random_T_cam_lidar(
    rng: np.random.Generator, rotation_deg: float = 3.0, translation_m: float = 0.02
) -> Transform:
    """The nominal mounting composed with a random rotation (σ per axis) and translation offset."""
    nominal = Transform(R_CAM_LIDAR_NOMINAL, -R_CAM_LIDAR_NOMINAL @ CAMERA_ABOVE_LIDAR_M)
    phi = np.deg2rad(rotation_deg) * rng.normal(size=3)
    dt = translation_m * rng.uniform(-1.0, 1.0, size=3)
    return Transform(so3_exp(phi), dt) @ nominal


@dataclass(frozen=True)
class Clock:
    """Stamps of the two sensors: free-running clocks with a constant offset and jitter.

    Images come at ``image_rate_hz`` (25 Hz for the A655sc at 640×480), clouds at ``cloud_rate_hz``
    (one VLP-16 revolution), offset by ``cloud_offset_ns`` and each stamp jittered (σ ``jitter_ns``).
    """

    image_rate_hz: float = 25.0
    cloud_rate_hz: float = 10.0
    start_ns: int = 1_700_000_000_000_000_000
    cloud_offset_ns: int = 7_300_000
    jitter_ns: int = 1_000_000

    def image_stamps_ns(self, duration_s: float, rng: np.random.Generator) -> npt.NDArray[np.int64]:
        return self._stamps(self.image_rate_hz, 0, duration_s, rng)

    def cloud_stamps_ns(self, duration_s: float, rng: np.random.Generator) -> npt.NDArray[np.int64]:
        return self._stamps(self.cloud_rate_hz, self.cloud_offset_ns, duration_s, rng)

    def _stamps(
        self, rate_hz: float, offset_ns: int, duration_s: float, rng: np.random.Generator
    ) -> npt.NDArray[np.int64]:
        n = int(np.floor(duration_s * rate_hz)) + 1
        period_ns = 1e9 / rate_hz
        jitter = np.clip(rng.normal(0.0, self.jitter_ns, n), -3 * self.jitter_ns, 3 * self.jitter_ns)
        ideal = np.arange(n) * period_ns + offset_ns + jitter
        return self.start_ns + np.round(ideal).astype(np.int64)


@dataclass(frozen=True)
class Rig:
    """The sensor stack: camera model and settings, LiDAR, extrinsic and clocks."""

    intrinsics: Intrinsics
    T_cam_lidar: Transform
    constants: PlanckConstants = field(default_factory=PlanckConstants)
    netd_k: float = 0.03
    blur_sigma_px: float = 0.6
    supersample: int = 3
    kelvin_per_count: float = 0.01
    clock: Clock = field(default_factory=Clock)
    image_frame_id: str = "thermal_camera"
    cloud_frame_id: str = "velodyne"

    @property
    def T_lidar_cam(self) -> Transform:
        return self.T_cam_lidar.inverse()
