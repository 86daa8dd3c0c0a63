"""What a file holds, in a few lines: a bag, a dataset folder, a cloud, an image, a calibration, camera_info or
target file.

:func:`describe_file` is what ``thermomap inspect`` prints: a quick way to check that a file is what it
should be; a bad file raises :class:`~thermomap.errors.InputError` naming it.
"""

from __future__ import annotations

import os
from dataclasses import replace
from pathlib import Path

import numpy as np
import yaml

from thermomap.acquisition.dataset import MANIFEST, read_dataset
from thermomap.errors import InputError
from thermomap.io.bags import BagReader, is_bag
from thermomap.io.calibration_file import read_calibration
from thermomap.io.camera_info import read_camera_info
from thermomap.io.clouds import read_cloud
from thermomap.io.flir import FlirFrame, flir_kelvin, is_flir_file, iter_seq, read_flir
from thermomap.io.folders import CLOUD_SUFFIXES, natural_key
from thermomap.io.images import read_image
from thermomap.radiometry.flir import FlirSettings, flir_model_from_dict, load_flir_settings
from thermomap.targets import load_target
from thermomap.topics import DEFAULT_CLOUD_TOPIC, DEFAULT_IMAGE_TOPIC

__all__ = ["describe_file"]

_CLOUD = {".pcd", ".ply"}
_IMAGE = {".png", ".tif", ".tiff", ".jpg", ".jpeg"}
_YAML = {".yml", ".yaml"}


def describe_file(
    path: str | os.PathLike[str],
    *,
    image_topic: str | None = None,
    cloud_topic: str | None = None,
    flir_settings: str | os.PathLike[str] | None = None,
) -> list[str]:
    """A few lines on what ``path`` holds.

    Parameters
    ----------
    path
        A ``.bag`` file or ROS 2 bag folder (its topics, the first image and cloud), a dataset folder that
        ``thermomap acquire`` wrote (its calibration pairs, target, camera and source; or the ``--out``
        folder holding it), a ``.pcd``/``.ply`` cloud, an image, or a ``.yml`` calibration, camera_info or
        target file; a FLIR radiometric file (``.fff``, ``.seq``, radiometric ``.jpg``: camera, size, Planck and
        atmospheric constants, object parameters, temperature range) or a folder of them (one line each).
    image_topic, cloud_topic
        Bags: the topics to decode the first message of (default: the seed's topics when present); a topic
        asked for must exist.
    flir_settings
        FLIR files: a YAML of values replacing the stored ones (:func:`~thermomap.radiometry.flir.load_flir_settings`).

    Raises
    ------
    InputError
        Missing, unknown or malformed file.
    """
    p = Path(path)
    if not p.exists():
        raise InputError("no such file or folder", p)
    settings = None if flir_settings is None else load_flir_settings(flir_settings)
    suffix = p.suffix.lower()
    if is_bag(p):
        return _summarise_bag(p, image_topic, cloud_topic)
    if p.is_dir():
        flir_files = _flir_files(p)
        if flir_files:
            return _summarise_flir_folder(p, flir_files, settings)
        if not any((d / MANIFEST).is_file() for d in (p, *(c for c in p.iterdir() if c.is_dir()))):
            raise InputError(
                f"a folder that is neither a ROS 2 bag nor a dataset folder (no {MANIFEST}; "
                "thermomap acquire writes one)",
                p,
            )
        return _summarise_dataset(p)
    if suffix in (".fff", ".seq", ".csq") or (suffix in (".jpg", ".jpeg") and is_flir_file(p)):
        return _summarise_flir(p, settings)
    if suffix in _CLOUD:
        return _summarise_cloud(p)
    if suffix in _IMAGE:
        return _summarise_image(p)
    if suffix in _YAML:
        return _summarise_yaml(p)
    raise InputError("unknown kind of file (expected .bag, a ROS 2 bag folder, .pcd, .ply, image or .yml)", p)


def _summarise_bag(path: Path, image_topic: str | None, cloud_topic: str | None) -> list[str]:
    lines = []
    with BagReader(path) as bag:
        topics = bag.topics()
        for topic, msgtype in sorted(topics.items()):
            lines.append(f"{topic}: {msgtype}, {bag.message_count(topic)} messages")
        # An explicitly requested topic must exist (the reader names the topics there are).
        image_topic = image_topic or (DEFAULT_IMAGE_TOPIC if DEFAULT_IMAGE_TOPIC in topics else None)
        cloud_topic = cloud_topic or (DEFAULT_CLOUD_TOPIC if DEFAULT_CLOUD_TOPIC in topics else None)
        if image_topic is not None:
            frame = next(iter(bag.images(image_topic)))
            lines.append(
                f"first image: {frame.width}x{frame.height} {frame.encoding}, stamp {frame.stamp_ns} ns"
            )
            if frame.is_radiometric:
                kelvin = frame.temperature_k()
                lines.append(f"  temperature {np.nanmin(kelvin):.2f} .. {np.nanmax(kelvin):.2f} K")
        if cloud_topic is not None:
            cloud = next(iter(bag.clouds(cloud_topic)))
            lines.append(
                f"first cloud: {len(cloud)} points, fields {sorted(cloud.fields)}, stamp {cloud.stamp_ns} ns"
            )
    return lines


def _summarise_dataset(path: Path) -> list[str]:
    dataset = read_dataset(path)
    lines = [] if dataset.root == path else [f"dataset {dataset.root}"]
    rejected = len(dataset.pairs) - len(dataset.usable_pairs)
    lines.append(
        f"{len(dataset.pairs)} calibration pairs, {rejected} rejected in review, "
        f"{len(dataset.usable_pairs)} used by thermomap calibrate"
    )
    summary = dataset.summary
    if "synchronised_pairs" in summary:
        lines.append(
            f"acquired from {summary['synchronised_pairs']} synchronised pairs, "
            f"{summary.get('valid_pairs', '?')} valid; left out: {dataset.rejection_summary()}"
        )
    kind = dataset.manifest.get("target", {}).get("type", "?")
    lines.append(f"target: {kind}, {dataset.target!r}")
    intr = dataset.intrinsics
    lines.append(
        f"intrinsics: {intr.model} {intr.width}x{intr.height}, fx {intr.fx:.2f} fy {intr.fy:.2f} "
        f"cx {intr.cx:.2f} cy {intr.cy:.2f}"
    )
    source = dataset.manifest.get("source")
    if isinstance(source, dict):
        where = source.get("path", "?")
        kind = source.get("kind", "recording")
        topics = ", ".join(str(source[k]) for k in ("image_topic", "cloud_topic") if source.get(k))
        lines.append(f"source: {kind} {where}" + (f" ({topics})" if topics else ""))
    elif source is not None:
        lines.append(f"source: {source}")
    created = dataset.manifest.get("created")
    if created:
        lines.append(f"created {created} by {dataset.manifest.get('generator', 'thermomap')}")
    return lines


def _summarise_cloud(path: Path) -> list[str]:
    cloud = read_cloud(path)
    lo, hi = (
        (cloud.points.min(axis=0), cloud.points.max(axis=0)) if len(cloud) else (np.zeros(3), np.zeros(3))
    )
    return [
        f"{len(cloud)} points, fields {sorted(cloud.fields)}",
        f"bounds x {lo[0]:.3f}..{hi[0]:.3f}  y {lo[1]:.3f}..{hi[1]:.3f}  z {lo[2]:.3f}..{hi[2]:.3f} m",
    ]


def _summarise_image(path: Path) -> list[str]:
    frame = read_image(path)
    lines = [f"{frame.width}x{frame.height} {frame.encoding} ({frame.image.dtype})"]
    if frame.is_radiometric:
        kelvin = frame.temperature_k()
        lines.append(f"temperature {np.nanmin(kelvin):.2f} .. {np.nanmax(kelvin):.2f} K")
    return lines


_FLIR_LISTED = 20


def _flir_files(folder: Path) -> list[Path]:
    """The FLIR radiometric files directly in ``folder`` (not in sub-folders), naturally sorted."""
    found = [
        c
        for c in folder.iterdir()
        if c.is_file()
        and not c.name.startswith(".")
        and c.suffix.lower() in (".fff", ".seq", ".csq", ".jpg", ".jpeg")
        and is_flir_file(c)
    ]
    return sorted(found, key=lambda c: natural_key(c.name))


def _flir_lines(frame: FlirFrame, kelvin: np.ndarray) -> list[str]:
    cam, c, a, o = frame.camera, frame.model.camera, frame.model.atmosphere, frame.model.object
    who = cam.get("camera_model") or "unnamed camera"
    who = who if who.upper().startswith("FLIR") else f"FLIR {who}"
    extra = ", ".join(
        f"{label} {cam[key]}"
        for key, label in (("camera_serial_number", "serial"), ("lens_model", "lens"))
        if cam.get(key)
    )
    lines = [
        who + (f" ({extra})" if extra else "") + f", {frame.width}x{frame.height} raw "
        f"{int(frame.raw.min())}..{int(frame.raw.max())}",
        f"Planck R1 {c.R1:.8g} R2 {c.R2:.8g} B {c.B:.8g} F {c.F:.8g} O {c.O:.8g}; atmosphere alpha1 {a.alpha1:.6g} "
        f"alpha2 {a.alpha2:.6g} beta1 {a.beta1:.6g} beta2 {a.beta2:.6g} X {a.x:.6g}",
        f"object: emissivity {o.emissivity:.3g}, distance {o.distance_m:.4g} m, reflected {o.reflected_k:.2f} K, "
        f"air {o.atmosphere_k:.2f} K, humidity {100 * o.relative_humidity:.3g} %, window {o.window_k:.2f} K "
        f"transmission {o.window_transmission:.4g}",
        f"temperature {kelvin.min():.2f} .. {kelvin.max():.2f} K (median {np.median(kelvin):.2f} K), "
        "with these settings",
    ]
    if frame.range_k is not None:
        lines[-1] += f"; camera range {frame.range_k[0]:.2f} .. {frame.range_k[1]:.2f} K"
    return lines


def _model(frame: FlirFrame, path: Path, settings: FlirSettings | None) -> FlirFrame:
    """The frame with ``settings`` replacing some of its stored values."""
    if not settings:
        return frame
    try:
        return replace(frame, model=flir_model_from_dict(settings, base=frame.model))
    except (TypeError, ValueError) as err:
        raise InputError(f"the FLIR settings given do not apply: {err}", path) from err


def _summarise_flir(path: Path, settings: FlirSettings | None) -> list[str]:
    if path.suffix.lower() in (".seq", ".csq"):
        frames = [_model(f, path, settings) for f in iter_seq(path)]
        first = frames[0]
        lines = [f"{len(frames)} FLIR frames; the first:"]
        return lines + [f"  {line}" for line in _flir_lines(first, flir_kelvin(first, path))]
    frame = _model(read_flir(path), path, settings)
    return _flir_lines(frame, flir_kelvin(frame, path))


def _summarise_flir_folder(folder: Path, files: list[Path], settings: FlirSettings | None) -> list[str]:
    clouds = sum(1 for c in folder.iterdir() if c.suffix.lower() in CLOUD_SUFFIXES)
    lines = [f"{len(files)} FLIR radiometric files" + (f", {clouds} clouds" if clouds else "")]
    models = set()
    for k, file in enumerate(files):
        frame = _model(read_flir(file), file, settings)
        kelvin = flir_kelvin(frame, file)
        models.add(frame.model)
        if k < _FLIR_LISTED:
            o = frame.model.object
            lines.append(
                f"{file.name}: {frame.camera.get('camera_model') or 'FLIR'} {frame.width}x{frame.height}, "
                f"R1 {frame.model.camera.R1:.8g} B {frame.model.camera.B:.8g} O {frame.model.camera.O:.8g}, "
                f"emissivity {o.emissivity:.3g}, distance {o.distance_m:.4g} m, "
                f"{kelvin.min():.2f} .. {kelvin.max():.2f} K"
            )
    if len(files) > _FLIR_LISTED:
        lines.append(f"... and {len(files) - _FLIR_LISTED} more")
    lines.append(
        "one set of constants and settings for all files"
        if len(models) == 1
        else f"{len(models)} different sets of constants and settings: each file is converted with its own"
    )
    return lines


def _summarise_yaml(path: Path) -> list[str]:
    text = path.read_text(encoding="utf-8", errors="replace")
    if text.lstrip().startswith("%YAML"):
        calib = read_calibration(path)
        intr = calib.intrinsics
        lines = [
            f"{intr.model} camera {intr.width}x{intr.height}: fx {intr.fx:.2f} fy {intr.fy:.2f} "
            f"cx {intr.cx:.2f} cy {intr.cy:.2f}, dist {[round(float(d), 5) for d in intr.dist]}"
        ]
        if calib.T_cam_lidar is not None:
            t = calib.T_cam_lidar[:3, 3]
            lines.append(f"T_cam_lidar translation ({t[0]:.4f}, {t[1]:.4f}, {t[2]:.4f}) m")
        return lines
    try:
        content = yaml.safe_load(text)
    except yaml.YAMLError as err:
        mark = getattr(err, "problem_mark", None)
        where = f" at line {mark.line + 1}" if mark is not None else ""
        raise InputError(f"malformed YAML{where}", path) from err
    if not isinstance(content, dict):
        raise InputError("expected a YAML mapping", path)
    if "type" in content:
        return [repr(load_target(path))]
    if "camera_matrix" in content or {"K", "D"} <= content.keys():
        intr = read_camera_info(path)
        return [
            f"{intr.model} camera {intr.width}x{intr.height}: K {intr.K.tolist()}, dist {intr.dist.tolist()}"
        ]
    raise InputError("not a calibration, camera_info or target file", path)
