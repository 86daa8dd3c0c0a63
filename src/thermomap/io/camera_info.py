"""ROS camera_info YAML: the ``camera_calibration_parsers`` layout, and the flat message layout.

The ``camera_calibration_parsers`` layout (what ``camera_calibration`` saves and
``camera_info_manager`` loads)::

    image_width: 640
    image_height: 512
    camera_name: thermal
    camera_matrix: {rows: 3, cols: 3, data: [fx, 0, cx, 0, fy, cy, 0, 0, 1]}
    distortion_model: plumb_bob          # pinhole, (k1, k2, p1, p2, k3); 'equidistant' for fisheye (k1..k4)
    distortion_coefficients: {rows: 1, cols: 5, data: [...]}
    rectification_matrix: {rows: 3, cols: 3, data: [1, 0, 0, 0, 1, 0, 0, 0, 1]}
    projection_matrix: {rows: 3, cols: 4, data: [fx, 0, cx, 0, 0, fy, cy, 0, 0, 0, 1, 0]}

The flat layout mirrors the ``sensor_msgs/CameraInfo`` message (``width``, ``height``,
``distortion_model``, ``D``, ``K``, optionally ``R``, ``P``; ROS 2 spells them ``d``, ``k``,
``r``, ``p``), as in the acfr data set's ``camera_info.yaml``. Distortion model names:
``plumb_bob``, ``pinhole``, ``radtan`` → pinhole; ``equidistant``, ``fisheye`` → fisheye.
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
import yaml

from thermomap.camera.intrinsics import CameraModelName, Intrinsics
from thermomap.errors import InputError
from thermomap.io.atomic import atomic_path
from thermomap.limits import MAX_IMAGE_SIDE_PX, check_yaml_depth

__all__ = ["read_camera_info", "write_camera_info"]

_MODEL_NAMES: dict[str, CameraModelName] = {
    "plumb_bob": "pinhole",
    "pinhole": "pinhole",
    "radtan": "pinhole",
    "equidistant": "fisheye",
    "fisheye": "fisheye",
}
_ROS_MODEL_NAME: dict[CameraModelName, str] = {"pinhole": "plumb_bob", "fisheye": "equidistant"}


def _load_mapping(path: str | os.PathLike[str]) -> dict[str, Any]:
    try:
        text = Path(path).read_text(encoding="utf-8-sig")
    except (OSError, UnicodeDecodeError) as err:
        raise InputError(f"cannot read: {err}", path) from err
    check_yaml_depth(text, path)
    try:
        content = yaml.safe_load(text)
    except yaml.YAMLError as err:
        mark = getattr(err, "problem_mark", None)
        where = f" at line {mark.line + 1}" if mark is not None else ""
        problem = getattr(err, "problem", None) or str(err)
        raise InputError(f"not valid YAML{where}: {' '.join(str(problem).split())}", path) from err
    except RecursionError as err:
        raise InputError("not valid YAML: nested too deeply", path) from err
    if content is None:
        raise InputError("empty file, expected a camera_info mapping", path)
    if not isinstance(content, dict):
        raise InputError(f"expected a mapping at the top level, got {type(content).__name__}", path)
    return content


def _numbers(value: object, key: str, path: str | os.PathLike[str]) -> npt.NDArray[np.float64]:
    if not isinstance(value, list) or any(isinstance(v, bool) for v in value):
        raise InputError(f"{key} must be a list of numbers, got {type(value).__name__}", path)
    try:
        array = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as err:
        raise InputError(f"{key} must be a list of numbers", path) from err
    if array.ndim != 1:
        raise InputError(f"{key} must be a flat list of numbers, got shape {array.shape}", path)
    if not np.isfinite(array).all():
        raise InputError(f"{key} holds non-finite values", path)
    return array


def _ros_matrix(
    content: Mapping[str, Any], key: str, path: str | os.PathLike[str], shape: tuple[int, int] | None
) -> npt.NDArray[np.float64]:
    if key not in content:
        raise InputError(f"missing required key {key!r}", path)
    node = content[key]
    if not isinstance(node, dict) or not {"rows", "cols", "data"} <= set(node):
        raise InputError(f"{key} must be a mapping with rows, cols and data", path)
    rows, cols = node["rows"], node["cols"]
    if not all(isinstance(v, int) and not isinstance(v, bool) and v >= 0 for v in (rows, cols)):
        raise InputError(f"{key}: rows and cols must be non-negative integers, got {rows!r}, {cols!r}", path)
    data = _numbers(node["data"], f"{key}.data", path)
    if data.size != rows * cols:
        raise InputError(f"{key}: data has {data.size} values, expected rows*cols = {rows * cols}", path)
    if shape is not None and (rows, cols) != shape:
        raise InputError(f"{key} must be {shape[0]}x{shape[1]}, got {rows}x{cols}", path)
    return data.reshape(rows, cols)


def _size(content: Mapping[str, Any], key: str, path: str | os.PathLike[str]) -> int:
    value = content.get(key, 0)
    if isinstance(value, bool) or not isinstance(value, int) or not 0 <= value <= MAX_IMAGE_SIDE_PX:
        raise InputError(f"{key} must be an integer in 0..{MAX_IMAGE_SIDE_PX} (pixels), got {value!r}", path)
    return value


def _model(content: Mapping[str, Any], path: str | os.PathLike[str]) -> CameraModelName:
    name = content.get("distortion_model", "plumb_bob")
    if not isinstance(name, str) or name not in _MODEL_NAMES:
        raise InputError(
            f"unsupported distortion_model {name!r} (expected one of {', '.join(_MODEL_NAMES)})", path
        )
    return _MODEL_NAMES[name]


def _flat_key(content: Mapping[str, Any], upper: str) -> str | None:
    for key in (upper, upper.lower()):
        if key in content:
            return key
    return None


def read_camera_info(path: str | os.PathLike[str]) -> Intrinsics:
    """Read intrinsics from a ROS camera_info YAML file (either layout, see the module docstring).

    Raises
    ------
    InputError
        Unreadable or malformed YAML, a missing key, a wrong matrix size, non-finite values,
        an unsupported distortion model or coefficient count.
    """
    content = _load_mapping(path)
    model = _model(content, path)
    if "camera_matrix" in content:
        K = _ros_matrix(content, "camera_matrix", path, (3, 3))
        dist = (
            _ros_matrix(content, "distortion_coefficients", path, None).reshape(-1)
            if "distortion_coefficients" in content
            else np.zeros(0)
        )
        dist_key = "distortion_coefficients"
        width, height = _size(content, "image_width", path), _size(content, "image_height", path)
    else:
        k_key = _flat_key(content, "K")
        if k_key is None:
            raise InputError("missing required key 'camera_matrix' (or the flat layout's 'K')", path)
        K = _numbers(content[k_key], k_key, path)
        if K.size != 9:
            raise InputError(f"{k_key} must hold 9 values (3x3, row-major), got {K.size}", path)
        K = K.reshape(3, 3)
        d_key = _flat_key(content, "D")
        dist = _numbers(content[d_key], d_key, path) if d_key is not None else np.zeros(0)
        dist_key = d_key or "D"
        width, height = _size(content, "width", path), _size(content, "height", path)
    # ROS leaves D empty for an undistorted camera; plumb_bob may omit the trailing k3.
    allowed = (0, 4) if model == "fisheye" else (0, 4, 5)
    if dist.size not in allowed:
        raise InputError(
            f"{dist_key}: {model} needs 0 or {' or '.join(str(n) for n in allowed[1:])} coefficients, "
            f"got {dist.size}",
            path,
        )
    if not (math.isclose(K[2, 2], 1.0) and K[2, 0] == 0.0 and K[2, 1] == 0.0 and K[1, 0] == 0.0):
        raise InputError(
            f"camera matrix must be [[fx, s, cx], [0, fy, cy], [0, 0, 1]], got {K.tolist()}", path
        )
    try:
        return Intrinsics(model, K, dist, width, height)
    except ValueError as err:
        raise InputError(str(err), path) from err


def write_camera_info(
    path: str | os.PathLike[str], intrinsics: Intrinsics, camera_name: str = "thermal"
) -> None:
    """Write intrinsics in the ``camera_calibration_parsers`` YAML layout, atomically.

    The rectification matrix is the identity and the projection matrix ``[K | 0]``
    (a monocular camera). Pinhole is written as ``plumb_bob`` (5 coefficients), fisheye as
    ``equidistant`` (4).
    """
    K = np.asarray(intrinsics.K, dtype=np.float64)
    P = np.hstack([K, np.zeros((3, 1))])
    content: dict[str, Any] = {
        "image_width": int(intrinsics.width),
        "image_height": int(intrinsics.height),
        "camera_name": str(camera_name),
        "camera_matrix": {"rows": 3, "cols": 3, "data": K.reshape(-1).tolist()},
        "distortion_model": _ROS_MODEL_NAME[intrinsics.model],
        "distortion_coefficients": {
            "rows": 1,
            "cols": int(intrinsics.dist.size),
            "data": np.asarray(intrinsics.dist, dtype=np.float64).tolist(),
        },
        "rectification_matrix": {"rows": 3, "cols": 3, "data": np.eye(3).reshape(-1).tolist()},
        "projection_matrix": {"rows": 3, "cols": 4, "data": P.reshape(-1).tolist()},
    }
    text = yaml.safe_dump(content, sort_keys=False, default_flow_style=None)
    with atomic_path(path) as tmp:
        tmp.write_text(text, encoding="utf-8")
