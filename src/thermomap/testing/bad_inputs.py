"""A generated corpus of bad inputs for every verb, and the check that each is refused properly.

:func:`build_corpus` writes a handful of small good inputs (a calibration, a camera, two targets, a folder of
images and clouds, a bag, a dataset folder) and then, from them, every bad case: each good file truncated,
emptied, with flipped bytes, re-encoded or replaced by garbage; clouds, images and YAML files with NaN, inf,
huge or absurd values; headers that claim more than the machine has; missing topics and fields; outputs
that exist, sit under a regular file or have over-long names; bad numeric options. Each :class:`Case` is
one command line with the file (or option) its error must name.

:func:`run_case` runs a case in this process (``thermomap.cli.main.main``) and says what is wrong with
the outcome, if anything: the exit code must be 2, stderr one line naming the file and starting with
``thermomap VERB: error:``, no traceback, and nothing left under the final output name (nor a temporary
beside it); an output that existed is unchanged.

``tests/corpus/test_bad_input_corpus.py`` runs every case; run as a script it prints the counts by class
and verb (and every failing case and the slowest ones).
"""

from __future__ import annotations

import contextlib
import io
import shutil
import struct
import zlib
from collections import Counter
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
import yaml

from thermomap.geometry import Transform
from thermomap.io.bags import BagWriter
from thermomap.io.calibration_file import write_intrinsics
from thermomap.io.camera_info import write_camera_info
from thermomap.io.clouds import write_cloud
from thermomap.io.images import write_image
from thermomap.pipeline.calibration import Calibration
from thermomap.targets import save_target, target_to_dict
from thermomap.testing.plate_dataset import (
    CAMERA,
    R_NOMINAL,
    TARGET,
    H,
    W,
    spread_planes,
    write_plate_dataset,
)
from thermomap.types import PointCloud, ThermalFrame

__all__ = ["Case", "build_corpus", "counts", "run_case"]

MARKED_TARGET = """type: marked_plate
plate_size_m: [0.56, 0.7]
marker_diameter_m: 0.05
markers_m:
- [0.05, 0.05]
- [0.51, 0.05]
- [0.51, 0.65]
- [0.05, 0.65]
polarity: hot
"""
IMAGE_TOPIC, CLOUD_TOPIC = "/camnode/image_raw", "/velodyne_points"
LONG_NAME = "x" * 300


@dataclass(frozen=True)
class Case:
    """One bad command line.

    Attributes
    ----------
    id
        Unique name of the case (``map/pcd/truncated-50``).
    klass
        Its class (``truncated PCD``, ``existing output``, ...), for the counts.
    argv
        The arguments after ``thermomap``.
    names
        Fragments the error line must contain (the file's path, or the option).
    out
        The final output name that must not exist afterwards (None: the verb writes nothing).
    keep
        An output that existed before and must be unchanged afterwards (existing-output cases).
    """

    id: str
    klass: str
    argv: tuple[str, ...]
    names: tuple[str, ...]
    out: str | None = None
    keep: str | None = None

    @property
    def verb(self) -> str:
        return self.argv[0]


# --------------------------------------------------------------------------- the good inputs


def _sphere(n: int, radius: float = 5.0) -> npt.NDArray[np.float64]:
    d = np.random.default_rng(0).normal(size=(n, 3))
    return np.asarray(radius * d / np.linalg.norm(d, axis=1, keepdims=True))


def _frame_k(value: float | npt.NDArray[np.float64] = 300.0) -> ThermalFrame:
    img = np.broadcast_to(np.asarray(value, np.float64), (H, W)) + np.linspace(0, 2, W)[None, :]
    return ThermalFrame(img.astype(np.float32), "32FC1")


def _write_bag(path: Path, frames: int = 3, clouds: bool = True, images: bool = True) -> Path:
    with BagWriter(path) as bag:
        for k in range(frames):
            stamp = 1_000_000_000 + k * 100_000_000
            if images:
                counts = (30000 + 100 * np.arange(W)[None, :] + np.zeros((H, 1))).astype(np.uint16)
                bag.write_image(IMAGE_TOPIC, ThermalFrame(counts, "mono16", stamp_ns=stamp))
            if clouds:
                bag.write_cloud(CLOUD_TOPIC, PointCloud(_sphere(300), stamp_ns=stamp, frame_id="velodyne"))
    return path


def _write_dataset(root: Path, pairs: int = 3) -> Path:
    rng = np.random.default_rng(1)
    T = Transform(R_NOMINAL, np.array([0.02, 0.1, -0.03]))
    return write_plate_dataset(root, spread_planes(rng, pairs), T, rng)


@dataclass(frozen=True)
class Base:
    """The good inputs every bad case is made from."""

    root: Path
    calibration: Path
    intrinsics: Path
    camera_info: Path
    plate: Path
    marked: Path
    frames: Path  # a.tiff a.pcd b.tiff b.pcd
    bag: Path
    dataset: Path

    @staticmethod
    def write(root: Path) -> Base:
        root.mkdir(parents=True, exist_ok=True)
        cal = root / "calibration.yml"
        Calibration(CAMERA, Transform(R_NOMINAL, np.array([0.02, 0.1, -0.03]))).save(cal)
        intr = root / "intrinsics.yml"
        write_intrinsics(intr, CAMERA)
        info = root / "camera_info.yml"
        write_camera_info(info, CAMERA)
        plate = root / "plate.yml"
        save_target(plate, TARGET)
        marked = root / "marked.yml"
        marked.write_text(MARKED_TARGET)
        frames = root / "frames"
        frames.mkdir()
        for stem in ("a", "b"):
            write_image(frames / f"{stem}.tiff", _frame_k())
            write_cloud(frames / f"{stem}.pcd", PointCloud(_sphere(400)))
        bag = _write_bag(root / "rec.bag")
        dataset = _write_dataset(root / "dataset")
        return Base(root, cal, intr, info, plate, marked, frames, bag, dataset)


# --------------------------------------------------------------------------- byte-level damage


def _damages(data: bytes, text: bool) -> Iterator[tuple[str, str, bytes]]:
    """(name, class word, damaged bytes) of a good file's content."""
    n = len(data)
    yield "empty", "empty", b""
    for frac in (0.02, 0.3, 0.6, 0.9):
        yield f"truncated-{int(frac * 100)}", "truncated", data[: max(1, int(n * frac))]
    rng = np.random.default_rng(n)
    yield "garbage", "garbage", rng.integers(0, 256, n, dtype=np.uint8).tobytes()
    yield "zeros", "garbage", bytes(n)
    for seed in (1, 2):
        arr = bytearray(data)
        r = np.random.default_rng(seed)
        for pos in r.integers(0, min(n, 200), 6):  # the header: where flipped bytes must be noticed
            arr[int(pos)] ^= 0xFF
        yield f"flipped-header-{seed}", "flipped bytes", bytes(arr)
    if text:
        yield "utf16", "wrong encoding", data.decode("utf-8", "replace").encode("utf-16")
        yield "latin1-bytes", "wrong encoding", data + b"\n# \xff\xfe\xfa\n"


# --------------------------------------------------------------------------- semantic damage


def _pcd_text(points: npt.NDArray[np.float64], header: dict[str, str] | None = None) -> bytes:
    h = {
        "VERSION": "0.7",
        "FIELDS": "x y z",
        "SIZE": "4 4 4",
        "TYPE": "F F F",
        "COUNT": "1 1 1",
        "WIDTH": str(len(points)),
        "HEIGHT": "1",
        "VIEWPOINT": "0 0 0 1 0 0 0",
        "POINTS": str(len(points)),
        "DATA": "ascii",
    }
    h.update(header or {})
    lines = [f"{k} {v}" for k, v in h.items() if v != ""]
    body = "".join(f"{x:g} {y:g} {z:g}\n" for x, y, z in points)
    return ("\n".join(lines) + "\n" + body).encode()


def _pcd_cases() -> Iterator[tuple[str, str, bytes]]:
    sphere = _sphere(50)
    yield "nan-points", "NaN/inf/huge values", _pcd_text(np.full((50, 3), np.nan))
    yield "inf-points", "NaN/inf/huge values", _pcd_text(np.full((50, 3), np.inf))
    yield "1e30-points", "NaN/inf/huge values", _pcd_text(np.full((50, 3), 1e30))
    yield "1e30-some", "NaN/inf/huge values", _pcd_text(np.vstack([sphere, np.full((5, 3), 1e30)]))
    yield "20km-points", "NaN/inf/huge values", _pcd_text(np.vstack([sphere, [[2e4, 0.0, 0.0]]]))
    yield "no-points", "empty and constant", _pcd_text(np.zeros((0, 3)))
    yield "constant", "empty and constant", _pcd_text(np.zeros((50, 3)))
    yield (
        "no-z",
        "missing fields",
        _pcd_text(sphere, {"FIELDS": "x y", "SIZE": "4 4", "TYPE": "F F", "COUNT": "1 1"}),
    )
    yield (
        "few-columns",
        "wrong sizes",
        _pcd_text(sphere, {"FIELDS": "x y z w", "SIZE": "4 4 4 4", "TYPE": "F F F F", "COUNT": "1 1 1 1"}),
    )
    yield (
        "points-1e14",
        "memory bombs",
        _pcd_text(sphere, {"WIDTH": "100000000000000", "POINTS": "100000000000000"}),
    )
    yield (
        "binary-1e12",
        "memory bombs",
        _pcd_text(sphere[:0], {"WIDTH": "1000000000000", "POINTS": "1000000000000", "DATA": "binary"}),
    )
    yield "width-mismatch", "wrong sizes", _pcd_text(sphere, {"WIDTH": "7"})
    yield "negative-points", "wrong sizes", _pcd_text(sphere, {"WIDTH": "-50", "POINTS": "-50"})
    yield "size-3", "wrong sizes", _pcd_text(sphere, {"SIZE": "3 3 3"})
    yield "type-q", "wrong encodings", _pcd_text(sphere, {"TYPE": "Q Q Q"})
    yield "data-weird", "wrong encodings", _pcd_text(sphere, {"DATA": "zip"})
    yield (
        "compressed-bogus",
        "truncated",
        _pcd_text(sphere[:0], {"DATA": "binary_compressed", "WIDTH": "50", "POINTS": "50"})
        + struct.pack("<II", 10, 10**9)
        + b"\0" * 10,
    )
    yield "no-data-line", "missing fields", _pcd_text(sphere, {"DATA": ""})
    yield "text-numbers", "garbage PCD", _pcd_text(sphere).replace(b".", b",")


def _ply_text(
    points: npt.NDArray[np.float64], count: int | None = None, props: str = "xyz", fmt: str = "ascii"
) -> bytes:
    n = len(points) if count is None else count
    header = f"ply\nformat {fmt} 1.0\nelement vertex {n}\n"
    header += "".join(f"property float {p}\n" for p in props) + "end_header\n"
    if fmt == "ascii":
        body = "".join(" ".join(f"{v:g}" for v in p[: len(props)]) + "\n" for p in points).encode()
    else:
        body = points[:, : len(props)].astype("<f4").tobytes()
    return header.encode() + body


def _ply_cases() -> Iterator[tuple[str, str, bytes]]:
    sphere = _sphere(50)
    yield "nan-points", "NaN/inf/huge values", _ply_text(np.full((50, 3), np.nan))
    yield "1e30-points", "NaN/inf/huge values", _ply_text(np.full((50, 3), 1e30), fmt="binary_little_endian")
    yield "inf-points", "NaN/inf/huge values", _ply_text(np.full((50, 3), np.inf), fmt="binary_little_endian")
    yield "no-points", "empty and constant", _ply_text(np.zeros((0, 3)))
    yield "constant", "empty and constant", _ply_text(np.zeros((50, 3)))  # a VLP-16's "no return"
    yield "no-z", "missing fields", _ply_text(sphere, props="xy")
    yield "vertices-1e14", "memory bombs", _ply_text(sphere, count=10**14)
    yield "binary-vertices-1e14", "memory bombs", _ply_text(sphere, count=10**14, fmt="binary_little_endian")
    yield "short-binary", "truncated", _ply_text(sphere, count=80, fmt="binary_little_endian")
    yield "bad-format", "wrong encodings", _ply_text(sphere, fmt="binary_middle_endian")
    yield "negative-count", "wrong sizes", _ply_text(sphere, count=-5)


def _png_with_size(w: int, h: int) -> bytes:
    import cv2

    _, buf = cv2.imencode(".png", np.zeros((4, 4), np.uint16))
    data = bytearray(buf.tobytes())
    data[16:24] = struct.pack(">II", w, h)
    data[29:33] = struct.pack(">I", zlib.crc32(bytes(data[12:29])))
    return bytes(data)


def _image_cases(tmp: Path) -> Iterator[tuple[str, str, str, bytes]]:
    """(name, class, suffix, bytes) of bad images."""
    import cv2

    def tiff(img: npt.NDArray[Any]) -> bytes:
        ok, buf = cv2.imencode(".tiff", img)
        assert ok
        return bytes(buf.tobytes())

    def png(img: npt.NDArray[Any]) -> bytes:
        ok, buf = cv2.imencode(".png", img)
        assert ok
        return bytes(buf.tobytes())

    base = np.full((H, W), 300.0, np.float32) + np.linspace(0, 2, W, dtype=np.float32)[None, :]
    yield "header-100000", "memory bombs", ".png", _png_with_size(100_000, 100_000)
    yield "header-65535x1", "memory bombs", ".png", _png_with_size(65535, 1)
    yield "one-pixel", "wrong sizes", ".tiff", tiff(np.full((1, 1), 300.0, np.float32))
    yield "one-row", "wrong sizes", ".tiff", tiff(np.full((1, W), 300.0, np.float32))
    yield "half-size", "wrong sizes", ".tiff", tiff(base[::2, ::2].copy())
    yield "nan-kelvin", "NaN/inf/huge values", ".tiff", tiff(np.full((H, W), np.nan, np.float32))
    yield "inf-kelvin", "NaN/inf/huge values", ".tiff", tiff(np.full((H, W), np.inf, np.float32))
    yield "zero-kelvin", "NaN/inf/huge values", ".tiff", tiff(np.zeros((H, W), np.float32))
    yield "minus-50-kelvin", "NaN/inf/huge values", ".tiff", tiff(np.full((H, W), -50.0, np.float32))
    yield "1e30-kelvin", "NaN/inf/huge values", ".tiff", tiff(np.full((H, W), 1e30, np.float32))
    yield "colour-16bit", "wrong encodings", ".png", png(np.zeros((H, W, 3), np.uint16))
    yield "text-as-png", "wrong encodings", ".png", b"this is not an image\n" * 20
    yield "png-as-tiff", "wrong encodings", ".tiff", png(np.zeros((H, W), np.uint16))
    yield "zero-counts", "NaN/inf/huge values", ".png", png(np.zeros((H, W), np.uint16))


def _calibration_cases(good: str) -> Iterator[tuple[str, str, str]]:
    """(name, class, text) of bad calibration files, from the good file's text."""
    lines = good.splitlines()

    def replace_data(key: str, values: str) -> str:
        out, in_key, done = [], False, False
        for line in lines:
            if line.startswith(f"{key}:"):
                in_key = True
            if in_key and line.strip().startswith("data:") and not done:
                out.append(f"   data: [ {values} ]")
                done = True
                continue
            if in_key and done and not line.startswith(" "):
                in_key = False
            if in_key and done and line.startswith(" ") and "data" not in line and (":" not in line):
                continue
            out.append(line)
        return "\n".join(out) + "\n"

    yield (
        "nan-K",
        "NaN/inf/huge values",
        replace_data("cameraMatrix", ".Nan, 0., 31.5, 0., 80., 23.5, 0., 0., 1."),
    )
    yield (
        "inf-K",
        "NaN/inf/huge values",
        replace_data("cameraMatrix", ".Inf, 0., 31.5, 0., 80., 23.5, 0., 0., 1."),
    )
    yield (
        "negative-fx",
        "NaN/inf/huge values",
        replace_data("cameraMatrix", "-80., 0., 31.5, 0., 80., 23.5, 0., 0., 1."),
    )
    yield "zero-K", "empty and constant", replace_data("cameraMatrix", "0., 0., 0., 0., 0., 0., 0., 0., 0.")
    yield "short-K", "wrong sizes", replace_data("cameraMatrix", "80., 0., 31.5")
    yield "huge-dist", "NaN/inf/huge values", replace_data("distCoeffs", "1e300, 0., 0., 0., 0.")
    yield "nan-dist", "NaN/inf/huge values", replace_data("distCoeffs", ".Nan, 0., 0., 0., 0.")
    yield "rot-zero", "NaN/inf/huge values", replace_data("extrinsicRotTrans", ", ".join(["0."] * 12))
    yield (
        "trans-1e30",
        "NaN/inf/huge values",
        replace_data("extrinsicRotTrans", "0., -1., 0., 1e30, 0., 0., -1., 0.1, 1., 0., 0., -0.03"),
    )
    yield (
        "rot-nan",
        "NaN/inf/huge values",
        replace_data("extrinsicRotTrans", ".Nan, -1., 0., 0.02, 0., 0., -1., 0.1, 1., 0., 0., -0.03"),
    )
    yield (
        "no-cameraMatrix",
        "missing fields",
        "\n".join(line for line in lines if "cameraMatrix" not in line) + "\n",
    )
    yield "size-zero", "wrong sizes", good.replace(f"imageSize: [ {W}, {H} ]", "imageSize: [ 0, 0 ]")
    yield (
        "size-huge",
        "memory bombs",
        good.replace(f"imageSize: [ {W}, {H} ]", "imageSize: [ 1000000000, 1000000000 ]"),
    )
    yield "yaml-syntax", "garbage YAML", good.replace("data: [", "data: [[", 1)
    yield "a-list", "garbage YAML", "%YAML:1.0\n- 1\n- 2\n"
    yield "billion-laughs", "memory bombs", _billion_laughs()
    yield "deep-nesting", "memory bombs", "%YAML:1.0\nx: " + "[" * 1100 + "]" * 1100 + "\n"
    yield (
        "model-unknown",
        "wrong encodings",
        good.replace('distortionModel: "pinhole"', 'distortionModel: "banana"'),
    )


def _billion_laughs() -> str:
    lines = ['a: &a ["lol","lol","lol","lol","lol","lol","lol","lol","lol"]']
    prev = "a"
    for k in "bcdefghi":
        lines.append(f"{k}: &{k} [{', '.join([f'*{prev}'] * 9)}]")
        prev = k
    return "\n".join(lines) + "\n"


def _target_cases() -> Iterator[tuple[str, str, str]]:
    d = target_to_dict(TARGET)

    def dump(**changes: Any) -> str:
        x = dict(d)
        pattern = dict(x["pattern"])
        for k, v in changes.items():
            if k in pattern:
                pattern[k] = v
            else:
                x[k] = v
        x["pattern"] = pattern
        return yaml.safe_dump({k: v for k, v in x.items() if v is not None})

    yield "no-type", "missing fields", dump(type=None)
    yield "type-banana", "wrong encodings", dump(type="banana")
    yield "negative-size", "NaN/inf/huge values", dump(plate_size_m=[-1.0, 0.7])
    yield "nan-size", "NaN/inf/huge values", dump(plate_size_m=[float("nan"), 0.7])
    yield "huge-size", "NaN/inf/huge values", dump(plate_size_m=[1e30, 1e30])
    yield "nan-square", "NaN/inf/huge values", dump(square_m=float("nan"))
    yield "zero-square", "empty and constant", dump(square_m=0.0)
    yield "corners-0", "empty and constant", dump(inner_corners=[0, 0])
    yield "corners-1e9", "memory bombs", dump(inner_corners=[1_000_000_000, 1_000_000_000])
    yield "corners-text", "wrong encodings", dump(inner_corners="seven by nine")
    yield "no-pattern", "missing fields", yaml.safe_dump({k: v for k, v in d.items() if k != "pattern"})
    yield "board-outside-plate", "NaN/inf/huge values", dump(origin_m=[5.0, 5.0])
    yield "billion-laughs", "memory bombs", _billion_laughs()
    yield "a-string", "garbage YAML", "just a string\n"


def _marked_cases() -> Iterator[tuple[str, str, str]]:
    yield "no-markers", "missing fields", MARKED_TARGET.split("markers_m:")[0] + "polarity: hot\n"
    yield "three-markers", "wrong sizes", MARKED_TARGET.replace("- [0.05, 0.65]\n", "")
    yield "nan-marker", "NaN/inf/huge values", MARKED_TARGET.replace("[0.51, 0.65]", "[.nan, 0.65]")
    yield "marker-outside", "NaN/inf/huge values", MARKED_TARGET.replace("[0.51, 0.65]", "[5.0, 0.65]")
    yield "zero-diameter", "empty and constant", MARKED_TARGET.replace("0.05\nmarkers", "0.0\nmarkers")
    yield "polarity-warm", "wrong encodings", MARKED_TARGET.replace("polarity: hot", "polarity: warm")
    yield "checkerboard-instead", "wrong encodings", yaml.safe_dump(target_to_dict(TARGET))


def _camera_info_cases(good: str) -> Iterator[tuple[str, str, str]]:
    info = yaml.safe_load(good)

    def dump(**changes: Any) -> str:
        x = dict(info)
        for k, v in changes.items():
            if v is None:
                x.pop(k, None)
            else:
                x[k] = v
        return yaml.safe_dump(x)

    k = info["camera_matrix"]
    yield "no-K", "missing fields", dump(camera_matrix=None)
    yield "short-K", "wrong sizes", dump(camera_matrix={**k, "data": k["data"][:4]})
    yield "nan-K", "NaN/inf/huge values", dump(camera_matrix={**k, "data": [float("nan")] * 9})
    yield "width-negative", "wrong sizes", dump(image_width=-640)
    yield "width-1e9", "memory bombs", dump(image_width=1_000_000_000, image_height=1_000_000_000)
    yield "width-text", "wrong encodings", dump(image_width="wide")
    yield "model-unknown", "wrong encodings", dump(distortion_model="banana")


# --------------------------------------------------------------------------- bags


def _bag_cases(base: Base, bad: Path) -> Iterator[tuple[str, str, Path, tuple[str, ...]]]:
    """(name, class, bag, extra argv) of bad bags."""
    data = base.bag.read_bytes()
    for name, word, damaged in _damages(data, text=False):
        p = bad / f"bag-{name}.bag"
        p.write_bytes(damaged)
        yield name, f"{word} bag", p, ()
    # Flipped bytes in message data: inside the chunk, past the header records. A ROS 1 bag holds no
    # checksum: a flip is found when it breaks a record, a message's sizes or the physics (a point beyond
    # 10 km, a temperature at or below 0 K); these seeds do, a flip leaving plausible pixels cannot be.
    for seed in (4, 5, 6):
        arr = bytearray(data)
        r = np.random.default_rng(seed)
        lo, hi = len(arr) // 4, 3 * len(arr) // 4
        for pos in r.integers(lo, hi, 40):
            arr[int(pos)] ^= 0xFF
        p = bad / f"bag-flipped-data-{seed}.bag"
        p.write_bytes(bytes(arr))
        yield f"flipped-data-{seed}", "flipped bytes bag", p, ()
    p = _write_bag(bad / "bag-no-clouds.bag", clouds=False)
    yield "no-clouds", "missing topics", p, ()
    p = _write_bag(bad / "bag-no-images.bag", images=False)
    yield "no-images", "missing topics", p, ()
    yield "topic-absent", "missing topics", base.bag, ("--image-topic", "/no/such/topic")
    p = bad / "bag-text.bag"
    p.write_text("#ROSBAG V2.0\nnot really\n")
    yield "text", "garbage bag", p, ()
    p = bad / "bag-ros2-empty"
    p.mkdir()
    (p / "metadata.yaml").write_text("rosbag2_bagfile_information: {version: 9}\n")
    yield "ros2-metadata-only", "truncated bag", p, ()
    p = bad / "bag-ros2-garbage-metadata"
    p.mkdir()
    (p / "metadata.yaml").write_text("[[[\n")
    yield "ros2-garbage-metadata", "garbage bag", p, ()
    # messages that decode but lie about their sizes
    for name, frame_fn in _bad_message_frames().items():
        p = bad / f"bag-msg-{name}.bag"
        _write_bag_with_image_msg(p, frame_fn)
        yield f"msg-{name}", "bad message data", p, ()


def _bad_message_frames() -> dict[str, Callable[[Any], None]]:
    def short_data(msg: Any) -> None:
        msg.data = msg.data[: len(msg.data) // 2]

    def wrong_step(msg: Any) -> None:
        msg.step = 7

    def huge_height(msg: Any) -> None:
        msg.height = 1_000_000

    def encoding(msg: Any) -> None:
        msg.encoding = "banana16"

    def zero_size(msg: Any) -> None:
        msg.height, msg.width, msg.step = 0, 0, 0
        msg.data = msg.data[:0]

    return {
        "short-data": short_data,
        "wrong-step": wrong_step,
        "huge-height": huge_height,
        "encoding": encoding,
        "zero-size": zero_size,
    }


def _write_bag_with_image_msg(path: Path, mutate: Callable[[Any], None]) -> None:
    from thermomap.io.ros_messages import encode_image

    with BagWriter(path) as bag:
        for k in range(3):
            stamp = 1_000_000_000 + k * 100_000_000
            counts = (30000 + np.zeros((H, W))).astype(np.uint16)
            msg = encode_image(ThermalFrame(counts, "mono16", stamp_ns=stamp), bag.typestore)
            mutate(msg)
            bag.write(IMAGE_TOPIC, "sensor_msgs/msg/Image", stamp, msg)
            bag.write_cloud(CLOUD_TOPIC, PointCloud(_sphere(300), stamp_ns=stamp, frame_id="velodyne"))


# --------------------------------------------------------------------------- the corpus

# What ``inspect`` summarises rather than refuses: a reader reads these files (NaN points are "no return",
# an image's temperatures or size are for the stages to judge, a bag may lack a topic).
_INSPECT_READS = frozenset(
    {
        "nan-points",
        "inf-points",
        "20km-points",
        "no-points",
        "constant",
        "one-pixel",
        "one-row",
        "half-size",
        "nan-kelvin",
        "inf-kelvin",
        "zero-kelvin",
        "minus-50-kelvin",
        "1e30-kelvin",
        "zero-counts",
        "png-as-tiff",
        "flipped-header-2",
        "no-clouds",
        "no-images",
        "topic-absent",
        "one-pair",
        "no-pairs",
        "pattern-nan",
    }
)
# What reading only a file's intrinsics does not look at (its extrinsic block).
_INTRINSICS_IGNORE = frozenset({"rot-zero", "rot-nan", "trans-1e30"})


def build_corpus(root: Path) -> list[Case]:
    """Write the good inputs and every bad case under ``root``; the cases."""
    base = Base.write(root / "base")
    bad = root / "bad"
    bad.mkdir()
    outs = root / "out"
    outs.mkdir()
    cases: list[Case] = []

    def out_for(case_id: str, suffix: str = "") -> str:
        return str(outs / (case_id.replace("/", "--") + suffix))

    def add(
        case_id: str, klass: str, argv: list[str], names: tuple[str, ...], out: str | None = None
    ) -> None:
        cases.append(Case(case_id, klass, tuple(argv), names, out))

    def frames_with(name: str, file_name: str, content: bytes, drop: str | None = None) -> Path:
        folder = bad / f"frames-{name}"
        shutil.copytree(base.frames, folder)
        if drop is not None:
            (folder / drop).unlink()
        (folder / file_name).write_bytes(content)
        return folder / file_name

    # ---- clouds (PCD, PLY): map on a folder, and inspect
    good_pcd = (base.frames / "b.pcd").read_bytes()
    pcd_cases = [(n, f"{w} PCD", d) for n, w, d in _damages(good_pcd, text=False)]
    pcd_cases += [(n, f"{w} PCD" if w == "truncated" else w, d) for n, w, d in _pcd_cases()]
    for name, klass, content in pcd_cases:
        file = frames_with(f"pcd-{name}", "b.pcd", content)
        o = out_for(f"map/pcd/{name}")
        add(
            f"map/pcd/{name}",
            klass,
            ["map", str(file.parent), "--calibration", str(base.calibration), "--out", o],
            (str(file),),
            o,
        )
        if name not in _INSPECT_READS:
            add(f"inspect/pcd/{name}", klass, ["inspect", str(file)], (str(file),))
    good_ply = _ply_text(_sphere(50), fmt="binary_little_endian")
    ply_cases = [(n, f"{w} PLY", d) for n, w, d in _damages(good_ply, text=False)]
    ply_cases += [(n, w, d) for n, w, d in _ply_cases()]
    for name, klass, content in ply_cases:
        file = frames_with(f"ply-{name}", "b.ply", content, drop="b.pcd")
        o = out_for(f"map/ply/{name}")
        add(
            f"map/ply/{name}",
            klass,
            ["map", str(file.parent), "--calibration", str(base.calibration), "--out", o],
            (str(file),),
            o,
        )
        if name not in _INSPECT_READS:
            add(f"inspect/ply/{name}", klass, ["inspect", str(file)], (str(file),))

    # ---- images (TIFF, PNG): map on a folder, and inspect
    good_tiff = (base.frames / "b.tiff").read_bytes()
    image_cases = [(n, f"{w} TIFF", ".tiff", d) for n, w, d in _damages(good_tiff, text=False)]
    import cv2

    _, png_buf = cv2.imencode(".png", (30000 + np.zeros((H, W))).astype(np.uint16))
    image_cases += [(n, f"{w} PNG", ".png", d) for n, w, d in _damages(bytes(png_buf.tobytes()), text=False)]
    image_cases += list(_image_cases(bad))
    for name, klass, suffix, content in image_cases:
        key = f"{suffix[1:]}/{name}"
        file = frames_with(f"img-{suffix[1:]}-{name}", f"b{suffix}", content, drop="b.tiff")
        o = out_for(f"map/{key}")
        add(
            f"map/{key}",
            klass,
            ["map", str(file.parent), "--calibration", str(base.calibration), "--out", o],
            (str(file),),
            o,
        )
        if name not in _INSPECT_READS:
            add(f"inspect/{key}", klass, ["inspect", str(file)], (str(file),))

    # ---- calibration YAML: map, reflections, emissivity, inspect
    good_cal = base.calibration.read_text()
    cal_cases = [(n, f"{w} YAML", d) for n, w, d in _damages(good_cal.encode(), text=True)]
    cal_cases += [(n, w, t.encode()) for n, w, t in _calibration_cases(good_cal)]
    for name, klass, content in cal_cases:
        file = bad / f"calibration-{name}.yml"
        file.write_bytes(content)
        o = out_for(f"map/calibration/{name}")
        add(
            f"map/calibration/{name}",
            klass,
            ["map", str(base.frames), "--calibration", str(file), "--out", o],
            (str(file),),
            o,
        )
        add(f"inspect/calibration/{name}", klass, ["inspect", str(file)], (str(file),))
        if name in _INTRINSICS_IGNORE:
            continue
        o = out_for(f"acquire/intrinsics/{name}")
        add(
            f"acquire/intrinsics/{name}",
            klass,
            ["acquire", str(base.bag), "--target", str(base.plate), "--intrinsics", str(file), "--out", o],
            (str(file),),
            o,
        )
    for name in ("nan-K", "huge-dist", "trans-1e30", "truncated-30"):
        file = bad / f"calibration-{name}.yml"
        for verb in ("emissivity", "reflections"):
            o = out_for(f"{verb}/calibration/{name}")
            add(
                f"{verb}/calibration/{name}",
                dict((n, w) for n, w, _ in cal_cases)[name],
                [verb, str(base.bag), "--target", str(base.marked), "--calibration", str(file), "--out", o],
                (str(file),),
                o,
            )

    # ---- camera_info YAML: acquire --intrinsics, intrinsics --initial
    good_info = base.camera_info.read_text()
    for name, klass, text in _camera_info_cases(good_info):  # (width 0: a size left unknown is allowed)
        file = bad / f"camera_info-{name}.yml"
        file.write_text(text)
        o = out_for(f"acquire/camera_info/{name}")
        add(
            f"acquire/camera_info/{name}",
            klass,
            ["acquire", str(base.bag), "--target", str(base.plate), "--intrinsics", str(file), "--out", o],
            (str(file),),
            o,
        )
        o = out_for(f"intrinsics/initial/{name}", ".yml")
        add(
            f"intrinsics/initial/{name}",
            klass,
            ["intrinsics", str(base.bag), "--target", str(base.plate), "--initial", str(file), "--out", o],
            (str(file),),
            o,
        )

    # ---- target YAML: acquire, intrinsics, inspect; marked targets: reflections, emissivity
    good_target = base.plate.read_text()
    # (cut at 90 % the file is still a valid, shorter mapping: nothing to notice)
    target_cases = [
        (n, f"{w} YAML", d) for n, w, d in _damages(good_target.encode(), text=True) if n != "truncated-90"
    ]
    target_cases += [(n, w, t.encode()) for n, w, t in _target_cases()]
    for name, klass, content in target_cases:
        file = bad / f"target-{name}.yml"
        file.write_bytes(content)
        o = out_for(f"intrinsics/target/{name}", ".yml")
        add(
            f"intrinsics/target/{name}",
            klass,
            ["intrinsics", str(base.bag), "--target", str(file), "--out", o],
            (str(file),),
            o,
        )
        o = out_for(f"acquire/target/{name}")
        add(
            f"acquire/target/{name}",
            klass,
            [
                "acquire",
                str(base.bag),
                "--target",
                str(file),
                "--intrinsics",
                str(base.intrinsics),
                "--out",
                o,
            ],
            (str(file),),
            o,
        )
        add(f"inspect/target/{name}", klass, ["inspect", str(file)], (str(file),))
    for name, klass, text in _marked_cases():
        file = bad / f"marked-{name}.yml"
        file.write_text(text)
        o = out_for(f"reflections/target/{name}")
        add(
            f"reflections/target/{name}",
            klass,
            ["reflections", str(base.bag), "--target", str(file), "--out", o],
            (str(file),),
            o,
        )
        o = out_for(f"emissivity/target/{name}")
        add(
            f"emissivity/target/{name}",
            klass,
            [
                "emissivity",
                str(base.bag),
                "--target",
                str(file),
                "--calibration",
                str(base.calibration),
                "--out",
                o,
            ],
            (str(file),),
            o,
        )

    # ---- bags: map, inspect, intrinsics, reflections, emissivity, play
    for name, klass, bag, extra in _bag_cases(base, bad):
        o = out_for(f"map/bag/{name}")
        add(
            f"map/bag/{name}",
            klass,
            ["map", str(bag), "--calibration", str(base.calibration), "--out", o, *extra],
            (str(bag),),
            o,
        )
        if name not in _INSPECT_READS and not name.startswith(
            "flipped-data"
        ):  # inspect decodes 1 message a topic
            add(f"inspect/bag/{name}", klass, ["inspect", str(bag), *extra], (str(bag),))
        if name in (
            "empty",
            "truncated-30",
            "garbage",
            "text",
            "flipped-header-1",
        ):  # refused before a master
            add(f"play/bag/{name}", klass, ["play", str(bag)], (str(bag),))
        if "flipped" in name or name in (
            "truncated-30",
            "empty",
            "topic-absent",
            "msg-short-data",
            "msg-encoding",
        ):
            o = out_for(f"intrinsics/bag/{name}", ".yml")
            add(
                f"intrinsics/bag/{name}",
                klass,
                ["intrinsics", str(bag), "--target", str(base.plate), "--out", o, *extra],
                (str(bag),),
                o,
            )
            o = out_for(f"reflections/bag/{name}")
            add(
                f"reflections/bag/{name}",
                klass,
                ["reflections", str(bag), "--target", str(base.marked), "--out", o, *extra],
                (str(bag),),
                o,
            )
            o = out_for(f"emissivity/bag/{name}")
            add(
                f"emissivity/bag/{name}",
                klass,
                [
                    "emissivity",
                    str(bag),
                    "--target",
                    str(base.marked),
                    "--calibration",
                    str(base.calibration),
                    "--out",
                    o,
                    *extra,
                ],
                (str(bag),),
                o,
            )

    # ---- dataset folders: calibrate, verify, inspect
    for name, klass, mutate in _dataset_mutations():
        ds = bad / f"dataset-{name}"
        shutil.copytree(base.dataset, ds)
        mutate(ds)
        o = out_for(f"calibrate/{name}", ".yml")
        add(f"calibrate/{name}", klass, ["calibrate", str(ds), "--out", o], (str(ds),), o)
        if name not in ("one-pair", "pattern-nan"):  # verify reports a lone pair or a NaN plane as flags
            cases.append(
                Case(
                    f"verify/{name}",
                    klass,
                    ("verify", str(ds), "--no-leave-one-out"),
                    (str(ds),),
                    str(ds / "verify.html"),
                )
            )
        if name not in _INSPECT_READS:
            add(f"inspect/dataset/{name}", klass, ["inspect", str(ds)], (str(ds),))

    # ---- outputs: existing, under a regular file, over-long names
    regular = root / "a-regular-file"
    regular.write_text("not a folder\n")
    existing_dir = root / "existing-folder"
    existing_dir.mkdir()
    (existing_dir / "keep.txt").write_text("keep me\n")
    existing_file = root / "existing.yml"
    existing_file.write_text("keep me\n")
    verbs_out: dict[str, Callable[[str], list[str]]] = {
        "map": lambda o: ["map", str(base.frames), "--calibration", str(base.calibration), "--out", o],
        "acquire": lambda o: [
            "acquire",
            str(base.bag),
            "--target",
            str(base.plate),
            "--intrinsics",
            str(base.intrinsics),
            "--out",
            o,
        ],
        "calibrate": lambda o: ["calibrate", str(base.dataset), "--out", o],
        "intrinsics": lambda o: ["intrinsics", str(base.bag), "--target", str(base.plate), "--out", o],
        "reflections": lambda o: ["reflections", str(base.bag), "--target", str(base.marked), "--out", o],
        "emissivity": lambda o: [
            "emissivity",
            str(base.bag),
            "--target",
            str(base.marked),
            "--calibration",
            str(base.calibration),
            "--out",
            o,
        ],
        "simulate": lambda o: ["simulate", "plate", "--out", o],
        "demo": lambda o: ["demo", "--out", o],
    }
    file_outputs = {"calibrate", "intrinsics"}
    for verb, argv in verbs_out.items():
        existing = existing_file if verb in file_outputs else existing_dir
        if verb != "acquire":  # acquire writes a new dataset folder inside an existing --out
            cases.append(
                Case(
                    f"{verb}/out/existing",
                    "existing outputs",
                    tuple(argv(str(existing))),
                    (str(existing),),
                    None,
                    str(existing),
                )
            )
        under = str(regular / ("x.yml" if verb in file_outputs else "x"))
        add(f"{verb}/out/under-a-file", "outputs under a regular file", argv(under), (str(regular),), under)
        long = str(outs / (LONG_NAME + (".yml" if verb in file_outputs else "")))
        add(f"{verb}/out/over-long", "over-long outputs", argv(long), ("too long",), long)
        unwritable = "/sys/thermomap-corpus" + (".yml" if verb in file_outputs else "")  # EPERM, root too
        add(f"{verb}/out/unwritable", "unwritable outputs", argv(unwritable), (unwritable,), unwritable)
        deep = str(outs / "/".join(["d" * 200] * 25) / ("x.yml" if verb in file_outputs else "x"))
        add(f"{verb}/out/over-long-path", "over-long outputs", argv(deep), ("too long",), deep)
    o = str(outs / "calibration_file.yml")
    overlay = outs / "calibration_file_overlay_pose_000.png"
    overlay.write_bytes(b"an overlay of an earlier run")
    cases.append(
        Case(
            "calibrate/out/existing-overlay",
            "existing outputs",
            ("calibrate", str(base.dataset), "--out", o),
            (str(overlay),),
            o,
            str(overlay),
        )
    )
    o = str(outs / "cam.yml")
    add(
        "intrinsics/out/camera-info-same",
        "existing outputs",
        ["intrinsics", str(base.bag), "--target", str(base.plate), "--out", o, "--camera-info", o],
        (o,),
        o,
    )

    # ---- numeric options
    map_argv = ["map", str(base.frames), "--calibration", str(base.calibration)]
    for opt, value in [
        ("--kelvin-per-count", "0"),
        ("--kelvin-per-count", "-1"),
        ("--kelvin-per-count", "nan"),
        ("--kelvin-per-count", "inf"),
        ("--voxel-m", "nan"),
        ("--voxel-m", "1e-9"),
        ("--voxel-m", "1e9"),
        ("--max-dt-ms", "nan"),
        ("--max-dt-ms", "-5"),
        ("--range", "nan"),
        ("--range", "0"),
    ]:
        o = out_for(f"map/option{opt}={value}")
        opt_argv = [opt, value, "400"] if opt == "--range" else [opt, value]
        add(
            f"map/option{opt}={value}",
            "bad numeric options",
            [*map_argv, "--out", o, "--fuse", *opt_argv],
            (opt,),
            o,
        )
    sim_bad = [
        ("--seed", "-1"),
        ("--seed", str(2**40)),
        ("--poses", "0"),
        ("--poses", "100000000"),
        ("--frames", "0"),
        ("--frames", "1000000000"),
    ]
    for scenario in ("plate", "reflection", "intrinsics"):
        for opt, value in sim_bad:
            if opt == "--frames" and scenario != "reflection":
                continue
            o = out_for(f"simulate/{scenario}{opt}={value}")
            add(
                f"simulate/{scenario}/option{opt}={value}",
                "bad numeric options",
                ["simulate", scenario, "--out", o, opt, value],
                (opt,),
                o,
            )
    for opt, value in [
        ("--max-seconds", "nan"),
        ("--max-seconds", "inf"),
        ("--max-seconds", "-1"),
        ("--port", "-1"),
        ("--port", "99999"),
    ]:
        cases.append(
            Case(
                f"verify/option{opt}={value}",
                "bad numeric options",
                ("verify", str(base.dataset), "--serve", opt, value),
                (opt,),
                None,
            )
        )
    for verb, argv in (("acquire", verbs_out["acquire"]), ("intrinsics", verbs_out["intrinsics"])):
        for opt, value in [
            ("--kelvin-per-count", "nan"),
            ("--kelvin-per-count", "0"),
            ("--max-dt-ms", "inf"),
        ]:
            if verb == "intrinsics" and opt == "--max-dt-ms":
                opt, value = "--min-views", "0"
            o = out_for(f"{verb}/option{opt}={value}", ".yml" if verb in file_outputs else "")
            add(f"{verb}/option{opt}={value}", "bad numeric options", [*argv(o), opt, value], (opt,), o)
    for opt, value in [("--rate", "nan"), ("--rate", "0"), ("--wait-subscribers", "-1")]:
        add(f"play/option{opt}={value}", "bad numeric options", ["play", str(base.bag), opt, value], (opt,))
    for opt, value in [("--window", "1"), ("--threshold-k", "nan"), ("--w-fast", "inf")]:
        o = out_for(f"reflections/option{opt}={value}")
        add(
            f"reflections/option{opt}={value}",
            "bad numeric options",
            [*verbs_out["reflections"](o), opt, value],
            (opt,),
            o,
        )
    for opt, value in [("--ambient-k", "-5"), ("--contact-sigma-k", "nan"), ("--max-frames", "0")]:
        o = out_for(f"emissivity/option{opt}={value}")
        add(
            f"emissivity/option{opt}={value}",
            "bad numeric options",
            [*verbs_out["emissivity"](o), opt, value],
            (opt,),
            o,
        )
    return cases


def _dataset_mutations() -> list[tuple[str, str, Callable[[Path], Path]]]:
    def manifest(ds: Path) -> dict[str, Any]:
        loaded: dict[str, Any] = yaml.safe_load((ds / "dataset.yml").read_text())
        return loaded

    def save(ds: Path, m: dict[str, Any]) -> Path:
        (ds / "dataset.yml").write_text(yaml.safe_dump(m, sort_keys=False))
        return ds / "dataset.yml"

    def edit(fn: Callable[[dict[str, Any]], None]) -> Callable[[Path], Path]:
        def run(ds: Path) -> Path:
            m = manifest(ds)
            fn(m)
            return save(ds, m)

        return run

    def write_file(rel: str, content: bytes) -> Callable[[Path], Path]:
        def run(ds: Path) -> Path:
            (ds / rel).write_bytes(content)
            return ds / rel

        return run

    def remove(rel: str) -> Callable[[Path], Path]:
        def run(ds: Path) -> Path:
            (ds / rel).unlink()
            return ds / rel

        return run

    def one_pair(m: dict[str, Any]) -> None:
        m["pairs"] = m["pairs"][:1]

    def outside(m: dict[str, Any]) -> None:
        m["pairs"][1]["planes"][0]["file"] = "../../base/frames/a.pcd"

    def absolute(m: dict[str, Any]) -> None:
        m["pairs"][1]["planes"][0]["file"] = "/etc/hostname"

    def slash_id(m: dict[str, Any]) -> None:
        m["pairs"][1]["id"] = "../evil"

    def pattern_outside(m: dict[str, Any]) -> None:
        m["pairs"][0]["pattern_points"] = "../../base/plate.yml"

    def no_pairs(m: dict[str, Any]) -> None:
        m["pairs"] = []

    def nan_intrinsics(m: dict[str, Any]) -> None:
        m["intrinsics"]["K"][0][0] = float("nan")

    def bad_format(m: dict[str, Any]) -> None:
        m["format"] = "something else 7"

    def pairs_text(m: dict[str, Any]) -> None:
        m["pairs"] = "many"

    def duplicate_ids(m: dict[str, Any]) -> None:
        m["pairs"][1]["id"] = m["pairs"][0]["id"]

    def no_target(m: dict[str, Any]) -> None:
        del m["target"]

    good_pcd = _pcd_text(_sphere(50))
    return [
        ("one-pair", "datasets", edit(one_pair)),
        ("no-pairs", "datasets", edit(no_pairs)),
        ("manifest-path-outside", "datasets", edit(outside)),
        ("manifest-path-absolute", "datasets", edit(absolute)),
        ("pattern-path-outside", "datasets", edit(pattern_outside)),
        ("pair-id-slash", "datasets", edit(slash_id)),
        ("duplicate-ids", "datasets", edit(duplicate_ids)),
        ("nan-intrinsics", "NaN/inf/huge values", edit(nan_intrinsics)),
        ("format-unknown", "wrong encodings", edit(bad_format)),
        ("pairs-text", "garbage YAML", edit(pairs_text)),
        ("no-target", "missing fields", edit(no_target)),
        ("manifest-empty", "empty YAML", write_file("dataset.yml", b"")),
        (
            "manifest-truncated",
            "truncated YAML",
            lambda ds: write_file("dataset.yml", (ds / "dataset.yml").read_bytes()[:300])(ds),
        ),
        (
            "manifest-utf16",
            "wrong encoding YAML",
            lambda ds: write_file("dataset.yml", (ds / "dataset.yml").read_text().encode("utf-16"))(ds),
        ),
        ("manifest-billion-laughs", "memory bombs", write_file("dataset.yml", _billion_laughs().encode())),
        ("cloud-missing", "missing files", remove("pointclouds/pose_001_plane0.pcd")),
        ("cloud-truncated", "truncated PCD", write_file("pointclouds/pose_001_plane0.pcd", good_pcd[:120])),
        (
            "cloud-nan",
            "NaN/inf/huge values",
            write_file("pointclouds/pose_001_plane0.pcd", _pcd_text(np.full((50, 3), np.nan))),
        ),
        (
            "cloud-constant",
            "empty and constant",
            write_file("pointclouds/pose_001_plane0.pcd", _pcd_text(np.ones((50, 3)))),
        ),
        (
            "cloud-1e30",
            "NaN/inf/huge values",
            write_file("pointclouds/pose_001_plane0.pcd", _pcd_text(np.full((50, 3), 1e30))),
        ),
        ("pattern-garbage", "garbage YAML", write_file("pattern_points/pose_001.yml", b"[[[\n")),
        ("pattern-missing", "missing files", remove("pattern_points/pose_001.yml")),
        (
            "pattern-nan",
            "NaN/inf/huge values",
            write_file(
                "pattern_points/pose_001.yml",
                b"planes_cam: [{plane: 0, normal: [.nan, 0, 1], distance_m: 2.0}]\n",
            ),
        ),
    ]


# --------------------------------------------------------------------------- running


@contextlib.contextmanager
def _captured_stderr() -> Iterator[io.StringIO]:
    buf = io.StringIO()
    with contextlib.redirect_stderr(buf), contextlib.redirect_stdout(io.StringIO()):
        yield buf


def run_case(case: Case, main: Callable[[list[str]], int]) -> str | None:
    """Run ``case`` in this process through ``main`` (``thermomap.cli.main.main``); None when it is refused
    properly, else what went wrong."""
    before = Path(case.keep).read_bytes() if case.keep and Path(case.keep).is_file() else None
    listing = (
        sorted(p.name for p in Path(case.keep).iterdir()) if case.keep and Path(case.keep).is_dir() else None
    )
    with _captured_stderr() as err:
        try:
            code = main(["-q", *case.argv])
        except SystemExit as exc:  # argparse
            code = exc.code if isinstance(exc.code, int) else 1
        except BaseException as exc:  # a traceback is what the corpus looks for
            return f"raised {type(exc).__name__}: {str(exc)[:200]}"
    text = err.getvalue().strip()
    lines = text.splitlines()
    problems = []
    if code != 2:
        problems.append(f"exit {code}")
    if len(lines) != 1:
        problems.append(f"{len(lines)} stderr lines")
    elif not lines[0].startswith(f"thermomap {case.verb}: error: ") and not lines[0].startswith("usage"):
        problems.append("line not 'thermomap VERB: error:'")
    if "Traceback" in text:
        problems.append("traceback")
    missing = [n for n in case.names if n not in text and n.lstrip("-").replace("-", "_") not in text]
    if missing and len(lines) == 1:
        problems.append(f"does not name {missing[0]}")
    if case.out is not None:
        out = Path(case.out)
        with contextlib.suppress(OSError):
            if out.exists():
                problems.append("output left under the final name")
            if out.parent.is_dir() and any(p.name.startswith(f".{out.stem}.") for p in out.parent.iterdir()):
                problems.append("temporary left beside the output")
    if before is not None and Path(case.keep or "").read_bytes() != before:
        problems.append("existing output changed")
    if listing is not None and sorted(p.name for p in Path(case.keep or "").iterdir()) != listing:
        problems.append("existing output folder changed")
    if not problems:
        return None
    return "; ".join(problems) + f" | {text[-300:]!r}"


def counts(cases: list[Case], failures: dict[str, str]) -> str:
    """A Markdown table of the cases by class and verb, with the failures."""
    by_class = Counter(c.klass for c in cases)
    by_verb = Counter(c.verb for c in cases)
    failed_class = Counter(c.klass for c in cases if c.id in failures)
    lines = [
        f"{len(cases)} cases, {len(cases) - len(failures)} refused properly",
        "",
        "| class | cases | failing |",
        "| --- | ---: | ---: |",
    ]
    lines += [f"| {k} | {v} | {failed_class[k]} |" for k, v in sorted(by_class.items())]
    lines += ["", "| verb | cases |", "| --- | ---: |"]
    lines += [f"| {k} | {v} |" for k, v in sorted(by_verb.items())]
    return "\n".join(lines)
