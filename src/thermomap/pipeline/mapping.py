"""The mapping stage: temperatures for every LiDAR point, of one frame (:func:`map_frame`) or of a recording.

:func:`map_frame` maps one cloud with one synchronised thermal image under a
:class:`~thermomap.pipeline.calibration.Calibration` (its ring offsets applied, its camera model with
distortion, the ring-aware depth test); :func:`map_recording` does it for every synchronised pair of a
bag or folder and writes the coloured and temperature clouds, pictures and, optionally, the fused map.
"""

from __future__ import annotations

import itertools
import logging
import os
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
import numpy.typing as npt

from thermomap.errors import InputError
from thermomap.geometry import PoseTrack
from thermomap.io.atomic import atomic_dir
from thermomap.io.bags import BagReader, BagWriter, is_bag
from thermomap.io.clouds import read_cloud, write_cloud
from thermomap.io.folders import pair_folder
from thermomap.io.point_times import STAMP_CONVENTIONS, StampAt, point_times_ns, time_field
from thermomap.limits import MAX_KELVIN, MAX_VOXEL_M, MIN_VOXEL_M, check_number, check_output_path
from thermomap.mapping import COUNT_KEYS, MappingResult, OcclusionConfig, map_temperatures
from thermomap.mapping.colormap import colorize
from thermomap.mapping.fusion import VoxelMap, observation_weights
from thermomap.mapping.motion import Deskewed, NotCoveredError
from thermomap.mapping.uncertainty import (
    DEFAULT_UNCERTAINTY,
    PointUncertainty,
    UncertaintyModel,
    temperature_sigma,
)
from thermomap.pipeline.calibration import Calibration, CalibrationLike, as_calibration
from thermomap.pipeline.motion import (
    DEFAULT_SWEEP_PERIOD_NS,
    Motion,
    compensate,
    has_tf,
    sector_time_ns,
    sweep_period_of,
    trajectory_for,
)
from thermomap.pipeline.sources import SyncedPair, load_tum, poses_from_bag, synced_pairs
from thermomap.radiometry.flir import load_flir_settings
from thermomap.topics import DEFAULT_CLOUD_TOPIC, DEFAULT_IMAGE_TOPIC, INTENSITY_CLOUD_TOPIC, RGB_CLOUD_TOPIC
from thermomap.types import PointCloud, ThermalFrame, physical_kelvin, physical_points

__all__ = [
    "MapRunOptions",
    "MapRunResult",
    "MappedFrame",
    "check_map_options",
    "map_frame",
    "map_recording",
]

log = logging.getLogger(__name__)

_RANGE_FRAMES = 10  # frames the automatic colour range is taken from


@dataclass(frozen=True)
class MapRunOptions:
    image_topic: str = DEFAULT_IMAGE_TOPIC
    cloud_topic: str = DEFAULT_CLOUD_TOPIC
    max_dt_ns: int = 30_000_000
    occlusion: bool = True
    range_k: tuple[float, float] | None = None
    cloud_format: str = "pcd"  # pcd | ply | bag
    fuse: bool = False
    poses: str | None = None  # "tf" or a TUM file
    voxel_m: float = 0.05
    kelvin_per_count: float = 0.01
    cloud_suffix: str | None = None
    max_frames: int | None = None
    flir_settings: Path | None = None  # YAML of values replacing those stored in FLIR files (folders)
    deskew: str = "auto"  # auto | on | off: motion compensation (auto: when the clouds carry point times)
    trajectory: str = "auto"  # auto | tf | odometry | a TUM file: the sensor's path for motion compensation
    stamp_at: StampAt = "start"  # what relative per-point times are relative to: start | end of the sweep


@dataclass
class MapRunResult:
    out_dir: Path
    frames: int = 0
    counts: dict[str, int] = field(default_factory=dict)
    range_k: tuple[float, float] | None = None
    fused_voxels: int = 0
    pictures: list[Path] = field(default_factory=list)
    ring_offsets_applied: int = 0  # rings of the calibration whose range offset was applied to the points
    trajectory: str | None = None  # where the motion compensation's trajectory came from; None: none applied
    uncovered: int = 0  # clouds skipped because they reach past the trajectory (first or last sweep)


@dataclass(frozen=True, eq=False)
class MappedFrame:
    """One cloud mapped with one thermal image.

    Attributes
    ----------
    cloud
        The points as the extrinsic holds them (corrected for the calibration's ring offsets, if any), in
        the input cloud's frame and stamp, with the input's fields and ``temperature`` (float64 kelvin,
        NaN where the point got none: outside the image, behind the camera, hidden from it, or no data).
    result
        Per point: pixel, range, visibility, incidence, and the outcome counts.
    deskewed
        With motion compensation: the points in the LiDAR frame at the image's exposure (those the
        temperatures were looked up for) and the sensor's pose then; None without.
    uncertainty
        Per point: the temperature's σ (also the cloud's ``temperature_sigma`` field, kelvin) and whether
        it is flagged as uncertain (:mod:`thermomap.mapping.uncertainty`); None when not asked for.
    """

    cloud: PointCloud
    result: MappingResult
    deskewed: Deskewed | None = None
    uncertainty: PointUncertainty | None = None

    @property
    def temperature_k(self) -> npt.NDArray[np.float64]:
        """(N,) temperature of every point, kelvin; NaN where none."""
        return self.result.temperature_k


def map_frame(
    cloud: PointCloud,
    image: ThermalFrame | npt.ArrayLike,
    calibration: CalibrationLike,
    *,
    occlusion: bool | OcclusionConfig = True,
    name: str | os.PathLike[str] | None = None,
    motion: Motion | None = None,
    uncertainty: UncertaintyModel | None = DEFAULT_UNCERTAINTY,
) -> MappedFrame:
    """Give every point of ``cloud`` the temperature the thermal ``image`` sees there.

    Parameters
    ----------
    cloud
        A LiDAR cloud (metres, LiDAR frame); its ``ring`` field, when present, drives the depth test's mesh.
    image
        A radiometric frame (mono16 counts or 32FC1 kelvin) or an (H, W) array in kelvin, of the calibration's
        image size.
    calibration
        A :class:`~thermomap.pipeline.calibration.Calibration` with an extrinsic, or its file.
    occlusion
        Hide points the camera cannot see (parallax between the sensors); ``False`` is the naive projection.
    name
        Where the cloud comes from, named in errors.
    motion
        Motion compensation (:class:`~thermomap.pipeline.motion.Motion`): every point is deskewed from its
        own capture time to the image's stamp (its exposure) before it is projected and depth-tested; the
        image must then be a :class:`~thermomap.types.ThermalFrame`. None: the points as they are.
    uncertainty
        The sensors' noise for every point's temperature σ (with the calibration's covariance, when it has
        one); None: no σ.

    Returns
    -------
    MappedFrame
        The cloud (its points as given) with ``temperature`` and ``temperature_sigma`` fields and the
        per-point result.

    Raises
    ------
    InputError
        No extrinsic, an image that carries no temperature, has another size or is no physical frame
        (:func:`~thermomap.types.physical_kelvin`: smaller than 2×2 or ≤ 0 K), rings
        unknown for the calibration's ring offsets; with ``motion``, a cloud without (or with bad)
        per-point times or a trajectory that does not cover the cloud and the image.
    """
    cal = as_calibration(calibration)
    T = cal.extrinsic("mapping")
    if isinstance(image, ThermalFrame):
        if not image.is_radiometric:
            raise InputError(
                f"image encoding {image.encoding!r} carries no temperature (mono16 or 32FC1 needed)", name
            )
        kelvin = image.temperature_k()
    else:
        kelvin = np.asarray(image, dtype=np.float64)
        if kelvin.ndim != 2:
            raise InputError(f"a thermal image in kelvin must be (H, W), got shape {kelvin.shape}", name)
    physical_kelvin(kelvin, name)
    try:
        camera = cal.camera_for(kelvin.shape[1], kelvin.shape[0])
    except InputError as err:
        if name is None:
            raise
        raise InputError(f"{err.reason} ({err.path or 'the calibration'})", name) from err
    physical_points(cloud.points, name, from_sensor=True)  # a LiDAR-frame cloud: within 10 km
    points = cal.lidar_points(cloud, name)
    deskewed = _deskewed(points, image, motion, name)
    geometry = points.points if deskewed is None else deskewed.points
    result = map_temperatures(
        geometry, kelvin, camera, T, occlusion=occlusion, ring=points.fields.get("ring")
    )
    fields = dict(points.fields)
    fields["temperature"] = result.temperature_k
    sigma = None
    if uncertainty is not None:
        sigma = temperature_sigma(
            geometry,
            result.uv,
            kelvin,
            camera,
            T,
            cal.covariance,
            _with_ring_sigma(uncertainty, cal),
            mapped=np.isfinite(result.temperature_k),
            range_m=result.range_m,
        )
        fields["temperature_sigma"] = sigma.sigma_k
    return MappedFrame(
        PointCloud(points.points, fields, points.stamp_ns, points.frame_id),
        result,
        deskewed=deskewed,
        uncertainty=sigma,
    )


def _with_ring_sigma(model: UncertaintyModel, cal: Calibration) -> UncertaintyModel:
    """``model`` with the calibration's ring offsets' σ (their RMS over the rings applied), if any."""
    offsets = cal.ring_offsets
    if offsets is None or model.ring_offset_sigma_m > 0.0 or not cal.ring_offsets_applied:
        return model
    std = np.asarray(offsets.std_m, dtype=np.float64)
    std = std[np.isfinite(std)]
    return replace(model, ring_offset_sigma_m=float(np.sqrt(np.mean(std**2)))) if std.size else model


def _deskewed(
    points: PointCloud,
    image: ThermalFrame | npt.ArrayLike,
    motion: Motion | None,
    name: str | os.PathLike[str] | None,
) -> Deskewed | None:
    """The points at the image's exposure (``motion``), or None (no motion compensation)."""
    if motion is None:
        return None
    if not isinstance(image, ThermalFrame):
        raise ValueError("motion compensation needs the image as a ThermalFrame (its stamp is the exposure)")
    return compensate(points, image.stamp_ns, motion, name)


def _pose_track(source: Path, options: MapRunOptions, child_frame: str) -> PoseTrack:
    if options.poses in (None, "tf"):
        return poses_from_bag(source, child_frame)
    path = Path(options.poses)
    if not path.exists():
        raise InputError("no such trajectory file", path)
    return load_tum(path)


def _clouds(source: Path, options: MapRunOptions) -> Iterator[PointCloud]:
    """The clouds of a bag (topic ``options.cloud_topic``) or of a folder's pairs, in order."""
    if is_bag(source) or not source.is_dir():
        with BagReader(source) as bag:
            yield from bag.clouds(options.cloud_topic)
        return
    for pair in pair_folder(source, cloud_suffix=options.cloud_suffix):
        yield read_cloud(pair.cloud_path)


def _motion_for(source: Path, options: MapRunOptions) -> Motion | None:
    """The motion compensation of a run (``--deskew``), or None when it is off.

    ``auto``: on when the clouds carry per-point times (a warning says when they do not) and there is a
    trajectory (``--trajectory``, or for a bag its ``/tf`` or odometry over two clouds or more; a folder of
    pairs needs ``--trajectory``); ``on``: refuse clouds without. The sweep period is the spacing of the
    first two cloud stamps.
    """
    if options.deskew == "off":
        return None
    first = list(itertools.islice(_clouds(source, options), 2))
    if not first:
        return None  # the pairing says what is missing
    if time_field(first[0]) is None:
        if options.deskew == "on":
            point_times_ns(first[0], name=source)  # raises: no time field
        log.warning("%s: the clouds carry no per-point time; mapping without motion compensation", source)
        return None
    if (
        len(first) < 2
        and options.trajectory == "auto"
        and not has_tf(source, first[0].frame_id or "velodyne")
    ):
        log.warning("%s: one cloud and no /tf: mapping without motion compensation", source)
        return None
    period = sweep_period_of([c.stamp_ns for c in first]) if len(first) > 1 else DEFAULT_SWEEP_PERIOD_NS
    if not 0 < period <= 1_000_000_000:
        period = DEFAULT_SWEEP_PERIOD_NS
    track, where = trajectory_for(
        source,
        options.trajectory,
        first[0].frame_id or "velodyne",
        _clouds(source, options),
        options.stamp_at,
    )
    gap = round(1.5 * period) if where == "odometry" else None
    return Motion(track, options.stamp_at, period, where, gap)


def _capture_time(cal: Calibration, motion: Motion | None) -> Callable[[PointCloud], int] | None:
    """With motion compensation, the time a cloud is paired with an image by (:func:`sector_time_ns`)."""
    if motion is None or cal.intrinsics.width <= 0 or cal.intrinsics.height <= 0:
        return None
    camera = cal.camera_for(cal.intrinsics.width, cal.intrinsics.height)
    T = cal.extrinsic("mapping")
    stamp_at = motion.stamp_at
    return lambda cloud: sector_time_ns(cloud, camera, T, stamp_at)


def check_map_options(options: MapRunOptions) -> None:
    """Raise :class:`InputError` for an option of :func:`map_recording` outside its stated range.

    ``kelvin_per_count`` in (0, 1000] K/count, ``voxel_m`` in [1 mm, 100 m]
    (:data:`~thermomap.limits.MIN_VOXEL_M`), ``max_dt_ns`` in (0, 1 s], a fixed ``range_k`` finite with
    ``lo < hi``.
    """
    check_number("--kelvin-per-count", options.kelvin_per_count, 0.0, 1000.0, unit="K/count")
    check_number("--voxel-m", options.voxel_m, MIN_VOXEL_M, MAX_VOXEL_M, lo_open=False, unit="m")
    check_number("--max-dt-ms", options.max_dt_ns / 1e6, 0.0, 1000.0, unit="ms")
    if options.deskew not in ("auto", "on", "off"):
        raise InputError(f"--deskew must be auto, on or off, got {options.deskew!r}")
    if options.stamp_at not in STAMP_CONVENTIONS:
        raise InputError(
            f"--stamp-at must be one of {', '.join(STAMP_CONVENTIONS)}, got {options.stamp_at!r}"
        )
    if options.range_k is not None:
        lo, hi = options.range_k
        check_number("--range LO", lo, 0.0, MAX_KELVIN, unit="K")
        check_number("--range HI", hi, lo, MAX_KELVIN, unit="K")


def _no_temperature(
    totals: dict[str, int], frames: int, source: Path, calibration: Path | None
) -> InputError:
    counts = ", ".join(f"{k} {v}" for k, v in totals.items() if v or k == "total")
    which = f"the calibration ({calibration})" if calibration is not None else "the calibration"
    return InputError(
        f"no point of any cloud got a temperature ({frames} clouds; points: {counts}); "
        f"check {which} and the images",
        source,
    )


def map_recording(
    source: Path,
    calibration: CalibrationLike,
    out_dir: Path,
    options: MapRunOptions = MapRunOptions(),
    progress: Callable[[int, int], None] | None = None,
) -> MapRunResult:
    """Map every synchronised pair of ``source`` and write the clouds, pictures and (optionally) the fused map.

    Output folder (written atomically)::

        OUT/pointcloud_rgb/NNNNNN_<stamp>.pcd        x y z rgb (false colour, uint32 0x00RRGGBB)
        OUT/pointcloud_intensity/NNNNNN_<stamp>.pcd  x y z intensity temperature temperature_sigma
                                                     (kelvin; NaN = none)
        OUT/mapped.bag                               /pointcloud_rgb and /pointcloud_intensity (--format bag)
        OUT/fused_map.ply                            x y z temperature count spread temperature_sigma (--fuse)
        OUT/overlay.png, OUT/cloud_view.png          pictures of the first pair and of the mapped clouds
        OUT/sigma.png                                the first pair's points coloured by their σ
        OUT/summary.yml

    When the calibration carries per-laser range offsets (``lidarRingRangeOffsets``), every cloud is
    corrected once as it comes in (:meth:`Calibration.lidar_points`): the temperatures are looked up, and the
    clouds and the fused map written, at the corrected points (the points the extrinsic was estimated for);
    ``summary.yml`` says how many rings carried an offset.

    Raises
    ------
    InputError
        ``out_dir`` exists (checked first, before anything is read), a bad calibration, source or option
        (:func:`check_map_options`), or no point of any cloud got a temperature (nothing is written).
    """
    if check_output_path(out_dir).exists():
        raise InputError("exists already (choose another --out)", out_dir)
    check_map_options(options)
    flir_settings = None if options.flir_settings is None else load_flir_settings(options.flir_settings)
    cal = as_calibration(calibration)
    cal.extrinsic("map")
    if cal.intrinsics.width <= 0 or cal.intrinsics.height <= 0:
        log.warning("%s has no imageSize; taking it from the first image", cal.source or "the calibration")
    motion = _motion_for(source, options)
    capture = _capture_time(cal, motion)
    result = MapRunResult(
        out_dir,
        ring_offsets_applied=cal.ring_offsets_applied,
        trajectory=None if motion is None else motion.source,
    )
    totals = dict.fromkeys(COUNT_KEYS, 0)
    fused = VoxelMap(voxel_m=options.voxel_m) if options.fuse else None
    track: PoseTrack | None = None
    range_k = options.range_k
    pending: list[tuple[SyncedPair, npt.NDArray[np.float64]]] = []
    first: tuple[npt.NDArray[np.float64], MappingResult] | None = None
    first_sigma: PointUncertainty | None = None
    with_temperature = 0  # points that got a finite temperature, over all frames
    ends = [
        0,
        0,
    ]  # clouds skipped before the first mapped one, and after: one each may reach past the trajectory
    with atomic_dir(out_dir) as tmp:
        bag = BagWriter(tmp / "mapped.bag") if options.cloud_format == "bag" else None
        if options.cloud_format != "bag":
            (tmp / "pointcloud_rgb").mkdir()
            (tmp / "pointcloud_intensity").mkdir()
        last: list[PointCloud] = []

        def emit(pair: SyncedPair, temperature: npt.NDArray[np.float64]) -> None:
            assert range_k is not None
            rgb, _ = colorize(temperature, range_k)
            cloud = pair.cloud
            rgb_cloud = PointCloud(cloud.points, {"rgb": rgb}, cloud.stamp_ns, cloud.frame_id)
            last[:] = [rgb_cloud]
            t32 = temperature.astype(np.float32)
            int_fields: dict[str, npt.NDArray[np.generic]] = {"intensity": t32, "temperature": t32}
            if "temperature_sigma" in cloud.fields:
                int_fields["temperature_sigma"] = np.asarray(cloud.fields["temperature_sigma"], np.float32)
            int_cloud = PointCloud(cloud.points, int_fields, cloud.stamp_ns, cloud.frame_id)
            if bag is not None:
                bag.write_cloud(RGB_CLOUD_TOPIC, rgb_cloud)
                bag.write_cloud(INTENSITY_CLOUD_TOPIC, int_cloud)
            else:
                name = f"{pair.index:06d}_{cloud.stamp_ns}.{options.cloud_format}"
                write_cloud(tmp / "pointcloud_rgb" / name, rgb_cloud)
                write_cloud(tmp / "pointcloud_intensity" / name, int_cloud)

        def flush() -> tuple[float, float]:
            # The automatic colour range, once (colorize logs it), from the pending frames; then write them.
            # Called once some pending frame has a temperature (else the range would be NaN).
            nonlocal range_k
            _, range_k = colorize(np.concatenate([t for _, t in pending]))
            for p, t in pending:
                emit(p, t)
            pending.clear()
            return range_k

        try:
            for pair in synced_pairs(
                source,
                image_topic=options.image_topic,
                cloud_topic=options.cloud_topic,
                max_dt_ns=options.max_dt_ns,
                cloud_suffix=options.cloud_suffix,
                kelvin_per_count=options.kelvin_per_count,
                flir_settings=flir_settings,
                capture_ns=capture,
            ):
                if options.max_frames is not None and result.frames >= options.max_frames:
                    break
                name = source if pair.image_path is None else pair.image_path
                physical_points(pair.cloud.points, pair.cloud_path or source, from_sensor=True)
                try:
                    frame = map_frame(
                        pair.cloud, pair.frame, cal, occlusion=options.occlusion, name=name, motion=motion
                    )
                except NotCoveredError as err:
                    # The first or last sweep of a recording may reach past its trajectory: skipped, counted.
                    result.uncovered += 1
                    ends[result.frames > 0] += 1
                    if max(ends) > 1:
                        raise InputError(
                            f"{err.reason} ({result.uncovered} clouds outside the trajectory): give a "
                            "trajectory that covers the recording, or --deskew off",
                            source,
                        ) from err
                    log.warning("%s: cloud at %d skipped: %s", source, pair.cloud.stamp_ns, err.reason)
                    continue
                mapped = frame.result
                pair = replace(pair, cloud=frame.cloud)
                for key in COUNT_KEYS:
                    totals[key] += int(mapped.counts.get(key, 0))
                if result.frames == 0:
                    first = (pair.frame.temperature_k(), mapped)
                    first_sigma = frame.uncertainty
                if fused is not None:
                    if track is None:  # --poses, else the motion compensation's trajectory, else /tf
                        own = motion is not None and options.poses is None
                        track = (
                            motion.track
                            if own and motion
                            else _pose_track(source, options, pair.cloud.frame_id or "velodyne")
                        )
                    # Deskewed: the points at the image's time; else the cloud as it is, at its stamp.
                    d = frame.deskewed
                    points_now, stamp_now = (
                        (pair.cloud.points, pair.cloud.stamp_ns) if d is None else (d.points, d.reference_ns)
                    )
                    T_world = track.at(stamp_now)
                    if T_world is not None:
                        weights = observation_weights(mapped.range_m, mapped.cos_incidence)
                        sigma = None if frame.uncertainty is None else frame.uncertainty.sigma_k
                        fused.add(T_world.apply(points_now), mapped.temperature_k, weights, sigma)
                result.frames += 1
                with_temperature += int(np.count_nonzero(np.isfinite(mapped.temperature_k)))
                if range_k is None:
                    pending.append((pair, mapped.temperature_k))
                    # Frames without any temperature keep the range pending: it needs one.
                    if len(pending) >= _RANGE_FRAMES and with_temperature:
                        range_k = flush()
                else:
                    emit(pair, mapped.temperature_k)
                if progress:
                    progress(result.frames, 0)
            if pending and with_temperature:
                range_k = flush()
        finally:
            if bag is not None:
                bag.close()
        if result.frames == 0:
            raise InputError(
                f"no cloud has an image within {options.max_dt_ns / 1e6:g} ms (topics {options.image_topic}, "
                f"{options.cloud_topic}); try a larger --max-dt-ms",
                source,
            )
        if not with_temperature:
            raise _no_temperature(totals, result.frames, source, cal.source)
        result.range_k = range_k
        result.counts = totals
        from thermomap.report.mapping_pictures import cloud_view_picture, overlay_picture

        # Drawn now, in the clouds' colour range: colouring the first frame alone would compute (and log)
        # a second automatic range.
        assert first is not None
        result.pictures.append(overlay_picture(tmp / "overlay.png", first[0], first[1], range_k))
        if first_sigma is not None:
            from thermomap.report.health_pictures import sigma_picture

            result.pictures.append(
                sigma_picture(
                    tmp / "sigma.png", first[0], first[1].uv, first_sigma.sigma_k, first_sigma.flagged
                )
            )
        if fused is not None:
            fmap = fused.finalize()
            result.fused_voxels = len(fmap)
            write_cloud(
                tmp / "fused_map.ply",
                PointCloud(
                    fmap.centres,
                    {
                        "temperature": fmap.temperature_k.astype(np.float32),
                        "count": fmap.count.astype(np.uint32),
                        "spread": fmap.spread_k.astype(np.float32),
                        "temperature_sigma": fmap.sigma_k.astype(np.float32),
                    },
                    frame_id=track.frame_id if track else "map",
                ),
            )
        result.pictures.append(cloud_view_picture(tmp / "cloud_view.png", last[0], range_k))
        import yaml

        (tmp / "summary.yml").write_text(
            yaml.safe_dump(
                {
                    "source": str(source),
                    "calibration": str(cal.source) if cal.source is not None else None,
                    "frames": result.frames,
                    "counts": totals,
                    "colour_range_k": list(range_k) if range_k else None,
                    "fused_voxels": result.fused_voxels,
                    "ring_offsets_applied": result.ring_offsets_applied,
                },
                sort_keys=False,
            )
        )
    result.pictures = [out_dir / p.name for p in result.pictures]
    return result
