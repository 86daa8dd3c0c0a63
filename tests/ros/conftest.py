"""Fixtures of the live ROS tests: a roscore on a free 127.0.0.1 port per test module, processes stopped by
PID; the helpers are in :mod:`thermomap.testing.ros_processes`."""

from __future__ import annotations

import os
from collections.abc import Iterator
from pathlib import Path

import pytest

from thermomap.testing.ros_processes import Master, Processes, free_port, wait_for


@pytest.fixture(scope="module")
def master(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Master]:
    """A roscore for the test module (skips are decided by the module before this runs)."""
    folder = tmp_path_factory.mktemp("roscore")
    port = free_port()
    env = dict(os.environ)
    env.update(
        ROS_MASTER_URI=f"http://127.0.0.1:{port}",
        ROS_HOSTNAME="127.0.0.1",
        ROS_IP="127.0.0.1",
        ROS_HOME=str(folder / "ros_home"),
        ROS_LOG_DIR=str(folder / "ros_log"),
        PYTHONUNBUFFERED="1",
    )
    procs = Processes(env, folder)
    try:
        procs.start("roscore", ["roscore", "-p", str(port)])
        m = Master(env["ROS_MASTER_URI"], procs)
        wait_for(lambda: m.state() is not None, 20.0, "roscore did not come up", folder / "roscore.log")
        yield m
    finally:
        procs.stop_all()


@pytest.fixture
def procs(master: Master, tmp_path: Path) -> Iterator[Processes]:
    """Processes of one test (in its tmp_path), all stopped by PID at its end."""
    mine = Processes(master.procs.env, tmp_path)
    try:
        yield mine
    finally:
        mine.stop_all()
