"""Live tests under a real roscore: play recorded bags into the nodes and compare with the library.

roscore (one per module, conftest.py), the node, ``rosbag record`` and ``thermomap play`` run as
separate processes on 127.0.0.1 (a free port), each stopped by its PID at the end; every wait is
bounded. What the nodes published is read back from the recorded bag and compared with the offline
result on the same frames (``map_temperatures``; ``thermomap reflections``).
"""

from __future__ import annotations

import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from thermomap.camera import camera_from_intrinsics
from thermomap.io.bags import BagReader
from thermomap.mapping import map_temperatures
from thermomap.mapping.colormap import colorize
from thermomap.ros import ros_available
from thermomap.testing import ros_wall as fx
from thermomap.testing.ros_processes import Master, Processes, roslaunch, wait_for

pytestmark = pytest.mark.ros

if not all(shutil.which(tool) for tool in ("roscore", "rosbag", "roslaunch")) or not ros_available():
    pytest.skip(
        "ROS 1 is not installed (roscore, rosbag, roslaunch, rospy); .ci/install-ros.sh installs it",
        allow_module_level=True,
    )


def _play(procs: Processes, bag: Path, *extra: str) -> None:
    play = subprocess.run(
        [sys.executable, "-m", "thermomap", "play", str(bag), "--wait-subscribers", "10", *extra],
        env=procs.env,
        cwd=procs.cwd,
        capture_output=True,
        timeout=60,
        check=False,
    )
    assert play.returncode == 0, play.stderr.decode(errors="replace")


def test_mapping_node_publishes_the_library_result(master: Master, procs: Processes, tmp_path: Path) -> None:
    bag_path, calib_path = fx.write_wall_recording(tmp_path, duration_s=1.2, seed=7)
    node = roslaunch(procs, "thermal_mapping", f"calibration:={calib_path}")  # its launch file
    out_bag = tmp_path / "out.bag"
    recorder = procs.start(
        "record", ["rosbag", "record", "-O", str(out_bag), "/pointcloud_rgb", "/pointcloud_intensity"]
    )
    wait_for(
        lambda: master.nodes_on(1, "/velodyne_points"),
        30.0,
        "the node did not subscribe",
        tmp_path / "thermal_mapping.log",
    )
    wait_for(
        lambda: master.nodes_on(1, "/pointcloud_intensity"),
        30.0,
        "rosbag record did not subscribe",
        tmp_path / "record.log",
    )
    _play(procs, bag_path)
    time.sleep(3.0)  # the node finishes its last pair (~0.4 s each on a loaded machine)
    Processes.stop(recorder)
    assert node.poll() is None, (tmp_path / "thermal_mapping.log").read_text()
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


@pytest.fixture(scope="module")
def reflection_run(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """A small simulated reflection recording (6 frames) and ``thermomap reflections`` on it."""
    from thermomap.cli.main import main
    from thermomap.sim.recording import write_recording
    from thermomap.sim.scenarios import SurfaceOptions, simulate_surfaces

    folder = tmp_path_factory.mktemp("reflection")
    rec = write_recording(simulate_surfaces("reflection", SurfaceOptions(frames=6), 3), folder / "rec")
    offline = folder / "offline"
    args = ["-q", "reflections", str(rec / "reflection.bag"), "--target", str(rec / "target.yml")]
    args += ["--calibration", str(rec / "true_calibration.yml"), "--window", "4", "--out", str(offline)]
    assert main(args) == 0
    return rec, offline


@pytest.mark.slow  # ~10 s CPU: ray-casting the 6 frames (twice: with and without the can, for the truth)
def test_reflection_node_publishes_the_offline_result(
    master: Master, procs: Processes, tmp_path: Path, reflection_run: tuple[Path, Path]
) -> None:
    from thermomap.io import read_image

    rec, offline = reflection_run
    node = roslaunch(
        procs,
        "reflection_removal",
        f"target:={rec / 'target.yml'}",
        f"calibration:={rec / 'true_calibration.yml'}",
        "window:=4",
        "publish_mask:=true",
    )
    out_bag = tmp_path / "out.bag"
    topics = ["/camnode/image_corrected", "/camnode/reflection_mask"]
    recorder = procs.start("record", ["rosbag", "record", "-O", str(out_bag), *topics])
    wait_for(
        lambda: master.nodes_on(1, "/camnode/image_raw"),
        30.0,
        "the node did not subscribe",
        tmp_path / "reflection_removal.log",
    )
    wait_for(
        lambda: all(master.nodes_on(1, t) for t in topics),
        30.0,
        "rosbag did not subscribe",
        tmp_path / "record.log",
    )
    _play(procs, rec / "reflection.bag", "--topics", "/camnode/image_raw")
    # Wait until the recorder has (nearly) all frames on disk: rosbag writes 768 kB chunks, so all but
    # the last < 1 MB are there once the node is done (bounded; the node may first compile its kernels).
    n_expected = len(list((offline / "corrected").glob("*.png")))
    active = tmp_path / "out.bag.active"
    sizes: list[int] = []

    def settled() -> bool:
        sizes.append(active.stat().st_size if active.exists() else 0)
        full = sizes[-1] >= n_expected * 640 * 480 * 3 - (1 << 20)
        return full and len(sizes) > 10 and len(set(sizes[-10:])) == 1

    wait_for(
        settled, 60.0, "the corrected frames did not reach the recorder", tmp_path / "reflection_removal.log"
    )
    Processes.stop(recorder)
    assert node.poll() is None, (tmp_path / "reflection_removal.log").read_text()
    Processes.stop(node)
    assert "0 dropped" in (tmp_path / "reflection_removal.log").read_text()  # the shutdown summary

    with BagReader(out_bag) as bag:
        corrected = {f.stamp_ns: f for f in bag.images("/camnode/image_corrected")}
        masks = {f.stamp_ns: f for f in bag.images("/camnode/reflection_mask")}
    expected = {int(p.stem): p for p in (offline / "corrected").glob("*.png")}
    assert len(expected) >= 5 and set(corrected) == set(expected) == set(masks)
    with BagReader(rec / "reflection.bag") as bag:
        raw = {f.stamp_ns: f for f in bag.images("/camnode/image_raw")}
    changed = 0
    for stamp_ns, path in expected.items():
        frame = corrected[stamp_ns]
        assert (frame.encoding, frame.frame_id) == ("mono16", raw[stamp_ns].frame_id)
        np.testing.assert_array_equal(frame.image, read_image(path).image)  # the same counts as offline
        offline_mask = read_image(offline / "masks" / f"{stamp_ns}.png").image
        np.testing.assert_array_equal(masks[stamp_ns].image, offline_mask)
        replaced = masks[stamp_ns].image > 0
        np.testing.assert_array_equal(frame.image[~replaced], raw[stamp_ns].image[~replaced])
        changed += int(replaced.sum())
    assert changed > 100  # the can's reflection was found and replaced on some frames
