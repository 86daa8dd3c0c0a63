"""The image side of a pair: the target's pattern, its pose, its planes in the camera frame.

:func:`detect_pattern` wraps the detectors of :mod:`thermomap.detect` (checkerboard corners and
:func:`~thermomap.detect.target_pose.plate_pose` for a plate; circle grids and
:func:`~thermomap.detect.trihedron_grids.trihedron_pose` for a trihedron) and returns a
:class:`PatternView`, or the reason why there is none.

:func:`view_agreement` compares a view with a LiDAR candidate without knowing the extrinsic, from what
the two sensors see alike because they sit close together: the distance of each target plane from the
sensor (they differ by at most the baseline) and the angle at which each plane is seen (they differ by
the parallax, a few degrees at calibration distances).
"""

from __future__ import annotations

import dataclasses
import logging
import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from thermomap.acquisition.candidates import CloudCandidate
from thermomap.acquisition.motion import check_roi
from thermomap.camera import CameraModel, Intrinsics, camera_from_intrinsics
from thermomap.detect.checkerboard import detect_checkerboard
from thermomap.detect.circles import detect_circle_grids
from thermomap.detect.target_pose import TargetPose, plate_pose
from thermomap.detect.trihedron_grids import trihedron_pose
from thermomap.errors import CalibrationError
from thermomap.geometry import Plane
from thermomap.targets import PlateTarget, Target, TrihedronTarget

__all__ = ["Agreement", "PatternView", "detect_pattern", "view_agreement"]

logger = logging.getLogger(__name__)

FloatArray = npt.NDArray[np.float64]

_ROI_MARGIN = 0.1  # of the target's projected size, on each side
_ROI_MIN_MARGIN_PX = 4


@dataclass(frozen=True, eq=False)
class PatternView:
    """A target seen by the camera in one image.

    Attributes
    ----------
    pose
        The target's pose and planes in the camera frame, with their uncertainties.
    image_points_px
        (N, 2) pattern points as detected, pixels ``(u, v)``: the plate's inner corners in target order;
        for a trihedron the circle centres of every face seen, face by face.
    object_points_m
        (N, 3) the same points in the target frame, metres.
    face_of_point
        (N,) the plane (face) index of every point (all 0 for a plate).
    roi_px
        ``(u0, v0, u1, v1)`` the target's projected outline's bounding box with a margin, clipped to the
        image, pixels (``u1``, ``v1`` exclusive).
    centre_cam_m
        (3,) the plate's centre, or the trihedron's corner, camera frame, metres.
    plane_centres_cam_m
        (G, 3) the centre of every plane (the plate, each trihedron face), camera frame, metres.
    """

    pose: TargetPose
    image_points_px: FloatArray
    object_points_m: FloatArray
    face_of_point: npt.NDArray[np.intp]
    roi_px: tuple[int, int, int, int]
    centre_cam_m: FloatArray
    plane_centres_cam_m: FloatArray

    @property
    def planes_cam(self) -> tuple[Plane, ...]:
        return self.pose.planes_cam

    @property
    def reprojection_rms_px(self) -> float:
        return float(self.pose.reprojection_rms_px)


def _camera(camera: CameraModel | Intrinsics) -> CameraModel:
    return camera_from_intrinsics(camera) if isinstance(camera, Intrinsics) else camera


def _outline(target: Target) -> FloatArray:
    if isinstance(target, PlateTarget):
        return target.corner_points()
    assert isinstance(target, TrihedronTarget)
    return np.vstack([target.face_corner_points(f) for f in range(3)])


def _roi(camera: CameraModel, view_pose: TargetPose, target: Target) -> tuple[int, int, int, int]:
    uv, ok = camera.project(view_pose.T_cam_target.apply(_outline(target)))
    uv = uv[ok & np.isfinite(uv).all(axis=1)]
    if uv.shape[0] == 0:
        return (0, 0, camera.width, camera.height)
    lo, hi = uv.min(axis=0), uv.max(axis=0)
    margin = np.maximum(_ROI_MARGIN * (hi - lo), _ROI_MIN_MARGIN_PX)
    u0, v0 = np.floor(lo - margin).astype(int)
    u1, v1 = np.ceil(hi + margin).astype(int) + 1
    return (max(int(u0), 0), max(int(v0), 0), min(int(u1), camera.width), min(int(v1), camera.height))


def detect_pattern(
    image: npt.NDArray[Any],
    target: Target,
    camera: CameraModel | Intrinsics,
    *,
    radiometric: bool = True,
    search_roi_px: tuple[int, int, int, int] | None = None,
) -> PatternView | str:
    """Find the target's pattern in an image and solve the target's pose.

    Parameters
    ----------
    image
        (H, W) or (H, W, 3) pixels of any dtype, in the frame's own units (counts, kelvin, 8-bit).
    target
        The plate or the trihedron.
    camera
        The camera's intrinsics or model.
    radiometric
        Whether the image is thermal: the pattern's polarity (``target.yml``) is then used; an 8-bit
        colour picture of a printed board is searched with either polarity.
    search_roi_px
        ``(u0, v0, u1, v1)``: search only this part of the image (several times faster), e.g. the
        :attr:`PatternView.roi_px` of the same target in another frame; the pose uses the whole camera.

    Returns
    -------
    PatternView
        On success.
    str
        Otherwise, one line saying why (no board found, pose rejected, ambiguous trihedron faces).
    """
    cam = _camera(camera)
    pixels = np.asarray(image)
    if pixels.shape[0] != cam.height or pixels.shape[1] != cam.width:
        return f"image is {pixels.shape[1]}x{pixels.shape[0]} px, the intrinsics are for {cam.width}x{cam.height}"
    u0, v0 = 0, 0
    if search_roi_px is not None:
        u0, v0, u1, v1 = check_roi(search_roi_px, cam.width, cam.height)
        pixels = pixels[v0:v1, u0:u1]
    offset = np.array([u0, v0], dtype=np.float64)
    if isinstance(target, PlateTarget):
        return _plate_view(pixels, offset, target, cam, radiometric)
    if isinstance(target, TrihedronTarget):
        return _trihedron_view(pixels, offset, target, cam)
    raise ValueError(f"acquisition needs a plate or trihedron target, got {type(target).__name__}")


def _plate_view(
    pixels: npt.NDArray[Any], offset: FloatArray, target: PlateTarget, cam: CameraModel, radiometric: bool
) -> PatternView | str:
    pattern = target.pattern
    found = detect_checkerboard(
        pixels, pattern.inner_corners, polarity=pattern.polarity if radiometric else "auto"
    )
    if found is None:
        cols, rows = pattern.inner_corners
        return f"no complete {cols}x{rows} checkerboard in the image"
    corners = np.asarray(found.corners_uv, dtype=np.float64) + offset
    try:
        pose = plate_pose(corners, target, cam)
    except CalibrationError as err:
        return f"checkerboard found but no pose: {err}"
    object_points = target.object_points()
    centre = pose.T_cam_target.apply(target.centre_point()[None, :])[0]
    return PatternView(
        pose,
        corners,
        object_points,
        np.zeros(object_points.shape[0], dtype=np.intp),
        _roi(cam, pose, target),
        centre,
        centre[None, :].copy(),
    )


def _trihedron_view(
    pixels: npt.NDArray[Any], offset: FloatArray, target: TrihedronTarget, cam: CameraModel
) -> PatternView | str:
    gray = pixels.astype(np.float64).mean(axis=2) if pixels.ndim == 3 else pixels
    grids = [
        dataclasses.replace(g, centres_uv=g.centres_uv + offset)
        for g in detect_circle_grids(gray, target.pattern, None)
    ]
    result = trihedron_pose(grids, target, cam)
    if not isinstance(result, TargetPose):
        return f"trihedron pose rejected: {result.reason}"
    points, objects, faces = [], [], []
    for face in result.faces_seen:
        obj = target.face_object_points(face)
        uv, ok = cam.project(result.T_cam_target.apply(obj))
        points.append(np.where(ok[:, None], uv, np.nan))
        objects.append(obj)
        faces.append(np.full(obj.shape[0], face, dtype=np.intp))
    centre = np.asarray(result.T_cam_target.t, dtype=np.float64)
    half = np.array([target.face_size_m / 2, target.face_size_m / 2, 0.0])
    face_centres = np.stack([target.face_transform(f)[:3, :3] @ half for f in range(3)])
    return PatternView(
        result,
        np.vstack(points),
        np.vstack(objects),
        np.concatenate(faces),
        _roi(cam, result, target),
        centre,
        result.T_cam_target.apply(face_centres),
    )


@dataclass(frozen=True)
class Agreement:
    """How well a LiDAR candidate matches the camera's view, without the extrinsic.

    Attributes
    ----------
    distance_m
        Largest difference between corresponding planes' distances from their sensor, metres (at most
        the baseline between the sensors for the right surface).
    incidence_deg
        Largest difference between the angles at which corresponding planes are seen, degrees.
    permutation
        Trihedron: the LiDAR face matched to each camera face by these measures (plates: ``(0,)``).
    """

    distance_m: float
    incidence_deg: float
    permutation: tuple[int, ...]

    def within(self, max_baseline_m: float, max_incidence_deg: float) -> bool:
        return self.distance_m <= max_baseline_m and self.incidence_deg <= max_incidence_deg

    def cost(self, max_baseline_m: float, max_incidence_deg: float) -> float:
        return self.distance_m / max_baseline_m + self.incidence_deg / max_incidence_deg


def _incidence_deg(plane: Plane, point: FloatArray) -> float:
    cos = abs(float(plane.normal @ point)) / max(float(np.linalg.norm(point)), 1e-9)
    return math.degrees(math.acos(min(1.0, cos)))


def view_agreement(view: PatternView, candidate: CloudCandidate) -> Agreement:
    """Compare the camera's view of the target with a LiDAR candidate (module docstring).

    For a trihedron the faces are compared in every order that keeps the handedness; the best order's
    measures are returned (the final face correspondence is :func:`~thermomap.detect.faces.match_faces`'s).
    """
    cam_planes = view.planes_cam
    if len(cam_planes) != len(candidate.planes):
        return Agreement(math.inf, math.inf, ())
    centroids = candidate.centroids_m
    perms = [(0,)] if len(cam_planes) == 1 else [(0, 1, 2), (1, 2, 0), (2, 0, 1)]
    best: Agreement | None = None
    for perm in perms:
        dist = max(abs(cam_planes[j].distance - candidate.planes[k].distance) for j, k in enumerate(perm))
        inc = max(
            abs(
                _incidence_deg(cam_planes[j], view.plane_centres_cam_m[j])
                - _incidence_deg(candidate.planes[k], centroids[k])
            )
            for j, k in enumerate(perm)
        )
        agreement = Agreement(float(dist), float(inc), perm)
        if best is None or agreement.cost(1.0, 10.0) < best.cost(1.0, 10.0):
            best = agreement
    assert best is not None
    return best
