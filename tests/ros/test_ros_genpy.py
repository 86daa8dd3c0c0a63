"""Round trips through real genpy messages (serialised as on the wire); skipped without ROS."""

from __future__ import annotations

import io

import numpy as np
import pytest

from thermomap.ros import ros_available
from thermomap.ros.convert import cloud_from_genpy, cloud_to_genpy, image_from_genpy, image_to_genpy
from thermomap.types import PointCloud, ThermalFrame

if not ros_available():
    pytest.skip("ROS 1 Python packages (rospy, sensor_msgs) are not installed", allow_module_level=True)


def _wire(msg: object, cls: type) -> object:
    buffer = io.BytesIO()
    msg.serialize(buffer)  # type: ignore[attr-defined]
    back = cls()
    back.deserialize(buffer.getvalue())  # type: ignore[attr-defined]
    return back


def test_image_and_cloud_round_trip_through_genpy() -> None:
    from thermomap.ros._node import Ros

    ros = Ros()
    rng = np.random.default_rng(2)
    frame = ThermalFrame(rng.integers(0, 65535, (4, 5)).astype(np.uint16), "mono16", 3_000_000_007, "cam")
    back = image_from_genpy(
        _wire(image_to_genpy(frame, ros.sensor_msgs.Image, ros.get_message_class), ros.sensor_msgs.Image)
    )
    np.testing.assert_array_equal(back.image, frame.image)
    assert (back.stamp_ns, back.frame_id) == (frame.stamp_ns, "cam")
    cloud = PointCloud(
        rng.normal(size=(50, 3)),
        {
            "rgb": rng.integers(0, 1 << 24, 50).astype(np.uint32),
            "intensity": rng.random(50).astype(np.float32),
        },
        9_000_000_001,
        "velodyne",
    )
    msg = _wire(
        cloud_to_genpy(cloud, ros.sensor_msgs.PointCloud2, ros.get_message_class), ros.sensor_msgs.PointCloud2
    )
    assert [(f.name, f.datatype) for f in msg.fields] == [
        ("x", 7),
        ("y", 7),
        ("z", 7),
        ("rgb", 7),
        ("intensity", 7),
    ]  # type: ignore[attr-defined]
    got = cloud_from_genpy(msg)
    np.testing.assert_allclose(got.points, cloud.points, atol=1e-6)
    np.testing.assert_array_equal(got.fields["rgb"], cloud.fields["rgb"])
    assert (got.stamp_ns, got.frame_id) == (cloud.stamp_ns, "velodyne")
