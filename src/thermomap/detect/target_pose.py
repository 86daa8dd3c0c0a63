"""Target poses from image detections (PnP), the target's planes in the camera frame and their uncertainty.

Plate
    :func:`plate_pose`: PnP on the checkerboard corners; the plane is the plate's front face.

Trihedron (the seed's Appendix B, section 3.1, done as one joint PnP)
    :func:`trihedron_pose` decides which detected grid lies on which face, and in which of the grid's
    symmetric orderings, geometrically: every hypothesis is solved as one PnP over all circles of all
    its faces in the trihedron frame, and the one with the lowest reprojection error wins, if it wins
    clearly. Two constraints cut the hypotheses down, both physical:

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

Uncertainty
    The pose covariance is ``σ² (Jᵀ W J)⁻¹`` at the solution (left perturbation ``T ← exp(ξ) T``,
    ``ξ = (ρ, φ)`` in the camera frame, Huber weights ``W``), ``σ²`` the weighted residual variance.
    For each plane it gives ``sigma_cam_m``, the standard deviation of the plane's offset along its
    normal at the target's centre, and ``sigma_cam_rad``, that of its tilt about an in-plane axis
    (the RMS of the two): the inputs of :class:`thermomap.calib.observation.PlaneObservation`.
"""

from __future__ import annotations

import itertools
import logging
import math
from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np
import numpy.typing as npt

from thermomap.camera import CameraModel, Intrinsics, camera_from_intrinsics
from thermomap.camera.base import check_uv
from thermomap.detect.circles import (
    CircleGridDetection,
    CircleGridOptions,
    PolarityOption,
    detect_circle_grids,
)
from thermomap.errors import CalibrationError
from thermomap.geometry import Plane, Transform, hat, nearest_rotation, so3_exp
from thermomap.targets import PlateTarget, TrihedronTarget

__all__ = [
    "FRONT_WINDING",
    "PoseRejection",
    "TargetPose",
    "plate_pose",
    "trihedron_from_image",
    "trihedron_pose",
]

logger = logging.getLogger(__name__)

FloatArray = npt.NDArray[np.float64]

FRONT_WINDING = -1
"""Winding (see :class:`~thermomap.detect.circles.CircleGridDetection`) of a trihedron face seen from the front."""

_HUBER_K = 1.345
_MAD_TO_SIGMA = 1.4826
_MIN_SIGMA_PX = 0.02
_LM_ITERATIONS = 15
# A hypothesis predicts another face's circles to within this fraction of that grid's step, or not at all.
_GATE_STEPS = 0.4
# A grid centre farther than this in front of every face of a pose contradicts it.
_FLOATING_MARGIN_M = 0.03
# Hypotheses refined by LM: the best ones at the seed pose, in number of faces then reprojection error.
_REFINED_HYPOTHESES = 8


@dataclass(frozen=True, eq=False)
class TargetPose:
    """A target's pose in the camera frame and its planes, from one image.

    Attributes
    ----------
    T_cam_target
        Maps target-frame points into the camera frame.
    reprojection_rms_px
        RMS reprojection error over the points used, pixels.
    planes_cam
        The target's planes in the camera frame (Hesse form, ``distance >= 0``): the plate's front face,
        or the trihedron's faces 0, 1, 2.
    sigma_cam_m
        Per plane, standard deviation of its offset along its normal at the target's centre, metres.
    sigma_cam_rad
        Per plane, standard deviation of its tilt about an in-plane axis, radians.
    covariance
        (6, 6) covariance of the pose's left perturbation ``ξ = (ρ, φ)`` (metres, radians).
    faces_seen
        Indices of the planes whose pattern was detected (all but one when a trihedron face was missed).
    n_points
        Number of pattern points used.
    margin
        Reprojection RMS of the best competing hypothesis over this one's (trihedron; ``inf`` when
        none competes or for a plate).
    order_margin
        Trihedron: ``m0 · up`` minus the largest ``m · up`` of the other faces (how clearly face 0 is the
        most upward); ``inf`` for a plate.
    """

    T_cam_target: Transform
    reprojection_rms_px: float
    planes_cam: tuple[Plane, ...]
    sigma_cam_m: tuple[float, ...]
    sigma_cam_rad: tuple[float, ...]
    covariance: FloatArray
    faces_seen: tuple[int, ...]
    n_points: int
    margin: float = math.inf
    order_margin: float = math.inf

    @property
    def partial(self) -> bool:
        """Whether some plane's pattern was not seen (its plane follows from the pose of the others)."""
        return len(self.faces_seen) < len(self.planes_cam)


@dataclass(frozen=True)
class PoseRejection:
    """Why no pose was returned for a trihedron image.

    Attributes
    ----------
    reason
        One line for logs and the dataset manifest.
    best_rms_px, second_rms_px
        Reprojection RMS of the best and the best competing hypothesis (``inf`` when absent).
    n_faces
        Faces of the best hypothesis.
    """

    reason: str
    best_rms_px: float = math.inf
    second_rms_px: float = math.inf
    n_faces: int = 0

    def __bool__(self) -> bool:
        return False


# -- PnP --------------------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class _Fit:
    T: Transform
    rms_px: float
    covariance: FloatArray
    n_points: int


def _camera(camera: CameraModel | Intrinsics) -> CameraModel:
    return camera_from_intrinsics(camera) if isinstance(camera, Intrinsics) else camera


def _normalised(camera: CameraModel, uv: FloatArray) -> tuple[FloatArray, npt.NDArray[np.bool_]]:
    rays = camera.unproject(uv)
    ok = np.isfinite(rays).all(axis=1) & (rays[:, 2] > 1e-9)
    xy = np.full((uv.shape[0], 2), np.nan)
    xy[ok] = rays[ok, :2] / rays[ok, 2:3]
    return xy, ok


def _transform(rvec: npt.ArrayLike, tvec: npt.ArrayLike) -> Transform:
    R, _ = cv2.Rodrigues(np.asarray(rvec, dtype=np.float64).reshape(3, 1))
    return Transform(np.asarray(R, dtype=np.float64), np.asarray(tvec, dtype=np.float64).reshape(3))


def _initial_poses(object_points: FloatArray, xy: FloatArray, planar: bool) -> list[Transform]:
    """Closed-form poses from normalised image coordinates: IPPE's two (planar) or SQPnP's one."""
    obj = np.ascontiguousarray(object_points, dtype=np.float64)
    img = np.ascontiguousarray(xy, dtype=np.float64)
    K = np.eye(3)
    try:
        if planar:
            count, rvecs, tvecs, _ = cv2.solvePnPGeneric(obj, img, K, None, flags=cv2.SOLVEPNP_IPPE)
            return [_transform(rvecs[i], tvecs[i]) for i in range(count)]
        ok, rvec, tvec = cv2.solvePnP(obj, img, K, None, flags=cv2.SOLVEPNP_SQPNP)
    except cv2.error as err:
        logger.debug("PnP initialisation failed: %s", err)
        return []
    return [_transform(rvec, tvec)] if ok else []


def _residuals(camera: CameraModel, T: Transform, object_points: FloatArray, uv: FloatArray) -> FloatArray:
    projected, valid = camera.project(T.apply(object_points))
    res = projected - uv
    res[~valid] = np.nan
    return np.asarray(res)


def _pixel_residuals(
    camera: CameraModel, R: FloatArray, t: FloatArray, X: FloatArray, uv: FloatArray
) -> FloatArray:
    projected, valid = camera.project(X @ R.T + t)
    res = projected - uv
    res[~valid] = np.nan
    return np.asarray(res)


def _refine(camera: CameraModel, T0: Transform, object_points: FloatArray, uv: FloatArray) -> _Fit:
    """Levenberg–Marquardt on the pixel reprojection error with Huber weights; covariance at the end.

    Steps are left perturbations ``(R, t) ← (exp(φ) R, exp(φ) t + ρ)``, whose derivative at zero is that
    of ``Transform.exp(ξ) @ T``, so the covariance refers to ``ξ = (ρ, φ)``.
    """
    R, t = T0.R.copy(), T0.t.copy()
    n = object_points.shape[0]
    lam = 1e-3
    res = _pixel_residuals(camera, R, t, object_points, uv)
    w = _huber_weights(res)
    cost = _cost(res, w)
    J = np.zeros((n, 2, 6))
    for _ in range(_LM_ITERATIONS):
        p = object_points @ R.T + t
        _, valid, Jp = camera.project_with_jacobian(p)
        J = np.concatenate([Jp, -Jp @ hat(p)], axis=2)  # d uv / d (rho, phi)
        J[~valid] = 0.0
        r = np.where(np.isfinite(res), res, 0.0)
        A = np.einsum("n,nki,nkj->ij", w, J, J)
        g = np.einsum("n,nki,nk->i", w, J, r)
        improved = False
        while lam < 1e8:
            delta = -np.linalg.solve(A + lam * np.diag(np.diag(A) + 1e-12), g)
            dR = so3_exp(delta[3:])
            R_new, t_new = dR @ R, dR @ t + delta[:3]
            res_new = _pixel_residuals(camera, R_new, t_new, object_points, uv)
            cost_new = _cost(res_new, w)
            if cost_new <= cost:
                R, t, res, cost, lam, improved = R_new, t_new, res_new, cost_new, max(lam / 10, 1e-9), True
                break
            lam *= 10
        if not improved:
            break
        w = _huber_weights(res)
        previous, cost = cost, _cost(res, w)
        if np.linalg.norm(delta) < 1e-9 or abs(previous - cost) <= 1e-10 * max(cost, 1e-12):
            break
    finite = np.asarray(np.isfinite(res).all(axis=1))
    r = np.where(finite[:, None], res, 0.0)
    dof = max(2 * int(finite.sum()) - 6, 1)
    sigma2 = float(np.sum(w * np.sum(r * r, axis=1)) / dof)
    A = np.einsum("n,nki,nkj->ij", w * finite, J, J)
    try:
        cov = sigma2 * np.linalg.inv(A)
    except np.linalg.LinAlgError:
        cov = np.full((6, 6), np.inf)
    rms = float(np.sqrt(np.mean(np.sum(r[finite] ** 2, axis=1)))) if finite.any() else math.inf
    return _Fit(Transform(nearest_rotation(R), t), rms, cov, int(finite.sum()))


def _huber_weights(res: FloatArray) -> FloatArray:
    norm = np.linalg.norm(np.where(np.isfinite(res), res, np.inf), axis=1)
    finite = np.isfinite(norm)
    if not finite.any():
        return np.zeros(res.shape[0])
    sigma = max(_MAD_TO_SIGMA * float(np.median(norm[finite])) / math.sqrt(2 * math.log(2)), _MIN_SIGMA_PX)
    k = _HUBER_K * sigma
    w = np.where(norm <= k, 1.0, k / np.maximum(norm, 1e-300))
    return np.where(finite, w, 0.0)


def _cost(res: FloatArray, w: FloatArray) -> float:
    r2 = np.sum(np.where(np.isfinite(res), res, 0.0) ** 2, axis=1)
    bad = ~np.isfinite(res).all(axis=1) & (w > 0)
    return float(np.sum(w * r2) + 1e12 * np.count_nonzero(bad))


def _ellipse_offsets(
    camera: CameraModel, T: Transform, centres: FloatArray, axes: FloatArray, radius_m: float
) -> FloatArray:
    """(N, 2) image of each circle's outline, ellipse centre minus the projected circle centre, pixels.

    A circle's image is not centred on the image of its centre (perspective, and distortion): the
    offset grows with the circle's size and tilt, and is the same for all circles of a face, so it
    biases a pose unless it is modelled.

    Parameters
    ----------
    centres
        (N, 3) circle centres in the target frame, metres.
    axes
        (N, 2, 3) two orthonormal in-plane directions per circle, target frame.
    """
    theta = np.linspace(0.0, 2 * np.pi, 16, endpoint=False)
    ring = radius_m * (
        np.cos(theta)[None, :, None] * axes[:, None, 0] + np.sin(theta)[None, :, None] * axes[:, None, 1]
    )
    outline = (centres[:, None, :] + ring).reshape(-1, 3)
    uv, _ = camera.project(T.apply(outline))
    uv = uv.reshape(centres.shape[0], theta.size, 2)
    centre_uv, _ = camera.project(T.apply(centres))
    q = uv - centre_uv[:, None, :]
    x, y = q[..., 0], q[..., 1]
    phi = np.stack([x * x, x * y, y * y, x, y], axis=-1)
    A = np.einsum("nmi,nmj->nij", phi, phi)
    b = np.einsum("nmi->ni", phi)
    ok = np.isfinite(A).all(axis=(1, 2)) & (np.abs(np.linalg.det(A)) > 1e-300)
    out = np.zeros((centres.shape[0], 2))
    if ok.any():
        c = np.linalg.solve(A[ok], b[ok][..., None])[..., 0]
        M = np.stack([np.stack([2 * c[:, 0], c[:, 1]], -1), np.stack([c[:, 1], 2 * c[:, 2]], -1)], -2)
        out[ok] = np.linalg.solve(M, -c[:, 3:5][..., None])[..., 0]
    return np.where(np.isfinite(out), out, 0.0)


def _solve(
    camera: CameraModel,
    object_points: FloatArray,
    uv: FloatArray,
    planar: bool,
    T0: Transform | None = None,
    circles: tuple[FloatArray, float] | None = None,
) -> _Fit | None:
    """Robust PnP: closed-form start(s) on normalised coordinates, then LM in pixels; best of the starts.

    ``circles = (axes (N, 2, 3), radius_m)`` marks the points as circle centres: the observations are
    then compared with the images' ellipse centres (one correction, recomputed at the solution).
    """
    ok = np.asarray(np.isfinite(uv).all(axis=1))
    xy, rays_ok = _normalised(camera, np.where(ok[:, None], uv, 0.0))
    ok &= rays_ok
    if ok.sum() < 4:
        return None
    starts = [T0] if T0 is not None else _initial_poses(object_points[ok], xy[ok], planar)
    fits = [_refine(camera, T, object_points[ok], uv[ok]) for T in starts]
    fits = [
        f for f in fits if math.isfinite(f.rms_px) and float(np.min(f.T.apply(object_points[ok])[:, 2])) > 0
    ]
    if not fits:
        return None
    best = min(fits, key=lambda f: f.rms_px)
    if circles is not None:
        axes, radius_m = circles
        offsets = _ellipse_offsets(camera, best.T, object_points[ok], axes[ok], radius_m)
        best = _refine(camera, best.T, object_points[ok], uv[ok] - offsets)
    return best


def _plane_sigmas(cov: FloatArray, plane: Plane, centre_cam: FloatArray) -> tuple[float, float]:
    """Offset sd along the normal at ``centre_cam`` (m) and tilt sd about an in-plane axis (rad)."""
    n = plane.normal
    g = np.concatenate([n, np.cross(centre_cam, n)])  # d offset / d (rho, phi)
    var_offset = float(g @ cov @ g)
    basis = np.linalg.svd(n.reshape(1, 3))[2][1:]  # two unit vectors perpendicular to n
    var_tilt = float(np.mean(np.einsum("ki,ij,kj->k", basis, cov[3:, 3:], basis)))
    return math.sqrt(max(var_offset, 0.0)), math.sqrt(max(var_tilt, 0.0))


def _pose_result(
    fit: _Fit,
    planes_target: Sequence[tuple[FloatArray, float]],
    centres_target: Sequence[FloatArray],
    faces_seen: tuple[int, ...],
    margin: float = math.inf,
    order_margin: float = math.inf,
) -> TargetPose:
    planes, sig_m, sig_rad = [], [], []
    for (n_t, d_t), c_t in zip(planes_target, centres_target, strict=True):
        n_c = fit.T.R @ n_t
        plane = Plane(n_c, d_t + float(n_c @ fit.T.t))
        s_m, s_rad = _plane_sigmas(fit.covariance, plane, fit.T.apply(c_t.reshape(1, 3))[0])
        planes.append(plane)
        sig_m.append(s_m)
        sig_rad.append(s_rad)
    return TargetPose(
        T_cam_target=fit.T,
        reprojection_rms_px=fit.rms_px,
        planes_cam=tuple(planes),
        sigma_cam_m=tuple(sig_m),
        sigma_cam_rad=tuple(sig_rad),
        covariance=fit.covariance,
        faces_seen=faces_seen,
        n_points=fit.n_points,
        margin=margin,
        order_margin=order_margin,
    )


# -- plate ------------------------------------------------------------------------------------------------


def plate_pose(
    corners_uv: npt.ArrayLike, target: PlateTarget, camera: CameraModel | Intrinsics
) -> TargetPose:
    """The plate's pose from its checkerboard corners.

    Parameters
    ----------
    corners_uv
        (N, 2) corner pixels in the order of ``target.object_points()``; NaN rows are skipped.
    target
        The plate.
    camera
        The thermal camera (model or intrinsics); distortion is handled exactly.

    Returns
    -------
    TargetPose
        With one plane, the plate's front face (``Plane`` normalised to ``distance >= 0``: its normal
        points away from the camera).

    Raises
    ------
    ValueError
        When ``corners_uv`` does not have the pattern's (N, 2) shape.
    CalibrationError
        With fewer than 4 usable corners, or when no pose puts the plate in front of the camera.
    """
    obj = target.object_points()
    uv = check_uv(corners_uv, "corners_uv")
    if uv.shape[0] != obj.shape[0]:
        raise ValueError(f"corners_uv must have shape ({obj.shape[0]}, 2) for this plate, got {uv.shape}")
    fit = _solve(_camera(camera), obj, uv, planar=True)
    if fit is None:
        raise CalibrationError("plate pose: fewer than 4 usable corners, or no pose in front of the camera")
    normal, distance = target.plane()
    return _pose_result(fit, [(normal, distance)], [target.centre_point()], (0,))


# -- trihedron --------------------------------------------------------------------------------------------

# An assignment: per face 0, 1, 2, the (grid index, ordering index) on it, or None.
_Assignment = tuple[tuple[int, int] | None, tuple[int, int] | None, tuple[int, int] | None]


def _canonical(assignment: _Assignment) -> _Assignment:
    """The cyclic relabelling of an assignment that sorts first: one key per physical hypothesis."""
    shifts: list[_Assignment] = [
        (assignment[k], assignment[(k + 1) % 3], assignment[(k + 2) % 3]) for k in range(3)
    ]
    return min(shifts, key=lambda a: [(1_000_000, 0) if x is None else x for x in a])


def _octant_ok(T: Transform) -> bool:
    """Whether the camera lies in front of all three face planes (inside the concave octant)."""
    return bool(np.all(T.R.T @ (-T.t) > 0.0))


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
        normalised, allowed = [], []
        pattern_points = target.pattern.object_points()
        centres = np.full((len(detections), 3), np.nan)
        for g, det in enumerate(detections):
            ok = det.found
            xy, rays_ok = _normalised(camera, np.where(ok[:, None], det.centres_uv, 0.0))
            ok = ok & rays_ok
            xy[~ok] = np.nan
            normalised.append(xy)
            allowed.append(
                det.orderings_with_winding(FRONT_WINDING) if det.n_found >= 4 else np.zeros(0, np.intp)
            )
            poses = _initial_poses(pattern_points[ok], xy[ok], planar=True) if ok.sum() >= 4 else []
            if poses:
                centres[g] = poses[0].apply(pattern_points.mean(axis=0, keepdims=True))[0]
        points = tuple(target.face_object_points(f) for f in range(3))
        axes = tuple(target.face_transform(f)[:3, :2].T.copy() for f in range(3))
        return cls(tuple(detections), tuple(normalised), tuple(allowed), points, axes, centres)  # type: ignore[arg-type]

    def floating_grid(self, T: Transform, assignment: _Assignment, face_size_m: float) -> bool:
        """Whether a grid left out of ``assignment`` floats inside the trihedron ``T`` places.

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
        q = T.inverse().apply(self.centres_cam[others])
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


def _trimmed_rms(res: FloatArray) -> float:
    """RMS of the best 90 % of the finite residual norms (one outlier circle must not decide)."""
    norm = np.linalg.norm(res, axis=1)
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
            for T_face in _initial_poses(pattern_points[ok], xy[ok], planar=True):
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
            starts = _initial_poses(obj[ok], xy[ok], planar=False) if ok.sum() >= 6 else []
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
    cam = _camera(camera)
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
            candidates.append((n_faces, _trimmed_rms(_residuals(cam, T0, obj, uv)), assignment, T0))
    candidates.sort(key=lambda c: (-c[0], c[1]))
    # refine the plausible ones: as many faces as the best, within a factor of its error at the seed pose
    top = (
        [c for c in candidates if c[0] == candidates[0][0] and c[1] <= 10.0 * candidates[0][1]]
        if candidates
        else []
    )
    rest = [c for c in candidates if c not in top]
    ranked: list[tuple[int, float, _Assignment, _Fit]] = []
    for n_faces, _, assignment, T0 in (top + rest)[:_REFINED_HYPOTHESES]:
        obj, uv, _, axes = views.points(assignment)
        fit = _solve(cam, obj, uv, planar=False, T0=T0, circles=(axes, radius))
        if fit is None or not _octant_ok(fit.T) or views.floating_grid(fit.T, assignment, target.face_size_m):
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
    best_trimmed = _trimmed_rms(_residuals(cam, fit.T, obj, uv))
    rivals = [r for r, a in _alternatives(best, views, cam) if a != best]
    rivals += [
        _trimmed_rms(_residuals(cam, f.T, *views.points(a)[:2]))
        for n, _, a, f in ranked[1:]
        if n == n_faces and {s[0] for s in a if s} != {s[0] for s in best if s}
    ]
    second = min(rivals, default=math.inf)
    margin = second / max(best_trimmed, _MIN_SIGMA_PX)
    if margin < min_margin:
        return PoseRejection(
            f"ambiguous: another face assignment fits with {second:.2f} px against {best_trimmed:.2f} px"
            f" (ratio {margin:.2f} < {min_margin})",
            best_trimmed,
            second,
            n_faces,
        )
    # Relabel so that face 0 is the most upward (normals towards the sensors: the trihedron's axes).
    m = fit.T.R[:, [2, 0, 1]].T  # rows: m0, m1, m2 of the current labelling
    heights = m @ (up / np.linalg.norm(up))
    shift = int(np.argmax(heights))
    order_margin = float(heights[shift] - np.max(np.delete(heights, shift)))
    Q = Transform.from_matrix(target.face_transform(shift))
    relabelled = _Fit(fit.T @ Q, fit.rms_px, fit.covariance, fit.n_points)
    seen = tuple(sorted((f - shift) % 3 for f, s in enumerate(best) if s is not None))
    planes = [target.face_plane(f) for f in range(3)]
    size = target.face_size_m
    centres = [target.face_transform(f)[:3, :3] @ np.array([size / 2, size / 2, 0.0]) for f in range(3)]
    return _pose_result(relabelled, planes, centres, seen, margin, order_margin)


def trihedron_from_image(
    image: npt.ArrayLike,
    target: TrihedronTarget,
    camera: CameraModel | Intrinsics,
    *,
    polarity: PolarityOption = "auto",
    options: CircleGridOptions | None = None,
    up_cam: npt.ArrayLike = (0.0, -1.0, 0.0),
) -> TargetPose | PoseRejection:
    """Detect every circle grid in ``image`` and solve :func:`trihedron_pose` on them."""
    grids = detect_circle_grids(image, target.pattern, None, polarity=polarity, options=options)
    return trihedron_pose(grids, target, camera, up_cam=up_cam)
