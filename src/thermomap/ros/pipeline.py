"""What the ``thermal_mapping`` node does with one synchronised pair, without ROS.

:class:`MappingPipeline` runs :func:`thermomap.pipeline.map_frame` (the calibration's ring offsets,
full camera model, ring-mesh occlusion, bilinear kelvin lookup) and builds the two published clouds
in the input cloud's frame and stamp:

- ``/pointcloud_intensity``: ``x y z intensity temperature_sigma`` with ``intensity`` = temperature in
  kelvin (float32), the seed's intensity cloud, and every point's temperature σ in kelvin
  (:mod:`thermomap.mapping.uncertainty`);
- ``/pointcloud_rgb``: ``x y z rgb`` with ``rgb`` packed ``0x00RRGGBB`` (sent as float32 bits, as
  RViz expects), false colours from :func:`thermomap.mapping.colormap.colorize`.

By default only points that got a temperature are kept (the seed published the points inside the
image); ``keep_unmapped`` keeps every point (NaN intensity, grey colour).
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from thermomap.camera import CameraModel
from thermomap.mapping import MappingResult
from thermomap.mapping.colormap import colorize
from thermomap.pipeline.calibration import Calibration
from thermomap.pipeline.mapping import map_frame
from thermomap.types import PointCloud, ThermalFrame

__all__ = ["MappedClouds", "MappingParams", "MappingPipeline"]

logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class MappingParams:
    """Settings of the mapping node (ROS parameters of the same names, see ``docs/ros.md``).

    Attributes
    ----------
    range_k
        ``(lo, hi)`` kelvin of the colour map ends, or ``None`` for the 1st-99th percentile of each cloud.
    cmap
        A matplotlib colour map name.
    occlusion
        Hide points the camera cannot see (parallax); ``False`` is the seed's naive projection.
    keep_unmapped
        Publish every point, not only those with a temperature.
    """

    range_k: tuple[float, float] | None = None
    cmap: str = "inferno"
    occlusion: bool = True
    keep_unmapped: bool = False

    def __post_init__(self) -> None:
        if self.range_k is not None:
            lo, hi = (float(v) for v in self.range_k)
            if not (np.isfinite(lo) and np.isfinite(hi) and 0.0 <= lo < hi):
                raise ValueError(f"range_k must be finite kelvin with 0 <= lo < hi, got {self.range_k}")


@dataclass(frozen=True)
class MappedClouds:
    """The two output clouds of one pair, the library's per-point result and the time spent (s)."""

    rgb: PointCloud
    intensity: PointCloud
    result: MappingResult
    seconds: float


class MappingPipeline:
    """Map synchronised (frame, cloud) pairs into the rgb and intensity clouds.

    Parameters
    ----------
    calibration
        The rig's calibration, with an extrinsic (image size must match the frames); its per-laser range
        offsets are applied to every cloud, and the published clouds hold the corrected points.
    params
        Colour range, colour map, occlusion handling.

    Raises
    ------
    InputError
        The calibration has no extrinsic (an intrinsics-only file).
    """

    def __init__(self, calibration: Calibration, params: MappingParams | None = None) -> None:
        self.calibration = calibration
        self.T_cam_lidar = calibration.extrinsic("the mapping node")
        self.params = params or MappingParams()

    @property
    def camera(self) -> CameraModel:
        return self.calibration.camera()

    def warm_up(self) -> float:
        """Map a small synthetic pair once (compiles the kernels); return the seconds it took."""
        start = time.perf_counter()
        width, height = int(self.camera.width), int(self.camera.height)
        frame = ThermalFrame(np.full((height, width), 300.0, dtype=np.float32), "32FC1", 0, "warm_up")
        rows, cols = np.mgrid[-0.2:0.2:8j, -0.4:0.4:64j]
        points_cam = np.stack([cols.ravel(), rows.ravel(), np.full(rows.size, 3.0)], axis=1)
        points = self.T_cam_lidar.inverse().apply(points_cam)
        ring = np.repeat(np.arange(8, dtype=np.uint16), 64)
        self.process(frame, PointCloud(points, {"ring": ring}, 0, "warm_up"))
        return time.perf_counter() - start

    def process(self, frame: ThermalFrame, cloud: PointCloud) -> MappedClouds:
        """Map one pair.

        Parameters
        ----------
        frame
            Radiometric frame (mono16 counts or 32FC1 kelvin) of the camera's image size.
        cloud
            LiDAR cloud (N points, metres); its ``ring`` field, when present, drives the occlusion mesh.

        Returns
        -------
        MappedClouds
            Clouds with ``cloud.stamp_ns`` and ``cloud.frame_id``; points in input order (corrected for the
            calibration's ring offsets).
        """
        start = time.perf_counter()
        mapped = map_frame(cloud, frame, self.calibration, occlusion=self.params.occlusion)
        result = mapped.result
        temperature_k = result.temperature_k
        keep = np.ones(len(cloud), dtype=bool) if self.params.keep_unmapped else np.isfinite(temperature_k)
        rgb, _ = colorize(temperature_k[keep], self.params.range_k, cmap=self.params.cmap)
        points = mapped.cloud.points[keep]
        rgb_cloud = PointCloud(points, {"rgb": rgb}, cloud.stamp_ns, cloud.frame_id)
        intensity = temperature_k[keep].astype(np.float32)
        fields: dict[str, npt.NDArray[np.generic]] = {"intensity": intensity}
        if mapped.uncertainty is not None:
            fields["temperature_sigma"] = mapped.uncertainty.sigma_k[keep].astype(np.float32)
        intensity_cloud = PointCloud(points, fields, cloud.stamp_ns, cloud.frame_id)
        seconds = time.perf_counter() - start
        logger.debug("mapped %d of %d points in %.1f ms", int(keep.sum()), len(cloud), 1e3 * seconds)
        return MappedClouds(rgb_cloud, intensity_cloud, result, seconds)
