"""Readers and writers of every file format of the contract.

Bags (ROS 1, ROS 2 sqlite3/mcap) via rosbags; PCD and PLY clouds; 16-bit PNG and float TIFF thermal
frames; OpenCV FileStorage YAML calibration files; ROS camera_info YAML; folders of image/cloud pairs.
Every reader raises :class:`thermomap.errors.InputError` naming the file on bad input; every writer
writes atomically.
"""

from thermomap.io.atomic import atomic_dir, atomic_path, atomic_write_text
from thermomap.io.bags import BagMessage, BagReader, BagWriter, is_bag
from thermomap.io.calibration_file import (
    CalibrationFile,
    read_calibration,
    read_intrinsics,
    write_calibration,
    write_intrinsics,
)
from thermomap.io.camera_info import read_camera_info, write_camera_info
from thermomap.io.clouds import read_cloud, write_cloud
from thermomap.io.folders import FolderPair, pair_folder
from thermomap.io.images import read_image, write_image, write_png8
from thermomap.io.opencv_yaml import read_opencv_yaml, write_opencv_yaml
from thermomap.io.ros_messages import TransformRecord

__all__ = [
    "BagMessage",
    "BagReader",
    "BagWriter",
    "CalibrationFile",
    "FolderPair",
    "TransformRecord",
    "atomic_dir",
    "atomic_path",
    "atomic_write_text",
    "is_bag",
    "pair_folder",
    "read_calibration",
    "read_camera_info",
    "read_cloud",
    "read_image",
    "read_intrinsics",
    "read_opencv_yaml",
    "write_calibration",
    "write_camera_info",
    "write_cloud",
    "write_image",
    "write_intrinsics",
    "write_opencv_yaml",
    "write_png8",
]
