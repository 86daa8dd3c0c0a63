"""Temperatures of LiDAR points from a synchronised thermal frame (the seed's equation 3, done fully).

Every point is moved into the camera frame with ``T_cam_lidar`` and projected with the full camera model
(pinhole with radial-tangential distortion, or fisheye). Points behind the camera, beyond the model's
valid field of view or outside the image get no temperature; so do points that a nearer surface of the
cloud hides from the camera (the parallax between the two sensors, :mod:`thermomap.mapping.occlusion`).
The others read the frame *in kelvin* by bilinear interpolation between the four nearest pixel centres
(never from an 8-bit rendering). Every reason for a missing temperature is counted.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from thermomap.camera import CameraModel
from thermomap.geometry import Transform
from thermomap.geometry.checks import check_array, check_points
from thermomap.mapping._kernels.per_point import (
    STATUS_BEHIND,
    STATUS_IN_IMAGE,
    STATUS_INVALID,
    STATUS_OUTSIDE_FOV,
    STATUS_OUTSIDE_IMAGE,
)
from thermomap.mapping.backends import (
    Backend,
    lean_frame,
    lookup,
    map_points,
    map_points_lean,
    project,
    rasterize,
    resolve_backend,
    silhouette_fractions,
)
from thermomap.mapping.mesh import RangeImage
from thermomap.mapping.occlusion import (
    OcclusionConfig,
    extend_silhouettes,
    splat_depth_image,
)
from thermomap.mapping.sampling import check_frame_kelvin
from thermomap.mapping.silhouettes import Silhouettes, find_silhouettes
from thermomap.types import ThermalFrame, ring_numbers

__all__ = [
    "COUNT_KEYS",
    "MappingResult",
    "PointTemperatures",
    "lookup_temperatures",
    "lookup_temperatures_lean",
    "map_temperatures",
    "scan_depth_image",
]

logger = logging.getLogger(__name__)

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.intp]
BoolArray = npt.NDArray[np.bool_]

COUNT_KEYS: tuple[str, ...] = (
    "total",
    "invalid",
    "behind_camera",
    "outside_fov",
    "outside_image",
    "occluded",
    "no_data",
    "mapped",
)
# Points projecting up to this far outside the image (a fraction of its diagonal) still take part in
# the occlusion surfaces, so that surfaces crossing the image border are drawn.
_SURFACE_MARGIN = 0.25


@dataclass(frozen=True)
class MappingResult:
    """Per-point outcome of :func:`map_temperatures` (N points, in input order).

    Attributes
    ----------
    temperature_k
        (N,) temperature read from the frame, kelvin; NaN where the point got none.
    uv
        (N, 2) projection ``(u, v)``, pixels; NaN where the point is not projectable (invalid, behind
        the camera or beyond the valid field of view).
    range_m
        (N,) distance from the camera centre, metres; NaN for invalid points.
    in_image
        (N,) projected validly and inside the image.
    visible
        (N,) ``in_image`` and not occluded: the camera sees the point.
    occluded
        (N,) inside the image but hidden from the camera by a nearer surface of the cloud.
    cos_incidence
        (N,) cosine of the angle between the camera ray and the surface normal (from the ring mesh);
        NaN where unknown (no ``ring`` field, or a point on no triangle).
    counts
        Number of points per outcome, keys :data:`COUNT_KEYS`: ``total``; ``invalid`` (non-finite
        coordinates); ``behind_camera`` (``z <= 0``); ``outside_fov`` (in front but beyond the model's
        valid field of view); ``outside_image``; ``occluded``; ``no_data`` (visible, but the frame holds
        NaN there); ``mapped`` (got a temperature). All but ``total`` add up to ``total``.
    """

    temperature_k: FloatArray
    uv: FloatArray
    range_m: FloatArray
    in_image: BoolArray
    visible: BoolArray
    occluded: BoolArray
    cos_incidence: FloatArray
    counts: dict[str, int] = field(default_factory=dict)

    def __len__(self) -> int:
        return int(self.temperature_k.shape[0])


def _as_transform(T: Transform | npt.ArrayLike) -> Transform:
    return T if isinstance(T, Transform) else Transform.from_matrix(T)


def _occlusion_config(occlusion: bool | OcclusionConfig) -> OcclusionConfig | None:
    if isinstance(occlusion, OcclusionConfig):
        return occlusion
    if isinstance(occlusion, bool | np.bool_):
        return OcclusionConfig() if occlusion else None
    raise ValueError(f"occlusion must be True, False or an OcclusionConfig, got {type(occlusion).__name__}")


def map_temperatures(
    points_lidar: npt.ArrayLike,
    frame_kelvin: npt.ArrayLike | ThermalFrame,
    camera: CameraModel,
    T_cam_lidar: Transform | npt.ArrayLike,
    *,
    occlusion: bool | OcclusionConfig = True,
    ring: npt.ArrayLike | None = None,
    backend: Backend = "auto",
) -> MappingResult:
    """Read a temperature for every LiDAR point from a synchronised thermal frame.

    Parameters
    ----------
    points_lidar
        (N, 3) points in the LiDAR frame, metres; non-finite rows are counted ``invalid``.
    frame_kelvin
        (H, W) image in kelvin, or a radiometric :class:`~thermomap.types.ThermalFrame`; (H, W) must be
        the camera's image size.
    camera
        The camera model (distortion and valid field of view as the model defines them).
    T_cam_lidar
        LiDAR → camera transform, a :class:`~thermomap.geometry.Transform` or a (4, 4) matrix.
    occlusion
        ``True`` (default parameters), an :class:`OcclusionConfig`, or ``False`` for the naive
        projection that colours hidden points with their occluder's temperature.
    ring
        (N,) laser index of every point (the ``ring`` field). With it the depth test triangulates the
        scan in its range image, which is what a sparse multi-ring cloud needs, and ``cos_incidence`` is
        filled in; without it the depth test uses splats.
    backend
        ``"auto"``, ``"numpy"`` or ``"kernels"`` (:mod:`thermomap.mapping.backends`); all give the same
        result to rounding.

    Returns
    -------
    MappingResult
        Temperatures (NaN where none), projections, masks and counts by reason.

    Raises
    ------
    ValueError
        On inputs of the wrong shape, or a camera of unknown image size.
    InputError
        When ``frame_kelvin`` is a non-radiometric ThermalFrame.
    """
    P = check_points(points_lidar, "points_lidar", finite=False)
    n = P.shape[0]
    width, height = _image_size(camera)
    image = check_frame_kelvin(frame_kelvin, width, height)
    rings = None if ring is None else ring_numbers(ring, n)
    config = _occlusion_config(occlusion)
    resolve_backend(backend)
    T = _as_transform(T_cam_lidar)

    uv, z_cam, status = project(P, camera, T, backend)
    finite = status != STATUS_INVALID
    P = np.where(finite[:, None], P, np.nan)
    projected = status >= STATUS_OUTSIDE_IMAGE
    near = _near_image(uv, status, camera)
    ray = P - T.inverse().t  # from the camera centre, LiDAR frame
    range_m = np.sqrt(np.einsum("ij,ij->i", ray, ray))

    cos_incidence = np.full(n, np.nan)
    mesh = None
    if rings is not None:
        mesh = _ring_mesh(
            P, rings, near, T, config or OcclusionConfig(), backend, surfaces=config is not None
        )
        with np.errstate(invalid="ignore", divide="ignore"):
            cos = np.abs(np.einsum("ij,ij->i", mesh.normals_lidar, ray)) / range_m
        cos_incidence = np.clip(cos, 0.0, 1.0)
    zbuf = None
    if config is not None:
        if mesh is None:
            zbuf = splat_depth_image(P, z_cam, uv, near, width, height, config)
        else:
            zbuf = _mesh_depth_image(P, z_cam, uv, near, mesh, camera, T, image, config, backend)
    temperature, occluded = lookup(uv, z_cam, status, image, zbuf, config, backend)

    in_image = status == STATUS_IN_IMAGE
    visible = in_image & ~occluded
    mapped = np.isfinite(temperature)
    counts = {
        "total": n,
        "invalid": int(np.count_nonzero(status == STATUS_INVALID)),
        "behind_camera": int(np.count_nonzero(status == STATUS_BEHIND)),
        "outside_fov": int(np.count_nonzero(status == STATUS_OUTSIDE_FOV)),
        "outside_image": int(np.count_nonzero(status == STATUS_OUTSIDE_IMAGE)),
        "occluded": int(np.count_nonzero(occluded)),
        "no_data": int(np.count_nonzero(visible & ~mapped)),
        "mapped": int(np.count_nonzero(mapped)),
    }
    logger.debug("mapped %d of %d points: %s", counts["mapped"], n, counts)
    uv[~projected] = np.nan
    return MappingResult(temperature, uv, range_m, in_image, visible, occluded, cos_incidence, counts)


@dataclass(frozen=True)
class PointTemperatures:
    """Per-point outcome of :func:`lookup_temperatures` (N points, in input order).

    Attributes
    ----------
    temperature_k
        (N,) kelvin; NaN unless inside the image, not occluded and the frame holds data there.
    uv
        (N, 2) pixels; NaN where not projectable.
    in_image
        (N,) projected validly inside the image.
    occluded
        (N,) inside the image but behind the z-buffer by more than the tolerance.
    """

    temperature_k: FloatArray
    uv: FloatArray
    in_image: BoolArray
    occluded: BoolArray


def scan_depth_image(
    points_lidar: npt.ArrayLike,
    frame_kelvin: npt.ArrayLike | ThermalFrame,
    camera: CameraModel,
    T_cam_lidar: Transform | npt.ArrayLike,
    *,
    ring: npt.ArrayLike | None = None,
    occlusion: OcclusionConfig | None = None,
    backend: Backend = "auto",
) -> FloatArray:
    """The z-buffer :func:`map_temperatures` tests a scan's points against.

    Parameters are those of :func:`map_temperatures` (the frame places the silhouettes between rings).

    Returns
    -------
    (H, W) inverse camera depth ``1 / z`` of the scan's surfaces per pixel, 1/metres; 0 where empty.
    """
    P = check_points(points_lidar, "points_lidar", finite=False)
    width, height = _image_size(camera)
    image = check_frame_kelvin(frame_kelvin, width, height)
    rings = None if ring is None else ring_numbers(ring, P.shape[0])
    config = occlusion or OcclusionConfig()
    T = _as_transform(T_cam_lidar)
    uv, z_cam, status = project(P, camera, T, backend)
    P = np.where((status != STATUS_INVALID)[:, None], P, np.nan)
    near = _near_image(uv, status, camera)
    if rings is None:
        return splat_depth_image(P, z_cam, uv, near, width, height, config)
    mesh = _ring_mesh(P, rings, near, T, config, backend)
    return _mesh_depth_image(P, z_cam, uv, near, mesh, camera, T, image, config, backend)


def lookup_temperatures(
    points_lidar: npt.ArrayLike,
    frame_kelvin: npt.ArrayLike | ThermalFrame,
    camera: CameraModel,
    T_cam_lidar: Transform | npt.ArrayLike,
    inv_depth: npt.ArrayLike | None = None,
    *,
    occlusion: OcclusionConfig | None = None,
    backend: Backend = "auto",
) -> PointTemperatures:
    """Temperatures of any number of points against a frame and a z-buffer known in advance, in one pass.

    For clouds that are not the frame's own scan (an accumulated map, a dense cloud), with the z-buffer of
    the frame's scan (:func:`scan_depth_image`) or none. The per-point path: projection with the full
    camera model, depth test, bilinear lookup in kelvin (fused in one compiled loop with numba).

    Parameters
    ----------
    points_lidar, frame_kelvin, camera, T_cam_lidar
        As :func:`map_temperatures`; float32 points (a VLP-16 driver's) are read as they are, without a
        widened copy, with the same results as their float64 values.
    inv_depth
        (H, W) inverse-depth z-buffer, or ``None`` for no depth test.
    occlusion
        The tolerance and footprint of the depth test.
    backend
        ``"auto"``, ``"numpy"`` or ``"kernels"``.
    """
    P, image, zbuf = _lookup_inputs(points_lidar, frame_kelvin, camera, inv_depth)
    T = _as_transform(T_cam_lidar)
    uv, status, temperature, occluded = map_points(P, camera, T, image, zbuf, occlusion, backend)
    return PointTemperatures(temperature, uv, status == STATUS_IN_IMAGE, occluded)


def lookup_temperatures_lean(
    points_lidar: npt.ArrayLike,
    frame_kelvin: npt.ArrayLike | ThermalFrame,
    camera: CameraModel,
    T_cam_lidar: Transform | npt.ArrayLike,
    inv_depth: npt.ArrayLike | None = None,
    *,
    occlusion: OcclusionConfig | None = None,
    backend: Backend = "auto",
) -> tuple[npt.NDArray[np.float32], npt.NDArray[np.uint8]]:
    """:func:`lookup_temperatures` for a caller that needs only the temperatures and why some are missing.

    The lean path (:func:`thermomap.mapping.backends.map_points_lean`): float32 arithmetic on float32
    copies of the frame, 5 bytes out per point; within ~1e-3 K of :func:`lookup_temperatures`, at a
    higher rate (``docs/mapping-performance.md``). A streaming caller that maps several
    clouds against one frame builds :func:`~thermomap.mapping.backends.lean_frame` once and calls
    ``map_points_lean`` directly.

    Parameters
    ----------
    points_lidar, frame_kelvin, camera, T_cam_lidar, inv_depth, occlusion, backend
        As :func:`lookup_temperatures` (float32 points are read as they are).

    Returns
    -------
    temperature_k
        (N,) float32 kelvin, NaN exactly where the code is not ``LEAN_CODES["ok"]``.
    code
        (N,) uint8 :data:`thermomap.mapping.backends.LEAN_CODES` (ok, outside, behind, occluded,
        invalid, no_data).
    """
    P, image, zbuf = _lookup_inputs(points_lidar, frame_kelvin, camera, inv_depth)
    frame = lean_frame(image, zbuf, occlusion)
    return map_points_lean(P, camera, _as_transform(T_cam_lidar), frame, backend)


def _lookup_inputs(
    points_lidar: npt.ArrayLike,
    frame_kelvin: npt.ArrayLike | ThermalFrame,
    camera: CameraModel,
    inv_depth: npt.ArrayLike | None,
) -> tuple[npt.NDArray[np.float64] | npt.NDArray[np.float32], FloatArray, FloatArray | None]:
    """The checked points (float32 kept), frame (kelvin) and z-buffer of :func:`lookup_temperatures`."""
    P = _check_points_keep_float32(points_lidar)
    width, height = _image_size(camera)
    image = check_frame_kelvin(frame_kelvin, width, height)
    zbuf = None if inv_depth is None else check_array(inv_depth, (height, width), "inv_depth")
    return P, image, zbuf


def _check_points_keep_float32(
    points_lidar: npt.ArrayLike,
) -> npt.NDArray[np.float64] | npt.NDArray[np.float32]:
    """:func:`check_points`, except that a float32 (N, 3) array stays float32 (the kernels widen per point)."""
    float32 = isinstance(points_lidar, np.ndarray) and points_lidar.dtype == np.float32
    if float32 and np.ndim(points_lidar) == 2 and np.shape(points_lidar)[1] == 3:
        out: npt.NDArray[np.float32] = np.asarray(points_lidar)
        return out
    return check_points(points_lidar, "points_lidar", finite=False)


def _image_size(camera: CameraModel) -> tuple[int, int]:
    width, height = int(camera.width), int(camera.height)
    if width <= 0 or height <= 0:
        raise ValueError(f"the camera's image size is unknown ({width}×{height})")
    return width, height


def _near_image(uv: FloatArray, status: npt.NDArray[np.int8], camera: CameraModel) -> BoolArray:
    """Points that take part in the occlusion surfaces: projected, at most a margin outside the image."""
    margin = -_SURFACE_MARGIN * math.hypot(camera.width, camera.height)
    out: BoolArray = (status >= STATUS_OUTSIDE_IMAGE) & camera.in_image(uv, margin_px=margin)
    return out


def _mesh_depth_image(
    P: FloatArray,
    z_cam: FloatArray,
    uv: FloatArray,
    near: BoolArray,
    mesh: _RingMesh,
    camera: CameraModel,
    T: Transform,
    image: FloatArray,
    config: OcclusionConfig,
    backend: Backend,
) -> FloatArray:
    """Z-buffer of the ring mesh plus the silhouette strips (:mod:`thermomap.mapping.occlusion`)."""
    width, height = int(camera.width), int(camera.height)
    fraction = silhouette_fractions(P, mesh.silhouettes, camera, T, image, config, backend)
    edge, strips = extend_silhouettes(P, mesh.silhouettes, fraction)
    edge_uv, edge_z, edge_status = project(edge, camera, T, backend)
    vertices_uv = np.concatenate([uv, edge_uv])
    usable = np.concatenate([near, edge_status >= STATUS_OUTSIDE_IMAGE])
    z = np.concatenate([z_cam, edge_z])
    with np.errstate(divide="ignore", invalid="ignore"):
        inv_z = np.where(usable & (z > 0.0), 1.0 / z, 0.0)
    triangles = np.concatenate([mesh.triangles, strips])
    triangles = triangles[usable[triangles].all(axis=1)] if triangles.size else triangles
    logger.debug("%d triangles, %d silhouette strips", mesh.triangles.shape[0], strips.shape[0])
    return rasterize(vertices_uv, inv_z, triangles, width, height, backend)


@dataclass(frozen=True)
class _RingMesh:
    triangles: IntArray  # (T, 3) indices into the points
    normals_lidar: FloatArray  # (N, 3), NaN where unknown
    silhouettes: Silhouettes  # indices into the points


def _ring_mesh(
    P: FloatArray,
    rings: IntArray,
    near: BoolArray,
    T: Transform,
    cfg: OcclusionConfig,
    backend: Backend,
    surfaces: bool = True,
) -> _RingMesh:
    """The range-image mesh of the points ``near`` the image: normals, and (``surfaces``) triangles and
    silhouettes (only the depth test needs those)."""
    idx = np.flatnonzero(near)
    range_image = RangeImage.from_points(
        P[idx],
        rings[idx],
        cfg.mesh_options,
        seam_azimuth_rad=_seam_azimuth(T),
        compiled=resolve_backend(backend) == "kernels",
    )
    local_normals = range_image.normals()
    normals = np.full(P.shape, np.nan)
    normals[idx[: local_normals.shape[0]]] = local_normals
    if not surfaces:
        return _RingMesh(np.zeros((0, 3), dtype=np.intp), normals, Silhouettes.empty())
    triangles = idx[range_image.triangles()]
    local = find_silhouettes(range_image, local_normals)
    return _RingMesh(triangles, normals, local.reindexed(idx))


def _seam_azimuth(T_cam_lidar: Transform) -> float:
    """LiDAR azimuth straight behind the camera (where the ring mesh is cut open)."""
    axis = T_cam_lidar.R.T @ np.array([0.0, 0.0, 1.0])  # optical axis in the LiDAR frame
    return float(np.arctan2(-axis[1], -axis[0]))
