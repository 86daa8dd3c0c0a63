"""From a recording to valid calibration pairs: synchronisation, motion rejection, both sides' features.

The steps of :func:`acquire` (details and the numbers behind the defaults in ``docs/acquisition.md``):

1. **Scans.** Every cloud is searched for target-like surfaces (:func:`~thermomap.acquisition.candidates.search_cloud`,
   no crop box); all candidates are kept.
2. **Synchronisation.** Each cloud is paired with the nearest image within ``max_dt_ns`` (header stamps).
3. **Still in the LiDAR.** Candidates of consecutive scans that agree (:class:`~thermomap.acquisition.candidates.MatchTolerance`,
   both with the previous scan and with the first scan of the run) are linked into *tracks*: one surface
   seen unmoved. A scan counts only inside a track (a scan before and a scan after it agree with it).
4. **The camera's view.** For each track, the pattern is detected in the image paired with its middle scan;
   the track is the target if the camera's view agrees with it (:func:`~thermomap.acquisition.pattern.view_agreement`:
   plane distances within the sensors' baseline, viewing angles within a few degrees). This rejects the
   surfaces that look like the target to the LiDAR (a table's side) and that stay put while the target
   moves. Two tracks at once that both agree are resolved by the better agreement, or rejected as
   ambiguous.
5. **Still in the camera.** Every image taken during a track is compared with its reference image inside
   the target's region (:func:`~thermomap.acquisition.motion.image_change`); a scan is rejected when any image
   from ``motion_margin_ns`` before its sweep to ``motion_margin_ns`` after shows the target moved.
6. **One pair per static pose** (``aggregate=True``, the default): the valid scans of a track and the mean
   of its still images make one calibration pair: the LiDAR points of all its scans, and the pattern
   detected in the mean image, whose noise is √n times lower. With ``aggregate=False`` every valid scan is
   a pair of its own, with the pattern detected in its own image.
7. **Trihedron faces** are put in correspondence with :func:`~thermomap.detect.faces.match_faces`;
   ambiguous correspondences are rejected with the reason.

Steps 1 and 2 are here, step 3 is :mod:`~thermomap.acquisition.tracks`, steps 4 to 7 are
:mod:`~thermomap.acquisition.static_poses`. A folder of pairs
(:class:`~thermomap.acquisition.sources.FolderSource`) is a set of snapshots
(:mod:`~thermomap.acquisition.snapshots`): steps 3 and 5 need neighbouring frames and are skipped; every
pair is its own calibration pair.
"""

from __future__ import annotations

import logging
import math
import time

import numpy as np
import numpy.typing as npt

from thermomap.acquisition.candidates import CloudSearch, search_cloud
from thermomap.acquisition.options import AcquireOptions
from thermomap.acquisition.results import Acquisition, PairRecord, PosePair
from thermomap.acquisition.run import AcquireRun, Progress
from thermomap.acquisition.scans import ImageTimes, Scan, Stage
from thermomap.acquisition.snapshots import snapshot_pairs
from thermomap.acquisition.sources import RecordingSource
from thermomap.acquisition.static_poses import track_pairs
from thermomap.acquisition.sync import median_period_ns, nearest_stamps
from thermomap.acquisition.tracks import link_tracks, reject_track_ends
from thermomap.camera import Intrinsics
from thermomap.targets import PlateTarget, Target, TrihedronTarget
from thermomap.types import PointCloud

__all__ = ["acquire"]

logger = logging.getLogger(__name__)

IntArray = npt.NDArray[np.int64]
_SearchedCloud = tuple[int, int, CloudSearch, tuple[int, int] | None]
"""A cloud's index, stamp (ns), search and sweep span relative to the stamp (ns) if known."""


def acquire(
    source: RecordingSource,
    target: Target,
    intrinsics: Intrinsics,
    options: AcquireOptions | None = None,
    progress: Progress | None = None,
    total_clouds: int | None = None,
) -> Acquisition:
    """Turn a recording into calibration pairs (see the module docstring for the steps).

    Parameters
    ----------
    source
        A :class:`~thermomap.acquisition.sources.BagSource` or :class:`~thermomap.acquisition.sources.FolderSource`.
    target
        The plate or trihedron.
    intrinsics
        The camera's intrinsics (their image size must match the images when it is known).
    options
        Settings.
    progress
        ``progress(done, total)`` callback, called once per cloud and per image examined.
    total_clouds
        Number of clouds, for the progress total, if known.

    Returns
    -------
    Acquisition
        Every pair's status and the calibration pairs (possibly none: the caller decides what that means).

    Raises
    ------
    InputError
        When the source cannot be read.
    ValueError
        On a target that is neither a plate nor a trihedron.
    """
    if not isinstance(target, (PlateTarget, TrihedronTarget)):
        raise ValueError(f"acquisition needs a plate or trihedron target, got {type(target).__name__}")
    opts = options or AcquireOptions()
    run = AcquireRun(source, target, intrinsics, opts, progress or (lambda done, total: None))
    started = time.perf_counter()
    timings: dict[str, float] = {}

    # 1. scans and image stamps
    searched, image_stamps, frame_ids, seg_time = _search_clouds(run, total_clouds)
    timings["segmentation"] = seg_time
    timings["segmentation_per_scan"] = seg_time / max(len(searched), 1)
    n_clouds = len(searched)
    scans, stamps, period_ns = _scans(searched)
    images = ImageTimes.from_stamps(image_stamps, opts)

    # 2. synchronisation
    given = source.given_pairs()
    _synchronise(scans, stamps, given, image_stamps, images, opts.max_dt_ns)

    # 3.-7.
    pose_pairs: list[PosePair] = []
    t_detect = time.perf_counter()
    if source.snapshots:
        pose_pairs = snapshot_pairs(run, scans, n_clouds)
    else:
        tracks = link_tracks(scans, opts.match, period_ns)
        reject_track_ends(tracks, scans)
        pose_pairs = track_pairs(run, scans, tracks, images, n_clouds)
    timings["detection"] = time.perf_counter() - t_detect

    image_frame = next((p.image.frame_id for p in pose_pairs if p.image.frame_id), "")
    if image_frame:
        frame_ids["image_frame_id"] = image_frame
    records = _records(scans, pose_pairs, image_stamps)
    timings["total"] = time.perf_counter() - started
    duration = int(stamps[-1] - stamps[0] + period_ns) if stamps.size and given is None else 0
    acquisition = Acquisition(
        target=target,
        intrinsics=intrinsics,
        source={**source.describe(), **frame_ids},
        options=opts,
        pairs=records,
        poses=tuple(pose_pairs),
        duration_ns=duration,
        timings_s=timings,
    )
    logger.info("%s", acquisition.summary())
    return acquisition


def _search_clouds(
    run: AcquireRun, total_clouds: int | None
) -> tuple[list[_SearchedCloud], dict[int, int], dict[str, str], float]:
    """The first pass over the recording: every cloud searched, every image's stamp (``total_clouds``, if
    known, for the progress total).

    Returns
    -------
    searched
        Per cloud in reading order: its index, stamp, search and sweep span (relative, if known).
    image_stamps
        Per image index, its stamp, nanoseconds.
    frame_ids
        ``cloud_frame_id``: the first cloud's frame, if any.
    segmentation_s
        Wall time of the searches, seconds.
    """
    searched: list[_SearchedCloud] = []
    image_stamps: dict[int, int] = {}
    seg_time = 0.0
    frame_ids: dict[str, str] = {}
    options = run.options
    for item in run.source.stream():
        if item.kind == "image":
            image_stamps[item.index] = item.stamp_ns
            continue
        assert item.cloud is not None
        if item.cloud.frame_id:
            frame_ids.setdefault("cloud_frame_id", item.cloud.frame_id)
        t0 = time.perf_counter()
        rng = np.random.default_rng([options.seed, item.index])
        search = search_cloud(
            item.cloud,
            run.target,
            rng=rng,
            max_candidates=options.max_candidates,
            plate_points=options.plate_points,
            max_range_m=options.max_range_m,
        )
        seg_time += time.perf_counter() - t0
        searched.append((item.index, item.stamp_ns, search, _sweep_ns(item.cloud)))
        run.progress(len(searched), max(total_clouds or 0, len(searched)))
    return searched, image_stamps, frame_ids, seg_time


def _sweep_ns(cloud: PointCloud) -> tuple[int, int] | None:
    """The sweep's time span relative to the stamp, from the per-point ``time`` field (seconds), if any."""
    times = cloud.fields.get("time")
    if times is None or not len(times):
        return None
    t = np.asarray(times, dtype=np.float64)
    lo, hi = float(np.nanmin(t)), float(np.nanmax(t))
    if not (math.isfinite(lo) and math.isfinite(hi) and 0.0 <= hi - lo < 1.0):
        return None
    return round(lo * 1e9), round(hi * 1e9)


def _scans(searched: list[_SearchedCloud]) -> tuple[list[Scan], IntArray, int]:
    """The scans in time order, their stamps (ns) and the median scan period (ns; 0.1 s for one scan)."""
    searched.sort(key=lambda r: (r[1], r[0]))
    stamps = np.array([r[1] for r in searched], dtype=np.int64)
    period_ns = median_period_ns(stamps, 100_000_000)
    scans = []
    for index, stamp, search, sweep in searched:
        # Without per-point times the stamp may mark the sweep's start or its end: allow both.
        lo, hi = sweep if sweep is not None else (-period_ns, period_ns)
        scans.append(Scan(index, stamp, (stamp + lo, stamp + hi), search))
    return scans, stamps, period_ns


def _synchronise(
    scans: list[Scan],
    stamps_ns: IntArray,
    given: list[tuple[int, int, str]] | None,
    image_stamps: dict[int, int],
    images: ImageTimes,
    max_dt_ns: int,
) -> None:
    """Give every scan its image: the given pair's, else the nearest within ``max_dt_ns``; reject the scans
    without a target or without an image.

    Parameters
    ----------
    scans
        Every scan, in time order.
    stamps_ns
        (N,) the scans' stamps, nanoseconds.
    given
        The source's ``(cloud index, image index, key)`` pairs (snapshots), or None.
    image_stamps
        Per image index, its stamp, nanoseconds.
    images
        The same stamps by ascending image number.
    max_dt_ns
        Largest time difference between a cloud and its image, nanoseconds.
    """
    if given is not None:
        by_cloud = {c: (i, key) for c, i, key in given}
        for scan in scans:
            i, key = by_cloud[scan.index]
            scan.image_index, scan.dt_ns, scan.key = i, image_stamps[i] - scan.stamp_ns, key
    else:
        nearest, dt = nearest_stamps(stamps_ns, images.stamps_ns, max_dt_ns)
        for scan, k, d in zip(scans, nearest.tolist(), dt.tolist(), strict=True):
            if k >= 0:
                scan.image_index, scan.dt_ns = int(images.indices[k]), int(d)
    for scan in scans:
        if not scan.search.found:
            scan.reject(Stage.SEGMENT, f"target not found in the scan: {scan.search.reason}")
        elif scan.image_index is None:
            scan.reject(Stage.SYNC, f"no image within {max_dt_ns / 1e6:g} ms of the scan")


def _records(
    scans: list[Scan], pose_pairs: list[PosePair], image_stamps: dict[int, int]
) -> tuple[PairRecord, ...]:
    """Every scan's record: valid in the pair that holds it, else rejected with its reason."""
    members = {c: p.pair_id for p in pose_pairs for c in p.cloud_indices}
    records = []
    for scan in scans:
        valid = scan.index in members
        records.append(
            PairRecord(
                cloud_index=scan.index,
                cloud_stamp_ns=scan.stamp_ns,
                image_index=scan.image_index,
                image_stamp_ns=None if scan.image_index is None else image_stamps[scan.image_index],
                dt_ns=scan.dt_ns,
                status="valid" if valid else "rejected",
                reason="" if valid else (scan.reason or "rejected: no reason recorded"),
                pair_id=members.get(scan.index),
                key=scan.key,
            )
        )
    return tuple(records)
