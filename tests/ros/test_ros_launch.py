"""Each node's launch file under a real ``roslaunch``: the node comes up on its topics and services.

``roslaunch`` runs against the module's roscore (conftest.py) with ``ROS_PACKAGE_PATH`` holding the
``thermomap`` ROS package (``python -m thermomap.ros``) and ``python:=`` this interpreter; every
launch is stopped by its PID. Skipped with a reason where roslaunch is not installed.
The live tests (test_ros_live.py) start thermal_mapping and reflection_removal through their launch
files and check what they publish.
"""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

from thermomap.ros import ros_available
from thermomap.ros._rospy import ros_package_path
from thermomap.testing.ros_processes import Master, Processes, roslaunch, wait_for

pytestmark = pytest.mark.ros

if shutil.which("roscore") is None or shutil.which("roslaunch") is None or not ros_available():
    pytest.skip(
        "roslaunch is not installed (Debian: python3-roslaunch, pulled in by ros-core; .ci/install-ros.sh)",
        allow_module_level=True,
    )


def _args(name: str, folder: Path) -> list[str]:
    if name == "data_acquisition":
        return [f"out_dir:={folder / 'data'}"]
    from thermomap.sim.scenarios.surfaces import marked_plate
    from thermomap.targets import save_target

    save_target(folder / "target.yml", marked_plate())
    return [f"target:={folder / 'target.yml'}", "publish_mask:=true"]


# node -> (topics it must advertise, topics it must subscribe, services it must offer)
_GRAPH = {
    "thermal_mapping": (
        ["/pointcloud_rgb", "/pointcloud_intensity"],
        ["/camnode/image_raw", "/velodyne_points"],
        [],
    ),
    "data_acquisition": (
        [],
        ["/camnode/image_raw", "/velodyne_points"],
        ["/data_acquisition/take", "/data_acquisition/save"],
    ),
    "reflection_removal": (
        ["/camnode/image_corrected", "/camnode/reflection_mask"],
        ["/camnode/image_raw"],
        [],
    ),
}


def test_every_launch_file_has_its_node_entry() -> None:
    launch = sorted(p.stem for p in (ros_package_path() / "launch").glob("*.launch"))
    assert launch == sorted(_GRAPH)
    for name in launch:
        node = ros_package_path() / "nodes" / name
        assert node.is_file() and node.stat().st_mode & 0o100, f"{node} must be an executable script"
        assert f'type="{name}"' in (ros_package_path() / "launch" / f"{name}.launch").read_text()


# thermal_mapping comes up under roslaunch in test_ros_live.py (not slow); reflection_removal there too,
# but that test is slow (simulation), so its launch is also checked here.
@pytest.mark.parametrize("name", ["data_acquisition", "reflection_removal"])
def test_launch_file_brings_the_node_up(name: str, master: Master, procs: Processes, tmp_path: Path) -> None:
    launch = roslaunch(procs, name, *_args(name, tmp_path))
    advertised, subscribed, services = _GRAPH[name]
    node = f"/{name}"

    def up() -> bool:
        return (
            all(node in master.nodes_on(0, t) for t in advertised)
            and all(node in master.nodes_on(1, t) for t in subscribed)
            and all(node in master.nodes_on(2, s) for s in services)
        )

    wait_for(up, 60.0, f"{name} did not come up under roslaunch", tmp_path / f"{name}.log")
    assert launch.poll() is None
    Processes.stop(launch)
    assert launch.returncode is not None
    wait_for(
        lambda: not master.nodes_on(1, "/camnode/image_raw"),
        10.0,
        f"{name} did not unregister",
        tmp_path / f"{name}.log",
    )


@pytest.mark.parametrize(
    ("module", "argument", "expected"),
    [
        ("thermal_mapping", "_calibration:={folder}/missing.yml", "missing.yml"),
        ("reflection_removal", "_target:={folder}/missing.yml", "missing.yml"),
    ],
)
def test_a_node_with_a_bad_file_exits_2_with_one_line(
    master: Master, procs: Processes, tmp_path: Path, module: str, argument: str, expected: str
) -> None:
    """Bad input at start-up: one line naming the file on stderr, exit code 2, no traceback."""
    import subprocess
    import sys

    run = subprocess.run(
        [sys.executable, "-m", f"thermomap.ros.{module}", argument.format(folder=tmp_path)],
        env=procs.env,
        cwd=tmp_path,
        capture_output=True,
        timeout=60,
        check=False,
    )
    err = run.stderr.decode(errors="replace").strip().splitlines()
    assert run.returncode == 2, err
    assert len(err) == 1 and err[0].startswith(f"{module}: error:") and expected in err[0], err
