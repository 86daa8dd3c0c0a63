"""Registration by the 3D model: the plate's pose from LiDAR scans, no markers needed.

With a LiDAR-camera calibration, the plate found in a scan (:func:`thermomap.detect.segment_plate`)
gives its pose in the camera frame, and the pose gives the homography to the reference view
(:func:`~thermomap.reflection.pipeline.homography_from_pose`). Method (:func:`plate_pose_from_cloud`):

1. the plate's points, moved into the camera frame; their least-squares plane gives the plate's
   ``z`` axis (pointing away from the camera) and its distance: the best-measured part;
2. each ring crossing the plate ends on its left and right edges: one direction fitted to both sets
   of ring end points (two parallel lines) is the plate's ``y`` axis (sign: down in the camera's view;
   the plate is taken as upright, an upside-down plate cannot be told from its outline);
3. across the plate, the centre lies half-way between the mean left and right edges (the beams stop
   inside either edge by up to one azimuth step; the bias cancels in the middle);
4. along the plate, the rings sample it only every ring spacing ``s``: the top edge lies in the
   interval where the first ring is on the plate, the ring above it (``s`` higher) is not, and
   the same for the bottom ring; its middle is taken. This is the weak direction (error up to
   about ``s / 2``, a few centimetres at 2 m for a VLP-16's 2° rings).

Images and scans are not simultaneous (25 Hz and 10 Hz): :func:`plate_pose_track` interpolates the plate's
pose between the scans around an image's stamp (SE(3), linear in time).
"""

from __future__ import annotations

import logging
from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from thermomap.detect import AmbiguousTargetError, segment_plate
from thermomap.geometry import PoseTrack, Transform
from thermomap.targets import MarkedPlateTarget
from thermomap.types import PointCloud

__all__ = [
    "PlatePose",
    "check_T_cam_lidar",
    "plate_pose_from_cloud",
    "plate_pose_track",
    "reference_m_per_px",
]

logger = logging.getLogger(__name__)

Array = npt.NDArray[np.float64]


def check_T_cam_lidar(T_cam_lidar: npt.ArrayLike) -> Array:
    """Return a (4, 4) float64 rigid transform; raise ``ValueError`` naming the received shape."""
    T = np.asarray(T_cam_lidar, dtype=np.float64)
    if T.shape != (4, 4):
        raise ValueError(f"T_cam_lidar must have shape (4, 4), got {T.shape}")
    return Transform.from_matrix(T, atol=1e-6).matrix


@dataclass(frozen=True)
class PlatePose:
    """The plate's pose from one scan.

    Attributes
    ----------
    T_cam_plate
        (4, 4) plate frame (origin at the top-left corner, x right, y down, z into the plate) to the
        camera frame.
    stamp_ns
        The scan's stamp.
    rings
        Rings crossing the plate.
    ring_spacing_m
        Median spacing of those rings on the plate, metres (the along-plate uncertainty is about half).
    width_m
        Measured distance between the fitted left and right edges, metres (the plate's width, less up
        to one azimuth step per side).
    """

    T_cam_plate: Array
    stamp_ns: int
    rings: int
    ring_spacing_m: float
    width_m: float


def _ring_ids(cloud: PointCloud, indices: npt.NDArray[np.intp]) -> npt.NDArray[np.int64]:
    if "ring" in cloud.fields:
        return np.asarray(cloud.fields["ring"], dtype=np.int64)[indices]
    p = cloud.points[indices]
    elevation_deg = np.degrees(np.arctan2(p[:, 2], np.hypot(p[:, 0], p[:, 1])))
    order = np.argsort(elevation_deg)
    gaps = np.diff(elevation_deg[order]) > 0.5  # rings are >= ~1° apart; a ring's own spread is tiny
    ids = np.empty(len(p), dtype=np.int64)
    ids[order] = np.concatenate([[0], np.cumsum(gaps)])
    return ids


def plate_pose_from_cloud(
    cloud: PointCloud,
    target: MarkedPlateTarget,
    T_cam_lidar: npt.ArrayLike,
    *,
    rng: np.random.Generator,
    min_ring_points: int = 4,
    width_tolerance_m: float = 0.08,
    edge_tolerance_m: float = 0.015,
) -> PlatePose | None:
    """The plate's pose in the camera frame from one scan, or None when the scan does not show it.

    Parameters
    ----------
    cloud
        One scan in the LiDAR frame, metres, preferably with its ``ring`` field (else rings are told
        apart by elevation).
    target
        The plate (its size; markers are not used).
    T_cam_lidar
        (4, 4) LiDAR to camera transform.
    rng
        Random generator for the plane search.
    min_ring_points
        Rings with fewer points on the plate do not count.
    width_tolerance_m
        How far the fitted edge distance may differ from the plate's width.
    edge_tolerance_m
        Ring end points farther than this from the fitted side lines are refitted without.

    Returns
    -------
    PlatePose or None
        None (logged at DEBUG) when no single plate is found, fewer than 2 rings cross it, or its
        measured width does not match.
    """
    T = check_T_cam_lidar(T_cam_lidar)
    width_m, height_m = target.plate_size_m
    try:
        seg = segment_plate(cloud, target.plate_size_m, rng=rng)
    except AmbiguousTargetError as err:
        logger.debug("scan %d: %s", cloud.stamp_ns, err)
        return None
    if seg is None:
        logger.debug("scan %d: no plate found", cloud.stamp_ns)
        return None
    points = seg.inlier_points @ T[:3, :3].T + T[:3, 3]
    rings = _ring_ids(cloud, seg.indices)
    centre = points.mean(axis=0)
    _u, _s, vt = np.linalg.svd(points - centre, full_matrices=False)
    z = vt[2] if vt[2] @ centre > 0 else -vt[2]  # into the plate: away from the camera
    down = np.array([0.0, 1.0, 0.0]) - z[1] * z  # the camera's "down" within the plate
    if down @ down < 1e-6:
        logger.debug("scan %d: the plate is seen edge-on", cloud.stamp_ns)
        return None
    b = down / np.linalg.norm(down)
    a = np.cross(b, z)
    uv = np.column_stack([(points - centre) @ a, (points - centre) @ b])
    left, right, middle = [], [], []
    for ring in np.unique(rings):  # a few rings, not points
        sel = uv[rings == ring]
        if len(sel) < min_ring_points:
            continue
        left.append(sel[np.argmin(sel[:, 0])])
        right.append(sel[np.argmax(sel[:, 0])])
        middle.append(sel.mean(axis=0))
    if len(left) < 2:
        logger.debug("scan %d: %d ring(s) cross the plate, need 2", cloud.stamp_ns, len(left))
        return None
    order = np.argsort(np.asarray(middle)[:, 1])
    L, R, M = np.asarray(left)[order], np.asarray(right)[order], np.asarray(middle)[order]
    # The top and bottom rings may leave the plate through its top or bottom edge, not its sides.
    sides = slice(1, -1) if len(L) >= 4 else slice(None)
    d = _edge_direction(L[sides], R[sides], edge_tolerance_m)
    e = np.array([d[1], -d[0]])  # the plate's x in (a, b): y × z
    y_axis = d[0] * a + d[1] * b
    x_axis = e[0] * a + e[1] * b
    px_l, px_r = float(np.median(L[sides] @ e)), float(np.median(R[sides] @ e))
    measured_width = px_r - px_l
    if abs(measured_width - width_m) > width_tolerance_m:
        logger.debug("scan %d: edges %.3f m apart, plate is %.3f m", cloud.stamp_ns, measured_width, width_m)
        return None
    ring_y = np.sort(M @ d)  # the rings along the plate's y, top to bottom
    spacing = float(np.median(np.diff(ring_y)))
    first, last = float(ring_y[0]), float(ring_y[-1])
    top_lo = max(last - height_m, first - spacing)  # the top edge: the first ring on, the one above off
    top_hi = min(first, last + spacing - height_m)
    top = 0.5 * (top_lo + top_hi) if top_lo <= top_hi else 0.5 * (first + last) - height_m / 2
    left_edge = 0.5 * (px_l + px_r) - width_m / 2
    origin = centre + left_edge * x_axis + top * y_axis
    T_cam_plate = np.eye(4)
    T_cam_plate[:3, :3] = np.column_stack([x_axis, y_axis, z])
    T_cam_plate[:3, 3] = origin
    return PlatePose(T_cam_plate, int(cloud.stamp_ns), len(L), spacing, measured_width)


def _edge_direction(left: Array, right: Array, tolerance_m: float) -> Array:
    """Unit direction (2,) of two parallel lines through ``left`` and ``right`` points (K, 2), downwards.

    Total least squares on both sets centred on their own means; end points farther than
    ``tolerance_m`` from their line are dropped once and the fit repeated.
    """
    keep_l, keep_r = np.ones(len(left), dtype=bool), np.ones(len(right), dtype=bool)
    d = np.array([0.0, 1.0])
    for _ in range(2):
        cl, cr = left[keep_l].mean(axis=0), right[keep_r].mean(axis=0)
        _u, _s, vt = np.linalg.svd(np.vstack([left[keep_l] - cl, right[keep_r] - cr]), full_matrices=False)
        d = vt[0] if vt[0][1] > 0 else -vt[0]
        normal = np.array([d[1], -d[0]])
        res_l, res_r = np.abs((left - cl) @ normal), np.abs((right - cr) @ normal)
        new_l, new_r = res_l <= tolerance_m, res_r <= tolerance_m
        if (
            new_l.sum() < 2
            or new_r.sum() < 2
            or (np.array_equal(new_l, keep_l) and np.array_equal(new_r, keep_r))
        ):
            break
        keep_l, keep_r = new_l, new_r
    return np.asarray(d, dtype=np.float64)


def plate_pose_track(poses: Iterable[PlatePose], max_gap_ns: int = 150_000_000) -> PoseTrack:
    """The plate's poses from successive scans as a track to read at image stamps.

    An image between two scans at most ``2 * max_gap_ns`` apart gets their interpolation; otherwise the
    nearest scan's pose within ``max_gap_ns`` (also just before the first or after the last scan), else none.
    """
    found = list(poses)
    return PoseTrack.from_samples(
        [p.stamp_ns for p in found],
        [Transform.from_matrix(p.T_cam_plate, atol=1e-6) for p in found],
        frame_id="camera",
        max_gap_ns=max_gap_ns,
    )


def reference_m_per_px(
    T_cam_plate: npt.ArrayLike, focal_px: float, plate_size_m: tuple[float, float]
) -> float:
    """Reference pixel size matching the frame's scale at the plate centre: depth / focal length."""
    T = np.asarray(T_cam_plate, dtype=np.float64)
    if T.shape != (4, 4):
        raise ValueError(f"T_cam_plate must have shape (4, 4), got {T.shape}")
    if not focal_px > 0:
        raise ValueError(f"focal_px must be positive, got {focal_px}")
    centre = T[:3, :3] @ np.array([plate_size_m[0] / 2, plate_size_m[1] / 2, 0.0]) + T[:3, 3]
    if not centre[2] > 0:
        raise ValueError(f"the plate centre must be in front of the camera, got z = {centre[2]:.3f} m")
    return float(centre[2] / focal_px)
