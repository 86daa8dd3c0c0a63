"""The dataset folder of valid pairs (contract): written by ``thermomap acquire``, read by ``thermomap calibrate``.

Layout (file formats in ``docs/acquisition.md``)::

    <out>/<YYYY-MM-DD_HH-MM-SS>/
      dataset.yml                      manifest: source, target, intrinsics, options, every pair's status
      target.yml                       the target (contract format)
      thermal_intrinsics.yml           the camera (contract format)
      pointclouds/<id>_plane<j>.pcd    LiDAR points on plane j (x y z scan [ring]), binary PCD
      pointclouds/<id>_scan.pcd        the whole reference scan of the pair, for checks and overlays
      pattern_points/<id>.yml          image points, object points, camera-frame plane equations
      raw_images/<id>.png              one frame as received (16-bit PNG for mono16)
      raw_images/<id>_mean.tiff        the mean of the pose's still frames, kelvin (radiometric frames only)

The folder is written atomically: it appears complete or not at all.
"""

from __future__ import annotations

import logging
import math
import os
import re
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
import yaml

from thermomap._version import __version__
from thermomap.acquisition.results import Acquisition, PosePair
from thermomap.acquisition.sources import RecordingSource
from thermomap.calib.dataset_solve import PosePlanes
from thermomap.camera import Intrinsics
from thermomap.errors import InputError
from thermomap.io.atomic import atomic_dir
from thermomap.io.calibration_file import write_intrinsics
from thermomap.io.clouds import read_cloud, write_cloud
from thermomap.io.images import read_image, write_image, write_png8
from thermomap.limits import check_yaml_depth
from thermomap.mapping.colormap import colorize, unpack_rgb
from thermomap.targets import Target, save_target, target_from_dict, target_to_dict
from thermomap.types import PointCloud, ThermalFrame, ring_numbers

__all__ = ["DATASET_FORMAT", "Dataset", "DatasetPair", "find_dataset", "read_dataset", "write_dataset"]

logger = logging.getLogger(__name__)

DATASET_FORMAT = "thermomap-dataset 1"
MANIFEST = "dataset.yml"
FloatArray = npt.NDArray[np.float64]


def _plain(value: Any) -> Any:
    if isinstance(value, np.ndarray):
        return _plain(value.tolist())
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, dict):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_plain(v) for v in value]
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


class _Dumper(yaml.SafeDumper):
    """Block mappings; flow lists of scalars (matrix rows stay on one line)."""


def _represent_list(dumper: yaml.SafeDumper, data: list[Any]) -> yaml.Node:
    flow = bool(data) and all(not isinstance(v, dict | list) for v in data)
    return dumper.represent_sequence("tag:yaml.org,2002:seq", data, flow_style=flow)


_Dumper.add_representer(list, _represent_list)


def _dump(data: dict[str, Any]) -> str:
    return yaml.dump(_plain(data), Dumper=_Dumper, sort_keys=False, width=120, allow_unicode=True)


def _intrinsics_dict(intr: Intrinsics) -> dict[str, Any]:
    return {"model": intr.model, "K": intr.K, "dist": intr.dist, "width": intr.width, "height": intr.height}


def _options_dict(acq: Acquisition) -> dict[str, Any]:
    o = acq.options
    return {
        "max_dt_ns": o.max_dt_ns,
        "aggregate": o.aggregate,
        "match": {"angle_deg": o.match.angle_deg, "offset_m": o.match.offset_m, "shift_m": o.match.shift_m},
        "max_baseline_m": o.max_baseline_m,
        "max_incidence_deg": o.max_incidence_deg,
        "max_changed_fraction": o.max_changed_fraction,
        "motion_margin_ns": o.motion_margin_ns,
        "plate_points": o.plate_points,
        "seed": o.seed,
    }


def _pattern_dict(pose: PosePair) -> dict[str, Any]:
    view = pose.view
    return {
        "pair_id": pose.pair_id,
        "images_averaged": len(pose.image_indices),
        "image_indices": list(pose.image_indices),
        "reprojection_rms_px": view.reprojection_rms_px,
        "T_cam_target": view.pose.T_cam_target.matrix,
        "roi_px": list(view.roi_px),
        "image_points_px": view.image_points_px,
        "object_points_m": view.object_points_m,
        "point_plane": view.face_of_point,
        "planes_cam": [
            {
                "plane": j,
                "normal": plane.normal,
                "distance_m": plane.distance,
                "sigma_m": view.pose.sigma_cam_m[j],
                "sigma_rad": view.pose.sigma_cam_rad[j],
            }
            for j, plane in enumerate(view.planes_cam)
        ],
    }


def false_colour(kelvin: npt.ArrayLike) -> npt.NDArray[np.uint8]:
    """(H, W, 3) RGB picture of a frame in kelvin, inferno over its 1st-99th percentiles (NaN grey)."""
    image = np.asarray(kelvin, dtype=np.float64)
    rgb, _ = colorize(image.reshape(-1))
    return unpack_rgb(rgb).reshape(*image.shape, 3)


def _mean_frame(pose: PosePair) -> ThermalFrame | None:
    """The mean image as a 32FC1 kelvin frame (radiometric frames only)."""
    if pose.mean_image is None or not pose.image.is_radiometric:
        return None
    scale = pose.image.kelvin_per_count if pose.image.encoding == "mono16" else 1.0
    kelvin = (pose.mean_image * scale).astype(np.float32)
    return ThermalFrame(kelvin, "32FC1", pose.image.stamp_ns, pose.image.frame_id)


def _new_folder(out_root: Path) -> Path:
    stamp = time.strftime("%Y-%m-%d_%H-%M-%S")
    candidate = out_root / stamp
    n = 2
    while candidate.exists():
        candidate = out_root / f"{stamp}_{n}"
        n += 1
    return candidate


def write_dataset(
    acq: Acquisition,
    out_root: str | os.PathLike[str],
    source: RecordingSource | None = None,
    *,
    folder_name: str | None = None,
) -> Path:
    """Write the dataset folder ``<out_root>/<YYYY-MM-DD_HH-MM-SS>/`` of an acquisition, atomically.

    Parameters
    ----------
    acq
        The acquisition (its calibration pairs may be empty: the manifest still records every rejection).
    out_root
        The folder to create the dataset in (created if needed).
    source
        The source, to fetch each pair's whole reference scan (``pointclouds/<id>_scan.pcd``); without it
        no scan is written.
    folder_name
        The dataset folder's name instead of the current local time.

    Returns
    -------
    Path
        The dataset folder.
    """
    root = Path(out_root)
    root.mkdir(parents=True, exist_ok=True)
    target_dir = root / folder_name if folder_name else _new_folder(root)
    scans: dict[int, PointCloud] = {}
    if source is not None:
        scans = dict(source.clouds_at({p.reference_cloud_index for p in acq.poses}))
    with atomic_dir(target_dir) as tmp:
        for sub in ("pointclouds", "pattern_points", "raw_images"):
            (tmp / sub).mkdir()
        save_target(tmp / "target.yml", acq.target)
        write_intrinsics(
            tmp / "thermal_intrinsics.yml", acq.intrinsics, extra={"source": "thermomap acquire"}
        )
        entries = []
        for pose in acq.poses:
            entries.append(_write_pose(tmp, pose, scans.get(pose.reference_cloud_index)))
        manifest = {
            "format": DATASET_FORMAT,
            "generator": f"thermomap {__version__}",
            "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
            "source": acq.source,
            "target": target_to_dict(acq.target),
            "intrinsics": _intrinsics_dict(acq.intrinsics),
            "options": _options_dict(acq),
            "summary": {
                "synchronised_pairs": len(acq.pairs),
                "valid_pairs": acq.n_valid,
                "calibration_pairs": len(acq.poses),
                "rejections": acq.rejections(),
                "recording_s": acq.duration_ns / 1e9,
                "processing_s": acq.timings_s.get("total", 0.0),
                "segmentation_per_scan_s": acq.timings_s.get("segmentation_per_scan", 0.0),
            },
            "pairs": entries,
            "synchronised": [
                {
                    "cloud": p.cloud_index,
                    "cloud_stamp_ns": p.cloud_stamp_ns,
                    "image": p.image_index,
                    "image_stamp_ns": p.image_stamp_ns,
                    "dt_ns": p.dt_ns,
                    "status": p.status,
                    "reason": p.reason,
                    "pair": p.pair_id,
                    **({"key": p.key} if p.key is not None else {}),
                }
                for p in acq.pairs
            ],
        }
        (tmp / MANIFEST).write_text(
            "# thermomap dataset: valid calibration pairs; see docs/acquisition.md\n" + _dump(manifest),
            encoding="utf-8",
        )
    logger.info("wrote %s (%d calibration pairs)", target_dir, len(acq.poses))
    return target_dir


def _write_pose(tmp: Path, pose: PosePair, scan: PointCloud | None) -> dict[str, Any]:
    pid = pose.pair_id
    planes = []
    rings = pose.point_ring
    for j, (points, scan_index) in enumerate(zip(pose.points_lidar, pose.point_scan, strict=True)):
        name = f"pointclouds/{pid}_plane{j}.pcd"
        fields: dict[str, npt.NDArray[Any]] = {"scan": scan_index.astype(np.uint32)}
        if rings is not None:
            fields["ring"] = rings[j].astype(np.uint16)
        write_cloud(tmp / name, PointCloud(points, fields), xyz_dtype="float64")
        planes.append({"plane": j, "file": name, "points": int(points.shape[0])})
    pattern_name = f"pattern_points/{pid}.yml"
    (tmp / pattern_name).write_text(_dump(_pattern_dict(pose)), encoding="utf-8")
    suffix = ".tiff" if pose.image.encoding == "32FC1" else ".png"
    image_name = f"raw_images/{pid}{suffix}"
    write_image(tmp / image_name, pose.image)
    view_name = None
    if (
        pose.image.is_radiometric
    ):  # 16-bit and float frames look blank in a normal viewer: a false-colour copy
        view_name = f"raw_images/{pid}_view.png"
        write_png8(tmp / view_name, false_colour(pose.image.temperature_k()))
    mean = _mean_frame(pose)
    mean_name = None
    if mean is not None:
        mean_name = f"raw_images/{pid}_mean.tiff"
        write_image(tmp / mean_name, mean)
    scan_name = None
    if scan is not None:
        scan_name = f"pointclouds/{pid}_scan.pcd"
        write_cloud(tmp / scan_name, scan)
    return {
        "id": pid,
        "clouds": list(pose.cloud_indices),
        "images": len(pose.image_indices),
        "span_ns": list(pose.span_ns),
        "image_stamp_ns": pose.image.stamp_ns,
        "encoding": pose.image.encoding,
        "planes": planes,
        "pattern_points": pattern_name,
        "raw_image": image_name,
        "view_image": view_name,
        "mean_image": mean_name,
        "scan": scan_name,
        "agreement": {"distance_m": pose.agreement.distance_m, "incidence_deg": pose.agreement.incidence_deg},
        "face_permutation": list(pose.face_permutation),
        "face_margin_deg": pose.face_margin_deg,
    }


# -- reading -------------------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class DatasetPair:
    """One calibration pair of a dataset folder, with its files.

    Attributes
    ----------
    planes
        The camera planes and the LiDAR points, ready for :func:`thermomap.calib.dataset_solve.calibrate_pairs`.
    raw_image, mean_image, scan
        Paths of the frame as received, the mean frame (or None) and the whole reference scan (or None).
    T_cam_target
        The target's pose in the camera frame (4, 4).
    entry
        The pair's ``dataset.yml`` entry.
    """

    planes: PosePlanes
    raw_image: Path
    mean_image: Path | None
    scan: Path | None
    T_cam_target: FloatArray
    entry: dict[str, Any]

    @property
    def pair_id(self) -> str:
        return self.planes.pair_id

    @property
    def status(self) -> str:
        """``valid``, or ``rejected`` when a review (``thermomap verify``) rejected the pair."""
        return str(self.entry.get("status", "valid"))

    def read_image(self, kelvin_per_count: float = 0.01) -> ThermalFrame:
        return read_image(self.raw_image, kelvin_per_count)

    def read_scan(self) -> PointCloud | None:
        return None if self.scan is None else read_cloud(self.scan)


@dataclass(frozen=True, eq=False)
class Dataset:
    """A dataset folder read back.

    Attributes
    ----------
    root
        The folder.
    target, intrinsics
        What was acquired with.
    pairs
        The calibration pairs, in the manifest's order.
    manifest
        The whole ``dataset.yml``.
    """

    root: Path
    target: Target
    intrinsics: Intrinsics
    pairs: tuple[DatasetPair, ...]
    manifest: dict[str, Any]

    @property
    def usable_pairs(self) -> tuple[DatasetPair, ...]:
        """The pairs not rejected in review: what calibration uses."""
        return tuple(p for p in self.pairs if p.status != "rejected")

    @property
    def summary(self) -> dict[str, Any]:
        value = self.manifest.get("summary", {})
        return value if isinstance(value, dict) else {}

    def rejection_summary(self) -> str:
        rejections = self.summary.get("rejections") or {}
        if not isinstance(rejections, dict) or not rejections:
            return "none"
        return "; ".join(f"{n} {reason}" for reason, n in rejections.items())


def find_dataset(path: str | os.PathLike[str]) -> Path:
    """The dataset folder at ``path``: ``path`` itself, or the newest dataset inside it (an ``--out`` folder).

    Raises
    ------
    InputError
        ``path`` is missing, not a folder, or holds no ``dataset.yml`` (nor a sub-folder with one).
    """
    p = Path(path)
    if not p.exists():
        raise InputError("no such dataset folder", p)
    if not p.is_dir():
        raise InputError("not a dataset folder (expected the folder thermomap acquire wrote)", p)
    if (p / MANIFEST).is_file():
        return p
    inside = sorted(d for d in p.iterdir() if d.is_dir() and (d / MANIFEST).is_file())
    if not inside:
        raise InputError(
            f"not a dataset folder: no {MANIFEST} in it or in a sub-folder (run thermomap acquire)", p
        )
    if len(inside) > 1:
        logger.warning("%s holds %d datasets; using the newest, %s", p, len(inside), inside[-1].name)
    return inside[-1]


_PAIR_ID = re.compile(r"[A-Za-z0-9_][A-Za-z0-9_.-]{0,99}")


def check_pair_id(pair_id: object, path: Path | None = None) -> str:
    """``pair_id`` as a string if it can name files (letters, digits, ``_ . -``; no ``/``, not hidden).

    Raises
    ------
    InputError
        Naming ``path`` (the manifest) and the id.
    """
    pid = str(pair_id)
    if not _PAIR_ID.fullmatch(pid):
        raise InputError(
            f"pair id {pid!r} cannot name a file (letters, digits, '_', '.', '-' only; at most 100)", path
        )
    return pid


def _get(mapping: Any, key: str, path: Path, kind: type | tuple[type, ...]) -> Any:
    if not isinstance(mapping, dict) or key not in mapping:
        raise InputError(f"missing key {key!r}", path)
    value = mapping[key]
    if not isinstance(value, kind):
        raise InputError(f"{key} has the wrong type ({type(value).__name__})", path)
    return value


def _array(value: Any, shape: tuple[int | None, ...], what: str, path: Path) -> FloatArray:
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as err:
        raise InputError(f"{what} is not numeric", path) from err
    if arr.ndim != len(shape) or any(e is not None and e != s for e, s in zip(shape, arr.shape, strict=True)):
        raise InputError(f"{what} must have shape {shape}, got {arr.shape}", path)
    if not np.all(np.isfinite(arr)):
        raise InputError(f"{what} holds NaN or infinite numbers", path)
    return arr


def _file(root: Path, name: Any, what: str) -> Path:
    if not isinstance(name, str):
        raise InputError(f"{what}: file name missing", root / MANIFEST)
    path = root / name
    # A manifest names files inside its dataset folder only: no absolute names, no way out by "..".
    inside = not Path(name).is_absolute() and path.resolve().is_relative_to(root.resolve())
    if not inside:
        raise InputError(f"{what}: {name!r} lies outside the dataset folder", root / MANIFEST)
    if not path.is_file():
        raise InputError(f"{what} is missing (listed in {MANIFEST})", path)
    return path


def _load_yaml(path: Path) -> dict[str, Any]:
    try:
        content = yaml.safe_load(check_yaml_depth(path.read_text(encoding="utf-8-sig"), path))
    except (OSError, UnicodeDecodeError) as err:
        raise InputError(f"cannot read: {err}", path) from err
    except yaml.YAMLError as err:
        raise InputError(f"not valid YAML: {' '.join(str(err).split())}", path) from err
    except RecursionError as err:
        raise InputError("YAML nested too deeply", path) from err
    if not isinstance(content, dict):
        raise InputError("expected a mapping", path)
    return content


def read_dataset(path: str | os.PathLike[str]) -> Dataset:
    """Read a dataset folder (or the newest dataset inside an ``--out`` folder).

    Raises
    ------
    InputError
        Not a dataset folder, an unknown format, a missing or malformed file (the message names it).
    """
    root = find_dataset(path)
    manifest_path = root / MANIFEST
    manifest = _load_yaml(manifest_path)
    fmt = manifest.get("format")
    if fmt != DATASET_FORMAT:
        raise InputError(f"unknown dataset format {fmt!r} (expected {DATASET_FORMAT!r})", manifest_path)
    target = target_from_dict(_get(manifest, "target", manifest_path, dict), manifest_path)
    intr = _get(manifest, "intrinsics", manifest_path, dict)
    try:
        intrinsics = Intrinsics(
            intr.get("model", "pinhole"),
            _array(intr.get("K"), (3, 3), "intrinsics.K", manifest_path),
            _array(intr.get("dist"), (None,), "intrinsics.dist", manifest_path),
            int(intr.get("width", 0)),
            int(intr.get("height", 0)),
        )
    except (ValueError, TypeError) as err:
        raise InputError(f"intrinsics: {err}", manifest_path) from err
    entries = _get(manifest, "pairs", manifest_path, list)
    pairs = tuple(_read_pair(root, entry, manifest_path) for entry in entries)
    ids = [p.pair_id for p in pairs]
    duplicates = sorted({i for i in ids if ids.count(i) > 1})
    if duplicates:
        raise InputError(
            f"pair ids must be unique; listed more than once: {', '.join(duplicates)}", manifest_path
        )
    return Dataset(root, target, intrinsics, pairs, manifest)


def _plane_rings(cloud: PointCloud, path: Path) -> npt.NDArray[np.intp] | None:
    """A plane cloud's (K,) ``ring`` field as laser numbers, or None when it has none (older datasets)."""
    field = cloud.fields.get("ring")
    if field is None:
        return None
    try:
        return ring_numbers(field, len(cloud))
    except ValueError as err:
        raise InputError(str(err), path) from err


def _read_pair(root: Path, entry: Any, manifest_path: Path) -> DatasetPair:
    pid = check_pair_id(_get(entry, "id", manifest_path, (str, int)), manifest_path)
    pattern_path = _file(root, entry.get("pattern_points"), f"pair {pid} pattern points")
    pattern = _load_yaml(pattern_path)
    planes_cam = _get(pattern, "planes_cam", pattern_path, list)
    normals, distances, sig_m, sig_r = [], [], [], []
    for plane in planes_cam:
        normals.append(_array(_get(plane, "normal", pattern_path, list), (3,), "normal", pattern_path))
        distances.append(float(_get(plane, "distance_m", pattern_path, (int, float))))
        sig_m.append(float(plane.get("sigma_m") or math.nan))
        sig_r.append(float(plane.get("sigma_rad") or math.nan))
    plane_files = _get(entry, "planes", manifest_path, list)
    if len(plane_files) != len(normals):
        raise InputError(
            f"pair {pid}: {len(plane_files)} point clouds for {len(normals)} camera planes", manifest_path
        )
    points = []
    rings: list[npt.NDArray[np.intp] | None] = []
    for item in sorted(plane_files, key=lambda p: int(p.get("plane", 0))):
        cloud_path = _file(root, item.get("file"), f"pair {pid} plane points")
        cloud = read_cloud(cloud_path)
        if len(cloud) < 3:
            raise InputError(f"pair {pid}: fewer than 3 points on the plane", cloud_path)
        spread = np.linalg.svd(cloud.points - cloud.points.mean(axis=0), compute_uv=False)
        if not spread[1] > 1e-6 * np.sqrt(len(cloud)):  # all on one line or one point: no plane
            raise InputError(
                f"pair {pid}: the plane's points are collinear or coincident (no plane)", cloud_path
            )
        points.append(cloud.points)
        rings.append(_plane_rings(cloud, cloud_path))
    have_rings = all(r is not None for r in rings)
    try:
        planes = PosePlanes(
            pid,
            np.array(normals),
            np.array(distances),
            tuple(points),
            np.array(sig_m),
            np.array(sig_r),
            rings=tuple(r for r in rings if r is not None) if have_rings else None,
        )
    except ValueError as err:
        raise InputError(f"pair {pid}: {err}", pattern_path) from err
    raw = _file(root, entry.get("raw_image"), f"pair {pid} raw image")
    mean = _file(root, entry["mean_image"], f"pair {pid} mean image") if entry.get("mean_image") else None
    scan = _file(root, entry["scan"], f"pair {pid} scan") if entry.get("scan") else None
    T = _array(pattern.get("T_cam_target", np.eye(4).tolist()), (4, 4), "T_cam_target", pattern_path)
    return DatasetPair(planes, raw, mean, scan, T, dict(entry))
