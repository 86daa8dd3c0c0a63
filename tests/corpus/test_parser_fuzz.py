"""Property-based fuzzing of every parser: whatever the bytes, a reader returns a valid object or raises
:class:`~thermomap.errors.InputError` naming the file; never another exception, never a value out of its
stated limits. Few examples each (the corpus is the broad test; these look for what it did not list)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from thermomap.errors import InputError
from thermomap.io.bags import BagReader
from thermomap.io.calibration_file import read_calibration
from thermomap.io.camera_info import read_camera_info
from thermomap.io.clouds import read_cloud
from thermomap.io.images import read_image
from thermomap.io.ros_messages import decode_image, decode_pointcloud2, encode_image, typestore_for
from thermomap.limits import MAX_COORDINATE_M, MAX_IMAGE_SIDE_PX
from thermomap.targets import load_target
from thermomap.testing.bad_inputs import Base
from thermomap.types import ThermalFrame

FUZZ = settings(
    max_examples=15,
    deadline=None,
    derandomize=True,  # the same examples on every run and machine
    database=None,  # nothing saved between runs
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)


@pytest.fixture(scope="module")
def base(tmp_path_factory: pytest.TempPathFactory) -> Base:
    return Base.write(tmp_path_factory.mktemp("fuzz") / "base")


def _mutated(data: bytes, edits: list[tuple[int, int]], cut: int | None) -> bytes:
    out = bytearray(data)
    for pos, value in edits:
        out[pos % len(out)] = value
    return bytes(out[:cut] if cut is not None else out)


_EDITS = st.lists(st.tuples(st.integers(0, 1 << 20), st.integers(0, 255)), max_size=12)
_CUT = st.none() | st.integers(0, 4096)


def _refused_or_valid(tmp: Path, name: str, content: bytes, read: Any) -> Any:
    path = tmp / name
    path.write_bytes(content)
    try:
        return read(path)
    except InputError as err:
        assert err.path is not None and Path(err.path).name == name, err
        assert "\n" not in str(err)
        return None


@FUZZ
@given(edits=_EDITS, cut=_CUT, suffix=st.sampled_from([".pcd", ".ply"]))
def test_cloud_readers(
    base: Base, tmp_path: Path, edits: list[tuple[int, int]], cut: int | None, suffix: str
) -> None:
    good = (base.frames / "a.pcd").read_bytes()
    if suffix == ".ply":
        from thermomap.testing.bad_inputs import _ply_text, _sphere

        good = _ply_text(_sphere(40), fmt="binary_little_endian")
    cloud = _refused_or_valid(tmp_path, f"c{suffix}", _mutated(good, edits, cut), read_cloud)
    if cloud is not None:
        assert np.isfinite(cloud.points).all() and (np.abs(cloud.points) <= MAX_COORDINATE_M).all()


@FUZZ
@given(edits=_EDITS, cut=_CUT, suffix=st.sampled_from([".png", ".tiff"]))
def test_image_readers(
    base: Base, tmp_path: Path, edits: list[tuple[int, int]], cut: int | None, suffix: str
) -> None:
    import cv2

    _, buf = cv2.imencode(suffix, (30000 + np.arange(48 * 64).reshape(48, 64)).astype(np.uint16))
    frame = _refused_or_valid(tmp_path, f"i{suffix}", _mutated(bytes(buf.tobytes()), edits, cut), read_image)
    if frame is not None:
        assert min(frame.width, frame.height) >= 1 and max(frame.width, frame.height) <= MAX_IMAGE_SIDE_PX


_YAML_TEXT = st.text(
    st.sampled_from(list("abcdefghijklmnopqrstuvwxyz_:-[]{},. 0123456789\n'\"!#&*%|>")), max_size=200
)


@FUZZ
@given(
    edits=_EDITS, cut=_CUT, noise=_YAML_TEXT, which=st.sampled_from(["calibration", "target", "camera_info"])
)
def test_yaml_readers(
    base: Base, tmp_path: Path, edits: list[tuple[int, int]], cut: int | None, noise: str, which: str
) -> None:
    good = {"calibration": base.calibration, "target": base.plate, "camera_info": base.camera_info}[which]
    read = {"calibration": read_calibration, "target": load_target, "camera_info": read_camera_info}[which]
    content = _mutated(good.read_bytes(), edits, cut) + noise.encode()
    _refused_or_valid(tmp_path, f"{which}.yml", content, read)


@FUZZ
@given(edits=_EDITS, cut=st.none() | st.integers(0, 60000))
def test_bag_reader_and_message_decoding(
    base: Base, tmp_path: Path, edits: list[tuple[int, int]], cut: int | None
) -> None:
    def read_all(path: Path) -> int:
        with BagReader(path) as bag:
            images = list(bag.images())
            clouds = list(bag.clouds())
        for cloud in clouds:
            assert (np.abs(cloud.points) <= MAX_COORDINATE_M).all()
        return len(images) + len(clouds)

    data = base.bag.read_bytes()
    edits = [(len(data) // 4 + pos % (len(data) // 2), v) for pos, v in edits]  # mostly message data
    _refused_or_valid(tmp_path, "r.bag", _mutated(data, edits, cut), read_all)


@FUZZ
@given(
    height=st.integers(-2, 70000),
    width=st.integers(-2, 70000),
    step=st.integers(-2, 1 << 20),
    encoding=st.sampled_from(["mono16", "32FC1", "mono8", "bgr8", "rgb8", "16UC1", "bayer_rggb8", ""]),
    size=st.integers(0, 9000),
)
def test_image_message_decoding(height: int, width: int, step: int, encoding: str, size: int) -> None:
    store = typestore_for(1)
    msg = encode_image(ThermalFrame(np.full((48, 64), 30000, np.uint16), "mono16"), store)
    msg.height, msg.width, msg.step, msg.encoding = height, width, step, encoding
    msg.data = np.zeros(size, np.uint8)
    try:
        frame = decode_image(msg)
    except InputError:
        return
    assert frame.image.shape[:2] == (height, width)


@FUZZ
@given(
    height=st.integers(0, 5),
    width=st.integers(0, 500),
    point_step=st.integers(0, 64),
    row_step=st.integers(0, 10000),
    size=st.integers(0, 9000),
    offset=st.integers(-4, 40),
    datatype=st.integers(-1, 10),
    fill=st.integers(0, 255),
)
def test_cloud_message_decoding(
    height: int, width: int, point_step: int, row_step: int, size: int, offset: int, datatype: int, fill: int
) -> None:
    from thermomap.io.ros_messages import encode_pointcloud2
    from thermomap.types import PointCloud

    store = typestore_for(1)
    msg = encode_pointcloud2(PointCloud(np.ones((3, 3))), store)
    msg.height, msg.width, msg.point_step, msg.row_step = height, width, point_step, row_step
    msg.fields[1].offset, msg.fields[2].datatype = offset, datatype
    msg.data = np.full(size, fill, np.uint8)
    try:
        cloud = decode_pointcloud2(msg)
    except InputError:
        return
    assert len(cloud) <= height * width and (np.abs(cloud.points) <= MAX_COORDINATE_M).all()
