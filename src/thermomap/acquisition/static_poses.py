"""From tracks to calibration pairs: which track is the target, is it still in the camera, one pair per pose.

The steps after the LiDAR's tracks (:mod:`~thermomap.acquisition.tracks`), for a recording:

4. **The camera's view.** The pattern is detected in the image paired with each track's middle scan; the
   track is the target if the view agrees with it (:func:`~thermomap.acquisition.pattern.view_agreement`).
   Two tracks at once that both agree are resolved by the better agreement, or rejected as ambiguous.
5. **Still in the camera.** Every image from ``margin_ns`` before a track's first sweep to ``margin_ns``
   after its last is compared with the track's reference image inside the target's region
   (:func:`~thermomap.acquisition.motion.image_change`); the still ones are summed.
6. **The pairs.** A scan is valid when every image around its sweep is still. With ``aggregate`` the valid
   scans of a track and the mean of its still images make one pair (the pattern detected again in the mean
   image); else every valid scan is a pair of its own, with the pattern detected in its own image.
7. **Faces.** The camera's planes and the LiDAR's are put in correspondence
   (:func:`~thermomap.acquisition.pairs.face_correspondence`).
"""

from __future__ import annotations

import logging
import math
from collections.abc import Collection
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from thermomap.acquisition.motion import image_change
from thermomap.acquisition.options import AcquireOptions
from thermomap.acquisition.pairs import MIN_PLANE_POINTS, face_correspondence, plane_points
from thermomap.acquisition.pattern import PatternView, detect_pattern, view_agreement
from thermomap.acquisition.results import PosePair
from thermomap.acquisition.run import AcquireRun
from thermomap.acquisition.scans import ImageTimes, Scan, Stage, Track, reject_interior
from thermomap.acquisition.tracks import track_middle
from thermomap.types import ThermalFrame

__all__ = ["track_pairs"]

logger = logging.getLogger(__name__)

FloatArray = npt.NDArray[np.float64]


@dataclass
class _CameraWatch:
    """What the images around one track show.

    Attributes
    ----------
    changes
        Per image index, the fraction of the target's pixels changed from the reference image (1.0 for an
        image of another size).
    total
        The sum of the still images, float64, in the frames' units; None before the first.
    count
        The number of still images summed.
    averaged
        Their image indices, in reading order.
    """

    changes: dict[int, float] = field(default_factory=dict)
    total: FloatArray | None = None
    count: int = 0
    averaged: list[int] = field(default_factory=list)

    def mean_image(self) -> FloatArray | None:
        """The mean of the still images, or None with fewer than two."""
        if self.total is not None and self.count >= 2:
            return self.total / self.count
        return None


def track_pairs(
    run: AcquireRun,
    scans: list[Scan],
    tracks: list[Track],
    images: ImageTimes,
    n_clouds: int,
) -> list[PosePair]:
    """The calibration pairs of a recording's tracks (steps 4 to 7 of the module docstring).

    Parameters
    ----------
    run
        The recording, target, camera and settings; progress is reported once per image read.
    scans
        Every scan in time order, synchronised; a scan that makes no pair gets the reason.
    tracks
        The LiDAR's tracks of the scans, their ends already rejected.
    images
        Every image's number and stamp, and the motion margin.
    n_clouds
        The number of clouds already reported to ``run.progress``.

    Returns
    -------
    list of PosePair
        ``pose_000``, ... in time order.
    """
    live = [t for t in tracks if track_middle(t, scans) is not None]
    for track in live:
        k = track_middle(track, scans)
        assert k is not None
        track.reference_image = scans[track.positions[k]].image_index

    options = run.options
    # 4. the camera's view at each track's middle
    wanted = {t.reference_image for t in live if t.reference_image is not None}
    references, views = _detect_references(run, wanted, n_clouds)
    accepted = _identify_targets(live, scans, views, options)
    kept = _resolve_overlaps(accepted, scans, options.ambiguity_ratio)

    # 5. still in the camera; sums of the still images
    kept.sort(key=lambda t: t.positions[0])
    watches, own_images = _watch_tracks(run, scans, kept, references, images, n_clouds + len(wanted))

    # 6./7. the calibration pairs
    stamp_of = dict(zip(images.indices.tolist(), images.stamps_ns.tolist(), strict=True))
    out: list[PosePair] = []
    for track, watch in zip(kept, watches, strict=True):
        assert track.view is not None and track.agreement is not None and track.reference_image is not None
        valid = _still_scans(
            track, scans, watch.changes, stamp_of, images.margin_ns, options.max_changed_fraction
        )
        if not valid:
            continue
        reference = references[track.reference_image]
        if options.aggregate:
            mean = watch.mean_image()
            pose_view = _mean_view(mean, track.view, reference, run)
            group = _track_pair(
                f"pose_{len(out):03d}",
                track,
                valid,
                scans,
                pose_view,
                reference,
                mean,
                watch.averaged or [track.reference_image],
                options,
            )
            if isinstance(group, PosePair):
                out.append(group)
            continue
        for k in valid:
            scan = scans[track.positions[k]]
            assert scan.image_index is not None
            frame, own = own_images.get(scan.image_index, (None, "image not readable"))
            if isinstance(own, str):
                scan.reject(Stage.PAIR, f"pattern not found in the image: {own}")
                continue
            assert frame is not None
            group = _track_pair(
                f"pose_{len(out):03d}", track, [k], scans, own, frame, None, [scan.image_index], options
            )
            if isinstance(group, PosePair):
                out.append(group)
    return out


def _detect_references(
    run: AcquireRun, wanted: Collection[int], n_clouds: int
) -> tuple[dict[int, ThermalFrame], dict[int, PatternView | str]]:
    """The tracks' reference images (numbers ``wanted``) and the pattern detected in each (or why it was
    not found)."""
    references: dict[int, ThermalFrame] = {}
    views: dict[int, PatternView | str] = {}
    total = n_clouds + len(wanted)
    for done, (image_index, frame) in enumerate(run.source.images_at(wanted), start=1):
        run.progress(n_clouds + done, total)
        references[image_index] = frame
        views[image_index] = detect_pattern(
            frame.image, run.target, run.intrinsics, radiometric=frame.is_radiometric
        )
    return references, views


def _identify_targets(
    live: list[Track], scans: list[Scan], views: dict[int, PatternView | str], options: AcquireOptions
) -> list[Track]:
    """The tracks the camera's view agrees with, their view, agreement and cost set; the others' scans
    rejected."""
    accepted: list[Track] = []
    for track in live:
        assert track.reference_image is not None
        view = views.get(track.reference_image, "image not readable")
        k = track_middle(track, scans)
        assert k is not None
        if isinstance(view, str):
            track.reason = f"pattern not found in the image: {view}"
            reject_interior(track, scans, Stage.VIEW, track.reason)
            continue
        agreement = view_agreement(view, track.candidates[k])
        if not agreement.within(options.max_baseline_m, options.max_incidence_deg):
            track.reason = (
                f"not the target: the camera sees the target {agreement.distance_m:.2f} m / "
                f"{agreement.incidence_deg:.1f}° away from this {track.candidates[k].describe()}"
            )
            reject_interior(track, scans, Stage.NOT_TARGET, track.reason)
            continue
        track.view, track.agreement = view, agreement
        track.cost = agreement.cost(options.max_baseline_m, options.max_incidence_deg)
        accepted.append(track)
    return accepted


def _resolve_overlaps(accepted: list[Track], scans: list[Scan], ambiguity_ratio: float) -> list[Track]:
    """Two surfaces agreeing with the camera at the same time: the clearly better one, or neither."""
    accepted.sort(key=lambda t: t.cost)
    kept: list[Track] = []
    dropped: set[int] = set()
    for track in accepted:
        mine = {track.positions[k] for k in track.interior}
        rival = next((o for o in kept if mine & {o.positions[k] for k in o.interior}), None)
        if rival is None:
            kept.append(track)
            continue
        if rival.cost < ambiguity_ratio * track.cost:
            reject_interior(
                track,
                scans,
                Stage.NOT_TARGET,
                "not the target: another surface agrees better with the camera",
            )
            continue
        reason = (
            f"ambiguous target: two surfaces agree with the camera ({rival.candidates[0].describe()}, "
            f"{track.candidates[0].describe()})"
        )
        for t in (track, rival):
            reject_interior(t, scans, Stage.OVERLAP, reason)
        dropped.add(id(rival))
    return [t for t in kept if id(t) not in dropped]


def _watch_tracks(
    run: AcquireRun,
    scans: list[Scan],
    kept: list[Track],
    references: dict[int, ThermalFrame],
    images: ImageTimes,
    images_done: int,
) -> tuple[list[_CameraWatch], dict[int, tuple[ThermalFrame, PatternView | str]]]:
    """Compare every image around each track with its reference and sum the still ones.

    ``images_done`` is the count already reported to ``run.progress``.

    Returns
    -------
    watches
        Per track of ``kept``, what its images show.
    own_images
        Without ``options.aggregate``: per image paired with an interior scan, the frame and the pattern
        detected in it (or why it was not found); else empty.
    """
    options, margin_ns = run.options, images.margin_ns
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
    for track_id, (lo, hi) in enumerate(windows):
        for i in images.indices[(images.stamps_ns >= lo) & (images.stamps_ns <= hi)].tolist():
            needed.setdefault(int(i), []).append(track_id)
    watches = [_CameraWatch() for _ in kept]
    pair_images = {
        scans[t.positions[k]].image_index: track_id for track_id, t in enumerate(kept) for k in t.interior
    }
    own_images: dict[int, tuple[ThermalFrame, PatternView | str]] = {}
    total = images_done + len(needed)
    for done, (image_index, frame) in enumerate(run.source.images_at(needed), start=1):
        run.progress(images_done + done, total)
        for track_id in needed[image_index]:
            track, watch = kept[track_id], watches[track_id]
            assert track.view is not None and track.reference_image is not None
            reference = references[track.reference_image]
            if frame.image.shape != reference.image.shape:
                watch.changes[image_index] = 1.0
                continue
            change = image_change(frame.image, reference.image, track.view.roi_px, options.change)
            watch.changes[image_index] = change
            if change > options.max_changed_fraction:
                continue
            gray = np.asarray(frame.image, dtype=np.float64)
            watch.total = gray.copy() if watch.total is None else watch.total + gray
            watch.count += 1
            watch.averaged.append(image_index)
        if not options.aggregate and image_index in pair_images:
            roi = kept[pair_images[image_index]].view.roi_px  # type: ignore[union-attr]
            own_images[image_index] = (
                frame,
                detect_pattern(
                    frame.image,
                    run.target,
                    run.intrinsics,
                    radiometric=frame.is_radiometric,
                    search_roi_px=roi,
                ),
            )
    return watches, own_images


def _still_scans(
    track: Track,
    scans: list[Scan],
    changes: dict[int, float],
    stamp_of: dict[int, int],
    margin_ns: int,
    max_changed_fraction: float,
) -> list[int]:
    """Indices into the track of the interior scans every image around whose sweep is still; the others
    rejected."""
    valid: list[int] = []
    for k in track.interior:
        scan = scans[track.positions[k]]
        if scan.image_index is None:
            continue
        lo, hi = scan.sweep_ns[0] - margin_ns, scan.sweep_ns[1] + margin_ns
        during = [(i, c) for i, c in changes.items() if lo <= stamp_of[i] <= hi]
        worst = max((c for _, c in during), default=math.inf)
        if not during:
            scan.reject(Stage.STILL_CAMERA, "no camera frame during the sweep")
        elif worst > max_changed_fraction:
            scan.reject(
                Stage.STILL_CAMERA,
                f"target moved during the sweep: {100 * worst:.1f}% of the target's pixels changed (camera)",
            )
        else:
            valid.append(k)
    return valid


def _mean_view(
    mean_image: FloatArray | None, reference_view: PatternView, reference: ThermalFrame, run: AcquireRun
) -> PatternView:
    """The pattern detected again in the mean image, inside the reference view's region; the reference
    view when there is no mean image or the pattern is not found in it."""
    if mean_image is None:
        return reference_view
    mean_view = detect_pattern(
        mean_image,
        run.target,
        run.intrinsics,
        radiometric=reference.is_radiometric,
        search_roi_px=reference_view.roi_px,
    )
    if isinstance(mean_view, PatternView):
        return mean_view
    logger.warning("pattern not found in the mean image of a pose (%s); using one frame", mean_view)
    return reference_view


def _track_pair(
    pair_id: str,
    track: Track,
    members: list[int],
    scans: list[Scan],
    view: PatternView,
    image: ThermalFrame,
    mean_image: FloatArray | None,
    image_indices: list[int],
    options: AcquireOptions,
) -> PosePair | None:
    """A calibration pair from the given scans of a track, or None (the scans get the reason).

    Parameters
    ----------
    pair_id
        Its name.
    track
        The track.
    members
        Indices into the track of the scans that make the pair.
    scans
        Every scan, in time order.
    view
        The camera's view of the target (in the mean image when aggregated).
    image
        One frame as received (the reference).
    mean_image
        The mean of the still frames, or None.
    image_indices
        The images averaged (or the one used).
    options
        Settings.
    """
    middle = members[len(members) // 2]
    reference = track.candidates[middle]
    agreement = view_agreement(view, reference)
    member_scans = [scans[track.positions[k]] for k in members]
    if not agreement.within(options.max_baseline_m, options.max_incidence_deg):
        for scan in member_scans:
            scan.reject(
                Stage.PAIR,
                f"not the target: the camera's pose moved {agreement.distance_m:.2f} m from the scans'",
            )
        return None
    faces = face_correspondence(view, reference, options.T_guess)
    if isinstance(faces, str):
        for scan in member_scans:
            scan.reject(Stage.PAIR, faces)
        return None
    permutation, margin_deg = faces
    lidar = plane_points(
        [track.candidates[k] for k in members], [scan.index for scan in member_scans], permutation
    )
    few = [(j, p.shape[0]) for j, p in enumerate(lidar.points_lidar) if p.shape[0] < MIN_PLANE_POINTS]
    if few:
        j, n = few[0]
        for scan in member_scans:
            scan.reject(Stage.PAIR, f"too few LiDAR points: {n} on plane {j} (fewer than {MIN_PLANE_POINTS})")
        return None
    for scan in member_scans:
        scan.pair_id = pair_id
    return PosePair(
        pair_id=pair_id,
        cloud_indices=tuple(scan.index for scan in member_scans),
        image_indices=tuple(sorted(image_indices)),
        view=view,
        points_lidar=lidar.points_lidar,
        planes_lidar=tuple(reference.planes[j] for j in permutation),
        point_scan=lidar.point_scan,
        image=image,
        mean_image=mean_image,
        reference_cloud_index=scans[track.positions[middle]].index,
        span_ns=(member_scans[0].stamp_ns, member_scans[-1].stamp_ns),
        agreement=agreement,
        face_permutation=permutation,
        face_margin_deg=margin_deg,
        point_ring=lidar.point_ring,
    )
