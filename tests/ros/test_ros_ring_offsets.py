"""The mapping node's handler corrects each decoded cloud by the calibration's per-laser range offsets.

Real genpy messages, no ROS master; skipped without ROS 1's Python packages.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from thermomap.geometry import Transform
from thermomap.io.calibration_file import RingRangeOffsets
from thermomap.pipeline.calibration import Calibration
from thermomap.pipeline.lidar_corrections import correct_ring_offsets
from thermomap.ros import MappingParams, MappingPipeline, ros_available
from thermomap.ros.convert import cloud_from_genpy, cloud_to_genpy, image_to_genpy
from thermomap.ros.sync import Pair
from thermomap.testing import ros_wall as fx

if not ros_available():
    pytest.skip("ROS 1 Python packages (rospy, sensor_msgs) are not installed", allow_module_level=True)


def _offsets(rng: np.random.Generator) -> RingRangeOffsets:
    offsets = rng.uniform(-0.04, 0.04, 16)
    offsets[[0, 15]] = 0.0  # not estimated: left alone
    return RingRangeOffsets(
        np.arange(-15.0, 16.0, 2.0), offsets, np.full(16, 1e-3), np.full(16, 100, dtype=np.int64), "test"
    )


def _handle(pipeline: MappingPipeline, image: Any, cloud: Any) -> list[Any]:
    from thermomap.ros._node import Ros
    from thermomap.ros.thermal_mapping import PairHandler

    ros = Ros()
    published: list[Any] = []
    handler = PairHandler(
        pipeline,
        ros.sensor_msgs.PointCloud2,
        ros.get_message_class,
        published.append,
        published.append,
    )
    handler(Pair(image, fx.T0_NS, cloud, fx.T0_NS))
    return [cloud_from_genpy(m) for m in published]


def test_the_handler_maps_the_corrected_cloud() -> None:
    from thermomap.ros._node import Ros

    rng = np.random.default_rng(4)
    ros = Ros()
    cloud, frame = fx.wall_cloud(fx.T0_NS, rng, n_azimuth=600), fx.frame(1, fx.T0_NS)
    offsets = _offsets(rng)
    T = Transform.from_matrix(fx.T_CAM_LIDAR)
    pipeline = MappingPipeline(Calibration(fx.intrinsics(), T, ring_offsets=offsets), MappingParams())
    uncorrected = MappingPipeline(Calibration(fx.intrinsics(), T), MappingParams())
    image_msg = image_to_genpy(frame, ros.sensor_msgs.Image, ros.get_message_class)
    cloud_msg = cloud_to_genpy(cloud, ros.sensor_msgs.PointCloud2, ros.get_message_class)
    _, intensity = _handle(pipeline, image_msg, cloud_msg)
    _, raw = _handle(uncorrected, image_msg, cloud_msg)

    decoded = cloud_from_genpy(cloud_msg)
    expected = uncorrected.process(frame, correct_ring_offsets(decoded, offsets)).intensity
    np.testing.assert_allclose(intensity.points, expected.points, atol=1e-5)  # float32 on the wire
    np.testing.assert_allclose(intensity.fields["intensity"], expected.fields["intensity"], atol=1e-4)
    # The correction moved the points along their rays by the ring's offset (the wall is 4 m away) ...
    corrected = correct_ring_offsets(decoded, offsets)
    moved = np.linalg.norm(decoded.points, axis=1) - np.linalg.norm(corrected.points, axis=1)
    np.testing.assert_allclose(moved, offsets.offsets_m[decoded.fields["ring"]], atol=1e-9)
    # ... and without ring offsets the handler maps the cloud as received, which gives other points.
    plain = uncorrected.process(frame, decoded).intensity
    np.testing.assert_allclose(raw.points, plain.points, atol=1e-5)
    assert len(plain) > 1000
    assert len(plain) != len(expected) or np.abs(plain.points - expected.points).max() > 1e-3
