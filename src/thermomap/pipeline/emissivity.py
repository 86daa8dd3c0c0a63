"""The emissivity stage: classify a marked plate's materials and correct its temperatures from many views.

:func:`correct_temperatures` reads a bag of a ``marked_plate`` seen from several viewing angles, registers
the frames to the first usable one with the plate poses found from the markers (PnP on the undistorted
marker centres), takes the viewing angles from those poses or from the LiDAR's plate plane, and hands them
to :mod:`thermomap.emissivity` (classification, batched fit with the scene's constraints).
"""

from __future__ import annotations

import logging
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import numpy.typing as npt
import yaml

from thermomap.camera.base import CameraModel
from thermomap.detect import find_plates
from thermomap.emissivity import (
    DEFAULT_CONTACT_SIGMA_K,
    METAL,
    EmissivityResult,
    FitOptions,
    PerPixelFit,
    classify_paper,
    correct_emissivity,
    fit_per_pixel,
    output_arrays,
    plate_plane,
    plate_points,
    reference_pixels_in_frames,
    resample_to_reference,
    summary,
    viewing_angles,
    viewing_angles_from_poses,
)
from thermomap.errors import CalibrationError, InputError
from thermomap.geometry import Plane, bracket
from thermomap.io.atomic import atomic_dir
from thermomap.io.bags import BagReader
from thermomap.io.images import write_image, write_png8
from thermomap.limits import check_output_path
from thermomap.pipeline.calibration import Calibration, CalibrationLike, as_calibration
from thermomap.reflection import MarkerNotFoundError, MarkerTracker
from thermomap.report.emissivity_pictures import materials_picture
from thermomap.targets import MarkedPlateTarget, load_target_as
from thermomap.topics import DEFAULT_CLOUD_TOPIC, DEFAULT_IMAGE_TOPIC
from thermomap.types import PointCloud, ThermalFrame, physical_kelvin

__all__ = [
    "EmissivityRunOptions",
    "EmissivityRunResult",
    "correct_temperatures",
    "emissivity_from_frames",
    "lidar_plate_candidates",
    "planes_at_stamps",
    "plate_mask",
    "plate_pose_from_markers",
]

log = logging.getLogger(__name__)

FloatArray = npt.NDArray[np.float64]
_MIN_FRAMES = 3  # the fit needs several viewing angles
_AGREE_ANGLE_RAD = np.radians(15.0)  # a LiDAR plate candidate must agree this well with the markers' plane
_AGREE_DISTANCE_M = 0.3


@dataclass(frozen=True)
class EmissivityRunOptions:
    """Settings of :func:`correct_temperatures`.

    Attributes
    ----------
    image_topic
        Thermal image topic of the bag.
    max_frames
        Use at most this many frames (``None``: all).
    contact_sigma_k
        Prior on the difference of the regions' mean temperatures in kelvin: a marked plate's tape is
        stuck on the plate, one body (default 1 K); ``None`` for no such prior (the metal's temperature
        then rests on radiometry alone and is usually poorly determined: the summary says so).
    ambient_k
        Known reflected temperature in kelvin; ``None`` to estimate it.
    ambient_sigma_k
        Standard deviation of the ``ambient_k`` prior, kelvin (``inf``: only a starting point).
    edge_margin_m
        Reference pixels closer than this to the plate's edge (in the plate frame) are left out.
    baseline_stride
        Also run the seed's method on every ``baseline_stride``-th row and column of the plate
        (labels by the sum of consecutive differences, then an independent 4-parameter fit per pixel):
        the comparison the paper reports. ``None``: not run (it is slow: ~1 s per 1000 pixels).
    angles_from
        ``"markers"``: viewing angles from the plate poses the markers give; ``"lidar"``: from the
        plate plane the LiDAR sees (needs clouds and the calibration's extrinsic), interpolated to
        each image's stamp between the two clouds around it. The markers register the views either way.
    cloud_topic
        Point cloud topic, for ``angles_from="lidar"``.
    max_plane_gap_ms
        With ``angles_from="lidar"``: an image is used only if LiDAR plate planes exist within this
        time before and after it (or one within a fifth of it); other frames are skipped and counted.
    """

    image_topic: str = DEFAULT_IMAGE_TOPIC
    max_frames: int | None = None
    contact_sigma_k: float | None = DEFAULT_CONTACT_SIGMA_K
    ambient_k: float | None = None
    ambient_sigma_k: float = float("inf")
    edge_margin_m: float = 0.005
    baseline_stride: int | None = None
    angles_from: str = "markers"
    cloud_topic: str = DEFAULT_CLOUD_TOPIC
    max_plane_gap_ms: float = 150.0

    def __post_init__(self) -> None:
        if self.angles_from not in ("markers", "lidar"):
            raise ValueError(f"angles_from must be 'markers' or 'lidar', got {self.angles_from!r}")
        if not self.max_plane_gap_ms > 0:
            raise ValueError(f"max_plane_gap_ms must be > 0, got {self.max_plane_gap_ms}")
        if self.max_frames is not None and self.max_frames < 1:
            raise ValueError(f"max_frames must be >= 1 or None, got {self.max_frames}")
        if self.baseline_stride is not None and self.baseline_stride < 1:
            raise ValueError(f"baseline_stride must be >= 1 or None, got {self.baseline_stride}")
        if not self.edge_margin_m >= 0:
            raise ValueError(f"edge_margin_m must be >= 0, got {self.edge_margin_m}")


@dataclass(frozen=True)
class EmissivityRunResult:
    """What one run found.

    Attributes
    ----------
    result
        The emissivity stage's result on the reference view's (H, W) pixel grid.
    T_cam_plate
        (F, 4, 4) plate poses of the frames used (the first is the reference view).
    stamps_ns
        (F,) stamps of the frames used, nanoseconds.
    frames_skipped
        Frames whose markers were not found.
    summary
        YAML-ready summary (:func:`thermomap.emissivity.summary` plus the frame counts, and the
        baseline's statistics under ``baseline`` when it ran).
    baseline
        The seed's per-pixel fit on the sampled pixels (NaN elsewhere), when
        ``EmissivityRunOptions.baseline_stride`` was set.
    baseline_labels
        (H, W) the seed's metal/dielectric labels (every plate pixel), with ``baseline``.
    """

    result: EmissivityResult
    T_cam_plate: FloatArray
    stamps_ns: npt.NDArray[np.int64]
    frames_skipped: int
    summary: dict[str, Any]
    baseline: PerPixelFit | None = None
    baseline_labels: npt.NDArray[np.int8] | None = None

    @property
    def frames_used(self) -> int:
        return int(self.T_cam_plate.shape[0])

    def warnings(self) -> list[str]:
        """One line per material whose corrected temperature is poorly determined: why, and what would fix it."""
        return _warning_lines(self.summary)

    def summary_lines(self) -> list[str]:
        """Human-readable lines: frames, ambient, noise, each material's n, k, ε and corrected median."""
        info = self.summary
        frames = info["frames"]
        lines = [
            f"{frames['used']} frames used, {frames['skipped']} skipped (markers not found); "
            f"T_amb {info['ambient_k']:.2f} ± {info['sigma_ambient_k']:.3f} K, noise {info['noise_k']:.3f} K"
        ]
        angles = info.get("viewing_angles", {})
        if angles.get("source") == "lidar":
            lines.append(
                f"  viewing angles from the LiDAR: plate found in {angles['plate_planes']} of {angles['clouds']} "
                f"clouds, {angles['frames_without']} frames without a plane around them; "
                f"median |LiDAR - markers| {angles['median_abs_difference_to_markers_deg']:.2f} deg"
            )
        for m in info["materials"]:
            corrected = info["classes"][m["label"]].get("corrected_k", {})
            median = f"{corrected['median']:.2f} K" if "median" in corrected else "n/a"
            lines.append(
                f"  {m['label']:<10} {m['pixels']:>7} px  n {m['n']:.3g}  k {m['k']:.3g}  "
                f"eps {m['normal_emissivity']:.3f} ± {m['sigma_normal_emissivity']:.3f}  "
                f"median corrected {median}"
            )
        lines.extend(f"  {line}" for line in self.warnings())
        base = info.get("baseline")
        if base is not None:
            parts = [
                f"{name} {base[name]['median_k']:.2f} K ({base[name]['pixels']} px)"
                for name in ("metal", "dielectric")
                if "median_k" in base[name]
            ]
            lines.append(
                f"  seed per-pixel baseline (every {base['stride_px']} px): median " + ", ".join(parts)
            )
        return lines


def _warning_lines(info: dict[str, Any]) -> list[str]:
    out = []
    for name, entry in info.get("determination", {}).items():
        if not entry["determined"]:
            out.append(
                f"warning: the {name}'s corrected temperature is poorly determined "
                f"({'; '.join(entry['reasons'])}); it would be determined by "
                + " or ".join(entry["would_determine_it"])
            )
    return out


def check_centres(centres_px: npt.ArrayLike, m: int) -> FloatArray:
    """Return marker centres as a finite float64 (M, 2) array.

    Raises
    ------
    ValueError
        If the shape is not ``(m, 2)`` or a value is not finite.
    """
    c = np.asarray(centres_px, dtype=np.float64)
    if c.shape != (m, 2):
        raise ValueError(f"centres_px must have shape ({m}, 2), got {c.shape}")
    if not np.isfinite(c).all():
        raise ValueError("centres_px must be finite")
    return c


def plate_pose_from_markers(
    camera: CameraModel, target: MarkedPlateTarget, centres_px: npt.ArrayLike
) -> FloatArray:
    """Plate pose from the marker centres of one frame (planar PnP on undistorted centres).

    Parameters
    ----------
    camera
        Camera model; its ``unproject`` removes the lens distortion.
    target
        The marked plate (marker centres in the plate frame, metres).
    centres_px
        (M, 2) marker centres ``(u, v)`` in pixels, in the order of ``target.markers_m``.

    Returns
    -------
    numpy.ndarray
        (4, 4) ``T_cam_plate`` (plate frame to camera optical frame, metres).

    Raises
    ------
    CalibrationError
        If a centre cannot be undistorted or PnP fails or puts the plate behind the camera.
    """
    object_m = target.marker_points()
    centres = check_centres(centres_px, object_m.shape[0])
    rays = camera.unproject(centres)
    if not np.isfinite(rays).all():
        raise CalibrationError("a marker centre lies outside the camera model's invertible region")
    normalised = rays[:, :2] / rays[:, 2:3]
    ok, rvec, tvec = cv2.solvePnP(object_m, normalised, np.eye(3), None, flags=cv2.SOLVEPNP_IPPE)
    if ok:
        ok, rvec, tvec = cv2.solvePnP(
            object_m, normalised, np.eye(3), None, rvec, tvec, True, cv2.SOLVEPNP_ITERATIVE
        )
    if not ok:
        raise CalibrationError("PnP on the marker centres failed")
    T = np.eye(4)
    T[:3, :3] = cv2.Rodrigues(rvec)[0]
    T[:3, 3] = np.asarray(tvec, dtype=np.float64).ravel()
    if T[2, 3] <= 0:
        raise CalibrationError("PnP put the plate behind the camera")
    return T


def plate_mask(
    camera: CameraModel, T_cam_plate: npt.ArrayLike, target: MarkedPlateTarget, margin_m: float = 0.0
) -> npt.NDArray[np.bool_]:
    """(H, W) True where a pixel's ray meets the plate at least ``margin_m`` inside its edge."""
    X = plate_points(camera, np.asarray(T_cam_plate, dtype=np.float64))
    w, h = target.plate_size_m
    with np.errstate(invalid="ignore"):
        x, y = X[..., 0], X[..., 1]
        inside = (x >= margin_m) & (x <= w - margin_m) & (y >= margin_m) & (y <= h - margin_m)
    return np.asarray(inside, dtype=np.bool_)


def emissivity_from_frames(
    frames_k: Iterable[tuple[int, npt.ArrayLike]],
    camera: CameraModel,
    target: MarkedPlateTarget,
    options: EmissivityRunOptions = EmissivityRunOptions(),
    lidar_candidates: Sequence[tuple[int, Sequence[Plane]]] | None = None,
) -> EmissivityRunResult:
    """Register frames of a marked plate by their markers, classify the materials and correct.

    Parameters
    ----------
    frames_k
        ``(stamp_ns, image_k)`` pairs, each image (H, W) apparent temperature in kelvin.
    camera
        The thermal camera model.
    target
        The marked plate seen in the frames.
    options
        Frame limit, fit priors, the plate-edge margin and where the viewing angles come from.
    lidar_candidates
        With ``options.angles_from == "lidar"``: per cloud ``(stamp_ns, planes)``, the plate-like
        planes found in it, already in the camera frame (:func:`lidar_plate_candidates`); the one that
        agrees with the markers' plane (within 15° and 0.3 m) is the plate.

    Returns
    -------
    EmissivityRunResult

    Raises
    ------
    InputError
        If fewer than three frames show all markers (and, from the LiDAR, have a plate plane).
    ValueError
        If ``angles_from == "lidar"`` without ``lidar_candidates``.
    """
    images: list[FloatArray] = []
    poses: list[FloatArray] = []
    stamps: list[int] = []
    skipped = 0
    tracker = MarkerTracker(target)
    for stamp_ns, image in frames_k:
        if options.max_frames is not None and len(images) >= options.max_frames:
            break
        image_k = np.asarray(image, dtype=np.float64)
        try:
            found = tracker.find(image_k)
            T = plate_pose_from_markers(camera, target, found.centres_px)
        except (MarkerNotFoundError, CalibrationError) as err:
            log.info("frame %d skipped: %s", stamp_ns, err)
            tracker.reset()
            skipped += 1
            continue
        images.append(image_k)
        poses.append(T)
        stamps.append(int(stamp_ns))
    if len(images) < _MIN_FRAMES:  # the frames do not show the target: bad input, not a failed fit
        raise InputError(
            f"markers found in {len(images)} frames ({skipped} skipped); need at least {_MIN_FRAMES}"
        )
    angle_info: dict[str, Any] = {"source": options.angles_from}
    lidar_planes: list[Plane] = []
    if options.angles_from == "lidar":
        if lidar_candidates is None:
            raise ValueError("angles_from='lidar' needs lidar_candidates")
        plane_stamps, planes = _pick_plates(lidar_candidates, np.asarray(stamps), poses)
        at = planes_at_stamps(np.asarray(stamps), plane_stamps, planes, int(options.max_plane_gap_ms * 1e6))
        keep = [i for i, plane in enumerate(at) if plane is not None]
        angle_info.update(
            clouds=len(lidar_candidates), plate_planes=len(planes), frames_without=len(at) - len(keep)
        )
        images, poses, stamps = [images[i] for i in keep], [poses[i] for i in keep], [stamps[i] for i in keep]
        lidar_planes = [p for p in at if p is not None]
        if len(images) < _MIN_FRAMES:
            raise CalibrationError(
                f"{len(images)} frames have markers and a LiDAR plate plane; need at least {_MIN_FRAMES}"
            )
    T_cam_plate = np.stack(poses)
    pixels = reference_pixels_in_frames(camera, T_cam_plate, reference=0)
    stack = resample_to_reference(np.stack(images), pixels)
    theta = viewing_angles_from_poses(camera, T_cam_plate, reference=0)
    if lidar_planes:
        theta_markers = theta
        theta = _angles_from_planes(camera, lidar_planes, pixels)
        diff = np.abs(theta - theta_markers)
        angle_info["median_abs_difference_to_markers_deg"] = float(np.degrees(np.nanmedian(diff)))
    mask = plate_mask(camera, T_cam_plate[0], target, options.edge_margin_m)
    mask &= np.all(np.isfinite(stack), axis=0)
    if not mask.any():
        raise CalibrationError("no reference pixel of the plate is seen in every frame")
    fit = FitOptions(
        contact_sigma_k=options.contact_sigma_k,
        ambient_k=options.ambient_k,
        ambient_sigma_k=options.ambient_sigma_k,
    )
    result = correct_emissivity(stack, theta, mask=mask, options=fit, view_pixels=pixels)
    info = summary(result, fit)
    for line in _warning_lines(info):
        log.warning("%s", line)
    info["frames"] = {"used": len(images), "skipped": skipped, "reference_stamp_ns": stamps[0]}
    info["viewing_angles"] = angle_info
    baseline, baseline_labels = None, None
    if options.baseline_stride is not None:
        baseline_labels, baseline = _seed_baseline(stack, theta, mask, options.baseline_stride)
        info["baseline"] = _baseline_summary(baseline_labels, baseline, mask, options.baseline_stride)
    stamps_ns = np.asarray(stamps, dtype=np.int64)
    return EmissivityRunResult(result, T_cam_plate, stamps_ns, skipped, info, baseline, baseline_labels)


def lidar_plate_candidates(
    clouds: Iterable[PointCloud],
    target: MarkedPlateTarget,
    calibration: Calibration,
    *,
    seed: int = 0,
    source: str | Path | None = None,
) -> list[tuple[int, tuple[Plane, ...]]]:
    """Plate-sized planes of every scan, in the camera frame.

    Parameters
    ----------
    clouds
        Scans in the LiDAR frame.
    target
        The marked plate (its size is what is searched for).
    calibration
        Its extrinsic takes the planes into the camera frame; each scan is first corrected for its
        per-laser range offsets (:meth:`Calibration.lidar_points`), since the extrinsic holds for those.
    seed
        Seed of the plane search's RANSAC (the same seed gives the same planes).
    source
        Where the clouds come from (named in errors).

    Returns
    -------
    list
        ``(stamp_ns, planes)`` per scan; ``planes`` is empty where no plate-like surface was found.
    """
    T = calibration.extrinsic("viewing angles from the LiDAR")
    rng = np.random.default_rng(seed)
    out: list[tuple[int, tuple[Plane, ...]]] = []
    for cloud in clouds:
        search = find_plates(calibration.lidar_points(cloud, source), target.plate_size_m, rng=rng)
        out.append((cloud.stamp_ns, tuple(c.plane.transformed(T) for c in search.candidates)))
    return out


def planes_at_stamps(
    stamps_ns: npt.ArrayLike, plane_stamps_ns: npt.ArrayLike, planes: Sequence[Plane], max_gap_ns: int
) -> list[Plane | None]:
    """The plane at each stamp, interpolated between the measured planes before and after it.

    The normal is interpolated along the great circle and the distance linearly; a stamp with a
    measured plane within ``max_gap_ns / 5`` takes that plane when there is no pair around it.

    Parameters
    ----------
    stamps_ns
        (F,) stamps to evaluate, nanoseconds.
    plane_stamps_ns
        (C,) increasing stamps of ``planes``, nanoseconds.
    planes
        C planes in one frame.
    max_gap_ns
        Largest time from a stamp to the measured planes around it.

    Returns
    -------
    list
        F planes, ``None`` where no measured plane is close enough.
    """
    t = np.asarray(stamps_ns, dtype=np.int64)
    tp = np.asarray(plane_stamps_ns, dtype=np.int64)
    if tp.shape != (len(planes),):
        raise ValueError(f"plane_stamps_ns must have shape ({len(planes)},), got {tp.shape}")
    if tp.size > 1 and np.any(np.diff(tp) <= 0):
        raise ValueError("plane_stamps_ns must be strictly increasing")
    out: list[Plane | None] = []
    for stamp in t:
        j = bracket(tp, int(stamp))  # tp[j - 1] < stamp <= tp[j]
        before, after = j - 1, j
        around = before >= 0 and after < tp.size
        if around and stamp - tp[before] <= max_gap_ns and tp[after] - stamp <= max_gap_ns:
            alpha = float(stamp - tp[before]) / float(tp[after] - tp[before])
            out.append(_interpolate(planes[before], planes[after], alpha))
            continue
        near = [
            i for i in (before, after) if 0 <= i < tp.size and abs(int(tp[i]) - int(stamp)) <= max_gap_ns // 5
        ]
        out.append(planes[near[0]] if near else None)
    return out


def _interpolate(a: Plane, b: Plane, alpha: float) -> Plane:
    angle = a.angle_to(b)
    if angle < 1e-9:
        normal = a.normal
    else:
        normal = (np.sin((1 - alpha) * angle) * a.normal + np.sin(alpha * angle) * b.normal) / np.sin(angle)
    return Plane(normal, (1 - alpha) * a.distance + alpha * b.distance)


def _pick_plates(
    candidates: Sequence[tuple[int, Sequence[Plane]]],
    image_stamps_ns: npt.NDArray[np.int64],
    poses: list[FloatArray],
) -> tuple[npt.NDArray[np.int64], list[Plane]]:
    """Per scan, the candidate closest to the markers' plane of the nearest image, if it agrees."""
    stamps: list[int] = []
    planes: list[Plane] = []
    for stamp, options in sorted(candidates, key=lambda c: c[0]):
        if not options:
            continue
        ref = plate_plane(poses[int(np.argmin(np.abs(image_stamps_ns - stamp)))])
        scores = [(p.angle_to(ref), abs(p.distance - ref.distance)) for p in options]
        best = int(np.argmin([a / _AGREE_ANGLE_RAD + d / _AGREE_DISTANCE_M for a, d in scores]))
        angle, gap = scores[best]
        if angle <= _AGREE_ANGLE_RAD and gap <= _AGREE_DISTANCE_M and (not stamps or stamp > stamps[-1]):
            stamps.append(int(stamp))
            planes.append(options[best])
    return np.asarray(stamps, dtype=np.int64), planes


def _angles_from_planes(camera: CameraModel, planes: Sequence[Plane], pixels: FloatArray) -> FloatArray:
    """(F, H, W) viewing angle of each reference pixel's surface point in each view, from a plane per view."""
    theta = np.full(pixels.shape[:-1], np.nan)
    for f, plane in enumerate(planes):
        uv = pixels[f].reshape(-1, 2)
        seen = np.all(np.isfinite(uv), axis=1)
        flat = theta[f].reshape(-1)
        flat[seen] = viewing_angles(plane, camera, uv[seen])
        theta[f] = flat.reshape(theta.shape[1:])
    return theta


def _seed_baseline(
    stack: FloatArray, theta: FloatArray, mask: npt.NDArray[np.bool_], stride: int
) -> tuple[npt.NDArray[np.int8], PerPixelFit]:
    """The seed's method: its classification rule, then an unconstrained fit per sampled pixel."""
    labels = classify_paper(stack, theta)
    sample = np.zeros_like(mask)
    sample[::stride, ::stride] = True
    log.info("seed baseline: per-pixel fit of %d pixels", int((sample & mask).sum()))
    return labels, fit_per_pixel(stack, theta, labels, mask=sample & mask)


def _baseline_summary(
    labels: npt.NDArray[np.int8], fit: PerPixelFit, mask: npt.NDArray[np.bool_], stride: int
) -> dict[str, Any]:
    info: dict[str, Any] = {"method": "seed per-pixel fit (Appendix B eq. 9)", "stride_px": stride}
    for name, is_metal in (("metal", True), ("dielectric", False)):
        cls = mask & ((labels == METAL) == is_metal) & np.isfinite(fit.temperature_k)
        t = fit.temperature_k[cls]
        info[name] = {"pixels": int(t.size)}
        if t.size:
            info[name]["median_k"] = float(np.median(t))
            info[name]["p05_k"], info[name]["p95_k"] = (float(v) for v in np.percentile(t, [5, 95]))
    return info


def correct_temperatures(
    source: str | Path,
    target: MarkedPlateTarget | str | Path,
    calibration: CalibrationLike,
    out_dir: str | Path,
    options: EmissivityRunOptions = EmissivityRunOptions(),
) -> EmissivityRunResult:
    """Read a bag, run :func:`emissivity_from_frames` and write ``out_dir``.

    Writes ``materials.png`` and ``materials.npy`` (uint8 labels), ``corrected_k.tiff`` and
    ``sigma_k.tiff`` (float32 kelvin), ``before_after.png``, ``summary.yml`` and ``poses.npy``
    ((F, 4, 4) ``T_cam_plate``), all at once (the folder appears only when complete); with
    ``options.baseline_stride`` also ``baseline_k.tiff`` and ``baseline_materials.npy`` (the seed's method).

    Parameters
    ----------
    source
        A bag with frames of the plate seen from several viewing angles.
    target
        The ``marked_plate`` (or its ``target.yml``).
    calibration
        The camera (and, for ``options.angles_from="lidar"``, the extrinsic), or its file.
    out_dir
        Output folder (must not exist).
    options
        Priors, topics, frame limits (:class:`EmissivityRunOptions`).

    Raises
    ------
    InputError
        ``out_dir`` exists, the target is not a ``marked_plate``, or frames are not radiometric.
    CalibrationError
        Too few frames with all markers visible.
    """
    out = check_output_path(out_dir)
    if out.exists():
        raise InputError("exists already (choose another --out)", out)
    plate = load_target_as(target, (MarkedPlateTarget,), "emissivity correction needs a marked_plate")
    cal = as_calibration(calibration)
    with BagReader(Path(source)) as bag:
        candidates = None
        if options.angles_from == "lidar":
            cal.extrinsic("viewing angles from the LiDAR")
            candidates = lidar_plate_candidates(bag.clouds(options.cloud_topic), plate, cal, source=source)
        frames = _radiometric(bag.images(options.image_topic), f"{bag.path} ({options.image_topic})")
        try:
            run = emissivity_from_frames(frames, cal.camera(), plate, options, candidates)
        except InputError as err:
            if err.path is not None:
                raise
            raise InputError(
                f"{err.reason}; check --target and that the recording shows the marked plate", bag.path
            ) from err
    arrays = output_arrays(run.result)
    with atomic_dir(out) as tmp:
        write_png8(tmp / "materials.png", materials_picture(run.result.labels))
        np.save(tmp / "materials.npy", arrays["materials"])
        np.save(tmp / "poses.npy", run.T_cam_plate)
        stamp = int(run.stamps_ns[0])
        for name in ("corrected_k", "sigma_k"):
            write_image(tmp / f"{name}.tiff", ThermalFrame(arrays[name], "32FC1", stamp, "thermal_camera"))
        write_png8(tmp / "before_after.png", arrays["before_after"])
        if run.baseline is not None and run.baseline_labels is not None:
            write_image(
                tmp / "baseline_k.tiff",
                ThermalFrame(run.baseline.temperature_k.astype(np.float32), "32FC1", stamp, "thermal_camera"),
            )
            np.save(tmp / "baseline_materials.npy", run.baseline_labels)
        (tmp / "summary.yml").write_text(yaml.safe_dump(run.summary, sort_keys=False), encoding="utf-8")
    return run


def _radiometric(frames: Iterable[ThermalFrame], name: str) -> Iterable[tuple[int, FloatArray]]:
    for frame in frames:
        if not frame.is_radiometric:
            raise InputError(f"frames must be radiometric (mono16 or 32FC1), got {frame.encoding}")
        yield frame.stamp_ns, physical_kelvin(frame.temperature_k(), f"{name} frame at {frame.stamp_ns} ns")
