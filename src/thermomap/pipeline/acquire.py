"""The acquisition stage: valid calibration pairs from a recording, in memory, and their dataset folder.

:func:`acquire` opens a bag or a folder of image/cloud pairs, synchronises clouds and images, rejects
motion, finds the target's planes in each scan and its pattern in each image, and keeps one calibration
pair per static pose (:func:`thermomap.acquisition.acquire`). What it returns can go straight to
:func:`thermomap.calibrate`; :func:`save_dataset` writes the dataset folder
``<out>/<YYYY-MM-DD_HH-MM-SS>/`` (``pointclouds/``, ``pattern_points/``, ``raw_images/``, ``dataset.yml``)
that ``thermomap verify`` and ``thermomap calibrate`` read.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable
from pathlib import Path
from typing import Literal

from thermomap.acquisition import AcquireOptions, Acquisition, open_source
from thermomap.acquisition import acquire as acquire_pairs
from thermomap.acquisition.dataset import write_dataset
from thermomap.acquisition.sources import BagSource, load_intrinsics
from thermomap.acquisition.sync import MAX_DT_NS_LIMIT
from thermomap.camera import Intrinsics
from thermomap.errors import InputError
from thermomap.limits import MAX_SEED, check_count
from thermomap.pipeline.calibration import Calibration, CalibrationLike, as_calibration
from thermomap.targets import PlateTarget, Target, TrihedronTarget, load_target_as
from thermomap.topics import DEFAULT_CLOUD_TOPIC, DEFAULT_IMAGE_TOPIC
from thermomap.types import DEFAULT_KELVIN_PER_COUNT

__all__ = ["acquire", "save_dataset"]

PathLike = str | os.PathLike[str]


def acquire(
    source: PathLike,
    target: Target | PathLike,
    intrinsics: Intrinsics | Calibration | PathLike,
    *,
    max_dt_ns: int = 20_000_000,
    per_scan: bool = False,
    plate_points: Literal["inner", "inliers"] = "inner",
    max_baseline_m: float = 0.5,
    prior: CalibrationLike | None = None,
    image_topic: str = DEFAULT_IMAGE_TOPIC,
    cloud_topic: str = DEFAULT_CLOUD_TOPIC,
    cloud_suffix: str | None = None,
    kelvin_per_count: float = DEFAULT_KELVIN_PER_COUNT,
    seed: int = 0,
    progress: Callable[[int, int], None] | None = None,
) -> Acquisition:
    """Find the valid calibration pairs of a recording.

    Parameters
    ----------
    source
        A ``.bag`` file, a ROS 2 bag folder, or a folder of image/cloud files paired by name or time stamp.
    target
        The target (``target.yml``, a plate or a trihedron).
    intrinsics
        The camera: ``thermal_intrinsics.yml``, a ROS camera_info YAML, :class:`~thermomap.camera.Intrinsics`
        or a :class:`~thermomap.pipeline.calibration.Calibration`.
    max_dt_ns
        Largest time difference between a cloud and its image (default 20 ms).
    per_scan
        One pair per valid scan instead of one per static pose (all its scans and its mean image).
    plate_points
        Plate points kept: ``inner`` (away from mixed edge returns) or ``inliers``.
    max_baseline_m
        Largest distance between the two sensors, metres (identifies the target).
    prior
        A rough calibration whose rotation decides trihedron face correspondences.
    image_topic, cloud_topic, cloud_suffix, kelvin_per_count
        Bags: the topics; folders: what cloud file names add to the image name; the scale of mono16 counts.
    seed
        Random seed of the plane segmentation.
    progress
        ``progress(done, total)`` over the recording.

    Returns
    -------
    Acquisition
        Every synchronised pair with what became of it, and the calibration pairs.

    Raises
    ------
    InputError
        Bad options, source, target or intrinsics; no valid pair.
    """
    if not (0 < max_dt_ns <= MAX_DT_NS_LIMIT):
        raise InputError(
            f"--max-dt-ms must be in (0, {MAX_DT_NS_LIMIT / 1e6:g}] milliseconds, got {max_dt_ns / 1e6:g}"
        )
    if not (math.isfinite(max_baseline_m) and max_baseline_m > 0):
        raise InputError(f"--max-baseline-m must be a positive number, got {max_baseline_m:g}")
    if not (math.isfinite(kelvin_per_count) and kelvin_per_count > 0):
        raise InputError(f"--kelvin-per-count must be a positive number, got {kelvin_per_count:g}")
    check_count("--seed", seed, 0, MAX_SEED)
    plate_or_trihedron = load_target_as(
        target, (PlateTarget, TrihedronTarget), "acquire needs a plate or trihedron"
    )
    if isinstance(intrinsics, Calibration):
        camera = intrinsics.intrinsics
    elif isinstance(intrinsics, Intrinsics):
        camera = intrinsics
    else:
        camera = load_intrinsics(intrinsics)
    T_guess = None if prior is None else as_calibration(prior).extrinsic("--prior")
    recording = open_source(
        source,
        image_topic=image_topic,
        cloud_topic=cloud_topic,
        cloud_suffix=cloud_suffix,
        max_dt_ns=max_dt_ns,
        kelvin_per_count=kelvin_per_count,
    )
    options = AcquireOptions(
        max_dt_ns=max_dt_ns,
        aggregate=not per_scan,
        max_baseline_m=max_baseline_m,
        plate_points=plate_points,
        T_guess=T_guess,
        seed=seed,
    )
    total = recording.cloud_count if isinstance(recording, BagSource) else len(recording.pairs)
    result = acquire_pairs(
        recording, plate_or_trihedron, camera, options, progress=progress, total_clouds=total
    )
    if not result.poses:
        raise InputError(f"no valid pair: {result.summary()}", source)
    return result


def save_dataset(acquisition: Acquisition, out: PathLike, *, folder_name: str | None = None) -> Path:
    """Write the dataset folder of an acquisition into ``out`` (created if needed), atomically.

    The recording is opened again (as :attr:`Acquisition.source` describes it) to copy each pair's whole
    reference scan beside its plane points.

    Returns
    -------
    Path
        The dataset folder, ``<out>/<YYYY-MM-DD_HH-MM-SS>`` (or ``<out>/<folder_name>``).
    """
    described = acquisition.source
    path = described.get("path")
    recording = None
    if isinstance(path, str) and Path(path).exists():
        recording = open_source(
            path,
            image_topic=str(described.get("image_topic", DEFAULT_IMAGE_TOPIC)),
            cloud_topic=str(described.get("cloud_topic", DEFAULT_CLOUD_TOPIC)),
            cloud_suffix=_optional_str(described.get("cloud_suffix")),
            max_dt_ns=acquisition.options.max_dt_ns,
            kelvin_per_count=_number(described.get("kelvin_per_count"), DEFAULT_KELVIN_PER_COUNT),
        )
    return write_dataset(acquisition, out, recording, folder_name=folder_name)


def _optional_str(value: object) -> str | None:
    return None if value is None else str(value)


def _number(value: object, default: float) -> float:
    return float(value) if isinstance(value, (int, float)) else default
