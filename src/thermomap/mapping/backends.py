"""The per-point path behind one seam: NumPy (always there) or compiled loops (with numba).

Three operations do per-point or per-pixel work and have two implementations:

- ``project``: LiDAR points → camera depth, pixel and status (:data:`thermomap.mapping._kernels`
  status codes: invalid, behind the camera, beyond the valid field of view, outside the image, inside);
- ``rasterize``: triangles → inverse-depth z-buffer;
- ``lookup``: the depth test against the z-buffer, then the bilinear temperature lookup.

``"numpy"`` uses the camera model's own ``project`` (any :class:`~thermomap.camera.CameraModel`) and
the vectorised NumPy code; ``"kernels"`` runs the loops of :mod:`thermomap.mapping._kernels`, compiled by
numba when it is installed (plain Python otherwise: correct, but only usable on small inputs — the tests
do that); for cameras other than ``PinholeCamera`` / ``FisheyeCamera`` its projection falls back to
NumPy. ``"auto"`` picks ``"kernels"`` when numba is installed.
"""

from __future__ import annotations

from typing import Literal

import numpy as np
import numpy.typing as npt

from thermomap.camera import CameraModel, FisheyeCamera, PinholeCamera
from thermomap.geometry import Transform
from thermomap.mapping import _kernels as kernels
from thermomap.mapping.occlusion import OcclusionConfig, occluded_points
from thermomap.mapping.raster import rasterize_triangles
from thermomap.mapping.sampling import sample_bilinear

__all__ = ["BACKENDS", "Backend", "lookup", "project", "rasterize", "resolve_backend"]

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.intp]
BoolArray = npt.NDArray[np.bool_]
StatusArray = npt.NDArray[np.int8]
Backend = Literal["auto", "numpy", "kernels"]
BACKENDS: tuple[Backend, ...] = ("auto", "numpy", "kernels")


def resolve_backend(backend: Backend) -> Literal["numpy", "kernels"]:
    """The backend ``"auto"`` stands for here (``"kernels"`` when numba is installed)."""
    if backend == "auto":
        return "kernels" if kernels.HAVE_NUMBA else "numpy"
    if backend in ("numpy", "kernels"):
        return backend
    raise ValueError(f"backend must be one of {BACKENDS}, got {backend!r}")


def project(
    points_lidar: FloatArray, camera: CameraModel, T_cam_lidar: Transform, backend: Backend = "auto"
) -> tuple[FloatArray, FloatArray, StatusArray]:
    """Project LiDAR points with the full camera model.

    Parameters
    ----------
    points_lidar
        (N, 3) float64 points in the LiDAR frame, metres (non-finite rows allowed).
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
        (N,) int8 status codes (``_kernels.STATUS_*``).
    """
    n = points_lidar.shape[0]
    width, height = int(camera.width), int(camera.height)
    if resolve_backend(backend) == "kernels" and isinstance(camera, PinholeCamera | FisheyeCamera):
        i = camera.intrinsics
        intr = np.array([i.fx, i.fy, float(i.K[0, 1]), i.cx, i.cy])
        uv, z_cam, status = np.empty((n, 2)), np.empty(n), np.empty(n, dtype=np.int8)
        P = np.ascontiguousarray(points_lidar, dtype=np.float64)
        R, t = np.ascontiguousarray(T_cam_lidar.R), np.ascontiguousarray(T_cam_lidar.t)
        if isinstance(camera, PinholeCamera):
            r_max2 = camera.max_normalised_radius**2
            kernels.project_pinhole_kernel(
                P, R, t, intr, np.array(i.dist), r_max2, width, height, uv, z_cam, status
            )
        else:
            theta_max = camera.max_incidence_rad
            kernels.project_fisheye_kernel(
                P, R, t, intr, np.array(i.dist), theta_max, width, height, uv, z_cam, status
            )
        return uv, z_cam, status
    finite = np.isfinite(points_lidar).all(axis=1)
    points_cam = np.full((n, 3), np.nan)
    points_cam[finite] = T_cam_lidar.apply(points_lidar[finite])  # (NaN rows would make matmul warn)
    uv, projected = camera.project(points_cam)
    z_cam = points_cam[:, 2]
    status = np.full(n, kernels.STATUS_INVALID, dtype=np.int8)
    status[finite & ~(z_cam > 0.0)] = kernels.STATUS_BEHIND
    status[(z_cam > 0.0) & ~projected] = kernels.STATUS_OUTSIDE_FOV
    status[projected] = np.where(
        camera.in_image(uv[projected]), kernels.STATUS_IN_IMAGE, kernels.STATUS_OUTSIDE_IMAGE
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
    kernels.rasterize_kernel(np.ascontiguousarray(uv), np.ascontiguousarray(inv_depth), tri, buf)
    return buf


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
    in_image = status == kernels.STATUS_IN_IMAGE
    cfg = config or OcclusionConfig()
    if resolve_backend(backend) == "kernels":
        temperature, occluded = np.empty(n), np.empty(n, dtype=bool)
        use_depth = inv_depth is not None
        zbuf = np.ascontiguousarray(inv_depth) if inv_depth is not None else np.zeros((2, 2))
        noise = float(cfg.tolerance_m(0.0))
        bilinear = cfg.footprint == "bilinear"
        kernels.lookup_kernel(
            np.ascontiguousarray(uv),
            np.ascontiguousarray(z_cam),
            status,
            np.ascontiguousarray(image_k),
            zbuf,
            use_depth,
            bilinear,
            noise,
            cfg.relative_tolerance,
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
