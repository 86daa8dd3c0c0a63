"""Viewing angles of surface pixels: the angle between each camera ray and the surface normal.

The plate (or any locally planar surface) is given in the camera optical frame, either as a
:class:`~thermomap.geometry.Plane` (from the LiDAR plane fit, moved into the camera frame with the
calibration: ``plane_lidar.transformed(T_cam_lidar)``), as ``(normal, distance)``, or as a plate pose
``T_cam_plate`` (the plate frame has ``z`` into the plate, see the target conventions).

A *registered stack* is a sequence of views resampled onto the pixel grid of a reference view, so
that pixel ``(u, v)`` of every view shows the same surface point. Registration itself (markers,
features) lives elsewhere; this module takes its result as per-frame plate poses or homographies
and returns, for every reference pixel and view, the viewing angle, plus the pixel where that
surface point appears in each view (to resample the images).
"""

from __future__ import annotations

from collections.abc import Sequence

import cv2
import numpy as np
import numpy.typing as npt
from scipy.ndimage import distance_transform_edt

from thermomap.camera import CameraModel
from thermomap.camera.base import check_uv
from thermomap.geometry import Plane, Transform
from thermomap.geometry.checks import check_array

__all__ = [
    "PlaneLike",
    "border_distance_in_views",
    "check_poses",
    "homography_pixels",
    "plate_plane",
    "plate_points",
    "reference_pixels_in_frames",
    "resample_to_reference",
    "viewing_angles",
    "viewing_angles_from_homographies",
    "viewing_angles_from_poses",
]

FloatArray = npt.NDArray[np.float64]
PlaneLike = Plane | tuple[npt.ArrayLike, float]
PoseLike = npt.ArrayLike | Transform


def _as_plane(plane: PlaneLike) -> Plane:
    if isinstance(plane, Plane):
        return plane
    normal, distance = plane
    return Plane(np.asarray(normal, dtype=np.float64), float(distance))


def _as_pose(pose: PoseLike, name: str) -> FloatArray:
    if isinstance(pose, Transform):
        return pose.matrix
    T = check_array(pose, (4, 4), name)
    Transform.from_matrix(T)  # validates the rotation block
    return T


def check_poses(T_cam_plate: Sequence[PoseLike] | npt.ArrayLike, name: str = "T_cam_plate") -> FloatArray:
    """Return per-frame poses as an (F, 4, 4) array.

    Raises
    ------
    ValueError
        If there is no pose, a pose is not (4, 4) or its rotation block is not a rotation.
    """
    if isinstance(T_cam_plate, np.ndarray):
        items: list[PoseLike] = list(check_array(T_cam_plate, (None, 4, 4), name))
    else:
        items = list(T_cam_plate)  # type: ignore[arg-type]
    if not items:
        raise ValueError(f"{name} must hold at least one (4, 4) pose, got none")
    return np.stack([_as_pose(T, f"{name}[{i}]") for i, T in enumerate(items)])


def plate_plane(T_cam_plate: PoseLike) -> Plane:
    """The plate's plane ``z_plate = 0`` in the camera frame.

    Parameters
    ----------
    T_cam_plate
        (4, 4) pose mapping plate points into the camera frame.

    Returns
    -------
    Plane
        Normal ``± R[:, 2]`` and distance of the plane from the camera centre, metres.
    """
    T = _as_pose(T_cam_plate, "T_cam_plate")
    normal = T[:3, 2]
    return Plane(normal, float(normal @ T[:3, 3]))


def _rays(camera: CameraModel, uv: npt.ArrayLike | None) -> tuple[FloatArray, tuple[int, ...]]:
    if uv is None:
        rays = camera.pixel_rays()
        return rays.reshape(-1, 3), rays.shape[:2]
    p = check_uv(uv)
    return camera.unproject(p), (p.shape[0],)


def viewing_angles(plane: PlaneLike, camera: CameraModel, uv: npt.ArrayLike | None = None) -> FloatArray:
    """Angle between the camera ray through each pixel and the plane's normal.

    Parameters
    ----------
    plane
        The surface plane in the camera optical frame: a :class:`~thermomap.geometry.Plane` or
        ``(normal (3,), distance_m)``.
    camera
        Camera model (rays through pixels).
    uv
        (N, 2) pixel coordinates ``(u, v)``; ``None`` for every pixel of the image.

    Returns
    -------
    numpy.ndarray
        (N,) or (H, W) angles in radians in [0, π/2); NaN where the ray does not meet the plane in
        front of the camera (it runs parallel or away, or the plane passes through the camera
        centre) or the pixel cannot be unprojected.
    """
    p = _as_plane(plane)
    rays, shape = _rays(camera, uv)
    cos_theta = rays @ p.normal
    with np.errstate(invalid="ignore"):
        hit = (cos_theta > 0) & (p.distance > 0)
        theta = np.where(hit, np.arccos(np.clip(cos_theta, 0.0, 1.0)), np.nan)
    return np.asarray(theta, dtype=np.float64).reshape(shape)


def plate_points(camera: CameraModel, T_cam_plate: PoseLike, uv: npt.ArrayLike | None = None) -> FloatArray:
    """Plate-frame points seen through pixels: the rays intersected with the plate's plane.

    Parameters
    ----------
    camera
        Camera model.
    T_cam_plate
        (4, 4) plate pose in the view the pixels belong to.
    uv
        (N, 2) pixels; ``None`` for every pixel.

    Returns
    -------
    numpy.ndarray
        (N, 3) or (H, W, 3) points in the plate frame (``z = 0``), metres; NaN where the ray misses
        the plane (see :func:`viewing_angles`). Points outside the plate's outline are returned too:
        masking the plate is the caller's business.
    """
    T = _as_pose(T_cam_plate, "T_cam_plate")
    plane = plate_plane(T)
    rays, shape = _rays(camera, uv)
    cos_theta = rays @ plane.normal
    with np.errstate(invalid="ignore", divide="ignore"):
        t = np.where((cos_theta > 0) & (plane.distance > 0), plane.distance / cos_theta, np.nan)
    points_cam = rays * t[:, None]
    points_plate = (points_cam - T[:3, 3]) @ T[:3, :3]
    points_plate[:, 2] = np.where(np.isnan(t), np.nan, 0.0)
    return points_plate.reshape(*shape, 3)


def _reference_points(
    camera: CameraModel,
    T_cam_plate: Sequence[PoseLike] | npt.ArrayLike,
    reference: int,
    uv: npt.ArrayLike | None,
) -> tuple[FloatArray, FloatArray, tuple[int, ...]]:
    """Checked (F, 4, 4) poses, the reference pixels' plate points (N, 3) and the pixel shape.

    Raises
    ------
    ValueError
        On a bad pose or a reference index out of range.
    """
    poses = check_poses(T_cam_plate)
    if not -poses.shape[0] <= reference < poses.shape[0]:
        raise ValueError(f"reference must index one of the {poses.shape[0]} views, got {reference}")
    points_plate = plate_points(camera, poses[reference], uv)
    return poses, points_plate.reshape(-1, 3), points_plate.shape[:-1]


def viewing_angles_from_poses(
    camera: CameraModel,
    T_cam_plate: Sequence[PoseLike] | npt.ArrayLike,
    reference: int = 0,
    uv: npt.ArrayLike | None = None,
) -> FloatArray:
    """Viewing angle of every reference pixel's surface point in every view, from per-frame plate poses.

    Parameters
    ----------
    camera
        Camera model (the same camera in every view).
    T_cam_plate
        (F, 4, 4) plate poses, one per view (from LiDAR plane fits and the calibration, or markers).
    reference
        Index of the reference view whose pixel grid the stack is registered to.
    uv
        (N, 2) reference pixels; ``None`` for the full grid.

    Returns
    -------
    numpy.ndarray
        (F, N) or (F, H, W) angles in radians, NaN where the reference ray misses the plate's plane
        or the point lies behind the camera of a view. Angles depend only on the 3D point and the
        camera centre, not on whether the point falls inside the image; combine with
        :func:`reference_pixels_in_frames` for that.

    Raises
    ------
    ValueError
        On a bad pose or a reference index out of range.
    """
    poses, X, shape = _reference_points(camera, T_cam_plate, reference, uv)
    out = np.empty((poses.shape[0], X.shape[0]))
    for f, T in enumerate(poses):  # one vectorised pass per view
        p = X @ T[:3, :3].T + T[:3, 3]
        normal = T[:3, 2]
        with np.errstate(invalid="ignore"):
            cos_theta = np.abs(p @ normal) / np.linalg.norm(p, axis=1)
            out[f] = np.where(p[:, 2] > 0, np.arccos(np.clip(cos_theta, 0.0, 1.0)), np.nan)
    return out.reshape(poses.shape[0], *shape)


def reference_pixels_in_frames(
    camera: CameraModel,
    T_cam_plate: Sequence[PoseLike] | npt.ArrayLike,
    reference: int = 0,
    uv: npt.ArrayLike | None = None,
    margin_px: float = 0.0,
) -> FloatArray:
    """Where each reference pixel's surface point appears in every view.

    Parameters
    ----------
    camera, T_cam_plate, reference, uv
        As :func:`viewing_angles_from_poses`.
    margin_px
        Points closer than this to the image border count as outside.

    Returns
    -------
    numpy.ndarray
        (F, N, 2) or (F, H, W, 2) pixel coordinates ``(u, v)`` in each view; NaN where the point is
        not visible (behind the camera, outside the image or the model's field of view).
    """
    poses, X, shape = _reference_points(camera, T_cam_plate, reference, uv)
    out = np.full((poses.shape[0], X.shape[0], 2), np.nan)
    seen = np.all(np.isfinite(X), axis=1)
    for f, T in enumerate(poses):
        uv_f, valid = camera.project(X[seen] @ T[:3, :3].T + T[:3, 3])
        valid &= camera.in_image(uv_f, margin_px)
        rows = np.flatnonzero(seen)[valid]
        out[f, rows] = uv_f[valid]
    return out.reshape(poses.shape[0], *shape, 2)


def homography_pixels(H_frame_ref: npt.ArrayLike, uv: npt.ArrayLike) -> FloatArray:
    """Map reference pixels into every view with per-frame homographies.

    Parameters
    ----------
    H_frame_ref
        (F, 3, 3) homographies taking reference pixel coordinates to view pixel coordinates
        (for a distorting lens, on undistorted images).
    uv
        (N, 2) reference pixels.

    Returns
    -------
    numpy.ndarray
        (F, N, 2) pixel coordinates in each view; NaN where the point maps to infinity.
    """
    H = check_array(H_frame_ref, (None, 3, 3), "H_frame_ref")
    p = check_uv(uv)
    h = np.concatenate([p, np.ones((p.shape[0], 1))], axis=1)
    q = np.einsum("fij,nj->fni", H, h)
    with np.errstate(invalid="ignore", divide="ignore"):
        w = np.where(np.abs(q[..., 2:]) > 1e-12, q[..., 2:], np.nan)
        return np.asarray(q[..., :2] / w, dtype=np.float64)


def viewing_angles_from_homographies(
    camera: CameraModel,
    planes: Sequence[PlaneLike],
    H_frame_ref: npt.ArrayLike,
    uv: npt.ArrayLike | None = None,
) -> FloatArray:
    """Viewing angles of a stack registered by homographies, with the surface plane of every view.

    Parameters
    ----------
    camera
        Camera model.
    planes
        (F,) surface planes in each view's camera frame (e.g. the LiDAR plane of that frame moved
        by ``T_cam_lidar``).
    H_frame_ref
        (F, 3, 3) homographies from reference pixels to view pixels (see :func:`homography_pixels`).
    uv
        (N, 2) reference pixels; ``None`` for the full grid.

    Returns
    -------
    numpy.ndarray
        (F, N) or (F, H, W) angles in radians; NaN where the mapped pixel leaves the image or its
        ray misses the plane.

    Raises
    ------
    ValueError
        If the numbers of planes and homographies differ.
    """
    H = check_array(H_frame_ref, (None, 3, 3), "H_frame_ref")
    if len(planes) != H.shape[0]:
        raise ValueError(
            f"need one plane per homography: got {len(planes)} planes and {H.shape[0]} homographies"
        )
    if uv is None:
        v, u = np.mgrid[0 : camera.height, 0 : camera.width].astype(np.float64)
        grid = np.column_stack([u.ravel(), v.ravel()])
        shape: tuple[int, ...] = (camera.height, camera.width)
    else:
        grid = check_uv(uv)
        shape = (grid.shape[0],)
    mapped = homography_pixels(H, grid)
    out = np.full((H.shape[0], grid.shape[0]), np.nan)
    for f, plane in enumerate(planes):
        inside = camera.in_image(mapped[f])
        out[f, inside] = viewing_angles(plane, camera, mapped[f][inside])
    return out.reshape(H.shape[0], *shape)


def resample_to_reference(images: npt.ArrayLike, pixels: npt.ArrayLike) -> FloatArray:
    """Resample views onto the reference grid (bilinear), given where each reference pixel appears.

    Parameters
    ----------
    images
        (F, H', W') views (kelvin or signal; resampling is linear, so resample signal for exact
        radiometry or kelvin for a close approximation).
    pixels
        (F, H, W, 2) coordinates ``(u, v)`` in each view (NaN: not visible), e.g. from
        :func:`reference_pixels_in_frames`.

    Returns
    -------
    numpy.ndarray
        (F, H, W) float64 stack; NaN where the pixel is not visible or its neighbourhood leaves the view.
    """
    imgs = np.asarray(images, dtype=np.float64)
    maps = np.asarray(pixels, dtype=np.float64)
    if imgs.ndim != 3:
        raise ValueError(f"images must have shape (F, H', W'), got {imgs.shape}")
    if maps.ndim != 4 or maps.shape[0] != imgs.shape[0] or maps.shape[-1] != 2:
        raise ValueError(f"pixels must have shape ({imgs.shape[0]}, H, W, 2), got {maps.shape}")
    out = np.empty(maps.shape[:3])
    for f in range(imgs.shape[0]):
        mx = np.nan_to_num(maps[f, ..., 0], nan=-1e6).astype(np.float32)
        my = np.nan_to_num(maps[f, ..., 1], nan=-1e6).astype(np.float32)
        out[f] = cv2.remap(
            imgs[f], mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=np.nan
        )
    out[np.isnan(maps[..., 0])] = np.nan
    return out


def border_distance_in_views(labels: npt.ArrayLike, pixels: npt.ArrayLike) -> FloatArray:
    """How far, in each view's pixels, every reference pixel lies from a pixel of another label.

    Near a material border a view mixes both materials (optics blur, the pixel footprint, the
    resampling); in an oblique view the surface is foreshortened, so a pixel that is well inside a
    region in the reference view can be a mixed pixel there. The distance in the reference view
    (to the nearest pixel of another label, e.g. from :func:`~.classify.classify_materials`) is
    scaled by the smallest local stretch of the registration (singular value of the Jacobian of the
    map from reference pixels to view pixels), a lower bound of the distance in the view.

    Parameters
    ----------
    labels
        (H, W) label image in the reference view (any integer labels; off-surface pixels should
        carry a label of their own).
    pixels
        (F, H, W, 2) coordinates of the reference pixels in each view (NaN: not visible), e.g. from
        :func:`reference_pixels_in_frames`.

    Returns
    -------
    numpy.ndarray
        (F, H, W) distances in view pixels; NaN where the mapping is not known around the pixel.

    Raises
    ------
    ValueError
        On inconsistent shapes.
    """
    lab = np.asarray(labels)
    maps = np.asarray(pixels, dtype=np.float64)
    if lab.ndim != 2 or maps.ndim != 4 or maps.shape[1:3] != lab.shape or maps.shape[3] != 2:
        raise ValueError(
            f"labels must be (H, W) and pixels (F, H, W, 2) of that size, got {lab.shape}, {maps.shape}"
        )
    distance = np.zeros(lab.shape)
    for value in np.unique(lab):
        region = lab == value
        distance[region] = distance_transform_edt(region)[region]
    out = np.empty(maps.shape[:3])
    for f in range(maps.shape[0]):  # one view at a time: bounded temporaries
        du = np.gradient(maps[f], axis=1)  # d(u_f, v_f)/du_ref
        dv = np.gradient(maps[f], axis=0)
        a, c = du[..., 0], du[..., 1]
        b, d = dv[..., 0], dv[..., 1]
        # smallest singular value of [[a, b], [c, d]]
        s1 = a * a + b * b + c * c + d * d
        det = a * d - b * c
        with np.errstate(invalid="ignore"):
            s_min = np.sqrt(np.maximum(0.5 * (s1 - np.sqrt(np.maximum(s1 * s1 - 4.0 * det * det, 0.0))), 0.0))
        out[f] = distance * s_min
    return out
