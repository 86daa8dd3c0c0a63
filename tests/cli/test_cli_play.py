"""``thermomap play`` without a ROS master: one line and exit code 2 at once, not a wait forever."""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from thermomap.io.bags import BagWriter
from thermomap.ros import ros_available
from thermomap.testing.ros_processes import free_port
from thermomap.topics import DEFAULT_CLOUD_TOPIC
from thermomap.types import PointCloud

if not ros_available():
    pytest.skip("ROS 1 Python packages (rospy, sensor_msgs) are not installed", allow_module_level=True)


def test_play_without_a_master_fails_at_once(tmp_path: Path) -> None:
    bag = tmp_path / "rec.bag"
    with BagWriter(bag) as writer:
        points = np.random.default_rng(0).normal(size=(50, 3))
        writer.write_cloud(DEFAULT_CLOUD_TOPIC, PointCloud(points, {}, 1_000_000_000, "velodyne"))
    uri = f"http://127.0.0.1:{free_port()}"  # nothing listens there
    env = dict(os.environ, ROS_MASTER_URI=uri, ROS_HOSTNAME="127.0.0.1", ROS_HOME=str(tmp_path / "ros"))
    start = time.monotonic()
    # Before the check, rospy.init_node waited for a master forever: the timeout turns that into a failure.
    done = subprocess.run(
        [sys.executable, "-m", "thermomap", "play", str(bag)],
        env=env,
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )
    elapsed = time.monotonic() - start
    assert done.returncode == 2, done.stderr
    lines = done.stderr.strip().splitlines()
    assert lines == [f"thermomap play: error: no ROS master at {uri}; start roscore first"], done.stderr
    assert elapsed < 30, elapsed


def test_require_master_names_the_uri_from_the_environment(monkeypatch: pytest.MonkeyPatch) -> None:
    from thermomap.errors import InputError
    from thermomap.ros._node import require_master

    uri = f"http://127.0.0.1:{free_port()}/"
    monkeypatch.setenv("ROS_MASTER_URI", uri)
    start = time.monotonic()
    with pytest.raises(InputError, match=r"no ROS master at .*; start roscore first") as caught:
        require_master(timeout_s=1.0)
    assert uri in str(caught.value)
    assert time.monotonic() - start < 5


@pytest.mark.parametrize(
    ("option", "value"),
    [
        ("--rate", "0"),
        ("--rate", "nan"),
        ("--rate", "inf"),
        ("--wait-subscribers", "nan"),
        ("--wait-subscribers", "-1"),
    ],
)
def test_play_refuses_numeric_options_out_of_range(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], option: str, value: str
) -> None:
    from thermomap.cli.main import main

    code = main(["play", str(tmp_path / "any.bag"), option, value])
    err = capsys.readouterr().err
    assert code == 2 and len(err.strip().splitlines()) == 1, err
    assert f"{option} must be a finite number" in err
