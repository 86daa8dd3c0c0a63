"""The intrinsic calibration stage: the thermal camera's model from frames of a heated checkerboard plate.

:func:`calibrate_intrinsics` reads a bag (its image topic) or a folder of 16-bit/8-bit images (sorted by
name), splits the frames into still runs, detects the board once per run, selects views and calibrates the
camera (:func:`thermomap.calib.intrinsic.calibrate_sequence`). Whether the frames are snapshots (images
saved one by one, each a view of its own) or a recorded sequence (a view must stay still for 3 frames) is
decided from the data: frames more than 0.5 s apart, file names that are indices rather than time stamps,
or a sequence without one still run are snapshots. :func:`save_intrinsics` writes
``thermal_intrinsics.yml`` (the seed's layout plus ``imageSize``, ``distortionModel``, ``rms``, the
parameters' σ and per-view errors), the report picture beside it and, optionally, a ROS camera_info YAML.
"""

from __future__ import annotations

import contextlib
import itertools
import os
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np

from thermomap.calib.intrinsic import SequenceCalibration, calibrate_sequence
from thermomap.calib.trust import HeldOut, held_out_errors, trust_problems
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
    "snapshots_from_names",
    "snapshots_from_stamps",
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
    held_out
        The error on views left out of the fit (k-fold, :func:`thermomap.calib.trust.held_out_errors`).
    problems
        Why the calibration is not to be trusted (:func:`thermomap.calib.trust.trust_problems`); empty
        for a good one. Non-empty only when ``accept_poor`` let it through.
    """

    sequence: SequenceCalibration
    snapshots: bool
    source: Path
    held_out: HeldOut | None = None
    problems: tuple[str, ...] = ()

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
        if self.held_out is not None and np.isfinite(self.held_out.rms_px):
            provenance["heldOutRms"] = self.held_out.rms_px
            provenance["heldOutFolds"] = self.held_out.folds
        provenance["quality"] = "poor: " + "; ".join(self.problems) if self.problems else "good"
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
        if self.held_out is not None and np.isfinite(self.held_out.rms_px):
            lines.append(
                f"  held-out error {self.held_out.rms_px:.3f} px (each view against the fit of the others, "
                f"{self.held_out.folds}-fold)"
            )
        if self.problems:
            lines.append(f"  POOR (written with --accept-poor): {'; '.join(self.problems)}")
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
    """The folder's frames in name order; one of another size than the first is refused, by name."""
    first: tuple[Path, int, int] | None = None
    for path in images:
        frame = _real_frame(read_image(path, kelvin_per_count), path)
        if first is None:
            first = (path, frame.width, frame.height)
        elif (frame.width, frame.height) != first[1:]:
            raise InputError(
                f"a {frame.width}x{frame.height} image among {first[1]}x{first[2]} ones ({first[0].name}): "
                "one camera's images have one size",
                path,
            )
        yield frame


def _real_frame(frame: ThermalFrame, name: PathLike) -> ThermalFrame:
    """``frame`` if it is large enough to hold a target's corners (a 1×1 image is no frame)."""
    if min(frame.height, frame.width) < MIN_IMAGE_SIDE_PX:
        raise InputError(
            f"a {frame.width}x{frame.height} image is no camera frame "
            f"(at least {MIN_IMAGE_SIDE_PX}x{MIN_IMAGE_SIDE_PX} pixels needed)",
            name,
        )
    return frame


# Frames at most this far apart are a recorded sequence; farther apart they are snapshots.
SNAPSHOT_INTERVAL_S = 0.5
# Consecutive "stamps" closer than this are no camera's frame rate: the names are indices.
_INDEX_INTERVAL_NS = 1_000_000
_STAMP_PEEK = 6  # frames of a bag whose stamps decide


def snapshots_from_stamps(stamps_ns: Sequence[int]) -> bool:
    """Whether frames with these stamps (in reading order) are snapshots rather than a sequence.

    Snapshots: the median interval between consecutive stamps is over :data:`SNAPSHOT_INTERVAL_S`
    (images saved one by one), or under a millisecond (the "stamps" are image indices, ``0000``,
    ``0001``, ...). One frame alone is a snapshot.
    """
    if len(stamps_ns) < 2:
        return True
    steps = np.diff(np.asarray(stamps_ns, dtype=np.float64))
    median = float(np.median(np.abs(steps)))
    return median > SNAPSHOT_INTERVAL_S * 1e9 or median < _INDEX_INTERVAL_NS


def snapshots_from_names(stems: Sequence[str]) -> bool:
    """Whether images with these file stems are snapshots: not all time stamps, or stamps far apart."""
    stamps = [parse_stamp_ns(stem) for stem in stems]
    if any(stamp is None for stamp in stamps):
        return True
    return snapshots_from_stamps([int(stamp) for stamp in stamps if stamp is not None])


def _peek(frames: Iterator[ThermalFrame], n: int) -> tuple[list[ThermalFrame], Iterator[ThermalFrame]]:
    """The first ``n`` frames and an iterator over all of them (those first ones included)."""
    head = list(itertools.islice(frames, n))
    return head, itertools.chain(head, frames)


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
    accept_poor: bool = False,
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
        ``sequence`` (views must stay still for 3 frames), ``snapshots`` (every image a view) or ``auto``:
        decided from the data: frames more than 0.5 s apart, file names that are not time stamps
        (``0000.png``, ``IMG_12.jpg``) or a sequence without a single still run are snapshots.
    min_views, max_views
        Fewest usable views, most views kept.
    image_topic, kelvin_per_count
        Bags: the image topic; the scale of mono16 counts.
    accept_poor
        Return a calibration that fails the trust checks (:func:`thermomap.calib.trust.trust_problems`:
        fit RMS, held-out error, σ of fx, fy, cx, cy, image coverage, view count) instead of refusing
        it; its :attr:`IntrinsicsRun.problems` say why, and the file marks it ``quality: poor``.
    progress
        ``progress(frames_done, total)``.

    Raises
    ------
    InputError
        Bad options or input, too few usable views (the message says why), a calibration that fails
        the trust checks (unless ``accept_poor``; the message gives the reasons).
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
    if frames not in ("auto", "sequence", "snapshots"):
        raise InputError(f"--frames must be auto, sequence or snapshots, got {frames!r}")
    snapshots = frames == "snapshots"
    frame_iter: Iterator[ThermalFrame]
    again: Callable[[], Iterator[ThermalFrame]] | None
    with contextlib.ExitStack() as stack:
        if is_bag(source):
            bag = stack.enter_context(BagReader(source))
            total = bag.message_count(image_topic)

            def read_bag() -> Iterator[ThermalFrame]:
                for f in bag.images(image_topic, kelvin_per_count):
                    yield _real_frame(f, f"{source} ({image_topic})")

            frame_iter = read_bag()
            if frames == "auto":
                head, frame_iter = _peek(frame_iter, _STAMP_PEEK)
                snapshots = snapshots_from_stamps([f.stamp_ns for f in head])
            again = read_bag
        elif source.is_dir():
            images = _folder_images(source)
            total = len(images)
            if frames == "auto":
                snapshots = snapshots_from_names([p.stem for p in images])
            frame_iter = _read_folder(images, kelvin_per_count)
            again = lambda: _read_folder(images, kelvin_per_count)  # noqa: E731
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
                snapshot_frames=again if frames == "auto" else None,
            )
        except InputError as err:
            if err.path is None:
                raise InputError(err.reason, source) from err
            raise
    views_used = [v.detection.corners_uv for v in sequence.selection.selected if v.detection is not None]
    object_points = plate.pattern.object_points()
    held_out = held_out_errors(views_used, object_points, sequence.result)
    problems = trust_problems(sequence.result, views_used, held_out)
    if problems and not accept_poor:
        raise InputError(
            f"the calibration cannot be trusted: {'; '.join(problems)} "
            "(--accept-poor writes it anyway, marked as poor)",
            source,
        )
    return IntrinsicsRun(sequence, sequence.snapshots, source, held_out, tuple(problems))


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
