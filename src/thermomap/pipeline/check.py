"""The calibration health check of a recording: are the extrinsic and the data still consistent?

:func:`check_recording` takes every synchronised (image, cloud) pair of a bag or folder (thermal or colour
images alike), finds the depth edges of every cloud and the edges of its image, and asks
:func:`thermomap.calib.health.check_extrinsic` whether the calibration's extrinsic lines them up as well
as any extrinsic nearby, within the spread the frames allow (``docs/check.md``). No target is needed.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from thermomap.calib.health import (
    DEFAULT_TOLERANCE_DEG,
    DEFAULT_TOLERANCE_M,
    EdgeFrame,
    HealthResult,
    check_extrinsic,
    edge_frame,
    perturbed,
)
from thermomap.errors import InputError
from thermomap.pipeline.calibration import CalibrationLike, as_calibration
from thermomap.pipeline.sources import synced_pairs
from thermomap.topics import DEFAULT_CLOUD_TOPIC, DEFAULT_IMAGE_TOPIC

__all__ = ["CheckOptions", "CheckRunResult", "check_recording"]


@dataclass(frozen=True)
class CheckOptions:
    image_topic: str = DEFAULT_IMAGE_TOPIC
    cloud_topic: str = DEFAULT_CLOUD_TOPIC
    max_dt_ns: int = 30_000_000
    cloud_suffix: str | None = None
    kelvin_per_count: float = 0.01
    max_frames: int = 60  # frames used, evenly spread over the recording
    tolerance_deg: float = DEFAULT_TOLERANCE_DEG
    tolerance_m: float = DEFAULT_TOLERANCE_M


@dataclass
class CheckRunResult:
    health: HealthResult
    pairs: int = 0
    recording_s: float = 0.0  # the time the used pairs span
    seconds: float = 0.0  # how long the check took
    pictures: list[Path] = field(default_factory=list)

    def summary_lines(self) -> list[str]:
        h = self.health
        w = np.degrees(h.drift[:3])
        t = 1000.0 * h.drift[3:]
        ws = np.degrees(h.drift_sigma[:3])
        ts = 1000.0 * h.drift_sigma[3:]
        verdict = "CONSISTENT" if h.consistent else "DRIFTED"
        lines = [
            f"{verdict}: m² = {h.mahalanobis_sq:.1f} (drifted above 16.8), gain of the best correction "
            f"{h.gain_t:.1f} standard errors (drifted above 4.5), over {h.frames} frames, "
            f"{h.edge_points} depth-edge points",
            f"edge alignment score {h.score:.3f} ± {h.score_sigma:.3f}; best nearby {h.best_score:.3f}",
            "most likely correction: rotation "
            + ", ".join(f"{a:+.2f}±{_fmt(b)}°" for a, b in zip(w, ws, strict=True))
            + " (about the camera's x, y, z); translation "
            + ", ".join(f"{a:+.1f}±{_fmt(b)} mm" for a, b in zip(t, ts, strict=True)),
        ]
        free = [
            n
            for n, s in zip(("ωx", "ωy", "ωz", "tx", "ty", "tz"), h.drift_sigma, strict=True)
            if s > (math.radians(1.0) if n.startswith("ω") else 0.05)
        ]
        if free:
            lines.append(f"poorly determined by these edges (not checked): {', '.join(free)}")
        if self.recording_s > 0:
            lines.append(f"checked {self.recording_s:.1f} s of recording in {self.seconds:.1f} s")
        return lines


def _fmt(sigma: float) -> str:
    return "∞" if not math.isfinite(sigma) or sigma > 1e3 else f"{sigma:.2g}"


def check_recording(
    source: Path,
    calibration: CalibrationLike,
    options: CheckOptions = CheckOptions(),
    picture: Path | None = None,
) -> CheckRunResult:
    """Check the calibration's extrinsic against the edges of a recording (module notes).

    Parameters
    ----------
    source
        A bag or a folder of images and clouds (the clouds need a ``ring`` field).
    calibration
        The calibration (or its file) to check.
    options
        Topics, pairing and the check's resolution.
    picture
        Where to draw the edge alignment of one frame as given and corrected (PNG), if wanted.

    Raises
    ------
    InputError
        No extrinsic, no pair, clouds without rings, or too few depth edges to check anything.
    """
    start = time.perf_counter()
    cal = as_calibration(calibration)
    T = cal.extrinsic("check")
    # Frames are kept evenly spread without holding the recording: when more than max_frames are kept,
    # every other one goes and only every (doubled) stride-th pair is read on.
    frames: list[EdgeFrame] = []
    stamps: list[int] = []
    shape: tuple[int, int] | None = None
    stride, seen = 1, 0
    for pair in synced_pairs(
        source,
        image_topic=options.image_topic,
        cloud_topic=options.cloud_topic,
        max_dt_ns=options.max_dt_ns,
        cloud_suffix=options.cloud_suffix,
        kelvin_per_count=options.kelvin_per_count,
    ):
        seen += 1
        if (seen - 1) % stride:
            continue
        cloud = cal.lidar_points(pair.cloud, source)
        if "ring" not in cloud.fields:
            raise InputError("the clouds have no ring field; the check finds depth edges along rings", source)
        image = pair.frame.temperature_k() if pair.frame.is_radiometric else np.asarray(pair.frame.image)
        shape = (int(image.shape[0]), int(image.shape[1]))
        frames.append(edge_frame(cloud.points, cloud.fields["ring"], image))
        stamps.append(pair.cloud.stamp_ns)
        if len(frames) > options.max_frames:
            frames, stamps, stride = frames[::2], stamps[::2], 2 * stride
    if shape is None:
        raise InputError(f"no cloud has an image within {options.max_dt_ns / 1e6:g} ms", source)
    camera = cal.camera_for(shape[1], shape[0])
    try:
        health = check_extrinsic(
            frames,
            camera,
            T,
            cal.covariance,
            tolerance_deg=options.tolerance_deg,
            tolerance_m=options.tolerance_m,
        )
    except ValueError as err:
        raise InputError(f"cannot check: {err} (a longer recording, or more --max-frames)", source) from err
    result = CheckRunResult(health, len(frames), (max(stamps) - min(stamps)) / 1e9)
    if picture is not None:
        from thermomap.report.health_pictures import alignment_picture

        # the frame with the most depth-edge points inside the image shows the alignment best
        inside = [np.count_nonzero(camera.in_image(camera.project(T.apply(f.points))[0])) for f in frames]
        k = int(np.argmax(inside))
        result.pictures.append(
            alignment_picture(picture, frames[k], camera, T, perturbed(T, health.drift), health)
        )
    result.seconds = time.perf_counter() - start
    return result
