"""A folder of pairs: every given scan/image pair is a calibration pair of its own, or the reason it is not.

Snapshots have no neighbouring frames, so the steps that need them (still in the LiDAR, still in the
camera) are skipped: the pattern is detected in each pair's image, the candidate of its scan that agrees
with the camera's view is the target (:func:`~thermomap.acquisition.pattern.view_agreement`), and the faces
are put in correspondence.
"""

from __future__ import annotations

from collections.abc import Sequence

from thermomap.acquisition.candidates import CloudCandidate
from thermomap.acquisition.options import AcquireOptions
from thermomap.acquisition.pairs import MIN_PLANE_POINTS, face_correspondence, plane_points
from thermomap.acquisition.pattern import Agreement, PatternView, detect_pattern, view_agreement
from thermomap.acquisition.results import PosePair
from thermomap.acquisition.run import AcquireRun
from thermomap.acquisition.scans import Scan, Stage

__all__ = ["snapshot_pairs"]


def snapshot_pairs(run: AcquireRun, scans: list[Scan], n_clouds: int) -> list[PosePair]:
    """One calibration pair per given scan/image pair whose image and scan both show the target.

    Parameters
    ----------
    run
        The folder source, target, camera and settings; progress is reported once per image read.
    scans
        Every scan, with its given image; a scan that makes no pair gets the reason.
    n_clouds
        The number of clouds already reported to ``run.progress``.

    Returns
    -------
    list of PosePair
        Named by the folder key (``pose_000``, ... without one).
    """
    options = run.options
    wanted = {s.image_index: s for s in scans if s.search.found and s.image_index is not None}
    out: list[PosePair] = []
    done = 0
    for image_index, frame in run.source.images_at(list(wanted)):
        scan = wanted[image_index]
        done += 1
        run.progress(n_clouds + done, n_clouds + len(wanted))
        view = detect_pattern(frame.image, run.target, run.intrinsics, radiometric=frame.is_radiometric)
        if isinstance(view, str):
            scan.reject(Stage.VIEW, f"pattern not found in the image: {view}")
            continue
        chosen = _choose_candidate(view, scan.search.candidates, options)
        if isinstance(chosen, str):
            scan.reject(Stage.OVERLAP if chosen.startswith("ambiguous") else Stage.VIEW, chosen)
            continue
        k, agreement = chosen
        candidate = scan.search.candidates[k]
        faces = face_correspondence(view, candidate, options.T_guess)
        if isinstance(faces, str):
            scan.reject(Stage.PAIR, faces)
            continue
        permutation, margin_deg = faces
        few = [
            (j, candidate.points[j].shape[0])
            for j in permutation
            if candidate.points[j].shape[0] < MIN_PLANE_POINTS
        ]
        if few:
            scan.reject(
                Stage.PAIR, f"too few LiDAR points: {few[0][1]} on a plane (fewer than {MIN_PLANE_POINTS})"
            )
            continue
        pair_id = scan.key or f"pose_{len(out):03d}"
        scan.pair_id = pair_id
        lidar = plane_points([candidate], [scan.index], permutation)
        out.append(
            PosePair(
                pair_id=pair_id,
                cloud_indices=(scan.index,),
                image_indices=(image_index,),
                view=view,
                points_lidar=lidar.points_lidar,
                planes_lidar=tuple(candidate.planes[j] for j in permutation),
                point_scan=lidar.point_scan,
                image=frame,
                mean_image=None,
                reference_cloud_index=scan.index,
                span_ns=(scan.stamp_ns, scan.stamp_ns),
                agreement=agreement,
                face_permutation=permutation,
                face_margin_deg=margin_deg,
                point_ring=lidar.point_ring,
            )
        )
    return out


def _choose_candidate(
    view: PatternView, candidates: Sequence[CloudCandidate], options: AcquireOptions
) -> tuple[int, Agreement] | str:
    """The candidate that agrees with the camera's view, or why none does (or several do)."""
    max_baseline_m, max_incidence_deg = options.max_baseline_m, options.max_incidence_deg
    scored = []
    for k, candidate in enumerate(candidates):
        agreement = view_agreement(view, candidate)
        if agreement.within(max_baseline_m, max_incidence_deg):
            scored.append((agreement.cost(max_baseline_m, max_incidence_deg), k, agreement))
    if not scored:
        nearest = min(
            (view_agreement(view, c) for c in candidates),
            key=lambda a: a.cost(max_baseline_m, max_incidence_deg),
        )
        return (
            f"no surface agrees with the camera's view: {len(candidates)} candidate(s), the nearest at "
            f"{nearest.distance_m:.2f} m (> {max_baseline_m} m) / {nearest.incidence_deg:.1f}° "
            f"(> {max_incidence_deg}°) from it"
        )
    scored.sort(key=lambda s: s[0])
    if len(scored) > 1 and scored[0][0] >= options.ambiguity_ratio * scored[1][0]:
        return (
            f"ambiguous target: {len(scored)} surfaces agree with the camera's view "
            f"({', '.join(candidates[k].describe() for _, k, _ in scored[:2])})"
        )
    return scored[0][1], scored[0][2]
