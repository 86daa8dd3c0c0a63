"""Live test under a real roscore: play a recorded bag into the thermal_mapping node and compare.

roscore, the node, ``rosbag record`` and ``thermomap play`` run as separate processes on 127.0.0.1
(a free port), each stopped by its PID at the end; every wait is bounded. The published clouds are
read back from the recorded bag and compared with the library's mapping of the same frames.
"""

from __future__ import annotations

import os
import shutil
import signal
import socket
import subprocess
import sys
import time
import xmlrpc.client
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
import ros_fixtures as fx

from thermomap.camera import camera_from_intrinsics
from thermomap.io.bags import BagReader
from thermomap.mapping import map_temperatures
from thermomap.mapping.colormap import colorize
from thermomap.ros import ros_available

pytestmark = pytest.mark.ros

if shutil.which("roscore") is None or shutil.which("rosbag") is None or not ros_available():
    pytest.skip(
        "ROS 1 is not installed (roscore, rosbag, rospy); .ci/install-ros.sh installs it",
        allow_module_level=True,
    )


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class Processes:
    """Processes started by the test, stopped by PID (SIGINT, then SIGTERM, then SIGKILL)."""

    def __init__(self, env: dict[str, str], cwd: Path) -> None:
        self.env, self.cwd, self.started = env, cwd, []

    def start(self, name: str, argv: list[str]) -> subprocess.Popen[bytes]:
        with (self.cwd / f"{name}.log").open("wb") as log:  # the child keeps its own descriptor
            proc = subprocess.Popen(
                argv, env=self.env, cwd=self.cwd, stdout=log, stderr=subprocess.STDOUT, start_new_session=True
            )
        self.started.append(proc)
        return proc

    @staticmethod
    def stop(proc: subprocess.Popen[bytes], timeout_s: float = 10.0) -> None:
        for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGKILL):
            if proc.poll() is not None:
                return
            os.killpg(proc.pid, sig)  # its own session: the process and the children it started
            try:
                proc.wait(timeout=timeout_s)
            except subprocess.TimeoutExpired:
                continue

    def stop_all(self) -> None:
        for proc in reversed(self.started):
            self.stop(proc)


@pytest.fixture
def ros_env(tmp_path: Path) -> Iterator[tuple[Processes, str]]:
    port = _free_port()
    env = dict(os.environ)
    env.update(
        ROS_MASTER_URI=f"http://127.0.0.1:{port}",
        ROS_HOSTNAME="127.0.0.1",
        ROS_IP="127.0.0.1",
        ROS_HOME=str(tmp_path / "ros_home"),
        ROS_LOG_DIR=str(tmp_path / "ros_log"),
        PYTHONUNBUFFERED="1",
    )
    procs = Processes(env, tmp_path)
    try:
        procs.start("roscore", ["roscore", "-p", str(port)])
        master = env["ROS_MASTER_URI"]
        _wait(lambda: _state(master) is not None, 20.0, "roscore did not come up", tmp_path / "roscore.log")
        yield procs, master
    finally:
        procs.stop_all()


def _state(master_uri: str) -> list[list[tuple[str, list[str]]]] | None:
    try:
        with xmlrpc.client.ServerProxy(master_uri) as master:
            code, _msg, state = master.getSystemState("/thermomap_test")  # type: ignore[misc]
    except OSError:
        return None
    return state if code == 1 else None  # type: ignore[no-any-return]


def _subscribers(master: str, topic: str) -> list[str]:
    state = _state(master)
    return [] if state is None else next((nodes for name, nodes in state[1] if name == topic), [])


def _wait(condition: object, timeout_s: float, what: str, log: Path) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if callable(condition) and condition():
            return
        time.sleep(0.1)
    tail = log.read_text(errors="replace")[-2000:] if log.exists() else ""
    pytest.fail(f"{what} within {timeout_s} s; {log.name}:\n{tail}")


def test_mapping_node_publishes_the_library_result(ros_env: tuple[Processes, str], tmp_path: Path) -> None:
    procs, master = ros_env
    bag_path, calib_path = fx.write_wall_recording(tmp_path, duration_s=2.0, seed=7)
    node = procs.start(
        "node", [sys.executable, "-m", "thermomap.ros.thermal_mapping", f"_calibration:={calib_path}"]
    )
    out_bag = tmp_path / "out.bag"
    recorder = procs.start(
        "record", ["rosbag", "record", "-O", str(out_bag), "/pointcloud_rgb", "/pointcloud_intensity"]
    )
    _wait(
        lambda: _subscribers(master, "/velodyne_points"),
        30.0,
        "the node did not subscribe",
        tmp_path / "node.log",
    )
    _wait(
        lambda: len(_subscribers(master, "/pointcloud_intensity")) > 0,
        30.0,
        "rosbag record did not subscribe",
        tmp_path / "record.log",
    )
    play = subprocess.run(
        [sys.executable, "-m", "thermomap", "play", str(bag_path), "--wait-subscribers", "10"],
        env=procs.env,
        cwd=tmp_path,
        capture_output=True,
        timeout=60,
        check=False,
    )
    assert play.returncode == 0, play.stderr.decode(errors="replace")
    time.sleep(4.0)  # the node finishes its last pair
    Processes.stop(recorder)
    assert node.poll() is None, (tmp_path / "node.log").read_text()
    Processes.stop(node)
    assert out_bag.exists(), (tmp_path / "record.log").read_text()

    with BagReader(bag_path) as bag:
        frames = list(bag.images())
        clouds = {c.stamp_ns: c for c in bag.clouds()}
    with BagReader(out_bag) as bag:
        intensity = list(bag.clouds("/pointcloud_intensity"))
        rgb = {c.stamp_ns: c for c in bag.clouds("/pointcloud_rgb")}
    assert len(intensity) >= 2, "too few clouds published"
    camera = camera_from_intrinsics(fx.intrinsics())
    frame_stamps = np.array([f.stamp_ns for f in frames])
    for out in intensity:
        assert out.frame_id == "velodyne"
        cloud = clouds[out.stamp_ns]  # the node keeps the input cloud's stamp
        frame = frames[int(np.argmin(np.abs(frame_stamps - out.stamp_ns)))]
        expected = map_temperatures(cloud.points, frame, camera, fx.T_CAM_LIDAR, ring=cloud.fields["ring"])
        mapped = np.isfinite(expected.temperature_k)
        assert len(out) == int(mapped.sum()) > 1000
        np.testing.assert_allclose(out.points, cloud.points[mapped], atol=1e-5)  # float32 on the wire
        np.testing.assert_allclose(out.fields["intensity"], expected.temperature_k[mapped], atol=1e-4)
        colours, _ = colorize(expected.temperature_k[mapped])
        np.testing.assert_array_equal(rgb[out.stamp_ns].fields["rgb"], colours)
