"""The processes of the live ROS tests: roscore on a free 127.0.0.1 port, nodes, all stopped by PID.

The fixtures that start them (one roscore per test module) are in ``tests/ros/conftest.py``. Nothing here
imports rospy; :func:`wait_for` needs pytest (imported when it fails).
"""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
import xmlrpc.client
from collections.abc import Callable
from pathlib import Path
from typing import Any, cast


def free_port() -> int:
    """A TCP port on 127.0.0.1 that was free a moment ago."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class Processes:
    """Processes started by a test, stopped by PID (SIGINT, then SIGTERM, then SIGKILL)."""

    def __init__(self, env: dict[str, str], cwd: Path) -> None:
        self.env, self.cwd = env, cwd
        self.started: list[subprocess.Popen[bytes]] = []

    def start(self, name: str, argv: list[str], cwd: Path | None = None) -> subprocess.Popen[bytes]:
        with ((cwd or self.cwd) / f"{name}.log").open("wb") as log:  # the child keeps its own descriptor
            proc = subprocess.Popen(
                argv,
                env=self.env,
                cwd=cwd or self.cwd,
                stdout=log,
                stderr=subprocess.STDOUT,
                start_new_session=True,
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


class Master:
    """The running roscore: its URI, environment for children, and graph queries."""

    def __init__(self, uri: str, procs: Processes) -> None:
        self.uri, self.procs = uri, procs

    def state(self) -> list[list[tuple[str, list[str]]]] | None:
        """``[publishers, subscribers, services]`` as ``(name, nodes)`` lists, or None when unreachable."""
        try:
            with xmlrpc.client.ServerProxy(self.uri) as master:
                reply: Any = master.getSystemState("/thermomap_test")
        except OSError:
            return None
        code, _msg, state = reply
        return cast("list[list[tuple[str, list[str]]]]", state) if code == 1 else None

    def nodes_on(self, kind: int, name: str) -> list[str]:
        """Nodes publishing (0), subscribing (1) or serving (2) ``name``."""
        state = self.state()
        return [] if state is None else next((nodes for n, nodes in state[kind] if n == name), [])


def wait_for(condition: Callable[[], object], timeout_s: float, what: str, log: Path) -> None:
    """Poll ``condition`` every 0.1 s; fail with the tail of ``log`` after ``timeout_s``."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if condition():
            return
        time.sleep(0.1)
    import pytest

    tail = log.read_text(errors="replace")[-3000:] if log.exists() else ""
    pytest.fail(f"{what} within {timeout_s} s; {log.name}:\n{tail}")


def roslaunch(procs: Processes, name: str, *args: str) -> subprocess.Popen[bytes]:
    """Start ``roslaunch thermomap <name>.launch python:=<this interpreter> args...`` (log: ``<name>.log``).

    ``ROS_PACKAGE_PATH`` gets the ``thermomap`` ROS package (``python -m thermomap.ros``).
    """
    from thermomap.ros._rospy import ros_package_path

    procs.env = {**procs.env, "ROS_PACKAGE_PATH": str(ros_package_path())}
    argv = ["roslaunch", "thermomap", f"{name}.launch", f"python:={sys.executable}", *args]
    return procs.start(name, argv)
