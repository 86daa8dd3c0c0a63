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


def test_one_copy_paths_match_the_library_byte_for_byte() -> None:
    from thermomap.io.ros_messages import encode_image, encode_pointcloud2, typestore_for
    from thermomap.ros._node import Ros
    from thermomap.ros.convert import to_genpy

    ros = Ros()
    store, lookup = typestore_for(1), ros.get_message_class
    rng = np.random.default_rng(8)
    points = rng.normal(size=(40, 3))
    points[[3, 17]] = 0.0  # no return
    points[25, 1] = np.nan
    cloud = PointCloud(
        points,
        {
            "intensity": rng.random(40).astype(np.float32),
            "ring": rng.integers(0, 16, 40).astype(np.uint16),
            "rgb": rng.integers(0, 1 << 24, 40).astype(np.uint32),
        },
        4_000_000_123,
        "velodyne",
    )
    cls = ros.sensor_msgs.PointCloud2
    fast = cloud_to_genpy(cloud, cls, lookup)
    slow = to_genpy(encode_pointcloud2(cloud, store), cls, lookup)
    assert isinstance(fast.data, bytearray) and bytes(fast.data) == slow.data
    assert (fast.point_step, fast.row_step, fast.width, fast.is_dense) == (
        slow.point_step,
        slow.row_step,
        slow.width,
        False,
    )
    wire = _wire(fast, cls)
    got = cloud_from_genpy(wire)
    valid = np.isfinite(points).all(axis=1) & (points != 0).any(axis=1)
    np.testing.assert_allclose(got.points, points[valid].astype(np.float32), rtol=0)
    for name in ("intensity", "ring", "rgb"):
        np.testing.assert_array_equal(got.fields[name], cloud.fields[name][valid])
        assert got.fields[name].flags.c_contiguous
    assert len(cloud_from_genpy(wire, drop_invalid=False)) == 40
    wide = PointCloud(points[4:8], {"id": np.arange(4, dtype=np.int64)})  # the library's narrowing path
    assert cloud_from_genpy(_wire(cloud_to_genpy(wide, cls, lookup), cls)).fields["id"].tolist() == [
        0,
        1,
        2,
        3,
    ]

    frame = ThermalFrame(rng.integers(0, 65535, (6, 7)).astype(np.uint16), "mono16", 12, "cam")
    img_cls = ros.sensor_msgs.Image
    fast_img = image_to_genpy(frame, img_cls, lookup)
    assert bytes(fast_img.data) == to_genpy(encode_image(frame, store), img_cls, lookup).data
    view = image_from_genpy(_wire(fast_img, img_cls), kelvin_per_count=0.02)
    assert not view.image.flags.writeable  # a view of the message buffer, not a copy
    np.testing.assert_array_equal(view.image, frame.image)
    big = _wire(fast_img, img_cls)
    big.is_bigendian, big.data = 1, frame.image.astype(">u2").tobytes()
    np.testing.assert_array_equal(image_from_genpy(big).image, frame.image)  # the library's path
