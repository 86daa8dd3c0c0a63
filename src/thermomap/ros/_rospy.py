"""Finding ROS 1's Python packages (``rospy``, the generated messages) from the project's interpreter.

ROS Noetic's Python packages come from the system (Debian's ``python3-rospy`` …, or ROS's own
``/opt/ros/noetic``) and live outside the project's virtual environment. :func:`import_ros`
imports a module as it is; when that fails it appends the system's ``dist-packages`` folders
(*after* the venv's own, so the project's numpy etc. win) and tries again, provided the system's
Python has the same major.minor version as the running interpreter (its compiled modules would not
load otherwise). This is the only place outside the nodes that touches ``sys.path``.
"""

from __future__ import annotations

import importlib
import logging
import os
import sys
from pathlib import Path
from types import ModuleType

from thermomap.errors import ThermomapError

__all__ = ["RosUnavailableError", "import_ros", "ros_available", "ros_package_path", "ros_python_paths"]

logger = logging.getLogger(__name__)

_CANDIDATES = (
    "/opt/ros/noetic/lib/python3/dist-packages",
    "/usr/lib/python3/dist-packages",
)


class RosUnavailableError(ThermomapError):
    """ROS 1's Python packages cannot be imported by this interpreter."""

    exit_code = 2


def ros_python_paths() -> list[str]:
    """Folders holding ROS 1 Python packages on this machine (``$THERMOMAP_ROS_PYTHONPATH`` first).

    Returns
    -------
    list of str
        Existing folders that contain a ``rospy`` package, in search order.
    """
    extra = [p for p in os.environ.get("THERMOMAP_ROS_PYTHONPATH", "").split(os.pathsep) if p]
    return [p for p in (*extra, *_CANDIDATES) if (Path(p) / "rospy" / "__init__.py").is_file()]


def _system_python_matches(folder: str) -> bool:
    """True when ``folder``'s compiled modules are for this interpreter's version (or pure Python)."""
    tag = f"cpython-{sys.version_info.major}{sys.version_info.minor}"
    abi = list(Path(folder).glob("*/*.cpython-3*.so"))[:50]
    return not abi or any(tag in p.name for p in abi)


def import_ros(name: str = "rospy") -> ModuleType:
    """Import a ROS 1 Python module, making the system's ROS packages visible if needed.

    Parameters
    ----------
    name
        Module name, e.g. ``"rospy"``, ``"sensor_msgs.msg"``, ``"std_srvs.srv"``.

    Raises
    ------
    RosUnavailableError
        When the module is found nowhere; the message says how to install ROS.
    """
    try:
        return importlib.import_module(name)
    except ImportError:
        pass
    added = []
    explicit = set(os.environ.get("THERMOMAP_ROS_PYTHONPATH", "").split(os.pathsep)) - {""}
    for folder in ros_python_paths():
        # A folder the user names is trusted: ROS Noetic's holds cpython-38 extensions (roslz4, tf2)
        # next to the pure-Python rospy and messages the nodes need.
        if folder not in sys.path and (folder in explicit or _system_python_matches(folder)):
            sys.path.append(folder)
            added.append(folder)
    if added:
        logger.debug("appended %s to sys.path for ROS", added)
        importlib.invalidate_caches()
        try:
            return importlib.import_module(name)
        except ImportError as err:
            raise RosUnavailableError(f"cannot import {name} from {added}: {err}") from err
    raise RosUnavailableError(
        f"cannot import {name}: ROS 1 is not installed for Python "
        f"{sys.version_info.major}.{sys.version_info.minor} (see docs/ros.md; on Debian: "
        "apt-get install ros-core python3-rospy python3-sensor-msgs python3-std-srvs)"
    )


def ros_available() -> bool:
    """True when :func:`import_ros` can import ``rospy`` and ``sensor_msgs.msg``."""
    try:
        import_ros("rospy")
        import_ros("sensor_msgs.msg")
    except RosUnavailableError:
        return False
    return True


def ros_package_path() -> Path:
    """The folder of the ``thermomap`` ROS package (``package.xml``, ``launch/``, ``nodes/``).

    Put it on ``ROS_PACKAGE_PATH`` so that ``roslaunch thermomap <node>.launch`` and
    ``rosrun thermomap <node>`` find the nodes (``python -m thermomap.ros`` prints it).
    """
    return Path(__file__).resolve().parent
