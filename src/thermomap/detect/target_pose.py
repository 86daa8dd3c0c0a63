"""Target poses from image detections and the target's planes in the camera frame, with their uncertainty.

:class:`TargetPose` is what both targets give; :class:`PoseRejection` says why a trihedron image gave none.

Plate
    :func:`plate_pose`: PnP on the checkerboard corners; the plane is the plate's front face.

Trihedron
    :func:`thermomap.detect.trihedron_grids.trihedron_pose`: which detected circle grid lies on which
    face, decided geometrically by one joint PnP per hypothesis.

Uncertainty
    The pose covariance is that of the PnP (:mod:`thermomap.detect.pnp`). For each plane it gives
    ``sigma_cam_m``, the standard deviation of the plane's offset along its normal at the target's
    centre, and ``sigma_cam_rad``, that of its tilt about an in-plane axis (the RMS of the two): the
    inputs of :class:`thermomap.calib.observation.PlaneObservation`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from thermomap.camera import CameraModel, Intrinsics
from thermomap.camera.base import check_uv
from thermomap.detect.pnp import PoseFit, camera_model, solve_pnp
from thermomap.errors import CalibrationError
from thermomap.geometry import Plane, Transform
from thermomap.targets import PlateTarget

__all__ = ["PoseRejection", "TargetPose", "plate_pose", "pose_from_fit"]

FloatArray = npt.NDArray[np.float64]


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


def _plane_sigmas(covariance: FloatArray, plane: Plane, centre_cam: FloatArray) -> tuple[float, float]:
    """Offset sd along the normal at ``centre_cam`` (m) and tilt sd about an in-plane axis (rad).

    ``covariance`` (6, 6) is the pose's, of its left perturbation ``ξ = (ρ, φ)``.
    """
    n = plane.normal
    g = np.concatenate([n, np.cross(centre_cam, n)])  # d offset / d (rho, phi)
    var_offset = float(g @ covariance @ g)
    basis = np.linalg.svd(n.reshape(1, 3))[2][1:]  # two unit vectors perpendicular to n
    var_tilt = float(np.mean(np.einsum("ki,ij,kj->k", basis, covariance[3:, 3:], basis)))
    return math.sqrt(max(var_offset, 0.0)), math.sqrt(max(var_tilt, 0.0))


def pose_from_fit(
    fit: PoseFit,
    planes_target: Sequence[tuple[FloatArray, float]],
    centres_target: Sequence[FloatArray],
    faces_seen: tuple[int, ...],
    margin: float = math.inf,
    order_margin: float = math.inf,
) -> TargetPose:
    """The :class:`TargetPose` of a PnP fit: the target's planes moved into the camera frame, with sigmas.

    Parameters
    ----------
    fit
        The target's pose.
    planes_target
        Per plane, ``(normal, distance)`` in the target frame.
    centres_target
        Per plane, the (3,) point where its offset's sigma is taken (the target's centre), target frame.
    faces_seen, margin, order_margin
        As in :class:`TargetPose`.
    """
    T = fit.T_cam_target
    planes, sig_m, sig_rad = [], [], []
    for (n_t, d_t), c_t in zip(planes_target, centres_target, strict=True):
        n_c = T.R @ n_t
        plane = Plane(n_c, d_t + float(n_c @ T.t))
        s_m, s_rad = _plane_sigmas(fit.covariance, plane, T.apply(c_t.reshape(1, 3))[0])
        planes.append(plane)
        sig_m.append(s_m)
        sig_rad.append(s_rad)
    return TargetPose(
        T_cam_target=T,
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
    fit = solve_pnp(camera_model(camera), obj, uv, planar=True)
    if fit is None:
        raise CalibrationError("plate pose: fewer than 4 usable corners, or no pose in front of the camera")
    normal, distance = target.plane()
    return pose_from_fit(fit, [(normal, distance)], [target.centre_point()], (0,))
