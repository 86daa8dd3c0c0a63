"""The ``data_acquisition`` node: record synchronised raw pairs into the dataset folder, on request.

As the seed's "press 1 / press 2": the service ``~take`` (std_srvs/Trigger, or key ``1`` on the
node's terminal) puts the latest synchronised pair into a buffer; ``~save`` (or key ``2``) writes the
buffer into ``<out_dir>/<YYYY-MM-DD_HH-MM-SS>/`` (:class:`thermomap.ros.record.PairRecorder`).
Pattern and plane detection of each pair is left to ``thermomap acquire`` on the saved folder.

Parameters (``~name``): ``image_topic`` (``/camnode/image_raw``), ``cloud_topic``
(``/velodyne_points``), ``sync_slop_s`` (0.05), ``queue_size`` (10), ``kelvin_per_count`` (0.01),
``out_dir`` (``.``, the execution directory as in the seed), ``min_pairs`` (1), ``keyboard``
(true: read keys when stdin is a terminal).
"""

from __future__ import annotations

import sys
import threading
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from thermomap.errors import ThermomapError
from thermomap.ros._node import Ros, SyncedInputs, param, start_node
from thermomap.ros._rospy import import_ros
from thermomap.ros.convert import cloud_from_genpy, image_from_genpy
from thermomap.ros.record import PairRecorder
from thermomap.ros.sync import Pair

__all__ = ["DataAcquisitionNode", "main"]


class DataAcquisitionNode:
    """Subscriptions, buffer and services of the acquisition node (after ``rospy.init_node``)."""

    def __init__(self, ros: Ros) -> None:
        self.ros = ros
        srv: Any = import_ros("std_srvs.srv")
        self._srv = srv
        self.recorder = PairRecorder(Path(str(param(ros, "out_dir", "."))), int(param(ros, "min_pairs", 1)))
        self.kelvin_per_count = float(param(ros, "kelvin_per_count", 0.01))
        self._latest: Pair[Any, Any] | None = None
        self._lock = threading.Lock()
        self.inputs = SyncedInputs.from_params(ros, self._on_pair)
        self.services = (
            ros.rospy.Service("~take", srv.Trigger, lambda _req: self._reply(self.take)),
            ros.rospy.Service("~save", srv.Trigger, lambda _req: self._reply(self.save)),
        )

    def _on_pair(self, pair: Pair[Any, Any]) -> None:
        with self._lock:
            self._latest = pair

    def take(self) -> str:
        """Buffer the latest pair ("press 1"); return a one-line status."""
        with self._lock:
            pair = self._latest
        if pair is None:
            raise ValueError("no synchronised pair received yet")
        count = self.recorder.take(
            image_from_genpy(pair.image, self.kelvin_per_count), cloud_from_genpy(pair.cloud)
        )
        return f"{count} pairs buffered (cloud {pair.cloud_stamp_ns} ns)"

    def save(self) -> str:
        """Write the buffer ("press 2"); return the folder written."""
        return str(self.recorder.save())

    def _reply(self, action: Any) -> Any:
        try:
            message = str(action())
        except (ThermomapError, ValueError, OSError) as err:
            return self._srv.TriggerResponse(success=False, message=str(err))
        self.ros.rospy.loginfo("data_acquisition: %s", message)
        return self._srv.TriggerResponse(success=True, message=message)

    def read_keys(self) -> None:
        """Read ``1`` (take) and ``2`` (save) lines from stdin until it closes or ROS shuts down."""
        for line in sys.stdin:
            if self.ros.rospy.is_shutdown():
                return
            key = line.strip()
            if key in ("1", "2"):
                reply = self._reply(self.take if key == "1" else self.save)
                self.ros.rospy.loginfo("data_acquisition: key %s: %s", key, reply.message)


def main(argv: Sequence[str] | None = None) -> int:
    """Start the node and spin until shutdown; 2 when ROS is unusable."""
    started = start_node("data_acquisition", DataAcquisitionNode, argv)
    if started is None:
        return 2
    ros, node = started
    if bool(param(ros, "keyboard", True)) and sys.stdin.isatty():
        ros.rospy.loginfo("data_acquisition: press 1 + Enter to take a pair, 2 + Enter to save the buffer")
        threading.Thread(target=node.read_keys, daemon=True).start()
    ros.rospy.spin()
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
