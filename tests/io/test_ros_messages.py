"""Tests of the ROS message conversions (no files): known layouts, round trips, bad messages."""

from __future__ import annotations

from typing import Any

import numpy as np
import numpy.typing as npt
import pytest
from scipy.spatial.transform import Rotation

from thermomap.errors import InputError
from thermomap.io.ros_messages import (
    TransformRecord,
    check_transform,
    decode_image,
    decode_pointcloud2,
    decode_tf_message,
    decode_transform,
    encode_image,
    encode_pointcloud2,
    encode_tf_message,
    encode_transform,
    pointcloud2_dtype,
    stamp_to_ns,
    typestore_for,
)
from thermomap.types import PointCloud, ThermalFrame

STAMP_NS = 1_465_831_209_123_456_789  # 2016-06-13, nanoseconds not a round number


RNG_SEED = 20160613  # seeds the rng fixture of tests/conftest.py


@pytest.fixture(params=[1, 2], ids=["ros1", "ros2"])
def store(request: pytest.FixtureRequest) -> Any:
    return typestore_for(request.param)


def _serialised_round_trip(store: Any, msg: Any, msgtype: str) -> Any:
    """Push a message through the wire format of its ROS version and back."""
    if "seq" in {name for name, _ in store.fielddefs["std_msgs/msg/Header"][1]}:
        return store.deserialize_ros1(store.serialize_ros1(msg, msgtype), msgtype)
    return store.deserialize_cdr(store.serialize_cdr(msg, msgtype), msgtype)


def _header(store: Any, stamp_ns: int = STAMP_NS, frame_id: str = "thermal") -> Any:
    time = store.types["builtin_interfaces/msg/Time"](sec=stamp_ns // 10**9, nanosec=stamp_ns % 10**9)
    fields = {name for name, _ in store.fielddefs["std_msgs/msg/Header"][1]}
    extra = {"seq": 7} if "seq" in fields else {}
    return store.types["std_msgs/msg/Header"](stamp=time, frame_id=frame_id, **extra)


def _image_msg(
    store: Any, height: int, width: int, encoding: str, step: int, data: bytes, big: bool = False
) -> Any:
    return store.types["sensor_msgs/msg/Image"](
        header=_header(store),
        height=height,
        width=width,
        encoding=encoding,
        is_bigendian=int(big),
        step=step,
        data=np.frombuffer(data, dtype=np.uint8),
    )


def _padded_rows(pixels: npt.NDArray[Any], pad: int, rng: np.random.Generator) -> tuple[bytes, int]:
    """Serialise rows of ``pixels`` with ``pad`` random junk bytes after each; return (data, step)."""
    rows = pixels.reshape(pixels.shape[0], -1).view(np.uint8).reshape(pixels.shape[0], -1)
    junk = rng.integers(0, 256, size=(rows.shape[0], pad), dtype=np.uint8)
    padded = np.concatenate([rows, junk], axis=1)
    return padded.tobytes(), padded.shape[1]


# ------------------------------------------------------------------------------------------ images


@pytest.mark.parametrize(
    ("encoding", "dtype", "channels"),
    [("mono16", "<u2", 1), ("16UC1", "<u2", 1), ("32FC1", "<f4", 1), ("mono8", "u1", 1), ("bgr8", "u1", 3)],
)
def test_decode_image_honours_step_padding(
    store: Any, encoding: str, dtype: str, channels: int, rng: np.random.Generator
) -> None:
    shape = (48, 64) if channels == 1 else (48, 64, 3)
    if dtype == "<f4":
        pixels = rng.uniform(250.0, 350.0, size=shape).astype(dtype)
    else:
        pixels = rng.integers(0, np.iinfo(np.dtype(dtype)).max, size=shape, endpoint=True).astype(dtype)
    data, step = _padded_rows(pixels, pad=7, rng=rng)
    frame = decode_image(_image_msg(store, 48, 64, encoding, step, data))
    assert step > 64 * pixels.itemsize * channels
    np.testing.assert_array_equal(frame.image, pixels)
    assert frame.image.dtype == np.dtype(dtype).newbyteorder("=")
    assert frame.image.flags.c_contiguous and frame.image.flags.writeable
    assert frame.encoding == ("mono16" if encoding == "16UC1" else encoding)
    assert frame.stamp_ns == STAMP_NS
    assert frame.frame_id == "thermal"


@pytest.mark.parametrize(("encoding", "dtype"), [("mono16", "u2"), ("32FC1", "f4")])
def test_decode_image_big_endian(store: Any, encoding: str, dtype: str, rng: np.random.Generator) -> None:
    values = rng.integers(0, 65535, size=(48, 64)).astype(dtype)
    data, step = _padded_rows(values.astype(">" + dtype), pad=2, rng=rng)
    frame = decode_image(_image_msg(store, 48, 64, encoding, step, data, big=True))
    np.testing.assert_array_equal(frame.image, values)
    assert frame.image.dtype.isnative


@pytest.mark.parametrize(("encoding", "kept"), [("bgra8", "bgr8"), ("rgba8", "rgb8")])
def test_decode_image_drops_alpha(store: Any, encoding: str, kept: str, rng: np.random.Generator) -> None:
    pixels = rng.integers(0, 256, size=(6, 5, 4), dtype=np.uint8)
    frame = decode_image(_image_msg(store, 6, 5, encoding, 20, pixels.tobytes()))
    assert frame.encoding == kept
    np.testing.assert_array_equal(frame.image, pixels[:, :, :3])


def test_mono16_kelvin_per_count_is_kept(store: Any) -> None:
    counts = np.array([[30000, 31000]], dtype="<u2")
    frame = decode_image(_image_msg(store, 1, 2, "mono16", 4, counts.tobytes()), kelvin_per_count=0.04)
    np.testing.assert_allclose(frame.temperature_k(), [[1200.0, 1240.0]])
    with pytest.raises(ValueError, match="kelvin_per_count"):
        decode_image(_image_msg(store, 1, 2, "mono16", 4, counts.tobytes()), kelvin_per_count=0.0)


@pytest.mark.parametrize("encoding", ["mono16", "32FC1", "mono8", "bgr8", "rgb8"])
def test_image_round_trip_through_wire_format(store: Any, encoding: str, rng: np.random.Generator) -> None:
    if encoding == "32FC1":
        image: npt.NDArray[Any] = rng.uniform(200.0, 400.0, size=(48, 64)).astype(np.float32)
    elif encoding == "mono16":
        image = rng.integers(0, 65536, size=(48, 64)).astype(np.uint16)
    else:
        shape = (48, 64) if encoding == "mono8" else (48, 64, 3)
        image = rng.integers(0, 256, size=shape).astype(np.uint8)
    frame = ThermalFrame(image, encoding, stamp_ns=STAMP_NS, frame_id="cam")
    msg = _serialised_round_trip(store, encode_image(frame, store), "sensor_msgs/msg/Image")
    back = decode_image(msg)
    np.testing.assert_array_equal(back.image, image)
    assert back.image.dtype == image.dtype
    assert (back.encoding, back.stamp_ns, back.frame_id) == (encoding, STAMP_NS, "cam")


def test_decode_image_rejects_inconsistent_messages(store: Any) -> None:
    data = bytes(640 * 2 * 480)
    with pytest.raises(InputError, match=r"image 640x480 mono16 needs step >= 1280, got 640"):
        decode_image(_image_msg(store, 480, 640, "mono16", 640, data))
    with pytest.raises(InputError, match=r"needs 614400 bytes of data, got 614399"):
        decode_image(_image_msg(store, 480, 640, "mono16", 1280, data[:-1]))
    with pytest.raises(InputError, match=r"encoding 'yuv422' is not supported"):
        decode_image(_image_msg(store, 480, 640, "yuv422", 1280, data))


def test_encode_image_rejects_mismatched_frames(store: Any) -> None:
    with pytest.raises(ValueError, match=r"shape \(H, W, 3\), got \(4, 4\)"):
        encode_image(ThermalFrame(np.zeros((4, 4), np.uint8), "bgr8"), store)
    with pytest.raises(ValueError, match="mono16 image must be uint16"):
        encode_image(ThermalFrame(np.full((4, 4), 70000, np.int32), "mono16"), store)
    with pytest.raises(ValueError, match="encoding must be one of"):
        encode_image(ThermalFrame(np.zeros((4, 4), np.uint16), "16UC1"), store)
    with pytest.raises(ValueError, match="stamp_ns"):
        encode_image(ThermalFrame(np.zeros((4, 4), np.uint8), "mono8", stamp_ns=-1), store)


def test_realistic_image_decodes_exactly(store: Any, rng: np.random.Generator) -> None:
    counts = rng.integers(27000, 32000, size=(480, 640)).astype(np.uint16)
    data, step = _padded_rows(counts.astype(">u2"), pad=32, rng=rng)
    frame = decode_image(_image_msg(store, 480, 640, "mono16", step, data, big=True))
    np.testing.assert_array_equal(frame.image, counts)


# ------------------------------------------------------------------------------------------ clouds


def _fields(store: Any, layout: np.dtype[Any], datatypes: dict[str, int]) -> list[Any]:
    assert layout.fields is not None
    out = []
    for name in layout.names or ():
        sub, offset = layout.fields[name][:2]
        count = int(np.prod(sub.shape)) if sub.shape else 1
        point_field = store.types["sensor_msgs/msg/PointField"]
        out.append(point_field(name=name, offset=offset, datatype=datatypes[name], count=count))
    return out


def _cloud_msg(
    store: Any,
    records: npt.NDArray[Any],
    datatypes: dict[str, int],
    big: bool,
    row_pad: int = 0,
    fields: list[Any] | None = None,
) -> Any:
    """A PointCloud2 from a (H, W) structured array, each row followed by ``row_pad`` junk bytes."""
    height, width = records.shape
    rows = records.view(np.uint8).reshape(height, width * records.dtype.itemsize)
    data = np.concatenate([rows, np.full((height, row_pad), 0xEE, np.uint8)], axis=1)
    return store.types["sensor_msgs/msg/PointCloud2"](
        header=_header(store, frame_id="velodyne"),
        height=height,
        width=width,
        fields=_fields(store, records.dtype, datatypes) if fields is None else fields,
        is_bigendian=big,
        point_step=records.dtype.itemsize,
        row_step=data.shape[1],
        data=data.reshape(-1),
        is_dense=False,
    )


VELODYNE_TYPES = {"x": 7, "y": 7, "z": 7, "intensity": 7, "ring": 4, "time": 7, "rgb": 7, "normal": 8}


def _velodyne_layout(order: str) -> np.dtype[Any]:
    """velodyne_pointcloud's PointXYZIRT (32-byte points with padding) plus a float-packed rgb."""
    return np.dtype(
        {
            "names": ["x", "y", "z", "intensity", "ring", "time", "rgb"],
            "formats": [f"{order}f4"] * 4 + [f"{order}u2", f"{order}f4", f"{order}f4"],
            "offsets": [0, 4, 8, 16, 20, 24, 28],
            "itemsize": 36,
        }
    )


def _fill_velodyne(records: npt.NDArray[Any], rng: np.random.Generator) -> None:
    shape = records.shape
    for axis in "xyz":
        records[axis] = rng.uniform(-20.0, 20.0, size=shape)
    records["intensity"] = rng.uniform(0.0, 255.0, size=shape)
    records["ring"] = rng.integers(0, 16, size=shape)
    records["time"] = rng.uniform(0.0, 0.1, size=shape)
    # rgba-like values with the top byte set are NaN bit patterns as float32: bits must survive
    records["rgb"] = rng.integers(0, 2**32, size=shape, dtype=np.uint64).astype(np.uint32).view(np.float32)


@pytest.mark.parametrize("big", [False, True], ids=["little", "big"])
def test_decode_cloud_with_point_padding_and_byte_order(
    store: Any, big: bool, rng: np.random.Generator
) -> None:
    layout = _velodyne_layout(">" if big else "<")
    records = np.zeros((1, 500), dtype=layout)
    _fill_velodyne(records, rng)
    cloud = decode_pointcloud2(_cloud_msg(store, records, VELODYNE_TYPES, big))
    flat = records.reshape(-1)
    expected = np.stack([flat[a].astype(np.float64) for a in "xyz"], axis=1)
    np.testing.assert_array_equal(cloud.points, expected)
    np.testing.assert_array_equal(cloud.fields["intensity"], flat["intensity"])
    np.testing.assert_array_equal(cloud.fields["ring"], flat["ring"])
    assert cloud.fields["ring"].dtype == np.uint16 and cloud.fields["ring"].dtype.isnative
    np.testing.assert_array_equal(cloud.fields["rgb"], flat["rgb"].view(f"{'>' if big else '<'}u4"))
    assert cloud.fields["rgb"].dtype == np.uint32
    assert (cloud.stamp_ns, cloud.frame_id) == (STAMP_NS, "velodyne")


def test_decode_organised_cloud_flattens_row_major(store: Any, rng: np.random.Generator) -> None:
    layout = _velodyne_layout("<")
    records = np.zeros((16, 90), dtype=layout)
    _fill_velodyne(records, rng)
    records["ring"] = np.arange(16)[:, None]
    msg = _cloud_msg(store, records, VELODYNE_TYPES, big=False, row_pad=12)
    assert msg.row_step == 90 * 36 + 12
    cloud = decode_pointcloud2(msg)
    assert len(cloud) == 16 * 90
    np.testing.assert_array_equal(cloud.fields["ring"], np.repeat(np.arange(16), 90))
    np.testing.assert_array_equal(cloud.points[:, 0], records["x"].reshape(-1))


def test_decode_cloud_multi_count_field(store: Any, rng: np.random.Generator) -> None:
    layout = np.dtype({"names": ["x", "y", "z", "normal"], "formats": ["<f4"] * 3 + [("<f8", (3,))],
                       "offsets": [0, 4, 8, 16], "itemsize": 40})  # fmt: skip
    records = np.zeros((1, 20), dtype=layout)
    records["x"] = 1.0
    records["normal"] = rng.normal(size=(1, 20, 3))
    cloud = decode_pointcloud2(_cloud_msg(store, records, VELODYNE_TYPES, big=False))
    np.testing.assert_array_equal(cloud.fields["normal"], records["normal"][0])


def test_decode_cloud_drops_invalid_points(store: Any) -> None:
    layout = np.dtype([("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("intensity", "<f4")])
    records = np.zeros((1, 6), dtype=layout)
    records["x"] = [1.0, np.nan, 0.0, 2.0, np.inf, 0.0]
    records["y"] = [1.0, 1.0, 0.0, 0.0, 1.0, 0.0]
    records["z"] = [1.0, 1.0, 0.0, 0.0, 1.0, -0.5]
    records["intensity"] = np.arange(6)
    msg = _cloud_msg(store, records, VELODYNE_TYPES, big=False)
    kept = decode_pointcloud2(msg)
    np.testing.assert_array_equal(kept.fields["intensity"], [0, 3, 5])
    np.testing.assert_array_equal(kept.points, [[1, 1, 1], [2, 0, 0], [0, 0, -0.5]])
    assert len(decode_pointcloud2(msg, drop_invalid=False)) == 6


def test_decode_cloud_rejects_inconsistent_messages(store: Any) -> None:
    layout = np.dtype([("x", "<f4"), ("y", "<f4"), ("intensity", "<f4")])
    records = np.zeros((1, 4), dtype=layout)
    with pytest.raises(InputError, match=r"cloud has no z field \(fields: x, y, intensity\)"):
        decode_pointcloud2(_cloud_msg(store, records, VELODYNE_TYPES, big=False))

    good = np.zeros((2, 4), dtype=[("x", "<f4"), ("y", "<f4"), ("z", "<f4")])
    point_field = store.types["sensor_msgs/msg/PointField"]
    beyond = [point_field(name=n, offset=o, datatype=7, count=1) for n, o in (("x", 0), ("y", 4), ("z", 10))]
    with pytest.raises(InputError, match=r"field 'z' \(offset 10, 4 bytes\) extends beyond point_step 12"):
        decode_pointcloud2(_cloud_msg(store, good, VELODYNE_TYPES, big=False, fields=beyond))
    unknown = [
        point_field(name=n, offset=4 * i, datatype=7 if n != "z" else 9, count=1) for i, n in enumerate("xyz")
    ]
    with pytest.raises(InputError, match="unknown datatype 9"):
        decode_pointcloud2(_cloud_msg(store, good, VELODYNE_TYPES, big=False, fields=unknown))

    msg = _cloud_msg(store, good, VELODYNE_TYPES, big=False)
    msg.row_step = 40
    with pytest.raises(InputError, match=r"needs row_step >= 48, got 40"):
        decode_pointcloud2(msg)
    msg.row_step = 48
    msg.data = msg.data[:-1]
    with pytest.raises(InputError, match=r"needs 96 bytes of data, got 95"):
        decode_pointcloud2(msg)


def test_pointcloud2_dtype_skips_padding_fields(store: Any) -> None:
    point_field = store.types["sensor_msgs/msg/PointField"]
    fields = [
        point_field(name="x", offset=0, datatype=7, count=1),
        point_field(name="_", offset=4, datatype=2, count=4),
    ]
    dtype = pointcloud2_dtype(fields, point_step=8, is_bigendian=False)
    assert dtype.names == ("x",) and dtype.itemsize == 8


def _velodyne_cloud(rng: np.random.Generator, n_points: int) -> PointCloud:
    points = rng.uniform(-30.0, 30.0, size=(n_points, 3)).astype(np.float32).astype(np.float64)
    fields: dict[str, npt.NDArray[np.generic]] = {
        "intensity": rng.uniform(0.0, 255.0, n_points).astype(np.float32),
        "ring": rng.integers(0, 16, n_points).astype(np.uint16),
        "time": rng.uniform(0.0, 0.1, n_points).astype(np.float32),
        "rgb": rng.integers(0, 2**24, n_points).astype(np.uint32),
    }
    return PointCloud(points, fields, stamp_ns=STAMP_NS, frame_id="velodyne")


def test_cloud_round_trip_keeps_values_and_dtypes(store: Any, rng: np.random.Generator) -> None:
    cloud = _velodyne_cloud(rng, 300)
    msg = encode_pointcloud2(cloud, store)
    layout = {f.name: (f.offset, f.datatype, f.count) for f in msg.fields}
    assert list(layout) == ["x", "y", "z", "intensity", "ring", "time", "rgb"]
    assert layout["ring"][1] == 4 and layout["rgb"][1] == 7  # UINT16; rgb float-packed (PCL/RViz)
    assert all(offset % 4 == 0 for name, (offset, _, _) in layout.items() if name != "ring")
    assert msg.row_step == msg.point_step * 300 and msg.is_dense
    back = decode_pointcloud2(_serialised_round_trip(store, msg, "sensor_msgs/msg/PointCloud2"))
    np.testing.assert_array_equal(back.points, cloud.points)
    assert set(back.fields) == set(cloud.fields)
    for name, values in cloud.fields.items():
        np.testing.assert_array_equal(back.fields[name], values)
        assert back.fields[name].dtype == values.dtype
    assert (back.stamp_ns, back.frame_id) == (STAMP_NS, "velodyne")


def test_cloud_round_trip_float64_xyz_and_narrowed_integers(store: Any, rng: np.random.Generator) -> None:
    points = rng.normal(scale=1e5, size=(50, 3))
    cloud = PointCloud(points, {"label": np.arange(50, dtype=np.int64), "hit": np.ones(50, dtype=bool)})
    back = decode_pointcloud2(encode_pointcloud2(cloud, store, xyz_dtype="float64"))
    np.testing.assert_array_equal(back.points, points)
    np.testing.assert_array_equal(back.fields["label"], np.arange(50))
    assert back.fields["label"].dtype == np.int32 and back.fields["hit"].dtype == np.uint8
    with pytest.raises(ValueError, match="do not fit"):
        encode_pointcloud2(PointCloud(points, {"label": np.full(50, 2**40, np.int64)}), store)
    with pytest.raises(ValueError, match="reserved"):
        encode_pointcloud2(PointCloud(points, {"x": points[:, 0]}), store)


def test_empty_cloud_round_trips(store: Any) -> None:
    cloud = PointCloud(np.zeros((0, 3)), {"intensity": np.zeros(0, np.float32)}, stamp_ns=5)
    back = decode_pointcloud2(
        _serialised_round_trip(store, encode_pointcloud2(cloud, store), "sensor_msgs/msg/PointCloud2")
    )
    assert len(back) == 0 and back.fields["intensity"].dtype == np.float32 and back.stamp_ns == 5


def test_realistic_cloud_decodes_exactly(store: Any, rng: np.random.Generator) -> None:
    layout = _velodyne_layout("<")
    records = np.zeros((16, 1875), dtype=layout)  # 30 000 points, a VLP-16 revolution
    _fill_velodyne(records, rng)
    cloud = decode_pointcloud2(_cloud_msg(store, records, VELODYNE_TYPES, big=False, row_pad=4))
    assert len(cloud) == 30_000
    np.testing.assert_array_equal(cloud.points[:, 2], records["z"].reshape(-1))
    np.testing.assert_array_equal(cloud.fields["time"], records["time"].reshape(-1))


# ------------------------------------------------------------------------------------------ transforms


def _random_transform(rng: np.random.Generator) -> npt.NDArray[np.float64]:
    T = np.eye(4)
    T[:3, :3] = Rotation.random(random_state=rng).as_matrix()
    T[:3, 3] = rng.uniform(-2.0, 2.0, size=3)
    return T


def test_transform_round_trip(store: Any, rng: np.random.Generator) -> None:
    T = _random_transform(rng)
    msg = encode_transform(STAMP_NS, "velodyne", "thermal_optical", T, store)
    back = decode_transform(_serialised_round_trip(store, msg, "geometry_msgs/msg/TransformStamped"))
    np.testing.assert_allclose(back.T, T, rtol=0.0, atol=1e-12)
    assert (back.stamp_ns, back.parent, back.child, back.static) == (
        STAMP_NS,
        "velodyne",
        "thermal_optical",
        False,
    )
    quat_xyzw = [
        msg.transform.rotation.x,
        msg.transform.rotation.y,
        msg.transform.rotation.z,
        msg.transform.rotation.w,
    ]
    np.testing.assert_allclose(Rotation.from_quat(quat_xyzw).as_matrix(), T[:3, :3], atol=1e-12)


def test_tf_message_holds_several_transforms(store: Any, rng: np.random.Generator) -> None:
    records = [TransformRecord(STAMP_NS + i, "base", f"child{i}", _random_transform(rng)) for i in range(3)]
    msg = _serialised_round_trip(store, encode_tf_message(records, store), "tf2_msgs/msg/TFMessage")
    back = decode_tf_message(msg, static=True)
    assert [(r.stamp_ns, r.parent, r.child, r.static) for r in back] == [
        (STAMP_NS + i, "base", f"child{i}", True) for i in range(3)
    ]
    for got, want in zip(back, records, strict=True):
        np.testing.assert_allclose(got.T, want.T, rtol=0.0, atol=1e-12)


def test_ros1_tf_message_has_the_standard_md5() -> None:
    assert typestore_for(1).generate_msgdef("tf2_msgs/msg/TFMessage")[1] == "94810edda583a504dfda3829e70d7eec"


def test_check_transform_rejects_non_rigid_matrices() -> None:
    with pytest.raises(ValueError, match=r"shape \(4, 4\), got \(3, 4\)"):
        check_transform(np.zeros((3, 4)))
    scaled = np.diag([2.0, 1.0, 1.0, 1.0])
    with pytest.raises(ValueError, match="not a proper rotation"):
        check_transform(scaled)
    mirrored = np.diag([-1.0, 1.0, 1.0, 1.0])
    with pytest.raises(ValueError, match="not a proper rotation"):
        check_transform(mirrored)
    bottom = np.eye(4)
    bottom[3, 0] = 0.5
    with pytest.raises(ValueError, match="bottom row"):
        check_transform(bottom)


def test_decode_transform_rejects_zero_quaternion(store: Any) -> None:
    msg = encode_transform(0, "a", "b", np.eye(4), store)
    msg.transform.rotation.w = 0.0
    with pytest.raises(InputError, match="'a' -> 'b' has an invalid rotation"):
        decode_transform(msg)


def test_stamp_conversion_is_exact(store: Any) -> None:
    assert stamp_to_ns(_header(store, STAMP_NS).stamp) == STAMP_NS
    frame = ThermalFrame(np.zeros((1, 1), np.uint8), "mono8", stamp_ns=STAMP_NS)
    assert encode_image(frame, store).header.stamp.nanosec == 123_456_789
