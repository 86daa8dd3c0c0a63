"""The per-point path behind one seam: NumPy (always there) or compiled loops (with numba).

Five operations do per-point or per-pixel work and have two implementations:

- ``project``: LiDAR points → camera depth, pixel and status (:mod:`thermomap.mapping._kernels.per_point`
  status codes: invalid, behind the camera, beyond the valid field of view, outside the image, inside);
- ``rasterize``: triangles → inverse-depth z-buffer;
- ``lookup``: the depth test against the z-buffer, then the bilinear temperature lookup;
- ``map_points``: ``project`` and ``lookup`` in one pass, for a z-buffer known in advance (float32
  points, as a VLP-16 driver delivers them, are read as they are; ``texels=True`` reads one
  per-frame :func:`texel_table` record per point instead of four image pixels and a depth value:
  the same results, an opt-in variant (``docs/mapping-performance.md``); ``out=`` writes into
  arrays a streaming caller reuses from frame to frame);
- ``silhouette_fractions``: where each silhouette's surface ends along its arc, read from the image.

The lean path (:func:`map_points_lean`, with :func:`lean_frame`) is ``map_points`` for a caller that
wants only each point's temperature and why it has none: float32 arithmetic and reads (one float32 copy
of the image and of the depth-test image per frame), 5 bytes out per point (float32 kelvin, a uint8
code, :data:`LEAN_CODES`) instead of 26, within ~1e-3 K of it (rates: ``docs/mapping-performance.md``).
Pinhole cameras run the lean kernel; other cameras
(fisheye) and the NumPy backend take the float64 path and round its results (same codes).

``"numpy"`` uses the camera model's own ``project`` (any :class:`~thermomap.camera.CameraModel`) and
the vectorised NumPy code; ``"kernels"`` runs the loops of :mod:`thermomap.mapping._kernels`, compiled by
numba when it is installed (plain Python otherwise: correct, but only usable on small inputs — the tests
do that); for cameras other than ``PinholeCamera`` / ``FisheyeCamera`` its projection falls back to
NumPy. ``"auto"`` picks ``"kernels"`` when numba is installed.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
import numpy.typing as npt

from thermomap.camera import CameraModel, FisheyeCamera, PinholeCamera
from thermomap.geometry import Transform
from thermomap.mapping._kernels import bilinear, lean, lens, per_point, surfaces, texel
from thermomap.mapping._kernels.jit import HAVE_NUMBA
from thermomap.mapping.occlusion import OcclusionConfig, occluded_points
from thermomap.mapping.occlusion import silhouette_fractions as _numpy_silhouette_fractions
from thermomap.mapping.raster import rasterize_triangles
from thermomap.mapping.sampling import sample_bilinear
from thermomap.mapping.silhouettes import Silhouettes

__all__ = [
    "BACKENDS",
    "LEAN_CODES",
    "Backend",
    "LeanFrame",
    "check_outputs",
    "lean_codes",
    "lean_frame",
    "lookup",
    "map_points",
    "map_points_lean",
    "project",
    "rasterize",
    "resolve_backend",
    "silhouette_fractions",
    "texel_table",
]

FloatArray = npt.NDArray[np.float64]
PointsArray = npt.NDArray[np.float64] | npt.NDArray[np.float32]
IntArray = npt.NDArray[np.intp]
BoolArray = npt.NDArray[np.bool_]
StatusArray = npt.NDArray[np.int8]
Float32Array = npt.NDArray[np.float32]
CodeArray = npt.NDArray[np.uint8]
Backend = Literal["auto", "numpy", "kernels"]
BACKENDS: tuple[Backend, ...] = ("auto", "numpy", "kernels")


def resolve_backend(backend: Backend) -> Literal["numpy", "kernels"]:
    """The backend ``"auto"`` stands for here (``"kernels"`` when numba is installed)."""
    if backend == "auto":
        return "kernels" if HAVE_NUMBA else "numpy"
    if backend in ("numpy", "kernels"):
        return backend
    raise ValueError(f"backend must be one of {BACKENDS}, got {backend!r}")


def _kernel_model(camera: CameraModel, backend: Backend) -> int | None:
    """The kernels' model code for ``camera``, or None when the NumPy path is to be used."""
    if resolve_backend(backend) != "kernels":
        return None
    if isinstance(camera, PinholeCamera):
        return lens.MODEL_PINHOLE
    if isinstance(camera, FisheyeCamera):
        return lens.MODEL_FISHEYE
    return None


def _camera_vector(camera: CameraModel, T_cam_lidar: Transform) -> FloatArray:
    if not isinstance(camera, PinholeCamera | FisheyeCamera):
        raise TypeError(f"the kernels know PinholeCamera and FisheyeCamera, got {type(camera).__name__}")
    i = camera.intrinsics
    intr = (i.fx, i.fy, float(i.K[0, 1]), i.cx, i.cy)
    if isinstance(camera, PinholeCamera):
        limit = camera.max_normalised_radius**2
    else:
        limit = camera.max_incidence_rad
    out: FloatArray = lens.camera_vector(T_cam_lidar.R, T_cam_lidar.t, intr, i.dist, limit, i.width, i.height)
    return out


def _kernel_points(points_lidar: PointsArray) -> PointsArray:
    """C-contiguous points for the kernels: float32 stays float32 (read and widened per point), else float64."""
    if points_lidar.dtype == np.float32:
        narrow: npt.NDArray[np.float32] = np.ascontiguousarray(points_lidar, dtype=np.float32)
        return narrow
    return np.ascontiguousarray(points_lidar, dtype=np.float64)


def project(
    points_lidar: PointsArray, camera: CameraModel, T_cam_lidar: Transform, backend: Backend = "auto"
) -> tuple[FloatArray, FloatArray, StatusArray]:
    """Project LiDAR points with the full camera model.

    Parameters
    ----------
    points_lidar
        (N, 3) float64 or float32 points in the LiDAR frame, metres (non-finite rows allowed).
    camera
        The camera model; its image size must be known.
    T_cam_lidar
        LiDAR → camera transform.
    backend
        See the module notes.

    Returns
    -------
    uv
        (N, 2) pixels, NaN unless the status is outside-image or inside.
    z_cam
        (N,) depth along the optical axis, metres (NaN for invalid points).
    status
        (N,) int8 status codes (``_kernels.per_point.STATUS_*``).
    """
    n = points_lidar.shape[0]
    model = _kernel_model(camera, backend)
    if model is not None:
        uv, z_cam, status = np.empty((n, 2)), np.empty(n), np.empty(n, dtype=np.int8)
        P = _kernel_points(points_lidar)
        per_point.project_kernel(model, _camera_vector(camera, T_cam_lidar), P, uv, z_cam, status)
        return uv, z_cam, status
    points_lidar = np.asarray(points_lidar, dtype=np.float64)
    finite = np.isfinite(points_lidar).all(axis=1)
    points_cam = np.full((n, 3), np.nan)
    # NaN rows would make matmul warn; a C-contiguous Rᵀ keeps a multi-threaded BLAS from spinning
    points_cam[finite] = points_lidar[finite] @ np.ascontiguousarray(T_cam_lidar.R.T) + T_cam_lidar.t
    uv, projected = camera.project(points_cam)
    z_cam = points_cam[:, 2]
    status = np.full(n, per_point.STATUS_INVALID, dtype=np.int8)
    status[finite & ~(z_cam > 0.0)] = per_point.STATUS_BEHIND
    status[(z_cam > 0.0) & ~projected] = per_point.STATUS_OUTSIDE_FOV
    status[projected] = np.where(
        camera.in_image(uv[projected]), per_point.STATUS_IN_IMAGE, per_point.STATUS_OUTSIDE_IMAGE
    )
    return uv, z_cam, status


def rasterize(
    uv: FloatArray,
    inv_depth: FloatArray,
    triangles: IntArray,
    width: int,
    height: int,
    backend: Backend = "auto",
) -> FloatArray:
    """Inverse-depth z-buffer of triangles (:func:`thermomap.mapping.raster.rasterize_triangles`)."""
    if resolve_backend(backend) == "numpy":
        return rasterize_triangles(uv, inv_depth, triangles, width, height)
    buf = np.zeros((height, width))
    tri = np.ascontiguousarray(triangles, dtype=np.intp).reshape(-1, 3)
    if tri.size and (tri.min() < 0 or tri.max() >= uv.shape[0]):
        raise ValueError(f"triangle indices must lie in [0, {uv.shape[0]}), got [{tri.min()}, {tri.max()}]")
    surfaces.rasterize_kernel(np.ascontiguousarray(uv), np.ascontiguousarray(inv_depth), tri, buf)
    return buf


DepthTest = tuple[bool, bool, float, float]


def _depth_test(cfg: OcclusionConfig, use_depth: bool) -> DepthTest:
    """The kernels' depth-test parameters: (use_depth, nearest_footprint, noise_m, relative_tolerance)."""
    return use_depth, cfg.footprint == "nearest", float(cfg.tolerance_m(0.0)), cfg.relative_tolerance


def _lookup_arguments(
    image_k: FloatArray, inv_depth: FloatArray | None, cfg: OcclusionConfig
) -> tuple[FloatArray, FloatArray, DepthTest]:
    """The kernels' image, depth-test image and depth-test parameters."""
    image = np.ascontiguousarray(image_k, dtype=np.float64)
    nearest = cfg.footprint == "nearest"
    depth_px: FloatArray
    if inv_depth is None:
        depth_px = np.zeros((2, 2))
    else:
        depth_px = np.empty(inv_depth.shape)
        bilinear.depth_footprint_kernel(np.ascontiguousarray(inv_depth, dtype=np.float64), nearest, depth_px)
    return image, depth_px, _depth_test(cfg, inv_depth is not None)


def lookup(
    uv: FloatArray,
    z_cam: FloatArray,
    status: StatusArray,
    image_k: FloatArray,
    inv_depth: FloatArray | None,
    config: OcclusionConfig | None,
    backend: Backend = "auto",
) -> tuple[FloatArray, BoolArray]:
    """Depth test (when ``inv_depth`` is given) and bilinear lookup of the points inside the image.

    Returns
    -------
    temperature_k
        (N,) kelvin, NaN unless inside the image, not occluded and the pixels hold data.
    occluded
        (N,) hidden behind the z-buffer by more than the tolerance.
    """
    n = uv.shape[0]
    in_image = status == per_point.STATUS_IN_IMAGE
    cfg = config or OcclusionConfig()
    if resolve_backend(backend) == "kernels":
        temperature, occluded = np.empty(n), np.empty(n, dtype=bool)
        per_point.lookup_kernel(
            np.ascontiguousarray(uv),
            np.ascontiguousarray(z_cam),
            status,
            *_lookup_arguments(image_k, inv_depth, cfg),
            temperature,
            occluded,
        )
        return temperature, occluded
    occluded = np.zeros(n, dtype=bool)
    if inv_depth is not None:
        occluded = occluded_points(z_cam, uv, in_image, inv_depth, cfg)
    visible = in_image & ~occluded
    temperature = np.full(n, np.nan)
    temperature[visible] = sample_bilinear(image_k, uv[visible])
    return temperature, occluded


def check_outputs(out: tuple[npt.NDArray[np.generic], ...], n: int) -> None:
    """Raise ValueError unless ``out`` is :func:`map_points`' four output arrays for ``n`` points."""
    expected = (((n, 2), np.float64), ((n,), np.int8), ((n,), np.float64), ((n,), np.bool_))
    if len(out) != len(expected):
        raise ValueError(f"out must hold 4 arrays (uv, status, temperature_k, occluded), got {len(out)}")
    names = ("uv", "status", "temperature_k", "occluded")
    for name, array, (shape, dtype) in zip(names, out, expected, strict=True):
        if not isinstance(array, np.ndarray) or array.shape != shape or array.dtype != dtype:
            got = (getattr(array, "shape", None), getattr(array, "dtype", type(array).__name__))
            raise ValueError(f"out {name} must be a {shape} {np.dtype(dtype)} array, got {got[0]} {got[1]}")
        if not array.flags.c_contiguous or not array.flags.writeable:
            raise ValueError(f"out {name} must be C-contiguous and writeable")


def texel_table(
    image_k: FloatArray, inv_depth: FloatArray | None, config: OcclusionConfig | None
) -> FloatArray:
    """The per-frame texel table of :func:`map_points` with ``texels=True``.

    Parameters
    ----------
    image_k
        (H, W) kelvin.
    inv_depth
        (H, W) inverse-depth z-buffer, 1/metres, or ``None`` for no depth test.
    config
        The depth test's footprint.

    Returns
    -------
    (H · W, 8) float64, 64-byte aligned (one cache line per record): for the reading whose top-left pixel
    is (r, c), row ``r · W + c`` holds its four kelvin values and its depth-test values
    (:func:`thermomap.mapping._kernels.texel.texel_table_kernel`).
    """
    height, width = image_k.shape
    cfg = config or OcclusionConfig()
    nbytes = height * width * texel.TEXEL_SLOTS * 8
    raw = np.empty(nbytes + 64, dtype=np.uint8)
    offset = -raw.ctypes.data % 64
    table = raw[offset : offset + nbytes].view(np.float64).reshape(height * width, texel.TEXEL_SLOTS)
    table[-width:] = 0.0  # last row: never read, but defined
    table[width - 1 :: width] = 0.0  # last column
    depth = np.zeros((2, 2)) if inv_depth is None else np.ascontiguousarray(inv_depth, dtype=np.float64)
    texel.texel_table_kernel(
        np.ascontiguousarray(image_k, dtype=np.float64),
        depth,
        inv_depth is not None,
        cfg.footprint == "nearest",
        table,
    )
    return table


def map_points(
    points_lidar: PointsArray,
    camera: CameraModel,
    T_cam_lidar: Transform,
    image_k: FloatArray,
    inv_depth: FloatArray | None,
    config: OcclusionConfig | None,
    backend: Backend = "auto",
    *,
    texels: bool | FloatArray = False,
    out: tuple[FloatArray, StatusArray, FloatArray, BoolArray] | None = None,
) -> tuple[FloatArray, StatusArray, FloatArray, BoolArray]:
    """:func:`project` then :func:`lookup`, fused into one pass over the points by the kernels.

    Parameters
    ----------
    points_lidar
        (N, 3) float64 or float32 points, metres; float32 is read as it is (no widened copy).
    camera, T_cam_lidar, image_k, inv_depth, config, backend
        As :func:`project` and :func:`lookup`.
    texels
        ``True``: build the frame's :func:`texel_table` and read one record per point; or a table
        already built for this frame, z-buffer and footprint (a streaming caller's reuse); ``False``:
        read the image and the depth-test image directly. Same results either way; kernels only.
    out
        ``(uv, status, temperature_k, occluded)`` arrays to write into and return ((N, 2) float64, (N,)
        int8, (N,) float64, (N,) bool, C-contiguous), e.g. reused from frame to frame by a streaming
        caller (fresh arrays cost their page faults on every call); kernels only.

    Returns
    -------
    uv, status
        As :func:`project`.
    temperature_k, occluded
        As :func:`lookup`.
    """
    model = _kernel_model(camera, backend)
    n = points_lidar.shape[0]
    if out is not None:
        check_outputs(out, n)
    if model is None:
        uv, z_cam, status = project(points_lidar, camera, T_cam_lidar, "numpy")
        temperature, occluded = lookup(uv, z_cam, status, image_k, inv_depth, config, "numpy")
        if out is None:
            return uv, status, temperature, occluded
        out[0][...], out[1][...], out[2][...], out[3][...] = uv, status, temperature, occluded
        return out
    if out is None:
        uv, status = np.empty((n, 2)), np.empty(n, dtype=np.int8)
        temperature, occluded = np.empty(n), np.empty(n, dtype=bool)
    else:
        uv, status, temperature, occluded = out
    cfg = config or OcclusionConfig()
    cam = _camera_vector(camera, T_cam_lidar)
    points = _kernel_points(points_lidar)
    if texels is False:
        per_point.map_points_kernel(
            model,
            cam,
            points,
            *_lookup_arguments(image_k, inv_depth, cfg),
            (uv, status, temperature, occluded),
        )
        return uv, status, temperature, occluded
    height, width = image_k.shape
    table = texel_table(image_k, inv_depth, cfg) if texels is True else texels
    if table.shape != (height * width, texel.TEXEL_SLOTS) or table.dtype != np.float64:
        raise ValueError(
            f"texels must have shape ({height * width}, {texel.TEXEL_SLOTS}) float64, "
            f"got {table.shape} {table.dtype}"
        )
    texel.map_points_texel_kernel(
        model,
        cam,
        points,
        np.ascontiguousarray(table),
        (width, height),
        _depth_test(cfg, inv_depth is not None),
        (uv, status, temperature, occluded),
    )
    return uv, status, temperature, occluded


LEAN_CODES: dict[str, int] = {
    "ok": lean.LEAN_OK,
    "outside": lean.LEAN_OUTSIDE,
    "behind": lean.LEAN_BEHIND,
    "occluded": lean.LEAN_OCCLUDED,
    "invalid": lean.LEAN_INVALID,
    "no_data": lean.LEAN_NO_DATA,
}
"""The lean path's per-point codes: ``ok`` (the temperature is finite), ``outside`` (beyond the valid field
of view or outside the image), ``behind`` (z <= 0), ``occluded``, ``invalid`` (non-finite coordinates, or
beyond the float32 range), ``no_data`` (a pixel of non-zero weight is NaN)."""
_LEAN_MAX_PIXELS = 2**31 - 1  # the lean kernel indexes pixels with int32


@dataclass(frozen=True)
class LeanFrame:
    """One frame's inputs of :func:`map_points_lean`, built once per frame by :func:`lean_frame`.

    Attributes
    ----------
    image_k
        (H, W) float64 kelvin, as given (the fallback path reads it).
    inv_depth
        (H, W) inverse-depth z-buffer, 1/metres, as given, or ``None`` for no depth test.
    config
        The depth test's tolerance and footprint.
    image_f32
        (H, W) float32 copy of ``image_k``.
    depth_f32
        (H, W) float32 depth-test values (the largest of the four z-buffer pixels of each bilinear
        reading, or the z-buffer itself for the nearest footprint); (2, 2) zeros without a depth test.
    """

    image_k: FloatArray
    inv_depth: FloatArray | None
    config: OcclusionConfig
    image_f32: Float32Array
    depth_f32: Float32Array


def lean_frame(
    image_k: FloatArray, inv_depth: FloatArray | None, config: OcclusionConfig | None
) -> LeanFrame:
    """The per-frame float32 copies :func:`map_points_lean` reads.

    Parameters
    ----------
    image_k, inv_depth
        As :func:`texel_table`.
    config
        The depth test's tolerance and footprint (default :class:`OcclusionConfig`).
    """
    cfg = config or OcclusionConfig()
    image = np.ascontiguousarray(image_k, dtype=np.float64)
    if image.ndim != 2:
        raise ValueError(f"image_k must be (H, W), got shape {image.shape}")
    depth: Float32Array
    if inv_depth is None:
        depth = np.zeros((2, 2), dtype=np.float32)
        zbuf = None
    else:
        zbuf = np.ascontiguousarray(inv_depth, dtype=np.float64)
        if zbuf.shape != image.shape:
            raise ValueError(f"inv_depth must have the image's shape {image.shape}, got {zbuf.shape}")
        depth = np.empty(zbuf.shape, dtype=np.float32)
        bilinear.depth_footprint_kernel(zbuf, cfg.footprint == "nearest", depth)
    return LeanFrame(image, zbuf, cfg, image.astype(np.float32), depth)


def lean_codes(status: StatusArray, occluded: BoolArray, temperature_k: FloatArray) -> CodeArray:
    """The :data:`LEAN_CODES` of :func:`map_points`' outputs (what the lean path reports for them).

    Parameters
    ----------
    status, occluded, temperature_k
        (N,) as returned by :func:`map_points`.

    Returns
    -------
    (N,) uint8 codes.
    """
    code = np.full(status.shape, lean.LEAN_OUTSIDE, dtype=np.uint8)
    code[status == per_point.STATUS_INVALID] = lean.LEAN_INVALID
    code[status == per_point.STATUS_BEHIND] = lean.LEAN_BEHIND
    inside = status == per_point.STATUS_IN_IMAGE
    code[inside & occluded] = lean.LEAN_OCCLUDED
    code[inside & ~occluded & np.isnan(temperature_k)] = lean.LEAN_NO_DATA
    code[inside & ~occluded & ~np.isnan(temperature_k)] = lean.LEAN_OK
    return code


def _check_lean_outputs(out: tuple[Float32Array, CodeArray], n: int) -> None:
    """Raise ValueError unless ``out`` is :func:`map_points_lean`' two output arrays for ``n`` points."""
    if len(out) != 2:
        raise ValueError(f"out must hold 2 arrays (temperature_k, code), got {len(out)}")
    for name, array, dtype in zip(("temperature_k", "code"), out, (np.float32, np.uint8), strict=True):
        if not isinstance(array, np.ndarray) or array.shape != (n,) or array.dtype != dtype:
            got = (getattr(array, "shape", None), getattr(array, "dtype", type(array).__name__))
            raise ValueError(f"out {name} must be a ({n},) {np.dtype(dtype)} array, got {got[0]} {got[1]}")
        if not array.flags.c_contiguous or not array.flags.writeable:
            raise ValueError(f"out {name} must be C-contiguous and writeable")


def map_points_lean(
    points_lidar: PointsArray,
    camera: CameraModel,
    T_cam_lidar: Transform,
    frame: LeanFrame,
    backend: Backend = "auto",
    *,
    out: tuple[Float32Array, CodeArray] | None = None,
) -> tuple[Float32Array, CodeArray]:
    """Each point's temperature and why it has none, in one lean pass (float32; see the module notes).

    The projection, depth test and bilinear lookup of :func:`map_points` in float32 arithmetic on float32
    copies of the frame: results within ~1e-3 K of the float64 path; a point within float32 rounding of
    the image border or of the depth-test tolerance may get the other code (the tests allow 1 point in
    10⁴; measured: ``docs/mapping-performance.md``).

    Parameters
    ----------
    points_lidar
        (N, 3) float32 (read as they are) or float64 (rounded to float32) points, metres.
    camera, T_cam_lidar, backend
        As :func:`map_points`; a :class:`PinholeCamera` with the kernels runs the lean kernel, anything
        else the float64 path (:func:`map_points`) with its results rounded to float32.
    frame
        :func:`lean_frame` of the image, z-buffer and depth test (built once per frame).
    out
        ``(temperature_k, code)`` arrays to write into and return ((N,) float32, (N,) uint8,
        C-contiguous), e.g. reused from frame to frame.

    Returns
    -------
    temperature_k
        (N,) float32 kelvin, NaN exactly where the code is not ``ok``.
    code
        (N,) uint8 :data:`LEAN_CODES`.
    """
    if points_lidar.ndim != 2 or points_lidar.shape[1] != 3:
        raise ValueError(f"points_lidar must be (N, 3), got shape {points_lidar.shape}")
    n = points_lidar.shape[0]
    if out is not None:
        _check_lean_outputs(out, n)
    temperature, code = out if out is not None else (np.empty(n, np.float32), np.empty(n, np.uint8))
    model = _kernel_model(camera, backend)
    if model == lens.MODEL_PINHOLE and frame.image_k.size <= _LEAN_MAX_PIXELS:
        cfg = frame.config
        lean.map_points_lean_kernel(
            _camera_vector(camera, T_cam_lidar).astype(np.float32),
            _kernel_points(points_lidar),
            frame.image_f32,
            frame.depth_f32,
            _depth_test(cfg, frame.inv_depth is not None),
            temperature,
            code,
        )
        return temperature, code
    _, status, wide, occluded = map_points(
        points_lidar, camera, T_cam_lidar, frame.image_k, frame.inv_depth, frame.config, backend
    )
    temperature[...] = wide
    code[...] = lean_codes(status, occluded, wide)
    return temperature, code


def silhouette_fractions(
    points_lidar: FloatArray,
    silhouettes: Silhouettes,
    camera: CameraModel,
    T_cam_lidar: Transform,
    image_k: FloatArray,
    config: OcclusionConfig | None = None,
    backend: Backend = "auto",
) -> FloatArray:
    """:func:`thermomap.mapping.occlusion.silhouette_fractions`, one compiled loop per arc with the kernels."""
    cfg = config or OcclusionConfig()
    model = _kernel_model(camera, backend)
    if model is None or cfg.silhouette != "image" or len(silhouettes) == 0:
        return _numpy_silhouette_fractions(points_lidar, silhouettes, camera, T_cam_lidar, image_k, cfg)
    out = np.empty(len(silhouettes))
    surfaces.silhouette_fractions_kernel(
        model,
        _camera_vector(camera, T_cam_lidar),
        np.ascontiguousarray(points_lidar[silhouettes.near]),
        np.ascontiguousarray(silhouettes.far_unit, dtype=np.float64),
        np.linspace(0.0, 1.0, cfg.silhouette_samples),
        np.ascontiguousarray(image_k, dtype=np.float64),
        cfg.edge_contrast_k,
        out,
    )
    return out
