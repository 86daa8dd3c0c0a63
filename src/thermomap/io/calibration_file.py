"""``thermal_intrinsics.yml`` and ``calibration_file.yml``: the seed's calibration files (contract).

Both are OpenCV FileStorage YAML (see :mod:`thermomap.io.opencv_yaml`) with the keys

``calibrationDate``
    ``"Mon Jun 13 17:40:09 2016\\n"`` (C ``asctime``); optional on reading.
``cameraMatrix``
    3×3, ``dt: d``, pixels; required.
``distCoeffs``
    5×1 ``(k1, k2, p1, p2, k3)`` for ``pinhole``, 4×1 ``(k1, k2, k3, k4)`` for ``fisheye``; required.
``extrinsicRotTrans``
    3×4 ``[R | t]`` mapping LiDAR points into the camera frame (``p_cam = R p_lidar + t``);
    only in ``calibration_file.yml``; written with ``dt: d``.

and the optional extra keys ``imageSize`` (``[width, height]`` pixels), ``distortionModel``
(``pinhole`` or ``fisheye``; missing means ``pinhole``), ``rms`` (reprojection RMS, pixels),
``translationUnit`` (``m`` or ``mm``) and ``extrinsicCovariance`` (6×6, parameters ordered
``(ωx, ωy, ωz, tx, ty, tz)``: rotation vector in rad, translation in ``translationUnit``), and
``lidarRingRangeOffsets`` (optional; :class:`RingRangeOffsets`), a map of equal-length lists, ring order
(ring 0 the lowest beam)::

    lidarRingRangeOffsets:
       elevationsDeg: [ -15., -13., ... ]   # the rings' elevations, degrees
       offsetsM: [ 0., 5.3e-03, ... ]       # measured − true range, metres (0 where not estimated)
       stdM: [ .Nan, 6.9e-04, ... ]         # their standard deviations, metres (.Nan: not estimated)
       points: [ 0, 235, ... ]              # points of every ring the estimate used
       gauge: "..."                         # what the offsets leave to the extrinsic

The corrected point is ``p − o_ring p / |p|`` (the calibration's ``extrinsicRotTrans`` applies to
corrected points). Any other key is kept in :attr:`CalibrationFile.extra`.

Reading repairs, with a WARNING (logged and kept in :attr:`CalibrationFile.warnings`), what
the seed's own example needs: a translation with no ``translationUnit`` whose norm exceeds
5 is taken as millimetres, and a rotation block that is not orthonormal (fitted
unconstrained) is replaced by the nearest rotation. A block far from any rotation
(det ≤ 0, singular values outside [0.5, 2]) is an :class:`~thermomap.errors.InputError`.
"""

from __future__ import annotations

import logging
import math
import os
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt

from thermomap.camera.intrinsics import CameraModelName, Intrinsics
from thermomap.errors import InputError
from thermomap.io.opencv_yaml import read_opencv_yaml, write_opencv_yaml
from thermomap.limits import MAX_DISTORTION, MAX_IMAGE_SIDE_PX, MAX_RANGE_M

__all__ = [
    "CalibrationFile",
    "RingRangeOffsets",
    "read_calibration",
    "read_intrinsics",
    "write_calibration",
    "write_intrinsics",
]

logger = logging.getLogger(__name__)

KNOWN_KEYS = (
    "calibrationDate",
    "cameraMatrix",
    "distCoeffs",
    "extrinsicRotTrans",
    "imageSize",
    "distortionModel",
    "rms",
    "translationUnit",
    "extrinsicCovariance",
    "lidarRingRangeOffsets",
)
_MM_GUESS_NORM = 5.0
_UNIT_TO_M = {"m": 1.0, "mm": 1e-3}
_SINGULAR_RANGE = (0.5, 2.0)
_EXACT_TOL = 1e-9  # below this the block is kept bit for bit (our own files round-trip exactly)
_SILENT_TOL = 1e-5  # float32 storage noise: re-orthonormalised without a warning


def _check_matrix(value: object, shape: tuple[int, int], name: str) -> npt.NDArray[np.float64]:
    array = np.array(value, dtype=np.float64)
    if array.shape != shape:
        raise ValueError(f"{name} must have shape {shape}, got {array.shape}")
    if not np.isfinite(array).all():
        raise ValueError(f"{name} must be finite")
    array.setflags(write=False)
    return array


@dataclass(frozen=True, eq=False)
class RingRangeOffsets:
    """The LiDAR's per-ring range offsets stored with the extrinsic (``lidarRingRangeOffsets``).

    Attributes
    ----------
    elevations_deg
        (L,) elevation of every ring, degrees, ring order (ring 0 the lowest beam).
    offsets_m
        (L,) range offset of every ring (measured − true range), metres; 0 where not estimated.
    std_m
        (L,) their standard deviations, metres; NaN where not estimated.
    points
        (L,) number of points of every ring the estimate used.
    gauge
        What the offsets leave to the extrinsic, one line (e.g. no common offset, no linear trend).
    """

    elevations_deg: npt.NDArray[np.float64]
    offsets_m: npt.NDArray[np.float64]
    std_m: npt.NDArray[np.float64]
    points: npt.NDArray[np.int64]
    gauge: str = ""

    def __post_init__(self) -> None:
        el = np.array(self.elevations_deg, dtype=np.float64)
        if el.ndim != 1 or el.size == 0 or not np.isfinite(el).all():
            raise ValueError(f"elevations_deg must be finite with shape (L,), got shape {el.shape}")
        for name, dtype in (("offsets_m", np.float64), ("std_m", np.float64), ("points", np.int64)):
            value = np.array(getattr(self, name), dtype=dtype)
            if value.shape != el.shape:
                raise ValueError(f"{name} must have shape {el.shape} (one per ring), got {value.shape}")
            value.setflags(write=False)
            object.__setattr__(self, name, value)
        if not np.isfinite(self.offsets_m).all():
            raise ValueError("offsets_m must be finite")
        el.setflags(write=False)
        object.__setattr__(self, "elevations_deg", el)

    def corrected(self, points_lidar: npt.ArrayLike, rings: npt.ArrayLike) -> npt.NDArray[np.float64]:
        """(N, 3) points ``p − o_ring p / |p|`` for (N, 3) measured points and their (N,) rings, metres."""
        points = np.asarray(points_lidar, dtype=np.float64)
        ring = np.asarray(rings, dtype=np.intp)
        if points.ndim != 2 or points.shape[1] != 3 or ring.shape != (points.shape[0],):
            raise ValueError(f"need (N, 3) points and (N,) rings, got {points.shape} and {ring.shape}")
        norm = np.linalg.norm(points, axis=1, keepdims=True)
        out: npt.NDArray[np.float64] = points - self.offsets_m[ring][:, None] * points / np.where(
            norm > 0, norm, 1.0
        )
        return out


@dataclass(frozen=True, eq=False)
class CalibrationFile:
    """Contents of ``calibration_file.yml`` (or of ``thermal_intrinsics.yml``, without extrinsics).

    Attributes
    ----------
    intrinsics
        Camera model, matrix, distortion and image size.
    T_cam_lidar
        (4, 4) rigid transform mapping LiDAR points into the camera optical frame, metres;
        ``None`` for an intrinsics-only file.
    date
        Calibration date as C ``asctime`` prints it, without the trailing newline; empty
        when unknown.
    rms
        Reprojection RMS in pixels, if known.
    covariance
        (6, 6) covariance of ``(ωx, ωy, ωz, tx, ty, tz)`` (rad, m), if known.
    extra
        Every other top-level key of the file, as :func:`read_opencv_yaml` returns it.
    warnings
        What reading repaired (unit guessed, rotation re-orthonormalised), one line each.
    ring_offsets
        The LiDAR's per-ring range offsets estimated with the extrinsic (``lidarRingRangeOffsets``), if any.
    """

    intrinsics: Intrinsics
    T_cam_lidar: npt.NDArray[np.float64] | None = None
    date: str = ""
    rms: float | None = None
    covariance: npt.NDArray[np.float64] | None = None
    extra: dict[str, object] = field(default_factory=dict)
    warnings: tuple[str, ...] = ()
    ring_offsets: RingRangeOffsets | None = None

    def __post_init__(self) -> None:
        if self.T_cam_lidar is not None:
            T = _check_matrix(self.T_cam_lidar, (4, 4), "T_cam_lidar")
            if not np.array_equal(T[3], [0.0, 0.0, 0.0, 1.0]):
                raise ValueError(f"T_cam_lidar's last row must be (0, 0, 0, 1), got {T[3]}")
            object.__setattr__(self, "T_cam_lidar", T)
        if self.covariance is not None:
            object.__setattr__(self, "covariance", _check_matrix(self.covariance, (6, 6), "covariance"))
        if self.rms is not None and not (math.isfinite(self.rms) and self.rms >= 0):
            raise ValueError(f"rms must be finite and non-negative, got {self.rms}")
        clash = sorted(set(self.extra) & set(KNOWN_KEYS))
        if clash:
            raise ValueError(f"extra must not hold the file's own keys, got {clash}")

    @property
    def R_cam_lidar(self) -> npt.NDArray[np.float64] | None:
        """(3, 3) rotation block of :attr:`T_cam_lidar`, or ``None``."""
        return None if self.T_cam_lidar is None else self.T_cam_lidar[:3, :3]

    @property
    def t_cam_lidar_m(self) -> npt.NDArray[np.float64] | None:
        """(3,) translation of :attr:`T_cam_lidar` in metres, or ``None``."""
        return None if self.T_cam_lidar is None else self.T_cam_lidar[:3, 3]


def _get_matrix(
    entries: Mapping[str, object], key: str, path: str | os.PathLike[str], shapes: tuple[tuple[int, int], ...]
) -> npt.NDArray[np.float64]:
    if key not in entries:
        raise InputError(f"missing required key {key!r}", path)
    value = entries[key]
    if not isinstance(value, np.ndarray) or value.dtype.kind not in "iuf":
        raise InputError(f"{key} must be an !!opencv-matrix of numbers, got {type(value).__name__}", path)
    if value.shape not in shapes:
        expected = " or ".join(f"{r}x{c}" for r, c in shapes)
        got = "x".join(str(n) for n in value.shape)
        raise InputError(f"{key} must be {expected}, got {got}", path)
    array = value.astype(np.float64)
    if not np.isfinite(array).all():
        raise InputError(f"{key} holds non-finite values", path)
    return array


def _parse_intrinsics(
    entries: Mapping[str, object], path: str | os.PathLike[str], *, allow_missing_dist: bool = False
) -> Intrinsics:
    raw_model = entries.get("distortionModel", "pinhole")
    if raw_model not in ("pinhole", "fisheye"):
        raise InputError(f"distortionModel must be 'pinhole' or 'fisheye', got {raw_model!r}", path)
    model: CameraModelName = "fisheye" if raw_model == "fisheye" else "pinhole"
    K = _get_matrix(entries, "cameraMatrix", path, ((3, 3),))
    if "distCoeffs" in entries or not allow_missing_dist:
        # OpenCV accepts 4 radial-tangential coefficients (k3 = 0) and stores them as n x 1 or 1 x n.
        sizes = (4,) if model == "fisheye" else (5, 4)
        shapes = tuple(s for size in sizes for s in ((size, 1), (1, size)))
        dist = _get_matrix(entries, "distCoeffs", path, shapes).reshape(-1)
        if np.abs(dist).max() > MAX_DISTORTION:
            raise InputError(
                f"distCoeffs holds {dist[np.argmax(np.abs(dist))]:g}, beyond the ±{MAX_DISTORTION:g} of any lens",
                path,
            )
    else:
        dist = np.zeros(4 if model == "fisheye" else 5)
    width, height = 0, 0
    if "imageSize" in entries:
        size = entries["imageSize"]
        values = np.asarray(size).reshape(-1) if isinstance(size, (list, np.ndarray)) else np.zeros(0)
        if values.size != 2 or values.dtype.kind not in "iu" or (values <= 0).any():
            raise InputError(f"imageSize must be [width, height] in positive integers, got {size!r}", path)
        width, height = int(values[0]), int(values[1])
        if max(width, height) > MAX_IMAGE_SIDE_PX:
            raise InputError(
                f"imageSize {width}x{height} is larger than the {MAX_IMAGE_SIDE_PX} pixels a side read", path
            )
    try:
        return Intrinsics(model, K, dist, width, height)
    except ValueError as err:
        raise InputError(f"cameraMatrix/distCoeffs: {err}", path) from err


def _nearest_rotation(
    R: npt.NDArray[np.float64], path: str | os.PathLike[str]
) -> tuple[npt.NDArray[np.float64], str | None]:
    """The rotation closest to ``R`` in the Frobenius norm, and a warning if it differs visibly."""
    U, singular, Vt = np.linalg.svd(R)
    det = float(np.linalg.det(R))
    low, high = _SINGULAR_RANGE
    if det <= 0 or singular.min() < low or singular.max() > high:
        raise InputError(
            f"extrinsicRotTrans: rotation block is far from a rotation (det {det:.3g}, singular values "
            f"{', '.join(f'{s:.3g}' for s in singular)}; expected det > 0 and values in [{low}, {high}])",
            path,
        )
    rotation = U @ Vt  # det(U Vt) = +1 here because det(R) > 0
    deviation = float(np.linalg.norm(R - rotation))
    if deviation <= _EXACT_TOL:
        return R, None
    if deviation <= _SILENT_TOL:
        logger.debug("%s: re-orthonormalised the rotation block (Frobenius deviation %.2g)", path, deviation)
        return rotation, None
    columns = R / np.linalg.norm(R, axis=0)
    turn_deg = np.degrees(np.arccos(np.clip(np.sum(columns * rotation, axis=0), -1.0, 1.0)))
    message = (
        f"{path}: extrinsicRotTrans rotation block is not orthonormal (singular values "
        f"{', '.join(f'{s:.4f}' for s in singular)}, Frobenius deviation {deviation:.4f}); replaced it by "
        f"the nearest rotation, which turns its columns by up to {turn_deg.max():.3f}°"
    )
    return rotation, message


def _parse_extrinsics(
    entries: Mapping[str, object], path: str | os.PathLike[str]
) -> tuple[npt.NDArray[np.float64] | None, npt.NDArray[np.float64] | None, list[str]]:
    warnings: list[str] = []
    covariance = None
    if "extrinsicCovariance" in entries:
        covariance = _get_matrix(entries, "extrinsicCovariance", path, ((6, 6),))
        if not np.allclose(covariance, covariance.T, rtol=1e-6, atol=1e-12 * np.abs(covariance).max()):
            raise InputError("extrinsicCovariance is not symmetric", path)
    if "extrinsicRotTrans" not in entries:
        if "translationUnit" in entries or covariance is not None:
            raise InputError("translationUnit/extrinsicCovariance given without extrinsicRotTrans", path)
        return None, None, warnings
    block = _get_matrix(entries, "extrinsicRotTrans", path, ((3, 4),))
    translation = block[:, 3]
    unit = entries.get("translationUnit")
    if unit is None:
        norm = float(np.linalg.norm(translation))
        unit = "mm" if norm > _MM_GUESS_NORM else "m"
        if unit == "mm":
            warnings.append(
                f"{path}: extrinsicRotTrans translation has norm {norm:.4g} and no translationUnit; "
                f"read it as millimetres and converted it to metres"
            )
    if unit not in _UNIT_TO_M:
        raise InputError(f"translationUnit must be one of {sorted(_UNIT_TO_M)}, got {unit!r}", path)
    scale = _UNIT_TO_M[str(unit)]
    rotation, warning = _nearest_rotation(block[:, :3], path)
    if warning is not None:
        warnings.append(warning)
    T = np.eye(4)
    T[:3, :3] = rotation
    T[:3, 3] = translation * scale
    if not float(np.linalg.norm(T[:3, 3])) <= MAX_RANGE_M:
        raise InputError(
            f"extrinsicRotTrans translation of {np.linalg.norm(T[:3, 3]):.3g} m is beyond the {MAX_RANGE_M:g} m "
            "between two sensors of one rig",
            path,
        )
    if covariance is not None and scale != 1.0:
        factors = np.array([1.0, 1.0, 1.0, scale, scale, scale])
        covariance = covariance * np.outer(factors, factors)
    return T, covariance, warnings


def _parse_date(entries: Mapping[str, object], path: str | os.PathLike[str]) -> str:
    date = entries.get("calibrationDate", "")
    if not isinstance(date, str):
        raise InputError(f"calibrationDate must be a string, got {date!r}", path)
    return date.rstrip("\n")


def _parse_rms(entries: Mapping[str, object], path: str | os.PathLike[str]) -> float | None:
    if "rms" not in entries:
        return None
    rms = entries["rms"]
    if isinstance(rms, bool) or not isinstance(rms, (int, float)) or not (math.isfinite(rms) and rms >= 0):
        raise InputError(f"rms must be a finite non-negative number, got {rms!r}", path)
    return float(rms)


_RING_KEY = "lidarRingRangeOffsets"


def _parse_ring_offsets(
    entries: Mapping[str, object], path: str | os.PathLike[str]
) -> RingRangeOffsets | None:
    if _RING_KEY not in entries:
        return None
    value = entries[_RING_KEY]
    if not isinstance(value, dict):
        raise InputError(f"{_RING_KEY} must be a map, got {type(value).__name__}", path)
    lists: dict[str, npt.NDArray[Any]] = {}
    for key in ("elevationsDeg", "offsetsM", "stdM", "points"):
        item = value.get(key)
        array = np.asarray(item) if isinstance(item, list) else np.zeros(0)
        if item is None or not isinstance(item, list) or array.ndim != 1 or array.dtype.kind not in "iuf":
            raise InputError(f"{_RING_KEY}.{key} must be a list of numbers, got {item!r}", path)
        lists[key] = array
    gauge = value.get("gauge", "")
    if not isinstance(gauge, str):
        raise InputError(f"{_RING_KEY}.gauge must be a string, got {gauge!r}", path)
    if lists["points"].dtype.kind not in "iu":
        raise InputError(f"{_RING_KEY}.points must be integers", path)
    try:
        return RingRangeOffsets(
            lists["elevationsDeg"], lists["offsetsM"], lists["stdM"], lists["points"], gauge
        )
    except ValueError as err:
        raise InputError(f"{_RING_KEY}: {err}", path) from err


def read_intrinsics(path: str | os.PathLike[str], *, allow_missing_dist: bool = False) -> Intrinsics:
    """Read the camera intrinsics of ``thermal_intrinsics.yml`` (or of a ``calibration_file.yml``).

    Parameters
    ----------
    path
        OpenCV YAML file with ``cameraMatrix`` and ``distCoeffs``.
    allow_missing_dist
        Accept a file without ``distCoeffs`` (the seed's ``initial_intrinsics.yml``) and
        return zero distortion.

    Raises
    ------
    InputError
        Unreadable or malformed file, a missing key, a wrong shape, non-finite numbers.
    """
    return _parse_intrinsics(read_opencv_yaml(path), path, allow_missing_dist=allow_missing_dist)


def read_calibration(path: str | os.PathLike[str]) -> CalibrationFile:
    """Read ``calibration_file.yml`` (``T_cam_lidar`` is ``None`` for a ``thermal_intrinsics.yml``).

    Repairs are logged as WARNINGs and listed in :attr:`CalibrationFile.warnings` (see the
    module docstring); the returned ``T_cam_lidar`` always holds a proper rotation and a
    translation in metres.

    Raises
    ------
    InputError
        Unreadable or malformed file, a missing key, a wrong shape, non-finite numbers, an
        unknown ``translationUnit`` or ``distortionModel``, a rotation block far from any rotation.
    """
    entries = read_opencv_yaml(path)
    intrinsics = _parse_intrinsics(entries, path)
    T, covariance, warnings = _parse_extrinsics(entries, path)
    for warning in warnings:
        logger.warning("%s", warning)
    extra = {key: value for key, value in entries.items() if key not in KNOWN_KEYS}
    return CalibrationFile(
        intrinsics=intrinsics,
        T_cam_lidar=T,
        date=_parse_date(entries, path),
        rms=_parse_rms(entries, path),
        covariance=covariance,
        ring_offsets=_parse_ring_offsets(entries, path),
        extra=extra,
        warnings=tuple(warnings),
    )


def _entries(calib: CalibrationFile) -> dict[str, Any]:
    intrinsics = calib.intrinsics
    date = calib.date or time.asctime()
    entries: dict[str, Any] = {
        "calibrationDate": date,
        "cameraMatrix": np.asarray(intrinsics.K, dtype=np.float64),
        "distCoeffs": np.asarray(intrinsics.dist, dtype=np.float64).reshape(-1, 1),
    }
    if calib.T_cam_lidar is not None:
        entries["extrinsicRotTrans"] = np.asarray(calib.T_cam_lidar[:3, :4], dtype=np.float64)
    if intrinsics.width > 0 and intrinsics.height > 0:
        entries["imageSize"] = [intrinsics.width, intrinsics.height]
    entries["distortionModel"] = intrinsics.model
    if calib.rms is not None:
        entries["rms"] = float(calib.rms)
    if calib.T_cam_lidar is not None:
        entries["translationUnit"] = "m"
    if calib.covariance is not None:
        entries["extrinsicCovariance"] = np.asarray(calib.covariance, dtype=np.float64)
    if calib.ring_offsets is not None:
        rings = calib.ring_offsets
        entries[_RING_KEY] = {
            "elevationsDeg": [float(v) for v in rings.elevations_deg],
            "offsetsM": [float(v) for v in rings.offsets_m],
            "stdM": [float(v) for v in rings.std_m],
            "points": [int(v) for v in rings.points],
            "gauge": rings.gauge,
        }
    entries.update(calib.extra)
    return entries


def write_calibration(path: str | os.PathLike[str], calib: CalibrationFile) -> None:
    """Write ``calibration_file.yml`` in the seed's layout plus the extra keys, atomically.

    ``extrinsicRotTrans`` is written only when ``calib.T_cam_lidar`` is set (then with
    ``translationUnit: m``); an empty ``calib.date`` is replaced by the current local time.
    """
    write_opencv_yaml(path, _entries(calib))


def write_intrinsics(
    path: str | os.PathLike[str],
    intrinsics: Intrinsics,
    *,
    rms: float | None = None,
    extra: Mapping[str, object] | None = None,
    date: str | None = None,
) -> None:
    """Write ``thermal_intrinsics.yml``: date, ``cameraMatrix``, ``distCoeffs`` and the extra keys.

    Parameters
    ----------
    path
        Target file, replaced atomically.
    intrinsics
        What to store; ``imageSize`` is written when the size is known.
    rms
        Reprojection RMS in pixels.
    extra
        Further keys (see :func:`write_opencv_yaml` for the value types).
    date
        ``asctime``-style date; ``None`` means now.
    """
    calib = CalibrationFile(intrinsics=intrinsics, date=date or "", rms=rms, extra=dict(extra or {}))
    write_calibration(path, calib)
