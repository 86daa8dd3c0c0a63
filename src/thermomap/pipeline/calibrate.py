"""The extrinsic calibration stage: from calibration pairs (in memory or a dataset folder) to a :class:`Calibration`.

:func:`calibrate` takes what :func:`thermomap.acquire` returned, a dataset folder read back
(:func:`thermomap.acquisition.dataset.read_dataset`) or its path, or the pairs themselves, and returns a
:class:`~thermomap.pipeline.calibration.Calibration` holding the solve. :func:`save_calibration` writes
``calibration_file.yml``, the ROS launch snippet beside it and overlays of LiDAR points on a few pairs'
images.
"""

from __future__ import annotations

import glob
import logging
import math
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from thermomap.acquisition import Acquisition, PosePair
from thermomap.acquisition.dataset import Dataset, read_dataset
from thermomap.calib import PosePlanes, calibrate_pairs, covariance_rotvec_translation
from thermomap.calib.dataset_solve import min_pairs_needed
from thermomap.camera import Intrinsics
from thermomap.errors import InputError
from thermomap.io.atomic import atomic_write_text
from thermomap.io.calibration_file import RingRangeOffsets
from thermomap.limits import check_output_path
from thermomap.pipeline.calibration import Calibration
from thermomap.report.overlay import overlay_points, overlay_range_m, write_overlay
from thermomap.types import PointCloud

__all__ = [
    "CalibrationInput",
    "SavedCalibration",
    "calibrate",
    "check_calibration_out",
    "pose_planes",
    "save_calibration",
]

logger = logging.getLogger(__name__)

CalibrationInput = Acquisition | Dataset | Sequence[PosePlanes] | str | os.PathLike[str]
"""What :func:`calibrate` takes: an acquisition, a dataset (or its folder), or the pairs' planes."""


def pose_planes(pose: PosePair) -> PosePlanes:
    """The calibration input of one acquired pair: its camera planes and the LiDAR points on them.

    The same numbers as the pair's files in a dataset folder give when read back (a plane σ that is not
    positive is unknown, NaN).
    """
    view = pose.view
    sigma_m = [float(s) or math.nan for s in view.pose.sigma_cam_m]
    sigma_rad = [float(s) or math.nan for s in view.pose.sigma_cam_rad]
    rings = None if pose.point_ring is None else tuple(r.astype(np.intp) for r in pose.point_ring)
    return PosePlanes(
        pose.pair_id,
        np.array([plane.normal for plane in view.planes_cam], dtype=np.float64),
        np.array([plane.distance for plane in view.planes_cam], dtype=np.float64),
        tuple(np.asarray(p, dtype=np.float64) for p in pose.points_lidar),
        np.array(sigma_m),
        np.array(sigma_rad),
        rings=rings,
    )


@dataclass(frozen=True)
class _Pairs:
    planes: list[PosePlanes]
    origin: str
    frames: dict[str, object]
    intrinsics: Intrinsics


def _pairs_of(data: CalibrationInput, intrinsics: Intrinsics | None) -> _Pairs:
    if isinstance(data, (str, os.PathLike)):
        data = read_dataset(data)
    if isinstance(data, Dataset):
        if not data.pairs:
            raise InputError(
                f"the dataset holds no calibration pairs (rejected: {data.rejection_summary()})", data.root
            )
        skipped = [p.pair_id for p in data.pairs if p.status == "rejected"]
        usable = data.usable_pairs
        if not usable:
            raise InputError(
                f"every calibration pair was rejected in review ({', '.join(skipped)})", data.root
            )
        source = data.manifest.get("source") or {}
        return _Pairs([p.planes for p in usable], str(data.root), dict(source), data.intrinsics)
    if isinstance(data, Acquisition):
        if not data.poses:
            raise InputError(f"no valid calibration pair: {data.summary()}", str(data.source.get("path", "")))
        origin = str(data.source.get("path", "acquisition"))
        return _Pairs([pose_planes(p) for p in data.poses], origin, dict(data.source), data.intrinsics)
    planes = list(data)
    if not planes:
        raise InputError("no calibration pairs to calibrate from")
    if intrinsics is None:
        raise InputError("calibrating from bare pairs needs the camera's intrinsics (intrinsics=...)")
    return _Pairs(planes, "pairs", {}, intrinsics)


def calibrate(
    data: CalibrationInput,
    *,
    ring_offsets: bool = False,
    leave_one_out: bool = False,
    camera_sigmas: bool = False,
    parent_frame: str | None = None,
    child_frame: str | None = None,
    intrinsics: Intrinsics | None = None,
) -> Calibration:
    """The LiDAR → camera extrinsic of a set of calibration pairs.

    Parameters
    ----------
    data
        An :class:`~thermomap.acquisition.Acquisition`, a dataset folder (path or
        :class:`~thermomap.acquisition.dataset.Dataset`; pairs rejected in review are skipped), or a
        sequence of :class:`~thermomap.calib.dataset_solve.PosePlanes` (then give ``intrinsics``).
    ring_offsets
        Also estimate one range offset per laser ring (:mod:`thermomap.calib.ring_offsets`).
    leave_one_out
        Re-solve with each pair left out and report the spread.
    camera_sigmas
        Trust the camera planes' PnP standard deviations alone (default: per-plane floors with a common
        camera-plane error estimated from the residuals on top).
    parent_frame, child_frame
        LiDAR and camera frame ids (default: the recording's, else ``velodyne`` / ``thermal_camera``).
    intrinsics
        The camera, for bare pairs (an acquisition or dataset carries its own).

    Returns
    -------
    Calibration
        With :attr:`~Calibration.solution` (residuals, σ, leave-one-out, weakest direction).

    Raises
    ------
    InputError
        No usable pair, fewer pairs than the calibration needs; ring offsets asked for and the rings unknown.
    CalibrationError, DegenerateError
        Too few pairs, no convergence, or a pose set that leaves a direction undetermined (named).
    """
    pairs = _pairs_of(data, intrinsics)
    need = min_pairs_needed(max(p.num_planes for p in pairs.planes)) if pairs.planes else 1
    if len(pairs.planes) < need:  # too few poses recorded: bad input (exit 2), not a failed solve
        raise InputError(
            f"{len(pairs.planes)} usable pair(s) cannot constrain the calibration; need at least {need} "
            "(record more target poses)",
            pairs.origin,
        )
    solution = calibrate_pairs(
        pairs.planes,
        with_leave_one_out=leave_one_out,
        use_camera_sigmas=camera_sigmas,
        ring_offsets=ring_offsets,
    )
    result = solution.result
    provenance: dict[str, object] = {
        "pointToPlaneRmsM": float(result.rms_m),
        "stdRotationDeg": [float(v) for v in result.std_rotation_deg],
        "stdTranslationM": [float(v) for v in result.std_translation_m],
        "covarianceConvention": "(wx, wy, wz, tx, ty, tz): R_true = exp(w) R (camera frame), t in translationUnit",
        "pairs": len(pairs.planes),
        "dataset": pairs.origin,
        "parentFrame": parent_frame or str(pairs.frames.get("cloud_frame_id") or "velodyne"),
        "childFrame": child_frame or str(pairs.frames.get("image_frame_id") or "thermal_camera"),
    }
    if solution.loo is not None:
        provenance["leaveOneOutStdRotationDeg"] = [float(v) for v in solution.loo.std_rotation_deg]
        provenance["leaveOneOutStdTranslationM"] = [float(v) for v in solution.loo.std_translation_m]
    rings = None
    if solution.ring_offsets is not None:
        offsets = solution.ring_offsets.offsets
        rings = RingRangeOffsets(
            offsets.elevations_deg, offsets.offsets_m, offsets.std_m, offsets.counts, offsets.gauge_text()
        )
        provenance["pointToPlaneRmsWithoutRingOffsetsM"] = solution.ring_offsets.rms_before_m
    return Calibration(
        intrinsics=pairs.intrinsics,
        T_cam_lidar=result.T_cam_lidar,
        covariance=covariance_rotvec_translation(result),
        ring_offsets=rings,
        provenance=provenance,
        solution=solution,
    )


@dataclass(frozen=True)
class SavedCalibration:
    """What :func:`save_calibration` wrote."""

    calibration_file: Path
    launch_file: Path
    overlays: tuple[Path, ...]


def _spread(count: int, n: int) -> list[int]:
    """``n`` indices spread evenly over ``range(count)``."""
    if n <= 0 or count == 0:
        return []
    if n >= count:
        return list(range(count))
    return sorted({round(i * (count - 1) / (n - 1)) for i in range(n)}) if n > 1 else [count // 2]


def check_calibration_out(out: str | os.PathLike[str], overwrite: bool = False) -> Path:
    """``out`` as a path if a calibration file can be written there.

    A ``.yml`` name, not a folder; neither it nor the ``.launch`` and overlays beside it may exist unless ``overwrite``
    (the one rule of every verb: an existing output is refused unless ``--overwrite``).
    """
    path = check_output_path(out)
    if path.suffix.lower() not in (".yml", ".yaml"):
        raise InputError("--out must be a .yml file (calibration_file.yml)", path)
    if path.is_dir():
        raise InputError("is a folder; give the calibration file's name (calibration_file.yml)", path)
    if not overwrite:
        overlays = (
            sorted(path.parent.glob(f"{glob.escape(path.stem)}_overlay_*.png"))
            if path.parent.is_dir()
            else []
        )
        for existing in (path, path.with_suffix(".launch"), *overlays):
            if existing.exists():
                raise InputError("exists already (choose another --out, or give --overwrite)", existing)
    return path


def save_calibration(
    calibration: Calibration,
    out: str | os.PathLike[str],
    dataset: Dataset | None = None,
    *,
    overlays: int = 3,
    overwrite: bool = False,
) -> SavedCalibration:
    """Write ``calibration_file.yml``, ``<name>.launch`` beside it and ``overlays`` overlay pictures.

    The launch snippet runs a ``static_transform_publisher`` with the camera's pose in the LiDAR frame;
    the overlays (``<name>_overlay_<pair>.png``) show the LiDAR points of pairs spread over ``dataset``
    projected with the calibration (corrected for its ring offsets), coloured by range. The calibration
    file is written first: a failure after it never leaves a half-written file.

    Raises
    ------
    InputError
        ``out`` is no ``.yml`` name, or it or its ``.launch`` exists and ``overwrite`` is false.
    """
    path = check_calibration_out(out, overwrite)
    calibration.save(path)
    launch = path.with_suffix(".launch")
    atomic_write_text(launch, calibration.static_transform().launch_xml())
    written: list[Path] = []
    if dataset is not None and overlays > 0:
        written = _write_overlays(calibration, path, dataset, overlays)
    return SavedCalibration(path, launch, tuple(written))


def _write_overlays(calibration: Calibration, out: Path, dataset: Dataset, count: int) -> list[Path]:
    pairs = dataset.usable_pairs
    T = calibration.extrinsic("an overlay")
    written = []
    for k in _spread(len(pairs), count):
        pair = pairs[k]
        scan = pair.read_scan()
        if scan is None:
            ring_fields: dict[str, npt.NDArray[Any]] = {}
            if pair.planes.rings is not None:
                ring_fields["ring"] = np.concatenate(pair.planes.rings)
            scan = PointCloud(np.vstack(pair.planes.points_lidar), ring_fields)
        image = pair.read_image()
        if image.width != calibration.intrinsics.width or image.height != calibration.intrinsics.height:
            continue
        try:
            points = calibration.lidar_points(scan, pair.scan or dataset.root).points
        except InputError as err:  # the file is written already; an overlay is no reason to fail
            logger.warning("overlay of pair %s without ring offsets: %s", pair.pair_id, err)
            points = scan.points
        range_m = overlay_range_m(points, T, calibration.intrinsics)
        picture = overlay_points(image.image, points, T, calibration.intrinsics, range_m=range_m)
        path = out.with_name(f"{out.stem}_overlay_{pair.pair_id}.png")
        title = f"pair {pair.pair_id}: LiDAR points projected with the calibration, coloured by range"
        write_overlay(path, picture, range_m=range_m, title=title)
        written.append(path)
    return written
