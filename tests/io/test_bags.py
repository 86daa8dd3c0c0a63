"""Tests of BagReader/BagWriter on fixture bags built in tmp_path, for all three storages."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
import pytest
from scipy.spatial.transform import Rotation

from thermomap.errors import InputError
from thermomap.io.bags import BagMessage, BagReader, BagWriter, Storage
from thermomap.io.ros_messages import TransformRecord, encode_image
from thermomap.types import PointCloud, ThermalFrame

T0_NS = 1_700_000_000_000_000_000 // 1000 * 1000 + 123_456  # microsecond-odd stamps
STORAGES: list[tuple[Storage, str]] = [
    ("ros1", "fixture.bag"),
    ("sqlite3", "fixture_db3"),
    ("mcap", "fixture_mcap"),
]


RNG_SEED = 4242  # seeds the rng fixture of tests/conftest.py


@pytest.fixture(params=STORAGES, ids=[s for s, _ in STORAGES])
def storage_path(request: pytest.FixtureRequest, tmp_path: Path) -> tuple[Storage, Path]:
    storage, name = request.param
    return storage, tmp_path / name


def _frames(rng: np.random.Generator) -> dict[str, ThermalFrame]:
    return {
        "/thermal/mono16": ThermalFrame(
            rng.integers(0, 65536, (48, 64)).astype(np.uint16), "mono16", T0_NS, "cam"
        ),
        "/thermal/kelvin": ThermalFrame(
            rng.uniform(250, 350, (48, 64)).astype(np.float32), "32FC1", T0_NS + 1, "cam"
        ),
        "/thermal/mono8": ThermalFrame(
            rng.integers(0, 256, (48, 64)).astype(np.uint8), "mono8", T0_NS + 2, "cam"
        ),
        "/rgb/bgr8": ThermalFrame(
            rng.integers(0, 256, (48, 64, 3)).astype(np.uint8), "bgr8", T0_NS + 3, "rgb"
        ),
    }


def _cloud(rng: np.random.Generator, n_points: int, stamp_ns: int) -> PointCloud:
    points = rng.uniform(-20.0, 20.0, size=(n_points, 3)).astype(np.float32).astype(np.float64)
    fields: dict[str, npt.NDArray[np.generic]] = {
        "intensity": rng.uniform(0, 255, n_points).astype(np.float32),
        "ring": rng.integers(0, 16, n_points).astype(np.uint16),
        "time": rng.uniform(0, 0.1, n_points).astype(np.float32),
        "rgb": rng.integers(0, 2**24, n_points).astype(np.uint32),
    }
    return PointCloud(points, fields, stamp_ns, "velodyne")


def _transform(rng: np.random.Generator) -> npt.NDArray[np.float64]:
    T = np.eye(4)
    T[:3, :3] = Rotation.random(random_state=rng).as_matrix()
    T[:3, 3] = rng.uniform(-1.0, 1.0, 3)
    return T


def _assert_same_cloud(got: PointCloud, want: PointCloud) -> None:
    np.testing.assert_array_equal(got.points, want.points)
    assert set(got.fields) == set(want.fields)
    for name, values in want.fields.items():
        np.testing.assert_array_equal(got.fields[name], values)
        assert got.fields[name].dtype == values.dtype
    assert (got.stamp_ns, got.frame_id) == (want.stamp_ns, want.frame_id)


# ------------------------------------------------------------------------------------------ round trips


def test_images_round_trip(storage_path: tuple[Storage, Path], rng: np.random.Generator) -> None:
    storage, path = storage_path
    frames = [_frames(rng) for _ in range(3)]
    with BagWriter(path, storage) as bag:
        for i, batch in enumerate(frames):
            for topic, frame in batch.items():
                bag.write_image(topic, frame, receive_ns=frame.stamp_ns + i * 10**8 + 5_000_000)
    assert path.exists() and not [p for p in path.parent.iterdir() if p.name.startswith(".")]
    with BagReader(path) as bag:
        assert set(bag.topics()) == set(frames[0])
        for topic in frames[0]:
            assert bag.message_count(topic) == 3
            got = list(bag.images(topic))
            assert len(got) == 3
            for back, batch in zip(got, frames, strict=True):
                want = batch[topic]
                np.testing.assert_array_equal(back.image, want.image)
                assert back.image.dtype == want.image.dtype
                assert (back.encoding, back.stamp_ns, back.frame_id) == (
                    want.encoding,
                    want.stamp_ns,
                    want.frame_id,
                )


def test_clouds_round_trip_and_drop_nan(storage_path: tuple[Storage, Path], rng: np.random.Generator) -> None:
    storage, path = storage_path
    clouds = [_cloud(rng, 400, T0_NS + i * 10**8) for i in range(3)]
    invalid = np.zeros(400, dtype=bool)
    invalid[[3, 50, 399]] = True
    points = clouds[1].points.copy()
    points[3] = np.nan
    points[50, 2] = np.inf
    points[399] = 0.0
    clouds[1] = PointCloud(points, clouds[1].fields, clouds[1].stamp_ns, clouds[1].frame_id)
    with BagWriter(path, storage) as bag:
        for cloud in clouds:
            bag.write_cloud("/velodyne_points", cloud)
    with BagReader(path) as bag:
        got = list(bag.clouds())
        raw = list(bag.clouds(drop_invalid=False))
    assert [len(c) for c in got] == [400, 397, 400]
    _assert_same_cloud(got[0], clouds[0])
    _assert_same_cloud(got[1], clouds[1].select(~invalid))
    np.testing.assert_array_equal(raw[1].points, clouds[1].points)


def test_transforms_round_trip(storage_path: tuple[Storage, Path], rng: np.random.Generator) -> None:
    storage, path = storage_path
    static = [TransformRecord(T0_NS, "base_link", "velodyne", _transform(rng), static=True)]
    moving = [
        [
            TransformRecord(T0_NS + i, "odom", "base_link", _transform(rng)),
            TransformRecord(T0_NS + i, "map", "odom", _transform(rng)),
        ]
        for i in range(1, 4)
    ]
    with BagWriter(path, storage) as bag:
        bag.write_transforms(T0_NS, static, static=True)
        for records in moving:
            bag.write_transforms(records[0].stamp_ns, records)
    with BagReader(path) as bag:
        got = list(bag.transforms())
        only_static = list(bag.transforms(("/tf_static",)))
    want = static + [r for records in moving for r in records]
    assert [(r.stamp_ns, r.parent, r.child, r.static) for r in got] == [
        (r.stamp_ns, r.parent, r.child, r.static) for r in want
    ]
    for back, record in zip(got, want, strict=True):
        np.testing.assert_allclose(back.T, record.T, rtol=0.0, atol=1e-12)
    assert len(only_static) == 1 and only_static[0].static


def test_messages_merge_topics_in_receive_order(
    storage_path: tuple[Storage, Path], rng: np.random.Generator
) -> None:
    storage, path = storage_path
    image = ThermalFrame(np.zeros((4, 4), np.uint16), "mono16")
    with BagWriter(path, storage) as bag:
        # written topic by topic, out of time order: the reader must interleave them
        for i in (0, 2, 4):
            stamp = T0_NS + i * 50_000_000
            bag.write_image(
                "/camnode/image_raw", ThermalFrame(image.image, "mono16", stamp), receive_ns=stamp + 7_000
            )
        for i in (5, 3, 1):
            bag.write_cloud("/velodyne_points", _cloud(rng, 10, T0_NS + i * 50_000_000))
        string = bag.typestore.types["std_msgs/msg/String"](data="hello")
        bag.write("/note", "std_msgs/msg/String", T0_NS + 6 * 50_000_000, string)
    with BagReader(path) as bag:
        items = list(bag.messages())
        synced = list(bag.messages(["/velodyne_points", "/camnode/image_raw"]))
    assert all(isinstance(m, BagMessage) for m in items)
    assert [m.topic for m in items] == ["/camnode/image_raw", "/velodyne_points"] * 3 + ["/note"]
    receive = [m.receive_ns for m in items]
    assert receive == sorted(receive)
    for index, item in enumerate(items[:6]):
        assert item.stamp_ns == T0_NS + index * 50_000_000  # header stamp
        want_type = ThermalFrame if index % 2 == 0 else PointCloud
        assert isinstance(item.message, want_type)
    assert items[0].receive_ns - items[0].stamp_ns == 7_000
    assert items[6].message.data == "hello"  # type: ignore[attr-defined]
    assert items[6].stamp_ns == items[6].receive_ns  # no header: receive time
    assert [m.topic for m in synced] == [m.topic for m in items[:6]]


def test_reader_accepts_the_storage_file_inside_a_ros2_folder(tmp_path: Path) -> None:
    path = tmp_path / "run"
    with BagWriter(path, "mcap") as bag:
        bag.write_image("/camnode/image_raw", ThermalFrame(np.ones((2, 3), np.uint16), "mono16", 10))
    with BagReader(path / "run.mcap") as bag:
        assert bag.path == path
        assert bag.topics() == {"/camnode/image_raw": "sensor_msgs/msg/Image"}
        assert (bag.start_ns, bag.end_ns) == (10, 11)


def test_realistic_sizes_round_trip(tmp_path: Path, rng: np.random.Generator) -> None:
    frame = ThermalFrame(rng.integers(27000, 32000, (480, 640)).astype(np.uint16), "mono16", T0_NS, "cam")
    cloud = _cloud(rng, 30_000, T0_NS + 1)
    path = tmp_path / "big.bag"
    with BagWriter(path) as bag:
        bag.write_image("/camnode/image_raw", frame)
        bag.write_cloud("/velodyne_points", cloud)
    with BagReader(path) as bag:
        (back_frame,) = bag.images()
        (back_cloud,) = bag.clouds()
    np.testing.assert_array_equal(back_frame.image, frame.image)
    _assert_same_cloud(back_cloud, cloud)


# ------------------------------------------------------------------------------------------ writer rules


def test_writer_refuses_existing_target_unless_overwrite(storage_path: tuple[Storage, Path]) -> None:
    storage, path = storage_path
    frame = ThermalFrame(np.full((2, 2), 7, np.uint8), "mono8", 1)
    with BagWriter(path, storage) as bag:
        bag.write_image("/old", frame)
    with pytest.raises(FileExistsError, match="exists already"):
        BagWriter(path, storage)
    with BagWriter(path, storage, overwrite=True) as bag:
        bag.write_image("/new", frame)
    with BagReader(path) as reader:
        assert list(reader.topics()) == ["/new"]
    assert sorted(p.name for p in path.parent.iterdir()) == [path.name]


def test_writer_leaves_nothing_on_error(storage_path: tuple[Storage, Path]) -> None:
    storage, path = storage_path
    frame = ThermalFrame(np.zeros((2, 2), np.uint8), "mono8", 1)
    with pytest.raises(RuntimeError, match="boom"), BagWriter(path, storage) as bag:
        bag.write_image("/camnode/image_raw", frame)
        raise RuntimeError("boom")
    assert list(path.parent.iterdir()) == []

    with BagWriter(path, storage) as bag:
        bag.write_image("/kept", frame)
    with pytest.raises(RuntimeError, match="boom"), BagWriter(path, storage, overwrite=True) as bag:
        bag.write_image("/replacement", frame)
        raise RuntimeError("boom")
    with BagReader(path) as reader:
        assert list(reader.topics()) == ["/kept"]
    assert sorted(p.name for p in path.parent.iterdir()) == [path.name]


def test_writer_rejects_inconsistent_use(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match=r"must end in \.bag"):
        BagWriter(tmp_path / "x.mcap", "ros1")
    with pytest.raises(ValueError, match="must not"):
        BagWriter(tmp_path / "x.bag", "mcap")
    with pytest.raises(ValueError, match="storage must be one of"):
        BagWriter(tmp_path / "x", "zip")  # type: ignore[arg-type]
    frame = ThermalFrame(np.zeros((2, 2), np.uint8), "mono8", 1)
    with BagWriter(tmp_path / "x.bag") as bag:
        bag.write_image("/a", frame)
        with pytest.raises(ValueError, match="already carries sensor_msgs/msg/Image"):
            bag.write_cloud("/a", PointCloud(np.ones((1, 3))))
        with pytest.raises(ValueError, match="unknown to the ros1 typestore"):
            bag.write("/b", "my_msgs/msg/Thing", 1, object())
    with pytest.raises(RuntimeError, match="not open"):
        BagWriter(tmp_path / "y.bag").write_image("/a", frame)


# ------------------------------------------------------------------------------------------ bad input


def _small_bag(path: Path, storage: Storage = "ros1") -> Path:
    with BagWriter(path, storage) as bag:
        for i in range(20):
            bag.write_image(
                "/camnode/image_raw", ThermalFrame(np.full((48, 64), i, np.uint16), "mono16", i + 1)
            )
    return path


def test_missing_path(tmp_path: Path) -> None:
    missing = tmp_path / "nothing.bag"
    with pytest.raises(InputError, match="no such file") as err:
        BagReader(missing)
    assert str(missing) in str(err.value)


def test_truncated_bag(tmp_path: Path) -> None:
    path = _small_bag(tmp_path / "full.bag")
    cut = tmp_path / "cut.bag"
    data = path.read_bytes()
    cut.write_bytes(data[: len(data) // 2])
    with pytest.raises(InputError, match="truncated or corrupt") as err, BagReader(cut) as bag:
        list(bag.messages())
    assert str(cut) in str(err.value) and "rosbag reindex" in str(err.value)


@pytest.mark.parametrize("storage", ["sqlite3", "mcap"])
def test_truncated_ros2_storage(tmp_path: Path, storage: Storage) -> None:
    path = _small_bag(tmp_path / "run", storage)
    (inner,) = [p for p in path.iterdir() if p.name != "metadata.yaml"]
    data = inner.read_bytes()
    inner.write_bytes(data[: len(data) // 2])
    with pytest.raises(InputError, match="truncated or corrupt") as err, BagReader(path) as bag:
        list(bag.messages())
    assert str(path) in str(err.value)


@pytest.mark.parametrize("name", ["noise.bag", "noise.dat"])
def test_random_bytes_file(tmp_path: Path, rng: np.random.Generator, name: str) -> None:
    path = tmp_path / name
    path.write_bytes(rng.bytes(8192))
    with pytest.raises(InputError) as err, BagReader(path) as bag:
        list(bag.messages())
    assert str(path) in str(err.value)


def test_folder_without_metadata(tmp_path: Path) -> None:
    with pytest.raises(InputError, match=r"no metadata\.yaml") as err:
        BagReader(tmp_path)
    assert str(tmp_path) in str(err.value)


def test_missing_topic_lists_the_topics_present(tmp_path: Path) -> None:
    path = _small_bag(tmp_path / "small.bag")
    with BagReader(path) as bag:
        with pytest.raises(InputError, match=r"topic /velodyne_points is not in the bag") as err:
            bag.clouds()
        assert "/camnode/image_raw (sensor_msgs/msg/Image)" in str(err.value)
        assert str(path) in str(err.value)
        with pytest.raises(InputError, match="no TF topic"):
            bag.transforms()
        with pytest.raises(InputError, match="not in the bag"):
            bag.message_count("/nope")


def test_topic_of_the_wrong_type(tmp_path: Path) -> None:
    path = _small_bag(tmp_path / "small.bag")
    with (
        BagReader(path) as bag,
        pytest.raises(InputError, match="expected sensor_msgs/msg/PointCloud2") as err,
    ):
        bag.clouds("/camnode/image_raw")
    assert "has type sensor_msgs/msg/Image" in str(err.value) and str(path) in str(err.value)


def test_image_with_wrong_step_names_topic_and_index(storage_path: tuple[Storage, Path]) -> None:
    storage, path = storage_path
    with BagWriter(path, storage) as bag:
        good = ThermalFrame(np.zeros((48, 64), np.uint16), "mono16", 1)
        bag.write_image("/camnode/image_raw", good)
        bad = encode_image(ThermalFrame(np.zeros((48, 64), np.uint16), "mono16", 2), bag.typestore)
        bad.step = 64  # a mono16 row needs 128 bytes
        bag.write("/camnode/image_raw", "sensor_msgs/msg/Image", 2, bad)
    with BagReader(path) as bag:
        frames = bag.images()
        assert next(frames).stamp_ns == 1
        with pytest.raises(
            InputError, match=r"topic /camnode/image_raw message 1 .*needs step >= 128, got 64"
        ) as err:
            next(frames)
    assert str(path) in str(err.value)


def test_cloud_without_z_names_topic_and_index(storage_path: tuple[Storage, Path]) -> None:
    storage, path = storage_path
    with BagWriter(path, storage) as bag:
        store = bag.typestore
        header = store.types["std_msgs/msg/Header"]
        time = store.types["builtin_interfaces/msg/Time"](sec=1, nanosec=0)
        extra: dict[str, Any] = {"seq": 0} if storage == "ros1" else {}
        point_field = store.types["sensor_msgs/msg/PointField"]
        msg = store.types["sensor_msgs/msg/PointCloud2"](
            header=header(stamp=time, frame_id="velodyne", **extra),
            height=1,
            width=2,
            fields=[
                point_field(name="x", offset=0, datatype=7, count=1),
                point_field(name="y", offset=4, datatype=7, count=1),
            ],
            is_bigendian=False,
            point_step=8,
            row_step=16,
            data=np.zeros(16, np.uint8),
            is_dense=True,
        )
        bag.write("/velodyne_points", "sensor_msgs/msg/PointCloud2", 10**9, msg)
    with BagReader(path) as bag, pytest.raises(InputError, match=r"message 0 .*cloud has no z field") as err:
        list(bag.clouds())
    assert str(path) in str(err.value)
