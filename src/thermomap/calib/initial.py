"""Closed-form initial guesses of ``T_cam_lidar`` from plane correspondences.

* :func:`initial_from_trihedron` follows the seed (Appendix B, eqs. 2–4): in each pair the three face normals,
  as columns, form the rotation from the trihedron to each sensor frame; the corner, where the three planes
  meet, gives the translation. Several pairs are combined by rotation averaging, then the translation is
  re-solved on every plane with the rotation fixed.
* :func:`initial_from_planes` handles single-plane pairs: the rotation by Kabsch/SVD on the normal pairs
  (``n_c ≈ R n_l``), the translation by linear least squares on ``n_c · t = d_c − n_c · R c_l``.

Both need only each observation's planes (and the centroid of its LiDAR points).
"""

from __future__ import annotations

import logging
from collections.abc import Sequence

import numpy as np
import numpy.typing as npt

from thermomap.calib.observability import name_direction, normal_spread_advice
from thermomap.calib.observation import MAD_TO_SIGMA, PlaneObservation
from thermomap.errors import DegenerateError
from thermomap.geometry import Transform, average_rotations, nearest_rotation, rotation_angle

__all__ = ["MIN_NORMAL_SPREAD", "initial_from_planes", "initial_from_trihedron", "solve_translation"]

logger = logging.getLogger(__name__)

Array = npt.NDArray[np.float64]

# The plane normals must span 3D: the smallest singular value of the (G, 3) matrix of unit normals, divided
# by the largest, must reach this. Measured on 15 synthetic plates: normals within ±2° of one direction give
# 0.014–0.021, ±5° give 0.035–0.05, poses tilted by up to ±35° give 0.26–0.40.
MIN_NORMAL_SPREAD = 0.025
# A trihedron's three normals must be this far from coplanar (|det| of the 3×3 normal matrix).
_MIN_TRIHEDRON_DET = 0.5
# A face whose points spread by less than this across their main direction (RMS, metres) is too thin for
# its own normal: one ring spreads by its range noise only, two rings 2° apart at 2 m by about 3.5 cm.
_MIN_FACE_SPREAD_M = 0.05
# Robust re-weighting of the translation solve: Huber at this many robust sigmas of the plane residuals.
_HUBER_SIGMAS = 1.345


def initial_from_trihedron(observations: Sequence[PlaneObservation]) -> Transform:
    """Initial ``T_cam_lidar`` from trihedron pairs (three planes per pair), the seed's closed form.

    In each pair, with the normals as columns ordered by ``plane_id``: ``R_tl = [n_l1 n_l2 n_l3]`` and
    ``R_tc = [n_c1 n_c2 n_c3]`` are projected onto the nearest rotations (when the face order makes them
    left-handed, the third column is negated in both, which leaves ``R_tc R_tlᵀ`` unchanged);
    ``R_cam_lidar = R_tc R_tlᵀ``. Over several pairs the rotations are averaged (geodesic mean, with pairs
    more than three robust sigmas away from the first mean dropped). The translation is then solved by
    robust linear least squares on every plane with the rotation fixed (:func:`solve_translation`); for a
    single pair its three equations are the seed's corner construction ``t = c_cam − R c_lidar`` (the
    corner solving ``Nᵀ x = d`` in each frame), with the LiDAR points' centroids standing in for the fitted
    LiDAR distances.

    A face sampled too thinly for its own normal (nearly collinear points) gets the cross product of the
    other two; pairs with two thin faces, or whose LiDAR and camera faces differ in handedness, are left
    out of the rotation average (Kabsch on the normals when no pair is left).

    Parameters
    ----------
    observations
        Plane observations; every pair must have exactly three planes.

    Returns
    -------
    Transform

    Raises
    ------
    ValueError
        If a pair does not have three planes, or every usable pair's LiDAR and camera normals differ in
        handedness (faces matched inconsistently).
    DegenerateError
        If a pair's normals are nearly coplanar (no unique corner).
    """
    pairs = _group_by_pair(observations)
    Rs = []
    mismatched = []
    for pair_id, planes in pairs.items():
        if len(planes) != 3:
            raise ValueError(f"a trihedron pair needs 3 planes, pair {pair_id!r} has {len(planes)}")
        N_c = np.column_stack([o.normal_cam for o in planes])
        N_l = _lidar_normals(planes, float(np.linalg.det(N_c)))
        if N_l is None:
            logger.info("initial_from_trihedron: pair %r has two faces sampled too thinly; skipped", pair_id)
            continue
        det_l, det_c = float(np.linalg.det(N_l)), float(np.linalg.det(N_c))
        if min(abs(det_l), abs(det_c)) < _MIN_TRIHEDRON_DET:
            raise DegenerateError(
                f"pair {pair_id!r}: the three planes are far from orthogonal (|det| of the normals "
                f"{abs(det_l):.2f} in the LiDAR frame, {abs(det_c):.2f} in the camera frame); not a trihedron"
            )
        if np.sign(det_l) != np.sign(det_c):
            mismatched.append(pair_id)
            continue
        flip = np.diag([1.0, 1.0, np.sign(det_l)])
        R_tl = nearest_rotation(N_l @ flip)
        R_tc = nearest_rotation(N_c @ flip)
        Rs.append(R_tc @ R_tl.T)
    if mismatched and not Rs:
        raise ValueError(
            f"pair {mismatched[0]!r}: the LiDAR and camera faces have opposite handedness; "
            "the faces are matched inconsistently or a normal is flipped"
        )
    if mismatched:
        logger.warning(
            "initial_from_trihedron: pairs %s have LiDAR and camera faces of opposite handedness; left out of "
            "the rotation average",
            ", ".join(mismatched),
        )
    if not Rs:
        logger.info("initial_from_trihedron: no pair with three well-sampled faces; Kabsch on the normals")
        return initial_from_planes(observations)
    R_all = np.array(Rs)
    R = average_rotations(R_all)
    if len(Rs) > 2:
        angles = np.asarray(rotation_angle(R_all, R[None]), dtype=np.float64)
        sigma = MAD_TO_SIGMA * float(np.median(angles))
        keep = angles <= max(3.0 * sigma, 1e-9)
        if 0 < keep.sum() < len(Rs):
            logger.info(
                "initial_from_trihedron: %d of %d pairs dropped as rotation outliers", (~keep).sum(), len(Rs)
            )
            R = average_rotations(R_all[keep])
    obs = [o for planes in pairs.values() for o in planes]
    return Transform(R, solve_translation(obs, R))


def _lidar_normals(planes: Sequence[PlaneObservation], det_cam: float) -> Array | None:
    """(3, 3) the LiDAR normals of a trihedron pair as columns, a thinly sampled face's from the other two.

    A face crossed by one or two rings far from the corner has nearly collinear points, whose fitted normal
    can be tens of degrees off; the faces being orthogonal, its normal is the cross product of the other two
    (with the handedness of the camera's normals). None when two faces are thin.
    """
    thin = [_across_spread_m(o.points_lidar) < _MIN_FACE_SPREAD_M for o in planes]
    N = np.column_stack([o.plane_lidar.normal for o in planes])
    if sum(thin) > 1:
        return None
    if any(thin):
        k = thin.index(True)
        i, j = [m for m in range(3) if m != k]
        n = np.cross(N[:, i], N[:, j])
        n /= np.linalg.norm(n)
        N[:, k] = n
        if np.sign(np.linalg.det(N)) != np.sign(det_cam):
            N[:, k] = -n
    return N


def _across_spread_m(points: Array) -> float:
    """RMS spread of points across their main direction (second singular value / √K), metres."""
    centred = points - points.mean(axis=0)
    s = np.linalg.svd(centred, compute_uv=False)
    return float(s[1] / np.sqrt(points.shape[0]))


def initial_from_planes(observations: Sequence[PlaneObservation]) -> Transform:
    """Initial ``T_cam_lidar`` from single planes: Kabsch on the normals, then linear least squares for t.

    The rotation maximises ``Σ n_c · R n_l`` (``R = nearest_rotation(Σ n_c n_lᵀ)``); the translation solves
    ``n_c · t = d_c − n_c · R c_l`` over all planes (``c_l``: centroid of the plane's LiDAR points), see
    :func:`solve_translation`.

    Parameters
    ----------
    observations
        Plane observations, at least three planes whose normals span 3D.

    Returns
    -------
    Transform

    Raises
    ------
    DegenerateError
        With fewer than three planes, or when the LiDAR normals do not span 3D: the smallest singular value
        of the normal matrix is below :data:`MIN_NORMAL_SPREAD` times the largest. The message gives the
        singular values, the weak direction and the pose to add.
    """
    obs = list(observations)
    if len(obs) < 3:
        raise DegenerateError(f"at least 3 planes with different orientations are needed, got {len(obs)}")
    N_l = np.array([o.plane_lidar.normal for o in obs], dtype=np.float64)
    N_c = np.array([o.normal_cam for o in obs], dtype=np.float64)
    _check_normal_spread(N_l)
    R = nearest_rotation(N_c.T @ N_l)
    return Transform(R, solve_translation(obs, R))


def solve_translation(observations: Sequence[PlaneObservation], R_cam_lidar: npt.ArrayLike) -> Array:
    """Translation minimising the plane residuals with the rotation fixed (robust linear least squares).

    Each plane gives ``n_c · t = d_c − n_c · R c_l`` with ``c_l`` the centroid of its LiDAR points; the
    system is solved by least squares, then re-solved three times with Huber weights (1.345 robust sigmas).

    Parameters
    ----------
    observations
        At least three planes whose camera normals span 3D.
    R_cam_lidar
        (3, 3) rotation.

    Returns
    -------
    (3,) t_cam_lidar, metres.

    Raises
    ------
    DegenerateError
        When the camera normals do not span 3D.
    """
    R = np.asarray(R_cam_lidar, dtype=np.float64)
    if R.shape != (3, 3):
        raise ValueError(f"R_cam_lidar must have shape (3, 3), got {R.shape}")
    A = np.array([o.normal_cam for o in observations], dtype=np.float64)
    if A.shape[0] < 3:
        raise DegenerateError(f"at least 3 planes are needed to solve the translation, got {A.shape[0]}")
    C = np.array([o.centroid_lidar for o in observations], dtype=np.float64)
    b = np.array([o.distance_cam_m for o in observations]) - np.einsum("ij,ij->i", A, C @ R.T)
    w = np.ones(A.shape[0])
    t = np.zeros(3)
    for _ in range(4):
        sw = np.sqrt(w)
        t, _, rank, _ = np.linalg.lstsq(A * sw[:, None], b * sw, rcond=None)
        if rank < 3:
            raise DegenerateError("the camera plane normals do not span 3D; the translation is undetermined")
        r = A @ t - b
        scale = _HUBER_SIGMAS * MAD_TO_SIGMA * float(np.median(np.abs(r)))
        if scale <= 0.0:
            break
        w = 1.0 / np.maximum(np.abs(r) / scale, 1.0)
    out: Array = t
    return out


def _check_normal_spread(normals_lidar: Array) -> None:
    _, s, Vt = np.linalg.svd(normals_lidar, full_matrices=False)
    if s[2] >= MIN_NORMAL_SPREAD * s[0]:
        return
    _, weak = name_direction(Vt[2], "lidar")
    advice = (
        normal_spread_advice(normals_lidar, frame="lidar") or "add poses with the target tilted differently"
    )
    raise DegenerateError(
        "the plane normals do not span 3D (singular values of the normal matrix "
        f"{s[0]:.3g}, {s[1]:.3g}, {s[2]:.3g}; need smallest/largest >= {MIN_NORMAL_SPREAD}), so translation "
        f"along {weak} is unobservable; {advice}"
    )


def _group_by_pair(observations: Sequence[PlaneObservation]) -> dict[str, list[PlaneObservation]]:
    out: dict[str, list[PlaneObservation]] = {}
    for o in observations:
        out.setdefault(o.pair_id, []).append(o)
    for planes in out.values():
        planes.sort(key=lambda o: o.plane_id)
    if not out:
        raise ValueError("no observations given")
    return out
