"""ReflectionStream (static camera) and the nodes' Worker thread, without ROS."""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest

from thermomap.errors import InputError
from thermomap.reflection import EnvelopeRemover
from thermomap.ros._node import Worker
from thermomap.ros.removal import ReflectionStream, RemovalParams, encode_like
from thermomap.types import ThermalFrame

BACKGROUND_K = 300.0


def _frames(rng: np.random.Generator, n: int) -> tuple[list[ThermalFrame], list[np.ndarray]]:
    """A static 64x80 scene (a gradient) with a 20 K warm disc sliding across it, mono16 counts."""
    v, u = np.mgrid[0:64, 0:80]
    clean_k = BACKGROUND_K + 0.05 * u
    frames, discs = [], []
    for i in range(n):
        disc = (u - (8 + 6 * i)) ** 2 + (v - 32) ** 2 < 25
        kelvin = clean_k + 20.0 * disc + rng.normal(0.0, 0.03, clean_k.shape)
        counts = np.rint(kelvin / 0.01).astype(np.uint16)
        frames.append(ThermalFrame(counts, "mono16", 1_000 + i, "thermal_camera"))
        discs.append(disc)
    return frames, discs


def test_static_stream_removes_a_moving_reflection_and_keeps_the_encoding() -> None:
    rng = np.random.default_rng(4)
    frames, discs = _frames(rng, 12)
    stream = ReflectionStream(None, RemovalParams(window=6))
    reference = EnvelopeRemover(window=6)
    for i, (frame, disc) in enumerate(zip(frames, discs, strict=True)):
        out = stream.process(frame)
        assert out is not None
        assert (out.corrected.encoding, out.corrected.stamp_ns, out.corrected.frame_id) == (
            "mono16",
            frame.stamp_ns,
            "thermal_camera",
        )
        step = reference.update(frame.temperature_k())  # the library on the same frames
        np.testing.assert_array_equal(out.corrected_k, step.corrected_k)
        np.testing.assert_array_equal(out.mask.image > 0, step.mask)
        assert out.mask.encoding == "mono8" and set(np.unique(out.mask.image)) <= {0, 255}
        untouched = out.mask.image == 0
        np.testing.assert_array_equal(out.corrected.image[untouched], frame.image[untouched])
        if i >= 6:  # the disc has moved on from where it was a window ago: it is found and filled
            assert (out.mask.image[disc] > 0).mean() > 0.9
            err = out.corrected.temperature_k()[disc] - frame.temperature_k()[disc] + 20.0
            assert np.abs(err).max() < 0.5
    assert (stream.frames, stream.rejected) == (12, 0)


def test_encode_like_round_trips_counts_and_kelvin() -> None:
    rng = np.random.default_rng(1)
    kelvin = rng.uniform(250.0, 400.0, (9, 11))
    mono = ThermalFrame(np.zeros((9, 11), np.uint16), "mono16", 5, "cam", kelvin_per_count=0.04)
    back = encode_like(mono, kelvin)
    assert back.image.dtype == np.uint16 and back.kelvin_per_count == 0.04
    np.testing.assert_allclose(back.temperature_k(), kelvin, atol=0.02)
    np.testing.assert_array_equal(encode_like(mono, np.full((9, 11), 1e6)).image, 65535)  # clipped
    float_frame = ThermalFrame(np.zeros((9, 11), np.float32), "32FC1", 5, "cam")
    np.testing.assert_allclose(encode_like(float_frame, kelvin).image, kelvin, rtol=1e-6)
    with pytest.raises(ValueError, match=r"shape \(9, 11\)"):
        encode_like(mono, kelvin[:, :3])


def test_stream_rejects_bad_frames_and_settings() -> None:
    stream = ReflectionStream(None)
    with pytest.raises(InputError, match="radiometric"):
        stream.process(ThermalFrame(np.zeros((16, 16), np.uint8), "mono8"))
    stream.process(ThermalFrame(np.full((16, 16), 30000, np.uint16), "mono16"))
    with pytest.raises(ValueError, match=r"shape \(16, 16\)"):
        stream.process(ThermalFrame(np.full((16, 8), 30000, np.uint16), "mono16"))
    with pytest.raises(ValueError, match="method"):
        ReflectionStream(None, RemovalParams(method="median"))  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="window"):
        ReflectionStream(None, RemovalParams(window=1))


def test_warm_up_leaves_a_static_stream_as_new() -> None:
    frames, _discs = _frames(np.random.default_rng(7), 8)
    warmed, fresh = (
        ReflectionStream(None, RemovalParams(window=4)),
        ReflectionStream(None, RemovalParams(window=4)),
    )
    assert warmed.warm_up(80, 64) > 0
    assert (warmed.frames, warmed.remover.frames) == (0, 0)  # type: ignore[attr-defined]
    for frame in frames:
        a, b = warmed.process(frame), fresh.process(frame)
        assert a is not None and b is not None
        np.testing.assert_array_equal(a.corrected.image, b.corrected.image)
        np.testing.assert_array_equal(a.mask.image, b.mask.image)


def _plate_frames(rng: np.random.Generator, n: int) -> list[ThermalFrame]:
    """A marked plate (painted parts 315 K on 296 K) drifting right, 640x480 32FC1 with 30 mK noise."""
    import cv2

    from thermomap.sim.scenarios.surfaces import marked_plate

    target = marked_plate()
    s = 0.002
    w, h = target.plate_size_m
    gx, gy = np.meshgrid(np.arange(0, w, s) + s / 2, np.arange(0, h, s) + s / 2)
    painted = target.painted_mask(np.column_stack([gx.ravel(), gy.ravel()])).reshape(gx.shape)
    raster = np.where(painted, 315.0, 296.0).astype(np.float32)
    out = []
    for k in range(n):
        H = np.array([[400.0, 10.0, 180.0 + 3.0 * k], [5.0, 390.0, 100.0], [0, 0, 1]]) @ np.array(
            [[s, 0, s / 2], [0, s, s / 2], [0, 0, 1]]
        )
        img = cv2.warpPerspective(raster, H, (640, 480), flags=cv2.INTER_LINEAR, borderValue=295.0)
        img = img + rng.normal(0, 0.03, img.shape) + 20.0 * ((np.arange(640) - 250 - 12 * k) ** 2 < 100)
        out.append(ThermalFrame(img.astype(np.float32), "32FC1", 1_000 + k, "thermal_camera"))
    return out


def test_warm_up_runs_the_marker_path_and_leaves_the_stream_as_new(caplog: pytest.LogCaptureFixture) -> None:
    from thermomap.sim.scenarios.surfaces import marked_plate

    frames = _plate_frames(np.random.default_rng(3), 5)
    params = RemovalParams(window=3)
    warmed, fresh = ReflectionStream(marked_plate(), params), ReflectionStream(marked_plate(), params)
    with caplog.at_level("DEBUG", logger="thermomap.ros.removal"):
        warmed.warm_up()
    assert "3 of 3 synthetic frames registered" in caplog.text  # markers found, then tracked
    assert warmed.pipeline is not None and fresh.pipeline is not None
    assert (warmed.frames, warmed.rejected, warmed.pipeline.tracker.full_searches) == (0, 0, 0)
    assert warmed.pipeline.registration is None
    masked = 0
    for frame in frames:
        a, b = warmed.process(frame), fresh.process(frame)
        assert a is not None and b is not None
        np.testing.assert_array_equal(a.corrected_k, b.corrected_k)
        np.testing.assert_array_equal(a.mask.image, b.mask.image)
        masked += int((b.mask.image > 0).sum())
    assert masked > 1000  # the warm bar was found and replaced: the comparison covers the fill
    assert fresh.pipeline.frames == 5 and warmed.pipeline.tracker.full_searches == 1


def _wait_idle(worker: Worker[int]) -> None:
    deadline = time.monotonic() + 5.0
    while not worker.idle() and time.monotonic() < deadline:
        time.sleep(0.005)
    assert worker.idle()


def test_newest_only_worker_skips_stale_items_and_never_blocks_the_caller() -> None:
    gate, seen = threading.Event(), []

    def handle(item: int) -> None:
        gate.wait(5.0)
        seen.append(item)

    worker: Worker[int] = Worker(handle, "test-newest", newest_only=True)
    try:
        worker.offer(0)
        time.sleep(0.05)  # the worker holds item 0 until the gate opens
        start = time.perf_counter()
        for item in range(1, 6):
            worker.offer(item)
        assert time.perf_counter() - start < 0.05  # offering does not wait for the busy worker
        worker.offer(6, superseded=2)
        gate.set()
        _wait_idle(worker)
        assert seen == [0, 6]  # only the newest waiting item
        assert (worker.dropped, worker.handled) == (5 + 2, 2)
    finally:
        worker.stop()


def test_fifo_worker_keeps_order_drops_the_oldest_and_survives_errors() -> None:
    gate, seen = threading.Event(), []

    def handle(item: int) -> None:
        gate.wait(5.0)
        if item == 3:
            raise RuntimeError("bad item")
        seen.append(item)

    worker: Worker[int] = Worker(handle, "test-fifo", newest_only=False, capacity=3)
    try:
        worker.offer(0)
        time.sleep(0.05)
        for item in range(1, 6):  # 1..5 wait; the queue holds 3: 1 and 2 are dropped
            worker.offer(item)
        gate.set()
        _wait_idle(worker)
        assert seen == [0, 4, 5]  # 3 raised, was logged, and the worker went on
        assert worker.dropped == 2
    finally:
        worker.stop()
    with pytest.raises(ValueError, match="capacity"):
        Worker(handle, "bad", newest_only=False, capacity=0)
