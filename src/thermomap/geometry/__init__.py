"""Rigid transforms (SO(3), SE(3)), planes in Hesse normal form and RANSAC plane fitting."""

from __future__ import annotations

from thermomap.geometry.checks import check_points
from thermomap.geometry.plane import Plane, fit_plane_ransac
from thermomap.geometry.so3 import (
    average_rotations,
    check_rotation,
    hat,
    nearest_rotation,
    quat_xyzw_from_rotation,
    rotation_angle,
    rotation_from_quat_xyzw,
    rotation_from_rpy,
    rpy_from_rotation,
    so3_exp,
    so3_log,
    vee,
)
from thermomap.geometry.track import PoseTrack, bracket
from thermomap.geometry.transform import Transform

__all__ = [
    "Plane",
    "PoseTrack",
    "Transform",
    "average_rotations",
    "bracket",
    "check_points",
    "check_rotation",
    "fit_plane_ransac",
    "hat",
    "nearest_rotation",
    "quat_xyzw_from_rotation",
    "rotation_angle",
    "rotation_from_quat_xyzw",
    "rotation_from_rpy",
    "rpy_from_rotation",
    "so3_exp",
    "so3_log",
    "vee",
]
