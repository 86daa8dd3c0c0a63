"""``thermomap inspect PATH``: summarise a bag, dataset folder, cloud, image, calibration or target file.

A quick way to check that a file is what it should be; bad files give one line and exit 2.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from thermomap.cli.options import add_flir_settings

__all__ = ["add_arguments", "run"]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "path",
        type=Path,
        help="a .bag file, a ROS 2 bag folder, a dataset folder (thermomap acquire), .pcd/.ply, image, .yml, "
        "a FLIR file (.fff, .seq, radiometric .jpg) or a folder of them",
    )
    add_flir_settings(parser)
    parser.add_argument(
        "--image-topic",
        default=None,
        help="image topic to decode (bags; default /camnode/image_raw if present)",
    )
    parser.add_argument(
        "--cloud-topic",
        default=None,
        help="cloud topic to decode (bags; default /velodyne_points if present)",
    )


def run(args: argparse.Namespace) -> int:
    from thermomap.pipeline.inspect import describe_file

    lines = describe_file(
        args.path,
        image_topic=args.image_topic,
        cloud_topic=args.cloud_topic,
        flir_settings=args.flir_settings,
    )
    print(f"{args.path}:")
    for line in lines:
        print(f"  {line}")
    return 0
