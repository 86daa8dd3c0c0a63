"""The camera model for a set of intrinsics: :func:`camera_from_intrinsics`."""

from __future__ import annotations

from thermomap.camera.base import CameraModel
from thermomap.camera.fisheye import FisheyeCamera
from thermomap.camera.intrinsics import Intrinsics
from thermomap.camera.pinhole import PinholeCamera

__all__ = ["camera_from_intrinsics"]


def camera_from_intrinsics(intrinsics: Intrinsics) -> CameraModel:
    """The camera model for ``intrinsics.model``: ``PinholeCamera`` or ``FisheyeCamera``."""
    if intrinsics.model == "pinhole":
        return PinholeCamera(intrinsics)
    if intrinsics.model == "fisheye":
        return FisheyeCamera(intrinsics)
    raise ValueError(f"unknown camera model {intrinsics.model!r}")
