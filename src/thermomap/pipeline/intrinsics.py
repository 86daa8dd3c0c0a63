"""The intrinsic calibration stage: the thermal camera's model from frames of a heated checkerboard plate.

:func:`calibrate_intrinsics` reads a bag (its image topic) or a folder of 16-bit/8-bit images (sorted by
name), splits the frames into still runs, detects the board once per run, selects views and calibrates the
camera (:func:`thermomap.calib.intrinsic.calibrate_sequence`). A folder whose file names are not all time
stamps holds snapshots (images saved one by one): each image is a view of its own; time-stamped names and
bags are a recorded sequence, in which a view must stay still for 3 frames. :func:`save_intrinsics` writes
``thermal_intrinsics.yml`` (the seed's layout plus ``imageSize``, ``distortionModel``, ``rms``, the
parameters' σ and per-view errors), the report picture beside it and, optionally, a ROS camera_info YAML.
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np

from thermomap.calib.intrinsic import SequenceCalibration, calibrate_sequence
from thermomap.calib.views import REASONS, CollectOptions, SelectOptions
from thermomap.camera import CameraModelName, Intrinsics
from thermomap.errors import InputError
from thermomap.io.bags import BagReader, is_bag
from thermomap.io.calibration_file import read_intrinsics
from thermomap.io.camera_info import write_camera_info
from thermomap.io.folders import IMAGE_SUFFIXES, natural_key, parse_stamp_ns
from thermomap.io.images import read_image
from thermomap.limits import MIN_IMAGE_SIDE_PX, check_number, check_output_path
from thermomap.pipeline.calibration import Calibration
from thermomap.report.intrinsics_report import report_path_for, write_intrinsics_report
from thermomap.targets import PlateTarget, Target, load_target_as
from thermomap.topics import DEFAULT_IMAGE_TOPIC
from thermomap.types import DEFAULT_KELVIN_PER_COUNT, ThermalFrame

__all__ = [
    "FramesKind",
    "IntrinsicsRun",
    "SavedIntrinsics",
    "calibrate_intrinsics",
    "check_intrinsics_out",
    "save_intrinsics",
]

FramesKind = Literal["auto", "sequence", "snapshots"]
PathLike = str | os.PathLike[str]


@dataclass(frozen=True, eq=False)
class IntrinsicsRun:
    """An intrinsic calibration and how it was reached.

    Attributes
    ----------
    sequence
        The calibration, the views used and rejected, and why.
    snapshots
        Whether the frames were read as snapshots (every image a view) or as a sequence.
    source
        The bag or folder read.
    """

    sequence: SequenceCalibration
    snapshots: bool
    source: Path

    @property
    def intrinsics(self) -> Intrinsics:
        return self.sequence.result.intrinsics

    @property
    def calibration(self) -> Calibration:
        """The camera as a :class:`Calibration` (no extrinsic), with what the file records beside it."""
        result = self.sequence.result
        provenance = {
            "stdDeviationsIntrinsics": result.std,
            "perViewErrors": result.per_view_rms_px,
            "parameterNames": " ".join(result.parameter_names),
            "viewsUsed": len(result.used),
            "viewsRejectedOutliers": len(result.rejected),
            "framesRead": self.sequence.n_frames,
        }
        return Calibration(result.intrinsics, rms_px=result.rms_px, provenance=provenance)

    def summary_lines(self) -> list[str]:
        """The model, RMS, parameters with σ, views used and the rejections by reason."""
        result = self.sequence.result
        intr = result.intrinsics
        std = dict(zip(result.parameter_names, result.std, strict=True))
        lines = [
            f"{intr.model} {intr.width}x{intr.height}, RMS {result.rms_px:.3f} px",
            f"  fx {intr.fx:.2f} ± {std['fx']:.2f}  fy {intr.fy:.2f} ± {std['fy']:.2f}  "
            f"cx {intr.cx:.2f} ± {std['cx']:.2f}  cy {intr.cy:.2f} ± {std['cy']:.2f} px",
            f"  dist {' '.join(f'{d:.5g}' for d in intr.dist)}",
        ]
        counts = self.sequence.selection.frame_counts()
        views = self.sequence.selection.view_counts()
        used_frames = counts.pop("used", 0)
        kind = "snapshots" if self.snapshots else "a sequence"
        lines.append(
            f"  {len(result.used)} views used ({used_frames} of {self.sequence.n_frames} frames, read as {kind})"
        )
        for reason, n in sorted(counts.items(), key=lambda kv: -kv[1]):
            lines.append(
                f"  rejected: {views.get(reason, 0)} runs, {n} frames: {REASONS.get(reason, reason)}"
            )
        return lines


def _folder_images(folder: Path) -> list[Path]:
    try:
        entries = sorted(folder.iterdir(), key=lambda p: natural_key(p.name))
    except OSError as err:
        raise InputError(f"cannot read the folder: {err.strerror or err}", folder) from err
    images = [
        p
        for p in entries
        if p.is_file() and not p.name.startswith(".") and p.suffix.lower() in IMAGE_SUFFIXES
    ]
    if not images:
        raise InputError(f"no images ({', '.join(IMAGE_SUFFIXES)}) in the folder", folder)
    return images


def _read_folder(images: list[Path], kelvin_per_count: float) -> Iterator[ThermalFrame]:
    for path in images:
        yield _real_frame(read_image(path, kelvin_per_count), path)


def _real_frame(frame: ThermalFrame, name: PathLike) -> ThermalFrame:
    """``frame`` if it is large enough to hold a target's corners (a 1×1 image is no frame)."""
    if min(frame.height, frame.width) < MIN_IMAGE_SIDE_PX:
        raise InputError(
            f"a {frame.width}x{frame.height} image is no camera frame "
            f"(at least {MIN_IMAGE_SIDE_PX}x{MIN_IMAGE_SIDE_PX} pixels needed)",
            name,
        )
    return frame


def _initial_guess(
    initial: Intrinsics | PathLike | None, model: CameraModelName | None
) -> tuple[Intrinsics | None, CameraModelName]:
    """The initial guess for ``model`` (a bare camera matrix seeds either model) and the model to fit."""
    if initial is not None and not isinstance(initial, Intrinsics):
        path = initial
        initial = read_intrinsics(path, allow_missing_dist=True)
    else:
        path = None
    chosen: CameraModelName = model or (initial.model if initial is not None else "pinhole")
    if initial is not None and initial.model != chosen:
        if initial.dist.any():
            raise InputError(f"the initial guess is a {initial.model} model, --model is {chosen}", path)
        initial = Intrinsics(
            chosen, initial.K, np.zeros(4 if chosen == "fisheye" else 5), initial.width, initial.height
        )
    return initial, chosen


def calibrate_intrinsics(
    source: PathLike,
    target: Target | PathLike,
    *,
    model: CameraModelName | None = None,
    initial: Intrinsics | PathLike | None = None,
    polarity: Literal["auto", "cold", "hot"] | None = None,
    clahe: bool = False,
    frames: FramesKind = "auto",
    min_views: int = 8,
    max_views: int = 40,
    image_topic: str = DEFAULT_IMAGE_TOPIC,
    kelvin_per_count: float = DEFAULT_KELVIN_PER_COUNT,
    progress: Callable[[int, int], None] | None = None,
) -> IntrinsicsRun:
    """Calibrate the thermal camera from a recording of a heated checkerboard plate.

    Parameters
    ----------
    source
        A ``.bag`` file, a ROS 2 bag folder, or a folder of images.
    target
        The plate (``target.yml`` or a loaded :class:`~thermomap.targets.PlateTarget`).
    model
        ``pinhole`` or ``fisheye`` (default: the initial guess's model, else pinhole).
    initial
        An initial guess (``initial_intrinsics.yml`` or :class:`~thermomap.camera.Intrinsics`).
    polarity
        How the painted squares look (default: as the target says).
    clahe
        Equalise the detector's 8-bit picture (low contrast).
    frames
        ``sequence`` (views must stay still for 3 frames), ``snapshots`` (every image a view) or ``auto``
        (bags and time-stamped file names are sequences).
    min_views, max_views
        Fewest usable views, most views kept.
    image_topic, kelvin_per_count
        Bags: the image topic; the scale of mono16 counts.
    progress
        ``progress(frames_done, total)``.

    Raises
    ------
    InputError
        Bad options or input, too few usable views (the message says why).
    CalibrationError
        OpenCV fails or diverges.
    """
    source = Path(source)
    if not source.exists():
        raise InputError("no such file or folder", source)
    if min_views < 3 or max_views < min_views:
        raise InputError(f"need 3 <= --min-views <= --max-views, got {min_views} and {max_views}")
    check_number("--kelvin-per-count", kelvin_per_count, 0.0, 1000.0, unit="K/count")
    plate = load_target_as(target, (PlateTarget,), "intrinsic calibration needs a checkerboard plate")
    guess, chosen = _initial_guess(initial, model)
    snapshots = frames == "snapshots"
    with contextlib.ExitStack() as stack:
        if is_bag(source):
            bag = stack.enter_context(BagReader(source))
            total = bag.message_count(image_topic)
            frame_iter: Iterator[ThermalFrame] = (
                _real_frame(f, f"{source} ({image_topic})") for f in bag.images(image_topic, kelvin_per_count)
            )
        elif source.is_dir():
            images = _folder_images(source)
            total = len(images)
            if frames == "auto":
                snapshots = any(parse_stamp_ns(p.stem) is None for p in images)
            frame_iter = _read_folder(images, kelvin_per_count)
        else:
            raise InputError("expected a .bag file, a ROS 2 bag folder or a folder of images", source)
        try:
            sequence = calibrate_sequence(
                frame_iter,
                plate,
                model=chosen,
                initial=guess,
                polarity=polarity,
                clahe=clahe,
                collect_options=CollectOptions(min_run_frames=1) if snapshots else None,
                select_options=SelectOptions(min_views=min_views, max_views=max_views),
                progress=progress,
                total=total,
            )
        except InputError as err:
            if err.path is None:
                raise InputError(err.reason, source) from err
            raise
    return IntrinsicsRun(sequence, snapshots, source)


@dataclass(frozen=True)
class SavedIntrinsics:
    """What :func:`save_intrinsics` wrote."""

    intrinsics_file: Path
    report: Path | None
    camera_info: Path | None

    @property
    def paths(self) -> list[Path]:
        return [p for p in (self.intrinsics_file, self.report, self.camera_info) if p is not None]


def check_intrinsics_out(
    out: PathLike, *, camera_info: PathLike | None = None, report: bool = True, overwrite: bool = False
) -> Path:
    """``out`` as a path if :func:`save_intrinsics` may write there.

    Not a folder; ``camera_info`` another file; none of the files it writes (the calibration, the report
    picture, the camera_info YAML) may exist unless ``overwrite`` (the one rule of every verb).

    Raises
    ------
    InputError
        Naming the file concerned.
    """
    path = check_output_path(out)
    if path.is_dir():
        raise InputError("is a folder, expected a file name", path)
    outputs = [path]
    if camera_info is not None:
        info = check_output_path(camera_info, "--camera-info")
        if info.resolve() == path.resolve():
            raise InputError("--camera-info must be another file than --out (one would be lost)", info)
        if info.is_dir():
            raise InputError("is a folder, expected a file name (--camera-info)", info)
        outputs.append(info)
    if report:
        outputs.append(report_path_for(path))
    if not overwrite:
        for existing in outputs:
            if existing.exists():
                raise InputError("exists already (choose another --out, or give --overwrite)", existing)
    return path


def save_intrinsics(
    run: IntrinsicsRun,
    out: PathLike,
    *,
    camera_info: PathLike | None = None,
    report: bool = True,
    overwrite: bool = False,
) -> SavedIntrinsics:
    """Write ``thermal_intrinsics.yml``, its report picture (``<stem>_report.png``) and a camera_info YAML.

    The calibration file is written last: a failure before it leaves no calibration behind (every file is
    written atomically). Existing files are refused unless ``overwrite`` (:func:`check_intrinsics_out`).
    """
    path = check_intrinsics_out(out, camera_info=camera_info, report=report, overwrite=overwrite)
    report_path = write_intrinsics_report(run.sequence, report_path_for(path)) if report else None
    info_path = None
    if camera_info is not None:
        info_path = Path(camera_info)
        write_camera_info(info_path, run.intrinsics)
    run.calibration.save(path)
    return SavedIntrinsics(path, report_path, info_path)
