"""Writing a simulated scenario: bag(s), ``target.yml``, ground truth and true calibration files.

A scenario collects its messages in a :class:`Recording` and :func:`write_recording` writes the
whole output folder atomically (a temporary folder renamed at the end), so an interrupted run
leaves nothing half-written.

Output folder layout::

    DIR/
      <scenario>.bag              ROS 1 bag on the contract's topics
      <scenario>_ros2/            ROS 2 bag (mcap storage), with --ros2
      target.yml                  the target the scenario used (calibration scenarios)
      ground_truth.yml            scalar truth and per-pose truth, human-readable
      ground_truth.npz            per-frame arrays (stamps, flags, poses, truth images)
      true_intrinsics.yml         the camera's true intrinsics (contract format)
      true_calibration.yml        true intrinsics + true extrinsicRotTrans (contract format)
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
import yaml

from thermomap._version import __version__
from thermomap.io.atomic import atomic_dir
from thermomap.io.bags import BagWriter
from thermomap.io.calibration_file import CalibrationFile, write_calibration, write_intrinsics
from thermomap.io.ros_messages import TransformRecord
from thermomap.radiometry import constants_to_dict
from thermomap.sim.rig import Rig
from thermomap.targets import Target, save_target
from thermomap.topics import DEFAULT_CLOUD_TOPIC, DEFAULT_IMAGE_TOPIC
from thermomap.types import PointCloud, ThermalFrame

__all__ = ["Recording", "write_recording"]

# What the drivers add between acquisition and the bag's receive time.
IMAGE_LATENCY_NS = 12_000_000
CLOUD_LATENCY_NS = 25_000_000


@dataclass
class Recording:
    """Everything a scenario produced, in memory, before it is written."""

    scenario: str
    seed: int
    rig: Rig
    images: list[ThermalFrame] = field(default_factory=list)
    clouds: list[PointCloud] = field(default_factory=list)
    transforms: list[tuple[int, list[TransformRecord]]] = field(default_factory=list)
    static_transforms: list[TransformRecord] = field(default_factory=list)
    target: Target | None = None
    truth: dict[str, Any] = field(default_factory=dict)
    arrays: dict[str, npt.NDArray[Any]] = field(default_factory=dict)
    camera_only: bool = False


def _plain(value: Any) -> Any:
    """Turn numpy values into YAML-friendly Python values."""
    if isinstance(value, np.ndarray):
        return _plain(value.tolist())
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, Mapping):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_plain(v) for v in value]
    return value


class _TruthDumper(yaml.SafeDumper):
    """Block style for mappings, flow style for lists of numbers (matrix rows stay on one line)."""


def _represent_list(dumper: yaml.SafeDumper, data: list[Any]) -> yaml.Node:
    flow = all(not isinstance(v, dict | list) for v in data) or all(
        isinstance(v, list) and all(not isinstance(x, dict | list) for x in v) for v in data
    )
    return dumper.represent_sequence("tag:yaml.org,2002:seq", data, flow_style=flow and len(data) > 0)


_TruthDumper.add_representer(list, _represent_list)


def _truth_header(rec: Recording) -> dict[str, Any]:
    intr = rec.rig.intrinsics
    return {
        "scenario": rec.scenario,
        "seed": rec.seed,
        "generator": f"thermomap {__version__}",
        "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        "frames": {"camera": rec.rig.image_frame_id, "lidar": rec.rig.cloud_frame_id},
        "topics": {"image": DEFAULT_IMAGE_TOPIC, "cloud": None if rec.camera_only else DEFAULT_CLOUD_TOPIC},
        "T_cam_lidar": rec.rig.T_cam_lidar.matrix,
        "intrinsics": {
            "model": intr.model,
            "K": intr.K,
            "dist": intr.dist,
            "width": intr.width,
            "height": intr.height,
        },
        "camera": {
            "kelvin_per_count": rec.rig.kelvin_per_count,
            "netd_k": rec.rig.netd_k,
            "blur_sigma_px": rec.rig.blur_sigma_px,
            "supersample": rec.rig.supersample,
            "planck_constants": constants_to_dict(rec.rig.constants),
        },
        "clock": {
            "image_rate_hz": rec.rig.clock.image_rate_hz,
            "cloud_rate_hz": rec.rig.clock.cloud_rate_hz,
            "cloud_offset_ns": rec.rig.clock.cloud_offset_ns,
            "jitter_ns": rec.rig.clock.jitter_ns,
            "image_latency_ns": IMAGE_LATENCY_NS,
            "cloud_latency_ns": CLOUD_LATENCY_NS,
        },
        "counts": {"images": len(rec.images), "clouds": len(rec.clouds)},
    }


def _write_bag(path: Path, rec: Recording, storage: str) -> None:
    with BagWriter(path, storage=storage) as bag:  # type: ignore[arg-type]
        if rec.static_transforms:
            bag.write_transforms(
                rec.images[0].stamp_ns if rec.images else 0, rec.static_transforms, static=True
            )
        for frame in rec.images:
            bag.write_image(DEFAULT_IMAGE_TOPIC, frame, receive_ns=frame.stamp_ns + IMAGE_LATENCY_NS)
        for cloud in rec.clouds:
            bag.write_cloud(DEFAULT_CLOUD_TOPIC, cloud, receive_ns=cloud.stamp_ns + CLOUD_LATENCY_NS)
        for stamp_ns, records in rec.transforms:
            bag.write_transforms(stamp_ns, records)


def write_recording(
    rec: Recording,
    out_dir: str | Path,
    *,
    ros2: bool = False,
    overwrite: bool = False,
    progress: Callable[[str], None] | None = None,
) -> Path:
    """Write the scenario's output folder atomically and return its path.

    Raises
    ------
    FileExistsError
        ``out_dir`` exists and ``overwrite`` is False.
    """
    out = Path(out_dir)
    if out.exists() and not overwrite:
        raise FileExistsError(None, "exists already", str(out))
    # One temporary folder of this run; an existing out_dir is replaced only with overwrite, and only once
    # the new one is complete. Two runs racing on one out_dir: one wins, the other gets FileExistsError.
    with atomic_dir(out, overwrite=overwrite) as tmp:
        if progress:
            progress("writing bag")
        _write_bag(tmp / f"{rec.scenario}.bag", rec, "ros1")
        if ros2:
            _write_bag(tmp / f"{rec.scenario}_ros2", rec, "mcap")
        if rec.target is not None:
            save_target(tmp / "target.yml", rec.target)
        truth = {**_truth_header(rec), **rec.truth}
        (tmp / "ground_truth.yml").write_text(
            "# Ground truth of a thermomap simulation; arrays are in ground_truth.npz (see docs/simulator.md)\n"
            + yaml.dump(_plain(truth), Dumper=_TruthDumper, sort_keys=False, width=200),
            encoding="utf-8",
        )
        np.savez_compressed(tmp / "ground_truth.npz", allow_pickle=False, **rec.arrays)
        write_intrinsics(
            tmp / "true_intrinsics.yml", rec.rig.intrinsics, extra={"source": "simulation truth"}
        )
        write_calibration(
            tmp / "true_calibration.yml",
            CalibrationFile(
                rec.rig.intrinsics, rec.rig.T_cam_lidar.matrix, extra={"source": "simulation truth"}
            ),
        )
    return out
