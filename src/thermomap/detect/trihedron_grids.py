"""The trihedron's pose from the circle grids of one image: which grid is which face, in which ordering.

:func:`trihedron_pose` (the seed's Appendix B, section 3.1, done as one joint PnP) decides which detected
grid lies on which face, and in which of the grid's symmetric orderings, geometrically: every hypothesis
is solved as one PnP over all circles of all its faces in the trihedron frame, and the one with the
lowest reprojection error wins, if it wins clearly. Two constraints cut the hypotheses down, both
physical:

- each face is seen from its front (its pattern's first → second axis turns counter-clockwise on
  screen), so only the orderings of that winding are tried;
- the camera lies inside the concave octant of the corner (in front of all three face planes). A
  face mirrors the other two: the mirror images of their grids form, with the mirroring face, a
  perfectly rigid *virtual* trihedron; the camera sees that one from behind one of its faces, and
  this rule rejects it;
- no detected grid floats inside the octant: mirror images lie behind the faces that show them.
  Two faces' mirror images in the third fit, on their own, a trihedron pushed back along that face's
  normal (the pattern is symmetric on its face), with the real third grid floating in front of it.

Hypotheses are seeded by every grid in every front-facing ordering taken as face 0 (its planar
pose, both IPPE solutions), completed by the grids that lie where the other faces' circles are
predicted, ranked by the number of faces then the reprojection error, and the best few refined by
Levenberg–Marquardt. The margin compares the winner with every other labelling of the same grids
(all face assignments × front-facing orderings, one SQPnP each) and with the other refined
hypotheses of as many faces.

Symmetry (contract): the trihedron carries the same pattern on its three faces, so it looks the same
after a 120° turn about its diagonal: the image fixes the faces only up to a cyclic relabelling
(0 → 1 → 2 → 0). The labelling reported follows the rule the cloud side uses
(:mod:`thermomap.detect.cloud_trihedron`): face 0 is the face whose normal towards the sensors, ``m``,
has the largest component along ``up`` (the camera's ``−y`` by default), faces 1 and 2 follow from
the handedness. :func:`thermomap.detect.faces.match_faces` then settles the correspondence with the
LiDAR's faces, so a near-tie in "most upward" costs nothing.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from thermomap.camera import CameraModel, Intrinsics
from thermomap.detect.circle_blobs import CircleGridOptions
from thermomap.detect.circles import CircleGridDetection, detect_circle_grids
from thermomap.detect.pnp import (
    MIN_SIGMA_PX,
    PoseFit,
    camera_model,
    initial_poses,
    normalised_coordinates,
    reprojection_residuals,
    solve_pnp,
)
from thermomap.detect.preprocess import PolarityChoice
from thermomap.detect.target_pose import PoseRejection, TargetPose, pose_from_fit
from thermomap.geometry import Transform
from thermomap.targets import TrihedronTarget

__all__ = ["FRONT_WINDING", "trihedron_from_image", "trihedron_pose"]

FloatArray = npt.NDArray[np.float64]

FRONT_WINDING = -1
"""Winding (see :class:`~thermomap.detect.circles.CircleGridDetection`) of a trihedron face seen from the front."""

# A hypothesis predicts another face's circles to within this fraction of that grid's step, or not at all.
_GATE_STEPS = 0.4
# A grid centre farther than this in front of every face of a pose contradicts it.
_FLOATING_MARGIN_M = 0.03
# Hypotheses refined by LM: the best ones at the seed pose, in number of faces then reprojection error.
_REFINED_HYPOTHESES = 8

# An assignment: per face 0, 1, 2, the (grid index, ordering index) on it, or None.
_Assignment = tuple[tuple[int, int] | None, tuple[int, int] | None, tuple[int, int] | None]


def _canonical(assignment: _Assignment) -> _Assignment:
    """The cyclic relabelling of an assignment that sorts first: one key per physical hypothesis."""
    shifts: list[_Assignment] = [
        (assignment[k], assignment[(k + 1) % 3], assignment[(k + 2) % 3]) for k in range(3)
    ]
    return min(shifts, key=lambda a: [(1_000_000, 0) if x is None else x for x in a])


def _octant_ok(T_cam_tri: Transform) -> bool:
    """Whether the camera lies in front of all three face planes (inside the concave octant)."""
    return bool(np.all(T_cam_tri.R.T @ (-T_cam_tri.t) > 0.0))


@dataclass(frozen=True, eq=False)
class _Views:
    """What the search reuses: the detections, their normalised coordinates, the faces' points."""

    detections: tuple[CircleGridDetection, ...]
    normalised: tuple[FloatArray, ...]  # per detection (N, 2), NaN where not found or not unprojectable
    allowed: tuple[npt.NDArray[np.intp], ...]  # per detection, its front-facing orderings
    face_points: tuple[FloatArray, FloatArray, FloatArray]
    face_axes: tuple[FloatArray, FloatArray, FloatArray]  # (2, 3) first and second axis per face
    centres_cam: FloatArray  # (G, 3) each grid's centre placed by its own planar pose (NaN if none)

    @classmethod
    def build(
        cls, detections: Sequence[CircleGridDetection], target: TrihedronTarget, camera: CameraModel
    ) -> _Views:
        """The views of ``detections`` for a search on ``target`` seen by ``camera``."""
        normalised, allowed = [], []
        pattern_points = target.pattern.object_points()
        centres = np.full((len(detections), 3), np.nan)
        for g, det in enumerate(detections):
            ok = det.found
            xy, rays_ok = normalised_coordinates(camera, np.where(ok[:, None], det.centres_uv, 0.0))
            ok = ok & rays_ok
            xy[~ok] = np.nan
            normalised.append(xy)
            allowed.append(
                det.orderings_with_winding(FRONT_WINDING) if det.n_found >= 4 else np.zeros(0, np.intp)
            )
            poses = initial_poses(pattern_points[ok], xy[ok], planar=True) if ok.sum() >= 4 else []
            if poses:
                centres[g] = poses[0].apply(pattern_points.mean(axis=0, keepdims=True))[0]
        points = tuple(target.face_object_points(f) for f in range(3))
        axes = tuple(target.face_transform(f)[:3, :2].T.copy() for f in range(3))
        return cls(tuple(detections), tuple(normalised), tuple(allowed), points, axes, centres)  # type: ignore[arg-type]

    def floating_grid(self, T_cam_tri: Transform, assignment: _Assignment, face_size_m: float) -> bool:
        """Whether a grid left out of ``assignment`` floats inside the trihedron ``T_cam_tri`` places.

        Mirror images lie behind the faces that show them, never inside the concave octant; a grid there
        contradicts the pose. (Two faces' mirror images in the third fit, together, a trihedron pushed
        back along the third face's normal: the real third grid then floats in front of it.)
        """
        used = {s[0] for s in assignment if s is not None}
        others = [
            g for g in range(len(self.detections)) if g not in used and np.isfinite(self.centres_cam[g]).all()
        ]
        if not others:
            return False
        q = T_cam_tri.inverse().apply(self.centres_cam[others])
        inside = np.all((q > _FLOATING_MARGIN_M) & (q < face_size_m), axis=1)
        return bool(inside.any())

    def points(self, assignment: _Assignment) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
        """Object points (N, 3), pixels (N, 2), normalised coordinates (N, 2), in-plane axes (N, 2, 3)."""
        obj, uv, xy, axes = [], [], [], []
        for face, slot in enumerate(assignment):
            if slot is None:
                continue
            g, o = slot
            perm = self.detections[g].orderings[o]
            obj.append(self.face_points[face])
            uv.append(self.detections[g].centres_uv[perm])
            xy.append(self.normalised[g][perm])
            axes.append(np.broadcast_to(self.face_axes[face], (perm.size, 2, 3)))
        return np.vstack(obj), np.vstack(uv), np.vstack(xy), np.concatenate(axes)


def _trimmed_rms(residuals: FloatArray) -> float:
    """RMS of the best 90 % of the finite residual norms (one outlier circle must not decide)."""
    norm = np.linalg.norm(residuals, axis=1)
    norm = np.sort(norm[np.isfinite(norm)])
    if norm.size == 0:
        return math.inf
    keep = norm[: max(1, math.ceil(0.9 * norm.size))]
    return float(np.sqrt(np.mean(keep**2)))


def _hypotheses(views: _Views, target: TrihedronTarget, camera: CameraModel) -> dict[_Assignment, Transform]:
    """Assignments seeded by each grid in each front-facing ordering as face 0, completed by prediction.

    The seed grid's planar pose (both IPPE solutions) places the trihedron; each other face takes the
    grid and ordering whose circles lie within ``_GATE_STEPS`` grid steps of the predicted ones.
    """
    dets = views.detections
    pattern_points = target.pattern.object_points()
    T_face0_tri = Transform.from_matrix(target.face_transform(0)).inverse()
    out: dict[_Assignment, Transform] = {}
    for g, det in enumerate(dets):
        for o in views.allowed[g]:
            xy = views.normalised[g][det.orderings[o]]
            ok = np.isfinite(xy).all(axis=1)
            if ok.sum() < 4:
                continue
            for T_face in initial_poses(pattern_points[ok], xy[ok], planar=True):
                T = T_face @ T_face0_tri
                if not _octant_ok(T):
                    continue
                slots: list[tuple[int, int] | None] = [(g, int(o)), None, None]
                for face in (1, 2):
                    pred, valid = camera.project(T.apply(views.face_points[face]))
                    best, best_d = None, math.inf
                    for h, other in enumerate(dets):
                        if any(s is not None and s[0] == h for s in slots) or views.allowed[h].size == 0:
                            continue
                        c = other.centres_uv[other.orderings[views.allowed[h]]]  # (K, N, 2)
                        dist = np.linalg.norm(c - pred[None], axis=2)
                        dist[:, ~valid] = np.nan
                        usable = np.isfinite(dist)
                        count = usable.sum(axis=1)
                        mean = np.where(
                            count >= 4, np.where(usable, dist, 0.0).sum(axis=1) / np.maximum(count, 1), np.inf
                        )
                        k = int(np.argmin(mean))
                        if mean[k] < best_d and mean[k] < _GATE_STEPS * other.step_px:
                            best, best_d = (h, int(views.allowed[h][k])), float(mean[k])
                    slots[face] = best
                assignment: _Assignment = (slots[0], slots[1], slots[2])
                key = _canonical(assignment)
                if key not in out:
                    shift = next(k for k in range(3) if assignment[k:] + assignment[:k] == key)
                    # relabel: new face f is old face (f + shift) % 3
                    out[key] = T @ Transform.from_matrix(target.face_transform(shift))
    return out


def _alternatives(
    assignment: _Assignment, views: _Views, camera: CameraModel
) -> list[tuple[float, _Assignment]]:
    """Trimmed RMS of every labelling of the same grids (faces × front-facing orderings, modulo C3).

    Each labelling gets its own SQPnP pose; its residuals are taken in normalised image coordinates,
    scaled to pixels by the mean focal length (enough to rank hypotheses and to compare them).
    """
    grids = [s[0] for s in assignment if s is not None]
    K = camera.intrinsics.K
    focal = 0.5 * (float(K[0, 0]) + float(K[1, 1]))
    out: list[tuple[float, _Assignment]] = []
    seen: set[_Assignment] = set()
    for faces in itertools.permutations(range(3), len(grids)):
        for orders in itertools.product(*(views.allowed[g] for g in grids)):
            slots: list[tuple[int, int] | None] = [None, None, None]
            for g, f, o in zip(grids, faces, orders, strict=True):
                slots[f] = (g, int(o))
            key = _canonical((slots[0], slots[1], slots[2]))
            if key in seen:
                continue
            seen.add(key)
            obj, _, xy, _ = views.points(key)
            ok = np.isfinite(xy).all(axis=1)
            starts = initial_poses(obj[ok], xy[ok], planar=False) if ok.sum() >= 6 else []
            rms = math.inf
            if starts and _octant_ok(starts[0]):
                p = obj[ok] @ starts[0].R.T + starts[0].t
                with np.errstate(divide="ignore", invalid="ignore"):
                    res = (p[:, :2] / p[:, 2:3] - xy[ok]) * focal
                rms = _trimmed_rms(np.where(p[:, 2:3] > 0, res, np.inf))
            out.append((rms, key))
    return out


def trihedron_pose(
    detections: Sequence[CircleGridDetection],
    target: TrihedronTarget,
    camera: CameraModel | Intrinsics,
    *,
    up_cam: npt.ArrayLike = (0.0, -1.0, 0.0),
    max_rms_px: float = 1.0,
    min_margin: float = 2.0,
) -> TargetPose | PoseRejection:
    """The trihedron's pose from circle grids: which grid is which face, in which ordering, by geometry.

    Parameters
    ----------
    detections
        Circle grids found in one image (all of them, mirror images included: see
        :func:`~thermomap.detect.circles.detect_circle_grids` with ``n_grids=None``).
    target
        The trihedron.
    camera
        The thermal camera (model or intrinsics).
    up_cam
        The "up" direction in the camera frame for the face-labelling rule (module docstring).
    max_rms_px
        Largest accepted reprojection RMS of the best hypothesis, pixels.
    min_margin
        Smallest accepted ratio of the best competing hypothesis' (trimmed) reprojection RMS to the best's.

    Returns
    -------
    TargetPose
        With the three faces' planes (all three even when only two grids were found: ``partial``).
    PoseRejection
        With a reason when fewer than two faces fit together, the best fit is poor, or a different
        assignment fits almost as well.
    """
    if not isinstance(target, TrihedronTarget):
        raise ValueError(f"trihedron_pose needs a TrihedronTarget, got {type(target).__name__}")
    up = np.asarray(up_cam, dtype=np.float64).reshape(-1)
    if up.shape != (3,) or not np.isfinite(up).all() or np.linalg.norm(up) == 0:
        raise ValueError(f"up_cam must be a finite non-zero (3,) vector, got {up_cam!r}")
    cam = camera_model(camera)
    dets = list(detections)
    if not dets:
        return PoseRejection("no circle grid detected")
    radius = target.pattern.diameter_m / 2
    views = _Views.build(dets, target, cam)
    candidates: list[tuple[int, float, _Assignment, Transform]] = []
    for assignment, T0 in _hypotheses(views, target, cam).items():
        n_faces = sum(s is not None for s in assignment)
        if n_faces >= 2:
            obj, uv, _, _ = views.points(assignment)
            candidates.append(
                (n_faces, _trimmed_rms(reprojection_residuals(cam, T0, obj, uv)), assignment, T0)
            )
    candidates.sort(key=lambda c: (-c[0], c[1]))
    # refine the plausible ones: as many faces as the best, within a factor of its error at the seed pose
    top = (
        [c for c in candidates if c[0] == candidates[0][0] and c[1] <= 10.0 * candidates[0][1]]
        if candidates
        else []
    )
    rest = [c for c in candidates if c not in top]
    ranked: list[tuple[int, float, _Assignment, PoseFit]] = []
    for n_faces, _, assignment, T0 in (top + rest)[:_REFINED_HYPOTHESES]:
        obj, uv, _, axes = views.points(assignment)
        fit = solve_pnp(cam, obj, uv, planar=False, start=T0, circles=(axes, radius))
        if (
            fit is None
            or not _octant_ok(fit.T_cam_target)
            or views.floating_grid(fit.T_cam_target, assignment, target.face_size_m)
        ):
            continue
        ranked.append((n_faces, fit.rms_px, assignment, fit))
    if not ranked:
        n = max((d.n_found for d in dets), default=0)
        return PoseRejection(
            f"no two grids fit one trihedron seen from its concave side ({len(dets)} grids, largest {n} circles);"
            " one face alone leaves the face and the ordering ambiguous",
            n_faces=1,
        )
    ranked.sort(key=lambda r: (-r[0], r[1]))
    n_faces, best_rms, best, fit = ranked[0]
    if best_rms > max_rms_px:
        return PoseRejection(
            f"best {n_faces}-face fit has a reprojection RMS of {best_rms:.2f} px > {max_rms_px} px",
            best_rms,
            n_faces=n_faces,
        )
    obj, uv, _, _ = views.points(best)
    best_trimmed = _trimmed_rms(reprojection_residuals(cam, fit.T_cam_target, obj, uv))
    rivals = [r for r, a in _alternatives(best, views, cam) if a != best]
    rivals += [
        _trimmed_rms(reprojection_residuals(cam, f.T_cam_target, *views.points(a)[:2]))
        for n, _, a, f in ranked[1:]
        if n == n_faces and {s[0] for s in a if s} != {s[0] for s in best if s}
    ]
    second = min(rivals, default=math.inf)
    margin = second / max(best_trimmed, MIN_SIGMA_PX)
    if margin < min_margin:
        return PoseRejection(
            f"ambiguous: another face assignment fits with {second:.2f} px against {best_trimmed:.2f} px"
            f" (ratio {margin:.2f} < {min_margin})",
            best_trimmed,
            second,
            n_faces,
        )
    # Relabel so that face 0 is the most upward (normals towards the sensors: the trihedron's axes).
    m = fit.T_cam_target.R[:, [2, 0, 1]].T  # rows: m0, m1, m2 of the current labelling
    heights = m @ (up / np.linalg.norm(up))
    shift = int(np.argmax(heights))
    order_margin = float(heights[shift] - np.max(np.delete(heights, shift)))
    Q = Transform.from_matrix(target.face_transform(shift))
    relabelled = PoseFit(fit.T_cam_target @ Q, fit.rms_px, fit.covariance, fit.n_points)
    seen = tuple(sorted((f - shift) % 3 for f, s in enumerate(best) if s is not None))
    planes = [target.face_plane(f) for f in range(3)]
    size = target.face_size_m
    centres = [target.face_transform(f)[:3, :3] @ np.array([size / 2, size / 2, 0.0]) for f in range(3)]
    return pose_from_fit(relabelled, planes, centres, seen, margin, order_margin)


def trihedron_from_image(
    image: npt.ArrayLike,
    target: TrihedronTarget,
    camera: CameraModel | Intrinsics,
    *,
    polarity: PolarityChoice = "auto",
    options: CircleGridOptions | None = None,
    up_cam: npt.ArrayLike = (0.0, -1.0, 0.0),
) -> TargetPose | PoseRejection:
    """Detect every circle grid in ``image`` and solve :func:`trihedron_pose` on them."""
    grids = detect_circle_grids(image, target.pattern, None, polarity=polarity, options=options)
    return trihedron_pose(grids, target, camera, up_cam=up_cam)
