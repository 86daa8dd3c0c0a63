"""``thermomap play BAG``: publish a recorded bag's images and clouds to a running ROS 1 master.

The bag is read with :class:`thermomap.io.bags.BagReader` (ROS 1 or ROS 2 bags alike) and its
``sensor_msgs/Image`` and ``sensor_msgs/PointCloud2`` topics are published at their recorded
receive times (scaled by ``--rate``), header stamps unchanged, so that the nodes synchronise them
as they would live. ``rosbag play`` does the same for ROS 1 bags. Without a master answering at
``ROS_MASTER_URI`` it stops at once with one line (exit code 2) instead of waiting for one.
"""

from __future__ import annotations

import argparse
import logging

from thermomap.topics import DEFAULT_CLOUD_TOPIC, DEFAULT_IMAGE_TOPIC

__all__ = ["add_arguments", "run"]

logger = logging.getLogger(__name__)

_DEFAULT_TOPICS = (DEFAULT_IMAGE_TOPIC, DEFAULT_CLOUD_TOPIC)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("bag", help="a ROS 1 .bag file or a ROS 2 bag folder")
    parser.add_argument(
        "--topics",
        nargs="+",
        default=None,
        help=f"topics to publish (default: {DEFAULT_IMAGE_TOPIC} {DEFAULT_CLOUD_TOPIC}, those in the bag)",
    )
    parser.add_argument(
        "--rate", type=float, default=1.0, help="playback speed factor, up to 1000 (default 1)"
    )
    parser.add_argument(
        "--wait-subscribers",
        type=float,
        default=0.0,
        metavar="S",
        help="wait up to S seconds until every topic has a subscriber before starting (default: 0.5 s pause)",
    )
    parser.add_argument("--loop", action="store_true", help="start again at the end, until interrupted")


def run(args: argparse.Namespace) -> int:
    import time

    from thermomap.errors import InputError
    from thermomap.io.bags import BagReader
    from thermomap.limits import check_number
    from thermomap.ros._node import Ros, require_master
    from thermomap.ros.convert import cloud_to_genpy, image_to_genpy
    from thermomap.types import PointCloud, ThermalFrame

    check_number("--rate", args.rate, 0.0, 1000.0)
    check_number("--wait-subscribers", args.wait_subscribers, 0.0, 86400.0, lo_open=False, unit="s")
    with BagReader(args.bag) as bag:  # the bag is checked first: a bad one is named even without a master
        present = bag.topics()
        wanted = list(args.topics) if args.topics else [t for t in _DEFAULT_TOPICS if t in present]
        for topic in wanted:
            if present.get(topic) not in ("sensor_msgs/msg/Image", "sensor_msgs/msg/PointCloud2"):
                raise InputError(
                    f"topic {topic} is {present.get(topic, 'absent')}; play publishes images and clouds",
                    bag.path,
                )
        if not wanted:
            raise InputError("none of the default topics is in the bag; give --topics", bag.path)
        require_master()  # before rospy is imported (it logs); rospy.init_node would wait for a master forever
        ros = Ros()
        rospy, msgs = ros.rospy, ros.sensor_msgs
        kinds = {"sensor_msgs/msg/Image": msgs.Image, "sensor_msgs/msg/PointCloud2": msgs.PointCloud2}
        rospy.init_node("thermomap_play", anonymous=True, disable_signals=True)
        publishers = {t: rospy.Publisher(t, kinds[present[t]], queue_size=50) for t in wanted}
        deadline = time.monotonic() + max(args.wait_subscribers, 0.5)
        while time.monotonic() < deadline and not rospy.is_shutdown():
            if args.wait_subscribers > 0 and all(p.get_num_connections() > 0 for p in publishers.values()):
                break
            time.sleep(0.05)
        total = 0
        while True:
            start_wall, start_bag = time.monotonic(), bag.start_ns
            for item in bag.messages(wanted):
                due = start_wall + (item.receive_ns - start_bag) / 1e9 / args.rate
                pause = due - time.monotonic()
                if pause > 0:
                    time.sleep(pause)
                if rospy.is_shutdown():
                    return 130
                if isinstance(item.message, ThermalFrame):
                    msg = image_to_genpy(item.message, msgs.Image, ros.get_message_class)
                elif isinstance(item.message, PointCloud):
                    msg = cloud_to_genpy(item.message, msgs.PointCloud2, ros.get_message_class)
                else:  # pragma: no cover - filtered above
                    continue
                publishers[item.topic].publish(msg)
                total += 1
            if not args.loop:
                break
        time.sleep(0.2)  # let the last messages leave the sockets
        logger.info("published %d messages on %s", total, ", ".join(wanted))
        rospy.signal_shutdown("done")
    return 0
