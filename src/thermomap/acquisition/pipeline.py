"""From a recording to valid calibration pairs: synchronisation, motion rejection, both sides' features.

The steps (details and the numbers behind the defaults in ``docs/acquisition.md``):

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

A folder of pairs (:class:`~thermomap.acquisition.sources.FolderSource`) is a set of snapshots: steps 3 and 5 need
neighbouring frames and are skipped; every pair is its own calibration pair.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
import numpy.typing as npt

from thermomap.acquisition.candidates import (
    CloudCandidate,
    CloudSearch,
    MatchTolerance,
    PlatePoints,
    match_candidates,
    permute,
    search_cloud,
)
from thermomap.acquisition.motion import ChangeOptions, image_change
from thermomap.acquisition.pattern import Agreement, PatternView, detect_pattern, view_agreement
from thermomap.acquisition.sources import RecordingSource
from thermomap.acquisition.sync import check_max_dt_ns, nearest_stamps
from thermomap.camera import Intrinsics
from thermomap.detect.cloud_planes import AmbiguousTargetError
from thermomap.detect.faces import match_faces
from thermomap.geometry import Plane, Transform
from thermomap.targets import PlateTarget, Target, TrihedronTarget
from thermomap.types import PointCloud, ThermalFrame

__all__ = ["AcquireOptions", "Acquisition", "PairRecord", "PosePair", "acquire"]

logger = logging.getLogger(__name__)

FloatArray = npt.NDArray[np.float64]
Progress = Callable[[int, int], None]
PairStatus = Literal["valid", "rejected"]

# Stages a scan passes; a rejected scan reports the reason of the furthest stage it reached. A candidate the
# camera rules out ranks below the others' reasons: the scan's other candidates tell more about it.
_SEGMENT, _SYNC, _NOT_TARGET, _STILL_LIDAR, _VIEW, _OVERLAP, _STILL_CAMERA, _PAIR = range(8)
_MIN_PLANE_POINTS = 10


@dataclass(frozen=True)
class AcquireOptions:
    """Settings of :func:`acquire`.

    Attributes
    ----------
    max_dt_ns
        Largest time difference between a cloud and its image, nanoseconds.
    aggregate
        One pair per static pose (all its scans and the mean of its images); else one pair per scan.
    match
        How much a still target's plane may scatter between scans.
    max_baseline_m
        Largest distance between the sensors; bounds the difference of a plane's distance from each.
    max_incidence_deg
        Largest difference between the angles at which the two sensors see a plane, degrees.
    max_changed_fraction
        An image shows the target moved when more than this fraction of the target's pixels changed.
    change
        Noise thresholds of the image comparison.
    motion_margin_ns
        Images this long before and after a sweep must show the target still too; ``None``: 1.5 image
        periods or ``max_dt_ns``, whichever is longer.
    plate_points
        Plate points kept for calibration: ``"inliers"`` or ``"inner"`` (see :func:`search_cloud`).
    max_candidates
        Candidates kept per scan.
    max_range_m
        LiDAR points farther away are ignored, metres.
    ambiguity_ratio
        When two surfaces agree with the camera at once, the better one wins only if its agreement cost is
        below this fraction of the other's.
    T_guess
        Rough ``T_cam_lidar`` for the trihedron face correspondence (default: the nominal mounting, see
        :mod:`thermomap.detect.faces`).
    seed
        Seed of the segmentation's RANSAC (each scan gets its own stream).
    """

    max_dt_ns: int = 20_000_000
    aggregate: bool = True
    match: MatchTolerance = field(default_factory=MatchTolerance)
    max_baseline_m: float = 0.5
    max_incidence_deg: float = 10.0
    max_changed_fraction: float = 0.01
    change: ChangeOptions = field(default_factory=ChangeOptions)
    motion_margin_ns: int | None = None
    plate_points: PlatePoints = "inner"
    max_candidates: int = 4
    max_range_m: float = 8.0
    ambiguity_ratio: float = 0.5
    T_guess: Transform | None = None
    seed: int = 0

    def __post_init__(self) -> None:
        check_max_dt_ns(self.max_dt_ns)
        for name in ("max_baseline_m", "max_incidence_deg", "max_range_m"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be a positive number, got {value!r}")
        if not 0 < self.max_changed_fraction < 1:
            raise ValueError(f"max_changed_fraction must be in (0, 1), got {self.max_changed_fraction}")
        if not 0 < self.ambiguity_ratio <= 1:
            raise ValueError(f"ambiguity_ratio must be in (0, 1], got {self.ambiguity_ratio}")
        if self.motion_margin_ns is not None and self.motion_margin_ns < 0:
            raise ValueError(f"motion_margin_ns must be >= 0 or None, got {self.motion_margin_ns}")


@dataclass(frozen=True)
class PairRecord:
    """One synchronised cloud and image, and what became of them.

    Attributes
    ----------
    cloud_index, image_index
        Their numbers in the recording (order of arrival per topic; ``image_index`` None without an image).
    cloud_stamp_ns, image_stamp_ns, dt_ns
        Header stamps and ``image - cloud``, nanoseconds.
    status
        ``"valid"`` or ``"rejected"``.
    reason
        Why it was rejected (``"category: details"``), empty when valid.
    pair_id
        The calibration pair (static pose) it belongs to, when valid.
    key
        The file stem, for a folder.
    """

    cloud_index: int
    cloud_stamp_ns: int
    image_index: int | None
    image_stamp_ns: int | None
    dt_ns: int | None
    status: PairStatus
    reason: str = ""
    pair_id: str | None = None
    key: str | None = None

    @property
    def category(self) -> str:
        return self.reason.split(":", 1)[0]


@dataclass(frozen=True, eq=False)
class PosePair:
    """One calibration pair: the target at one pose, seen by both sensors.

    Attributes
    ----------
    pair_id
        ``pose_000``, ... in time order (or the folder key of a snapshot).
    cloud_indices
        The scans whose target points it holds.
    image_indices
        The images averaged into ``mean_image`` (or the one image used).
    view
        The pattern and the target's planes in the camera frame (from the mean image when aggregated).
    points_lidar
        Per camera plane (plate; trihedron faces 0, 1, 2), the (K, 3) LiDAR points on it, metres.
    planes_lidar
        Per camera plane, the segmentation's plane in the LiDAR frame (fitted on the whole surface, edges
        included, of the pose's middle scan): better conditioned than a fit of ``points_lidar`` when the
        inner points come from few rings.
    point_scan
        Per plane, the (K,) cloud index each point came from.
    image
        One image as received (the reference frame of the pose).
    mean_image
        (H, W) or (H, W, 3) float64 mean of the still images, in the frame's units; None for one image.
    reference_cloud_index
        The scan at the pose's middle (for overlays).
    span_ns
        First and last stamp of the pose's scans, nanoseconds.
    agreement
        The camera–LiDAR agreement that identified the target.
    face_permutation
        For camera face ``k``, the index of the LiDAR plane (in the segmentation's order) matched to it.
    face_margin_deg
        Margin of the trihedron face correspondence, degrees (inf for a plate).
    point_ring
        Per plane, the (K,) ``ring`` (uint16 laser number) of each point in its scan, in the order of
        ``points_lidar``; None unless every scan of the pair has a ``ring`` field.
    """

    pair_id: str
    cloud_indices: tuple[int, ...]
    image_indices: tuple[int, ...]
    view: PatternView
    points_lidar: tuple[FloatArray, ...]
    planes_lidar: tuple[Plane, ...]
    point_scan: tuple[npt.NDArray[np.int64], ...]
    image: ThermalFrame
    mean_image: FloatArray | None
    reference_cloud_index: int
    span_ns: tuple[int, int]
    agreement: Agreement
    face_permutation: tuple[int, ...]
    face_margin_deg: float = math.inf
    point_ring: tuple[npt.NDArray[np.uint16], ...] | None = None


@dataclass(frozen=True, eq=False)
class Acquisition:
    """What :func:`acquire` found.

    Attributes
    ----------
    target, intrinsics
        What was looked for, and the camera.
    source
        The source's description (for ``dataset.yml``).
    options
        The settings used.
    pairs
        Every synchronised pair (one per cloud), in time order.
    poses
        The calibration pairs.
    duration_ns
        Time spanned by the clouds, nanoseconds.
    timings_s
        Wall time of the stages, seconds (``segmentation``, ``detection``, ``total``, ...).
    """

    target: Target
    intrinsics: Intrinsics
    source: dict[str, object]
    options: AcquireOptions
    pairs: tuple[PairRecord, ...]
    poses: tuple[PosePair, ...]
    duration_ns: int
    timings_s: dict[str, float]

    @property
    def n_valid(self) -> int:
        return sum(p.status == "valid" for p in self.pairs)

    def rejections(self) -> dict[str, int]:
        """Rejected pairs per reason category, most frequent first."""
        counts: dict[str, int] = {}
        for p in self.pairs:
            if p.status == "rejected":
                counts[p.category] = counts.get(p.category, 0) + 1
        return dict(sorted(counts.items(), key=lambda kv: (-kv[1], kv[0])))

    def summary(self) -> str:
        """One line: poses, valid pairs, and the rejections by reason."""
        rejected = "; ".join(f"{n} {reason}" for reason, n in self.rejections().items()) or "none"
        return (
            f"{len(self.poses)} calibration pairs from {self.n_valid} of {len(self.pairs)} synchronised "
            f"scan/image pairs; rejected: {rejected}"
        )


@dataclass
class _Scan:
    index: int
    stamp_ns: int
    sweep_ns: tuple[int, int]
    search: CloudSearch
    image_index: int | None = None
    dt_ns: int | None = None
    stage: int = -1
    reason: str = ""
    pair_id: str | None = None
    key: str | None = None

    def reject(self, stage: int, reason: str) -> None:
        if stage >= self.stage:
            self.stage, self.reason = stage, reason


@dataclass
class _Track:
    """One surface seen unmoved in consecutive scans; candidates aligned to the first one's plane order."""

    positions: list[int]
    candidates: list[CloudCandidate]
    cost: float = math.inf
    view: PatternView | None = None
    agreement: Agreement | None = None
    reference_image: int | None = None
    reason: str = ""

    @property
    def interior(self) -> list[int]:
        """Indices into ``positions`` of the scans with a linked scan before and after."""
        return list(range(1, len(self.positions) - 1))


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
    tick = progress or (lambda done, total: None)
    started = time.perf_counter()
    timings: dict[str, float] = {}

    # 1. scans and image stamps
    raw: list[tuple[int, int, CloudSearch, tuple[int, int] | None]] = []
    image_stamps: dict[int, int] = {}
    seg_time = 0.0
    frame_ids: dict[str, str] = {}
    for item in source.stream():
        if item.kind == "image":
            image_stamps[item.index] = item.stamp_ns
            continue
        assert item.cloud is not None
        if item.cloud.frame_id:
            frame_ids.setdefault("cloud_frame_id", item.cloud.frame_id)
        t0 = time.perf_counter()
        rng = np.random.default_rng([opts.seed, item.index])
        search = search_cloud(
            item.cloud,
            target,
            rng=rng,
            max_candidates=opts.max_candidates,
            plate_points=opts.plate_points,
            max_range_m=opts.max_range_m,
        )
        seg_time += time.perf_counter() - t0
        raw.append((item.index, item.stamp_ns, search, _sweep_ns(item.cloud)))
        tick(len(raw), max(total_clouds or 0, len(raw)))
    timings["segmentation"] = seg_time
    timings["segmentation_per_scan"] = seg_time / max(len(raw), 1)
    n_clouds = len(raw)

    raw.sort(key=lambda r: (r[1], r[0]))
    stamps = np.array([r[1] for r in raw], dtype=np.int64)
    period_ns = int(np.median(np.diff(stamps))) if stamps.size > 1 else 100_000_000
    scans = []
    for index, stamp, search, sweep in raw:
        # Without per-point times the stamp may mark the sweep's start or its end: allow both.
        lo, hi = sweep if sweep is not None else (-period_ns, period_ns)
        scans.append(_Scan(index, stamp, (stamp + lo, stamp + hi), search))
    img_idx = np.array(sorted(image_stamps), dtype=np.int64)
    img_ns = np.array([image_stamps[int(i)] for i in img_idx], dtype=np.int64)
    image_period_ns = int(np.median(np.diff(np.sort(img_ns)))) if img_ns.size > 1 else 40_000_000
    margin_ns = (
        opts.motion_margin_ns
        if opts.motion_margin_ns is not None
        else max(opts.max_dt_ns, int(1.5 * image_period_ns))
    )

    # 2. synchronisation
    given = source.given_pairs()
    if given is not None:
        by_cloud = {c: (i, key) for c, i, key in given}
        for s in scans:
            i, key = by_cloud[s.index]
            s.image_index, s.dt_ns, s.key = i, image_stamps[i] - s.stamp_ns, key
    else:
        nearest, dt = nearest_stamps(stamps, img_ns, opts.max_dt_ns)
        for s, k, d in zip(scans, nearest.tolist(), dt.tolist(), strict=True):
            if k >= 0:
                s.image_index, s.dt_ns = int(img_idx[k]), int(d)
    for s in scans:
        if not s.search.found:
            s.reject(_SEGMENT, f"target not found in the scan: {s.search.reason}")
        elif s.image_index is None:
            s.reject(_SYNC, f"no image within {opts.max_dt_ns / 1e6:g} ms of the scan")

    pose_pairs: list[PosePair] = []
    t_detect = time.perf_counter()
    if source.snapshots:
        pose_pairs = _snapshot_pairs(source, scans, target, intrinsics, opts, tick, n_clouds)
    else:
        tracks = _link_tracks(scans, opts.match, period_ns)
        pose_pairs = _track_pairs(
            source, scans, tracks, target, intrinsics, opts, img_idx, img_ns, margin_ns, tick, n_clouds
        )
    timings["detection"] = time.perf_counter() - t_detect

    members = {c: p.pair_id for p in pose_pairs for c in p.cloud_indices}
    image_frame = next((p.image.frame_id for p in pose_pairs if p.image.frame_id), "")
    if image_frame:
        frame_ids["image_frame_id"] = image_frame
    records = []
    for s in scans:
        valid = s.index in members
        records.append(
            PairRecord(
                cloud_index=s.index,
                cloud_stamp_ns=s.stamp_ns,
                image_index=s.image_index,
                image_stamp_ns=None if s.image_index is None else image_stamps[s.image_index],
                dt_ns=s.dt_ns,
                status="valid" if valid else "rejected",
                reason="" if valid else (s.reason or "rejected: no reason recorded"),
                pair_id=members.get(s.index),
                key=s.key,
            )
        )
    timings["total"] = time.perf_counter() - started
    duration = int(stamps[-1] - stamps[0] + period_ns) if stamps.size and given is None else 0
    acquisition = Acquisition(
        target=target,
        intrinsics=intrinsics,
        source={**source.describe(), **frame_ids},
        options=opts,
        pairs=tuple(records),
        poses=tuple(pose_pairs),
        duration_ns=duration,
        timings_s=timings,
    )
    logger.info("%s", acquisition.summary())
    return acquisition


# -- snapshots -----------------------------------------------------------------------------------------------


def _choose(
    view: PatternView, candidates: Sequence[CloudCandidate], opts: AcquireOptions
) -> tuple[int, Agreement] | str:
    """The candidate that agrees with the camera's view, or why none does (or several do)."""
    scored = []
    for k, cand in enumerate(candidates):
        agreement = view_agreement(view, cand)
        if agreement.within(opts.max_baseline_m, opts.max_incidence_deg):
            scored.append((agreement.cost(opts.max_baseline_m, opts.max_incidence_deg), k, agreement))
    if not scored:
        nearest = min(
            (view_agreement(view, c) for c in candidates),
            key=lambda a: a.cost(opts.max_baseline_m, opts.max_incidence_deg),
        )
        return (
            f"no surface agrees with the camera's view: {len(candidates)} candidate(s), the nearest at "
            f"{nearest.distance_m:.2f} m (> {opts.max_baseline_m} m) / {nearest.incidence_deg:.1f}° "
            f"(> {opts.max_incidence_deg}°) from it"
        )
    scored.sort(key=lambda s: s[0])
    if len(scored) > 1 and scored[0][0] >= opts.ambiguity_ratio * scored[1][0]:
        return (
            f"ambiguous target: {len(scored)} surfaces agree with the camera's view "
            f"({', '.join(candidates[k].describe() for _, k, _ in scored[:2])})"
        )
    return scored[0][1], scored[0][2]


def _faces(
    view: PatternView, candidate: CloudCandidate, opts: AcquireOptions
) -> tuple[tuple[int, ...], float] | str:
    """The LiDAR plane for each camera plane, and the margin in degrees; or why it is ambiguous."""
    if len(candidate.planes) == 1:
        return (0,), math.inf
    try:
        found = match_faces(view.planes_cam, candidate.planes, opts.T_guess)
    except AmbiguousTargetError as err:
        return f"face correspondence ambiguous: {err}"
    except ValueError as err:
        return f"face correspondence failed: {err}"
    return tuple(found.permutation), math.degrees(found.margin_rad)


def _snapshot_pairs(
    source: RecordingSource,
    scans: list[_Scan],
    target: Target,
    intrinsics: Intrinsics,
    opts: AcquireOptions,
    tick: Progress,
    n_clouds: int,
) -> list[PosePair]:
    wanted = {s.image_index: s for s in scans if s.search.found and s.image_index is not None}
    out: list[PosePair] = []
    done = 0
    for image_index, frame in source.images_at(list(wanted)):
        s = wanted[image_index]
        done += 1
        tick(n_clouds + done, n_clouds + len(wanted))
        view = detect_pattern(frame.image, target, intrinsics, radiometric=frame.is_radiometric)
        if isinstance(view, str):
            s.reject(_VIEW, f"pattern not found in the image: {view}")
            continue
        chosen = _choose(view, s.search.candidates, opts)
        if isinstance(chosen, str):
            s.reject(_OVERLAP if chosen.startswith("ambiguous") else _VIEW, chosen)
            continue
        k, agreement = chosen
        cand = s.search.candidates[k]
        faces = _faces(view, cand, opts)
        if isinstance(faces, str):
            s.reject(_PAIR, faces)
            continue
        perm, margin = faces
        few = [(j, cand.points[j].shape[0]) for j in perm if cand.points[j].shape[0] < _MIN_PLANE_POINTS]
        if few:
            s.reject(_PAIR, f"too few LiDAR points: {few[0][1]} on a plane (fewer than {_MIN_PLANE_POINTS})")
            continue
        pair_id = s.key or f"pose_{len(out):03d}"
        s.pair_id = pair_id
        out.append(
            PosePair(
                pair_id=pair_id,
                cloud_indices=(s.index,),
                image_indices=(image_index,),
                view=view,
                points_lidar=tuple(cand.points[j] for j in perm),
                planes_lidar=tuple(cand.planes[j] for j in perm),
                point_scan=tuple(np.full(cand.points[j].shape[0], s.index, dtype=np.int64) for j in perm),
                image=frame,
                mean_image=None,
                reference_cloud_index=s.index,
                span_ns=(s.stamp_ns, s.stamp_ns),
                agreement=agreement,
                face_permutation=perm,
                face_margin_deg=margin,
                point_ring=None if cand.rings is None else tuple(cand.rings[j] for j in perm),
            )
        )
    return out


# -- tracks --------------------------------------------------------------------------------------------------


def _link_tracks(scans: list[_Scan], tol: MatchTolerance, period_ns: int) -> list[_Track]:
    """Link the candidates of consecutive scans that agree with each other and with their track's start."""
    tracks: list[_Track] = []
    open_tracks: list[_Track] = []
    previous_stamp: int | None = None
    for position, s in enumerate(scans):
        gap_ok = previous_stamp is not None and s.stamp_ns - previous_stamp <= 1.6 * period_ns
        previous_stamp = s.stamp_ns
        links: list[tuple[float, int, int, CloudCandidate]] = []
        if gap_ok:
            for t_id, track in enumerate(open_tracks):
                last, first = track.candidates[-1], track.candidates[0]
                for c_id, cand in enumerate(s.search.candidates):
                    step = match_candidates(last, cand)
                    if step is None or not step.within(tol):
                        continue
                    aligned = permute(cand, step.permutation)
                    start = match_candidates(first, aligned)
                    if start is None or not start.within(tol):
                        continue
                    links.append((step.cost(tol), t_id, c_id, aligned))
        links.sort(key=lambda link: link[0])
        used_tracks: set[int] = set()
        used_cands: set[int] = set()
        next_open: list[_Track] = []
        for _, t_id, c_id, aligned in links:
            if t_id in used_tracks or c_id in used_cands:
                continue
            used_tracks.add(t_id)
            used_cands.add(c_id)
            open_tracks[t_id].positions.append(position)
            open_tracks[t_id].candidates.append(aligned)
            next_open.append(open_tracks[t_id])
        for c_id, cand in enumerate(s.search.candidates):
            if c_id not in used_cands:
                track = _Track([position], [cand])
                tracks.append(track)
                next_open.append(track)
        open_tracks = next_open
    return tracks


def _middle(track: _Track, scans: list[_Scan]) -> int | None:
    """Index into the track of the interior scan nearest its middle that has an image."""
    interior = [k for k in track.interior if scans[track.positions[k]].image_index is not None]
    if not interior:
        return None
    centre = (interior[0] + interior[-1]) / 2
    return min(interior, key=lambda k: abs(k - centre))


def _track_pairs(
    source: RecordingSource,
    scans: list[_Scan],
    tracks: list[_Track],
    target: Target,
    intrinsics: Intrinsics,
    opts: AcquireOptions,
    img_idx: npt.NDArray[np.int64],
    img_ns: npt.NDArray[np.int64],
    margin_ns: int,
    tick: Progress,
    n_clouds: int,
) -> list[PosePair]:
    for track in tracks:
        inner = {track.positions[k] for k in track.interior}
        for position in track.positions:
            if position in inner:
                continue
            if position in (0, len(scans) - 1):
                reason = "target moved: no scan before or after it to compare with (LiDAR)"
            else:
                reason = "target moved: not at the same place in the scans before and after (LiDAR)"
            scans[position].reject(_STILL_LIDAR, reason)
    live = [t for t in tracks if _middle(t, scans) is not None]
    for track in live:
        k = _middle(track, scans)
        assert k is not None
        track.reference_image = scans[track.positions[k]].image_index

    # 4. the camera's view at each track's middle
    references: dict[int, ThermalFrame] = {}
    views: dict[int, PatternView | str] = {}
    wanted = {t.reference_image for t in live if t.reference_image is not None}
    total = n_clouds + len(wanted)
    for done, (image_index, frame) in enumerate(source.images_at(wanted), start=1):
        tick(n_clouds + done, total)
        references[image_index] = frame
        views[image_index] = detect_pattern(frame.image, target, intrinsics, radiometric=frame.is_radiometric)
    accepted: list[_Track] = []
    for track in live:
        assert track.reference_image is not None
        view = views.get(track.reference_image, "image not readable")
        k = _middle(track, scans)
        assert k is not None
        if isinstance(view, str):
            track.reason = f"pattern not found in the image: {view}"
            _reject_interior(track, scans, _VIEW, track.reason)
            continue
        agreement = view_agreement(view, track.candidates[k])
        if not agreement.within(opts.max_baseline_m, opts.max_incidence_deg):
            track.reason = (
                f"not the target: the camera sees the target {agreement.distance_m:.2f} m / "
                f"{agreement.incidence_deg:.1f}° away from this {track.candidates[k].describe()}"
            )
            _reject_interior(track, scans, _NOT_TARGET, track.reason)
            continue
        track.view, track.agreement = view, agreement
        track.cost = agreement.cost(opts.max_baseline_m, opts.max_incidence_deg)
        accepted.append(track)

    # Two surfaces agreeing with the camera at the same time: the clearly better one, or neither.
    accepted.sort(key=lambda t: t.cost)
    kept: list[_Track] = []
    dropped: set[int] = set()
    for track in accepted:
        mine = {track.positions[k] for k in track.interior}
        rival = next((o for o in kept if mine & {o.positions[k] for k in o.interior}), None)
        if rival is None:
            kept.append(track)
            continue
        if rival.cost < opts.ambiguity_ratio * track.cost:
            _reject_interior(
                track, scans, _NOT_TARGET, "not the target: another surface agrees better with the camera"
            )
            continue
        reason = (
            f"ambiguous target: two surfaces agree with the camera ({rival.candidates[0].describe()}, "
            f"{track.candidates[0].describe()})"
        )
        for t in (track, rival):
            _reject_interior(t, scans, _OVERLAP, reason)
        dropped.add(id(rival))
    kept = [t for t in kept if id(t) not in dropped]

    # 5. still in the camera; sums of the still images
    kept.sort(key=lambda t: t.positions[0])
    windows = []
    for track in kept:
        interior = [scans[track.positions[k]] for k in track.interior]
        windows.append(
            (
                min(s.sweep_ns[0] for s in interior) - margin_ns,
                max(s.sweep_ns[1] for s in interior) + margin_ns,
            )
        )
    needed: dict[int, list[int]] = {}
    for t_id, (lo, hi) in enumerate(windows):
        for i in img_idx[(img_ns >= lo) & (img_ns <= hi)].tolist():
            needed.setdefault(int(i), []).append(t_id)
    stamp_of = dict(zip(img_idx.tolist(), img_ns.tolist(), strict=True))
    changes: list[dict[int, float]] = [{} for _ in kept]
    sums: list[FloatArray | None] = [None for _ in kept]
    counts = [0 for _ in kept]
    averaged: list[list[int]] = [[] for _ in kept]
    own_views: dict[int, PatternView | str] = {}
    pair_images = {scans[t.positions[k]].image_index: t_id for t_id, t in enumerate(kept) for k in t.interior}
    own_frames: dict[int, ThermalFrame] = {}
    total = n_clouds + len(wanted) + len(needed)
    for done, (image_index, frame) in enumerate(source.images_at(needed), start=1):
        tick(n_clouds + len(wanted) + done, total)
        for t_id in needed[image_index]:
            track = kept[t_id]
            assert track.view is not None and track.reference_image is not None
            reference = references[track.reference_image]
            if frame.image.shape != reference.image.shape:
                changes[t_id][image_index] = 1.0
                continue
            change = image_change(frame.image, reference.image, track.view.roi_px, opts.change)
            changes[t_id][image_index] = change
            if change > opts.max_changed_fraction:
                continue
            gray = np.asarray(frame.image, dtype=np.float64)
            previous = sums[t_id]
            sums[t_id] = gray.copy() if previous is None else previous + gray
            counts[t_id] += 1
            averaged[t_id].append(image_index)
        if not opts.aggregate and image_index in pair_images:
            own_frames[image_index] = frame
            roi = kept[pair_images[image_index]].view.roi_px  # type: ignore[union-attr]
            own_views[image_index] = detect_pattern(
                frame.image, target, intrinsics, radiometric=frame.is_radiometric, search_roi_px=roi
            )

    # 6./7. the calibration pairs
    out: list[PosePair] = []
    for t_id, track in enumerate(kept):
        assert track.view is not None and track.agreement is not None and track.reference_image is not None
        valid: list[int] = []
        for k in track.interior:
            s = scans[track.positions[k]]
            if s.image_index is None:
                continue
            lo, hi = s.sweep_ns[0] - margin_ns, s.sweep_ns[1] + margin_ns
            during = [(i, c) for i, c in changes[t_id].items() if lo <= stamp_of[i] <= hi]
            worst = max((c for _, c in during), default=math.inf)
            if not during:
                s.reject(_STILL_CAMERA, "no camera frame during the sweep")
            elif worst > opts.max_changed_fraction:
                s.reject(
                    _STILL_CAMERA,
                    f"target moved during the sweep: {100 * worst:.1f}% of the target's pixels changed (camera)",
                )
            else:
                valid.append(k)
        if not valid:
            continue
        reference = references[track.reference_image]
        if opts.aggregate:
            total_sum = sums[t_id]
            mean: FloatArray | None = None
            if total_sum is not None and counts[t_id] >= 2:
                mean = total_sum / counts[t_id]
            pose_view: PatternView = track.view
            if mean is not None:
                mean_view = detect_pattern(
                    mean,
                    target,
                    intrinsics,
                    radiometric=reference.is_radiometric,
                    search_roi_px=track.view.roi_px,
                )
                if isinstance(mean_view, PatternView):
                    pose_view = mean_view
                else:
                    logger.warning(
                        "pattern not found in the mean image of a pose (%s); using one frame", mean_view
                    )
            group = _make_pair(
                f"pose_{len(out):03d}",
                track,
                valid,
                scans,
                pose_view,
                reference,
                mean,
                averaged[t_id] or [track.reference_image],
                opts,
            )
            if isinstance(group, PosePair):
                out.append(group)
            continue
        for k in valid:
            s = scans[track.positions[k]]
            assert s.image_index is not None
            own = own_views.get(s.image_index, "image not readable")
            if isinstance(own, str):
                s.reject(_PAIR, f"pattern not found in the image: {own}")
                continue
            group = _make_pair(
                f"pose_{len(out):03d}",
                track,
                [k],
                scans,
                own,
                own_frames[s.image_index],
                None,
                [s.image_index],
                opts,
            )
            if isinstance(group, PosePair):
                out.append(group)
    return out


def _reject_interior(track: _Track, scans: list[_Scan], stage: int, reason: str) -> None:
    for k in track.interior:
        scans[track.positions[k]].reject(stage, reason)


def _make_pair(
    pair_id: str,
    track: _Track,
    members: list[int],
    scans: list[_Scan],
    view: PatternView,
    image: ThermalFrame,
    mean: FloatArray | None,
    image_indices: list[int],
    opts: AcquireOptions,
) -> PosePair | None:
    """A calibration pair from the given scans of a track, or None (the scans get the reason)."""
    middle = members[len(members) // 2]
    reference = track.candidates[middle]
    agreement = view_agreement(view, reference)
    member_scans = [scans[track.positions[k]] for k in members]
    if not agreement.within(opts.max_baseline_m, opts.max_incidence_deg):
        for s in member_scans:
            s.reject(
                _PAIR, f"not the target: the camera's pose moved {agreement.distance_m:.2f} m from the scans'"
            )
        return None
    faces = _faces(view, reference, opts)
    if isinstance(faces, str):
        for s in member_scans:
            s.reject(_PAIR, faces)
        return None
    perm, margin = faces
    points = tuple(np.vstack([track.candidates[k].points[j] for k in members]) for j in perm)
    few = [(j, p.shape[0]) for j, p in enumerate(points) if p.shape[0] < _MIN_PLANE_POINTS]
    if few:
        j, n = few[0]
        for s in member_scans:
            s.reject(_PAIR, f"too few LiDAR points: {n} on plane {j} (fewer than {_MIN_PLANE_POINTS})")
        return None
    point_scan = tuple(
        np.concatenate(
            [
                np.full(track.candidates[k].points[j].shape[0], scans[track.positions[k]].index, np.int64)
                for k in members
            ]
        )
        for j in perm
    )
    point_ring = _member_rings([track.candidates[k] for k in members], perm)
    for s in member_scans:
        s.pair_id = pair_id
    return PosePair(
        pair_id=pair_id,
        cloud_indices=tuple(s.index for s in member_scans),
        image_indices=tuple(sorted(image_indices)),
        view=view,
        points_lidar=points,
        planes_lidar=tuple(reference.planes[j] for j in perm),
        point_scan=point_scan,
        image=image,
        mean_image=mean,
        reference_cloud_index=scans[track.positions[middle]].index,
        span_ns=(member_scans[0].stamp_ns, member_scans[-1].stamp_ns),
        agreement=agreement,
        face_permutation=perm,
        face_margin_deg=margin,
        point_ring=point_ring,
    )


def _member_rings(
    candidates: Sequence[CloudCandidate], perm: Sequence[int]
) -> tuple[npt.NDArray[np.uint16], ...] | None:
    """Per plane ``perm[j]``, the rings of the candidates' points concatenated like their points; None
    unless every candidate has them."""
    rings = [c.rings for c in candidates]
    if any(r is None for r in rings):
        return None
    return tuple(np.concatenate([r[j] for r in rings if r is not None]) for j in perm)
