"""Camera models: pinhole with OpenCV radial-tangential distortion and OpenCV fisheye (equidistant)."""

from __future__ import annotations

from thermomap.camera.base import CameraModel
from thermomap.camera.factory import camera_from_intrinsics
from thermomap.camera.fisheye import FisheyeCamera
from thermomap.camera.intrinsics import CameraModelName, Intrinsics
from thermomap.camera.pinhole import PinholeCamera

__all__ = [
    "CameraModel",
    "CameraModelName",
    "FisheyeCamera",
    "Intrinsics",
    "PinholeCamera",
    "camera_from_intrinsics",
]
