"""The reflection removal stage: moving thermal reflections taken out of the frames of a marked plate.

:func:`remove_reflections` reads a bag with frames of a ``marked_plate`` target and registers every frame
to the plate: by its markers (default), or with ``registration="lidar"`` by the 3D model, the plate's pose
from each LiDAR scan under the calibration (scans corrected for its per-laser range offsets), interpolated
to each image's stamp (:func:`lidar_plate_track`) and refined by the plate's own thermal texture
(``refine="ecc"``). It writes ``OUT/corrected/<stamp_ns>.png`` (16-bit, the input's encoding; ``.tiff``
for 32FC1), ``OUT/masks/<stamp_ns>.png``, ``OUT/before_after.png`` and, with ``bag=True``,
``OUT/corrected.bag`` with the corrected image topic; the folder appears only when complete.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np
import numpy.typing as npt

from thermomap.errors import InputError
from thermomap.geometry import PoseTrack
from thermomap.io import BagReader, BagWriter, atomic_dir, write_image, write_png8
from thermomap.limits import check_output_path
from thermomap.mapping.colormap import colormap_lut
from thermomap.pipeline.calibration import Calibration, CalibrationLike, as_calibration
from thermomap.reflection import (
    ReflectionPipeline,
    TextureAligner,
    homography_from_pose,
    make_remover,
    plate_pose_from_cloud,
    plate_pose_track,
    reference_m_per_px,
)
from thermomap.reflection.pipeline import Method
from thermomap.reflection.remover import ReflectionPolarity
from thermomap.report.framed import ColourBar, framed_picture
from thermomap.targets import MarkedPlateTarget, Target, load_target_as
from thermomap.topics import DEFAULT_CLOUD_TOPIC, DEFAULT_IMAGE_TOPIC
from thermomap.types import PointCloud, ThermalFrame, physical_kelvin

__all__ = ["ReflectionRun", "before_after_picture", "lidar_plate_track", "remove_reflections"]

PathLike = str | os.PathLike[str]
Registration = Literal["markers", "lidar"]


@dataclass(frozen=True)
class ReflectionRun:
    """What :func:`remove_reflections` did.

    Attributes
    ----------
    out_dir
        The output folder.
    written
        Corrected frames written.
    rejected
        Frames without a registration (markers not found, or no plate pose near their stamp).
    warmup_frames
        Frames the remover needs before its estimate holds.
    registration
        ``markers`` or ``lidar``.
    refine_failures
        Frames the texture alignment could not refine (None without it).
    """

    out_dir: Path
    written: int
    rejected: int
    warmup_frames: int
    registration: Registration
    refine_failures: int | None = None

    def summary(self) -> str:
        why = "markers not found" if self.registration == "markers" else "no plate pose within 150 ms"
        refined = (
            ""
            if self.refine_failures is None
            else f"; {self.refine_failures} frame(s) not refined by the texture"
        )
        return (
            f"{self.out_dir}: {self.written} corrected frames, {self.rejected} rejected ({why}); "
            f"warm-up {self.warmup_frames} frames{refined}"
        )


def lidar_plate_track(
    clouds: Iterable[PointCloud],
    target: MarkedPlateTarget,
    calibration: Calibration,
    *,
    name: PathLike | None = None,
    topic: str = DEFAULT_CLOUD_TOPIC,
) -> tuple[PoseTrack, float]:
    """The plate's pose from every scan (under the calibration's extrinsic and ring offsets), and the
    reference pixel size of the first scan's pose (depth of the plate centre / focal length, metres).

    Raises
    ------
    InputError
        No extrinsic, or no scan shows the plate.
    """
    T = calibration.extrinsic("--registration lidar")
    rng = np.random.default_rng(0)
    poses = []
    for cloud in clouds:
        pose = plate_pose_from_cloud(calibration.lidar_points(cloud, name), target, T.matrix, rng=rng)
        if pose is not None:
            poses.append(pose)
    if not poses:
        raise InputError(f"no scan on {topic} shows the plate", name)
    first = min(poses, key=lambda p: p.stamp_ns)
    focal_px = float(calibration.intrinsics.K[0, 0])
    return plate_pose_track(poses), reference_m_per_px(first.T_cam_plate, focal_px, target.plate_size_m)


def before_after_picture(before_k: npt.ArrayLike, after_k: npt.ArrayLike) -> npt.NDArray[np.uint8]:
    """A frame before and after removal side by side, false-coloured on the corrected frame's range.

    Returns an RGB picture titled "before | after" with a colour bar in kelvin (inferno).
    """
    a, b = np.asarray(before_k, dtype=np.float32), np.asarray(after_k, dtype=np.float32)
    finite = b[np.isfinite(b)]
    lo, hi = (float(v) for v in np.percentile(finite, [1.0, 99.5])) if finite.size else (0.0, 1.0)
    hi = max(hi, lo + 1e-3)
    gap = np.full((a.shape[0], 6), np.nan, dtype=np.float32)
    both = np.hstack([a, gap, b])
    level = np.clip(np.nan_to_num((both - lo) / (hi - lo) * 255, nan=0.0), 0, 255).astype(np.intp)
    rgb = colormap_lut("inferno")[level]
    rgb[:, a.shape[1] : a.shape[1] + gap.shape[1]] = 255
    title = "before | after: the reflection removed (same colour scale)"
    return framed_picture(rgb, title, colour_bar=ColourBar("inferno", lo, hi, "temperature (K)"))


def remove_reflections(
    source: PathLike,
    target: Target | PathLike,
    out_dir: PathLike,
    *,
    calibration: CalibrationLike | None = None,
    method: Method = "envelope",
    w_fast: float | None = None,
    w_slow: float | None = None,
    threshold_k: float | None = None,
    window: int | None = None,
    edge_px: float | None = None,
    tolerance_px: int | None = None,
    polarity: ReflectionPolarity = "warm",
    registration: Registration = "markers",
    refine: Literal["ecc", "none"] = "ecc",
    image_topic: str = DEFAULT_IMAGE_TOPIC,
    cloud_topic: str = DEFAULT_CLOUD_TOPIC,
    bag: bool = False,
    progress: Callable[[int, int], None] | None = None,
) -> ReflectionRun:
    """Remove moving reflections from every frame of a bag of a marked plate and write the results.

    Parameters
    ----------
    source
        A ROS 1 bag or ROS 2 bag folder with radiometric frames (mono16 or 32FC1).
    target
        The ``marked_plate`` (``target.yml``).
    out_dir
        Output folder (must not exist).
    calibration
        The camera (registration follows its distortion) and, for ``registration="lidar"``, the extrinsic.
    method, w_fast, w_slow, threshold_k, window, edge_px, tolerance_px, polarity
        The remover (:func:`thermomap.reflection.make_remover`): ``envelope`` (default) or ``paper`` (the two
        moving averages); unset parameters keep their defaults; ``polarity`` (envelope): ``warm``
        (default), ``cold`` or ``both`` reflections.
    registration, refine
        ``markers`` or ``lidar``; with ``lidar``, ``ecc`` refines by the plate's texture, ``none`` does not.
    image_topic, cloud_topic
        The bag's topics.
    bag
        Also write ``OUT/corrected.bag``.
    progress
        ``progress(frames_done, total)``.

    Raises
    ------
    InputError
        ``out_dir`` exists, a bad target, option or calibration, frames that are not radiometric.
    """
    out = check_output_path(out_dir)
    if out.exists():
        raise InputError("exists already (choose another --out)", out)
    plate = load_target_as(target, (MarkedPlateTarget,), "reflection removal needs a marked_plate")
    cal = None if calibration is None else as_calibration(calibration)
    if registration == "lidar" and (cal is None or not cal.has_extrinsic):
        raise InputError(
            "--registration lidar needs --calibration with extrinsicRotTrans",
            None if cal is None else cal.source,
        )
    try:
        remover = make_remover(
            method,
            w_fast=w_fast,
            w_slow=w_slow,
            threshold_k=threshold_k,
            window=window,
            edge_px=edge_px,
            tolerance_px=tolerance_px,
            polarity=polarity,
        )
    except ValueError as err:
        raise InputError(str(err)) from err
    track, m_per_px = None, None
    if registration == "lidar":
        assert cal is not None
        with BagReader(source) as reader:
            track, m_per_px = lidar_plate_track(
                reader.clouds(cloud_topic), plate, cal, name=source, topic=cloud_topic
            )
    aligner = TextureAligner() if track is not None and refine == "ecc" else None
    pipe = ReflectionPipeline(
        plate, remover, camera=None if cal is None else cal.camera(), m_per_px=m_per_px, aligner=aligner
    )
    with atomic_dir(out) as tmp, BagReader(source) as reader:
        (tmp / "corrected").mkdir()
        (tmp / "masks").mkdir()
        writer = BagWriter(tmp / "corrected.bag") if bag else None
        if writer is not None:
            writer.open()
        try:
            written, picture = _process(reader, image_topic, pipe, tmp, writer, track, progress)
        except BaseException:
            if writer is not None:
                writer.abort()
            raise
        if writer is not None:
            writer.close()
        if not written:  # nothing to show: refuse (the atomic folder is removed) rather than leave it empty
            raise InputError(
                f"no frame was corrected ({reader.message_count(image_topic)} frames on {image_topic}: "
                f"{pipe.rejected} without the target found, {remover.warmup_frames} warm-up); "
                "check --target and that the recording shows the marked plate",
                source,
            )
        if picture is not None:
            write_png8(tmp / "before_after.png", before_after_picture(*picture))
    return ReflectionRun(
        out,
        written,
        pipe.rejected,
        remover.warmup_frames,
        registration,
        None if aligner is None else aligner.failures,
    )


def _process(
    reader: BagReader,
    image_topic: str,
    pipe: ReflectionPipeline,
    out: Path,
    writer: BagWriter | None,
    track: PoseTrack | None,
    progress: Callable[[int, int], None] | None,
) -> tuple[int, tuple[npt.NDArray[np.float64], npt.NDArray[np.floating[Any]]] | None]:
    written = 0
    picture = None
    warmup = pipe.remover.warmup_frames
    total = reader.message_count(image_topic)
    for i, frame in enumerate(reader.images(image_topic)):
        if not frame.is_radiometric:
            raise InputError(f"frames must be radiometric (mono16 or 32FC1), got {frame.encoding}")
        kelvin = physical_kelvin(frame.temperature_k(), f"{reader.path} ({image_topic}) frame {i}")
        if track is None:
            res = pipe.process(kelvin)
        else:
            T_cam_plate = track.at(frame.stamp_ns)
            if T_cam_plate is None:
                pipe.rejected += 1
                res = None
            else:
                res = pipe.process(kelvin, homography_from_pose(T_cam_plate.matrix))
        if progress is not None:
            progress(i + 1, total)
        if res is None:
            continue
        if frame.encoding == "mono16":
            counts = np.rint(res.corrected_k / frame.kelvin_per_count)
            image = np.clip(counts, 0, 65535).astype(np.uint16)
        else:
            image = res.corrected_k.astype(np.float32)
        corrected = ThermalFrame(
            image, frame.encoding, frame.stamp_ns, frame.frame_id, frame.kelvin_per_count
        )
        suffix = ".png" if frame.encoding == "mono16" else ".tiff"
        write_image(out / "corrected" / f"{frame.stamp_ns}{suffix}", corrected)
        write_png8(out / "masks" / f"{frame.stamp_ns}.png", res.mask.astype(np.uint8) * 255)
        if writer is not None:
            writer.write_image(image_topic, corrected)
        written += 1
        if picture is None or pipe.frames <= warmup + 1:
            picture = (kelvin, res.corrected_k)
    return written, picture
