"""Per-message latency and output rate of the thermal_mapping node's work, without a ROS master.

A full VLP-16 cloud (16 rings x 1800 columns, 360 degrees, ~52k points) and a 640x480 mono16 frame
go through what the node does, with the node's own pieces: genpy messages as rospy delivers them
(deserialised from wire bytes), :class:`ApproximatePairer`, the newest-only :class:`Worker`
thread and :class:`PairHandler` (decode, map, encode, publish = serialise as rospy does once per
message). Reported:

1. per-stage split of one pair (median of 5, wall and the worker's thread CPU);
2. a real-time stream, 10 Hz clouds and 25 Hz images for ``--seconds``: latency per published
   cloud (cloud callback -> both clouds serialised), achieved output rate, stale pairs dropped,
   and the image/cloud callbacks' own duration (they must never wait for the mapping);
3. the reflection_removal node's per-frame work on 640x480 (static camera), budget 40 ms.

CPU numbers are process/thread CPU time (the machine is shared); run with
``python -m bench.bench_ros [--seconds S] [--no-occlusion]``.
"""

from __future__ import annotations

import argparse
import io
import threading
import time
from typing import Any

import numpy as np

from thermomap.geometry import Transform
from thermomap.pipeline.calibration import Calibration
from thermomap.ros import ApproximatePairer, MappingParams, MappingPipeline, ros_available
from thermomap.ros._node import Worker
from thermomap.ros.sync import Pair
from thermomap.testing import ros_wall as fx
from thermomap.types import PointCloud

_CLOUD_PERIOD_S, _IMAGE_PERIOD_S = 0.1, 0.04


def _serialise(msg: Any) -> int:
    buffer = io.BytesIO()
    msg.serialize(buffer)
    return buffer.tell()


def _wire(msg: Any) -> Any:
    buffer = io.BytesIO()
    msg.serialize(buffer)
    back = type(msg)()
    back.deserialize(buffer.getvalue())
    return back


def _full_scan(rng: np.random.Generator) -> PointCloud:
    """A 360-degree scan: the wall cloud's front half and a mirrored copy behind."""
    front = fx.wall_cloud(fx.T0_NS, rng, n_azimuth=1800)
    points = np.concatenate([front.points, front.points * np.array([-1.0, -1.0, 1.0])])
    fields = {k: np.concatenate([v, v]) for k, v in front.fields.items()}
    return PointCloud(points, fields, front.stamp_ns, "velodyne")


def _restamp(msg: Any, stamp_ns: int) -> Any:
    out = type(msg)()
    for slot in msg.__slots__:
        setattr(out, slot, getattr(msg, slot))
    header = type(msg.header)()
    header.frame_id = msg.header.frame_id
    header.stamp = type(msg.header.stamp)(stamp_ns // 1_000_000_000, stamp_ns % 1_000_000_000)
    out.header = header
    return out


def _ms(values: list[float]) -> str:
    a = 1e3 * np.asarray([v for v in values if np.isfinite(v)])
    return (
        "n/a"
        if a.size == 0
        else f"median {np.median(a):6.1f}, p90 {np.percentile(a, 90):6.1f}, max {a.max():6.1f}"
    )


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=5.0, help="length of the real-time stream (5)")
    parser.add_argument("--no-occlusion", action="store_true", help="the seed's naive projection")
    args = parser.parse_args(argv)
    if not ros_available():
        print("bench_ros: ROS 1 Python packages (rospy, sensor_msgs) are not installed; nothing measured")
        return
    from thermomap.ros._node import Ros
    from thermomap.ros.convert import cloud_to_genpy, image_to_genpy
    from thermomap.ros.thermal_mapping import PairHandler, summarise

    ros = Ros()
    msgs, lookup = ros.sensor_msgs, ros.get_message_class
    rng = np.random.default_rng(0)
    cloud = _full_scan(rng)
    cloud_msg = _wire(cloud_to_genpy(cloud, msgs.PointCloud2, lookup))
    image_msg = _wire(image_to_genpy(fx.frame(0, fx.T0_NS), msgs.Image, lookup))
    params = MappingParams(occlusion=not args.no_occlusion)
    pipeline = MappingPipeline(Calibration(fx.intrinsics(), Transform.from_matrix(fx.T_CAM_LIDAR)), params)
    pipeline.warm_up()
    print(
        f"cloud {len(cloud)} points ({len(cloud_msg.data) / 1e6:.1f} MB), image 640x480 mono16, "
        f"occlusion={params.occlusion}; budget {1e3 * _CLOUD_PERIOD_S:.0f} ms per cloud"
    )

    # 1. per-stage split
    handler = PairHandler(pipeline, msgs.PointCloud2, lookup, _serialise, _serialise)
    pair = Pair(image_msg, fx.T0_NS, cloud_msg, fx.T0_NS)
    handler(pair)
    for _ in range(5):
        handler(pair)
    timings = list(handler.timings)[1:]
    cpu = 1e3 * float(np.median([t.cpu_s for t in timings]))
    print(f"one pair, {summarise(timings).split(';')[0]}; CPU {cpu:.1f} ms ({timings[0].points} points out)")

    # 2. the real-time stream through pairer + newest-only worker
    received: dict[int, float] = {}
    stream_handler = PairHandler(
        pipeline, msgs.PointCloud2, lookup, _serialise, _serialise, received_s=received.get
    )
    pairer: ApproximatePairer[Any, Any] = ApproximatePairer(50_000_000, 10)
    worker: Worker[Pair[Any, Any]] = Worker(stream_handler, "bench-pairs", newest_only=True)
    callback_s: dict[str, list[float]] = {"image": [], "cloud": []}

    def offer(pairs: list[Pair[Any, Any]]) -> None:
        if pairs:
            worker.offer(pairs[-1], superseded=len(pairs) - 1)

    events = [(k * _IMAGE_PERIOD_S, "image") for k in range(int(args.seconds / _IMAGE_PERIOD_S))]
    events += [(0.005 + k * _CLOUD_PERIOD_S, "cloud") for k in range(int(args.seconds / _CLOUD_PERIOD_S))]
    events.sort()
    images = [_restamp(image_msg, fx.T0_NS + round(t * 1e9)) for t, kind in events if kind == "image"]
    clouds = [_restamp(cloud_msg, fx.T0_NS + round(t * 1e9)) for t, kind in events if kind == "cloud"]
    start_cpu = time.process_time()
    start = time.perf_counter()
    counters = {"image": 0, "cloud": 0}
    for t, kind in events:
        delay = start + t - time.perf_counter()
        if delay > 0:
            time.sleep(delay)
        c0 = time.perf_counter()
        if kind == "image":
            msg = images[counters["image"]]
            offer(pairer.add_image(msg, fx.T0_NS + round(t * 1e9)))
        else:
            msg = clouds[counters["cloud"]]
            stamp_ns = fx.T0_NS + round(t * 1e9)
            received[stamp_ns] = c0
            offer(pairer.add_cloud(msg, stamp_ns))
        counters[kind] += 1
        callback_s[kind].append(time.perf_counter() - c0)
    deadline = time.perf_counter() + 5.0
    while not worker.idle() and time.perf_counter() < deadline:
        time.sleep(0.01)
    elapsed = time.perf_counter() - start
    cpu_s = time.process_time() - start_cpu
    worker.stop()
    done = list(stream_handler.timings)
    n_clouds = counters["cloud"]
    print(
        f"stream {args.seconds:.0f} s: {n_clouds} clouds (10 Hz), {counters['image']} images (25 Hz) -> "
        f"{len(done)} published ({len(done) / args.seconds:.1f} Hz), {worker.dropped} stale pairs dropped, "
        f"{pairer.dropped} unpaired; process CPU {cpu_s / elapsed:.2f} cores"
    )
    print(f"  latency cloud received -> published, ms: {_ms([t.latency_s for t in done])}")
    print(f"  per stage: {summarise(done).split(';')[0]}")
    print(
        f"  callbacks, ms: image {_ms(callback_s['image'])}; cloud {_ms(callback_s['cloud'])}"
        f" (threads alive: {threading.active_count()})"
    )

    # 3. reflection_removal's per-frame work
    from thermomap.ros.convert import image_from_genpy
    from thermomap.ros.removal import ReflectionStream

    stream = ReflectionStream(None)
    frame_times, frame_cpu = [], []
    for k in range(30):
        msg = _restamp(image_msg, fx.T0_NS + k * 40_000_000)
        w0, c0 = time.perf_counter(), time.process_time()
        out = stream.process(image_from_genpy(msg))
        assert out is not None
        _serialise(image_to_genpy(out.corrected, msgs.Image, lookup))
        frame_times.append(time.perf_counter() - w0)
        frame_cpu.append(time.process_time() - c0)
    print(
        f"reflection_removal (static, envelope window 24), per 640x480 frame: wall {_ms(frame_times[5:])} ms; "
        f"CPU median {1e3 * np.median(frame_cpu[5:]):.1f} ms (budget 40 ms at 25 Hz)"
    )


if __name__ == "__main__":
    main()
