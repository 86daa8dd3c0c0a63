"""The compiled loops agree with the NumPy path; so do the same loops run as plain Python."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
import numpy.typing as npt
import pytest

from thermomap.camera import CameraModel, FisheyeCamera, Intrinsics, PinholeCamera
from thermomap.geometry import Transform, so3_exp
from thermomap.mapping import OcclusionConfig, map_temperatures
from thermomap.mapping._kernels import bilinear, per_point, surfaces
from thermomap.mapping._kernels.jit import HAVE_NUMBA
from thermomap.mapping._kernels.lens import MODEL_FISHEYE, MODEL_PINHOLE
from thermomap.mapping.backends import _camera_vector, lookup, map_points, project, rasterize, resolve_backend
from thermomap.sim.rig import lens_intrinsics
from thermomap.testing.parallax_room import ParallaxCase

Array = npt.NDArray[np.float64]
R_CAM_LIDAR = np.array([[0.0, -1.0, 0.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0]])


RNG_SEED = 123  # seeds the rng fixture of tests/conftest.py


def _cameras() -> dict[str, CameraModel]:
    seed = lens_intrinsics("smokebot")
    return {
        "smokebot": PinholeCamera(seed),
        "folding": PinholeCamera(Intrinsics("pinhole", seed.K, [-0.3, 0.0, 0.001, -0.002, 0.0], 640, 480)),
        "fisheye": FisheyeCamera(lens_intrinsics("fisheye")),
    }


def _points(rng: np.random.Generator, n: int) -> Array:
    """Points all around the sensor (many behind the camera or outside its view), some invalid."""
    points = rng.normal(size=(n, 3)) * rng.uniform(0.5, 10.0, size=(n, 1))
    points[: n // 3, 0] = np.abs(points[: n // 3, 0]) + 1.0  # a third in front
    points[rng.choice(n, 5, replace=False)] = np.nan
    points[rng.choice(n, 3, replace=False), 1] = np.inf
    return points


def _rig(rng: np.random.Generator) -> Transform:
    return Transform(so3_exp(np.deg2rad(3.0) * rng.normal(size=3)) @ R_CAM_LIDAR, [0.02, 0.1, -0.03])


@pytest.mark.parametrize("lens", ["smokebot", "folding", "fisheye"])
def test_projection_kernels_match_the_camera_models(rng: np.random.Generator, lens: str) -> None:
    camera = _cameras()[lens]
    T = _rig(rng)
    points = _points(rng, 20_000)
    uv_np, z_np, status_np = project(points, camera, T, "numpy")
    uv_k, z_k, status_k = project(points, camera, T, "kernels")
    np.testing.assert_array_equal(status_k, status_np)
    counts = np.bincount(status_np, minlength=5)
    assert counts[per_point.STATUS_INVALID] == 8
    assert (
        counts[[per_point.STATUS_BEHIND, per_point.STATUS_OUTSIDE_IMAGE, per_point.STATUS_IN_IMAGE]].min()
        > 100
    )
    assert (counts[per_point.STATUS_OUTSIDE_FOV] > 0) == (lens == "folding")  # only that lens folds back
    np.testing.assert_allclose(z_k, z_np, rtol=1e-15, atol=1e-12, equal_nan=True)
    np.testing.assert_allclose(uv_k, uv_np, rtol=1e-12, atol=1e-9, equal_nan=True)  # far off-image: huge


def test_rasterize_and_lookup_kernels_match_numpy(rng: np.random.Generator) -> None:
    width, height = 90, 70
    uv = rng.uniform([-5.0, -5.0], [width + 5.0, height + 5.0], size=(300, 2))
    inv_z = rng.uniform(0.1, 1.0, 300)
    inv_z[:3] = 0.0  # vertices behind: their triangles are skipped
    tri = np.array([rng.choice(300, 3, replace=False) for _ in range(200)])
    zbuf = rasterize(uv, inv_z, tri, width, height, "numpy")
    np.testing.assert_allclose(rasterize(uv, inv_z, tri, width, height, "kernels"), zbuf, rtol=0, atol=1e-12)
    image = rng.normal(300.0, 3.0, (height, width))
    image[10, 10:14] = np.nan
    n = 5000
    q_uv = rng.uniform(-0.5, [width - 0.5, height - 0.5], size=(n, 2))
    q_uv[:50, 1] = 10.0  # on the row holding NaN pixels: only zero-weight neighbours may be NaN
    q_z = rng.uniform(0.5, 12.0, n)
    status = np.full(n, per_point.STATUS_IN_IMAGE, dtype=np.int8)
    status[::7] = per_point.STATUS_OUTSIDE_IMAGE
    for config in (OcclusionConfig(), OcclusionConfig(footprint="nearest", relative_tolerance=0.1)):
        for depth in (zbuf, None):
            t_np, occ_np = lookup(q_uv, q_z, status, image, depth, config, "numpy")
            t_k, occ_k = lookup(q_uv, q_z, status, image, depth, config, "kernels")
            np.testing.assert_array_equal(occ_k, occ_np)
            np.testing.assert_allclose(t_k, t_np, rtol=0, atol=1e-9, equal_nan=True)
            assert occ_np.any() == (depth is not None)
            assert np.isnan(t_np).sum() > n // 7


def _plain(fn: Callable[..., Any]) -> Callable[..., Any]:
    """The Python function under a numba dispatcher (or the function itself without numba)."""
    py_func: Callable[..., Any] = getattr(fn, "py_func", fn)
    return py_func


def test_the_kernels_as_plain_python_agree_with_their_compiled_form(rng: np.random.Generator) -> None:
    """What runs when numba is missing: the same loops, uncompiled (small inputs only)."""
    T = _rig(rng)
    points = _points(rng, 3000)  # more than one block
    image = rng.normal(300.0, 1.0, (480, 640))
    tri = np.array([[0, 1, 2], [3, 4, 5], [6, 7, 8]])
    tri_uv = rng.uniform(0, [640, 480], size=(9, 2))
    w = rng.uniform(0.2, 1.0, 9)
    zbuf, zbuf_plain = np.zeros((480, 640)), np.zeros((480, 640))
    surfaces.rasterize_kernel(tri_uv, w, tri, zbuf)
    _plain(surfaces.rasterize_kernel)(tri_uv, w, tri, zbuf_plain)
    np.testing.assert_array_equal(zbuf_plain, zbuf)
    depth_px, depth_px_plain = np.empty_like(zbuf), np.empty_like(zbuf)
    bilinear.depth_footprint_kernel(zbuf, False, depth_px)
    _plain(bilinear.depth_footprint_kernel)(zbuf, False, depth_px_plain)
    np.testing.assert_array_equal(depth_px_plain, depth_px)
    lookup_args = (image, depth_px, (True, False, 0.06, 0.03))
    for name in ("folding", "fisheye"):
        camera = _cameras()[name]
        model = MODEL_PINHOLE if name == "folding" else MODEL_FISHEYE
        cam = _camera_vector(camera, T)
        outputs = []
        for kernel in (per_point.project_kernel, _plain(per_point.project_kernel)):
            out = (np.empty((3000, 2)), np.empty(3000), np.empty(3000, np.int8))
            kernel(model, cam, points, *out)
            outputs.append(out)
        for a, b in zip(*outputs, strict=True):
            np.testing.assert_array_equal(a, b)
        uv, z, status = outputs[0]
        looked = []
        for kernel in (per_point.lookup_kernel, _plain(per_point.lookup_kernel)):
            out2 = (np.empty(3000), np.empty(3000, bool))
            kernel(uv, z, status, *lookup_args, *out2)
            looked.append(out2)
        for a, b in zip(*looked, strict=True):
            np.testing.assert_array_equal(a, b)
        fused = (np.empty((3000, 2)), np.empty(3000, np.int8), np.empty(3000), np.empty(3000, bool))
        _plain(per_point.map_points_kernel)(model, cam, points, *lookup_args, fused)
        np.testing.assert_array_equal(fused[0], uv)
        np.testing.assert_array_equal(fused[1], status)
        np.testing.assert_array_equal(fused[2], looked[0][0])
        np.testing.assert_array_equal(fused[3], looked[0][1])


def test_the_depth_footprint_is_the_largest_of_the_four_pixels_read(rng: np.random.Generator) -> None:
    inv_depth = np.where(rng.random((7, 9)) < 0.5, rng.uniform(0.1, 1.0, (7, 9)), 0.0)
    out = np.full((7, 9), np.nan)
    bilinear.depth_footprint_kernel(inv_depth, False, out)
    quads = np.stack([inv_depth[:-1, :-1], inv_depth[:-1, 1:], inv_depth[1:, :-1], inv_depth[1:, 1:]])
    np.testing.assert_array_equal(out[:-1, :-1], quads.max(axis=0))
    assert not out[-1].any() and not out[:, -1].any()  # never read: a reading's top-left pixel is inside
    bilinear.depth_footprint_kernel(inv_depth, True, out)
    np.testing.assert_array_equal(out, inv_depth)


def test_the_fused_pass_equals_project_then_lookup(rng: np.random.Generator) -> None:
    camera = _cameras()["smokebot"]
    T = _rig(rng)
    points = _points(rng, 50_000)
    image = rng.normal(300.0, 1.0, (480, 640))
    zbuf = np.where(rng.random((480, 640)) < 0.3, 0.4, 0.0)  # a surface at 2.5 m over a third of the pixels
    config = OcclusionConfig()
    uv, z, status = project(points, camera, T, "numpy")
    temperature, occluded = lookup(uv, z, status, image, zbuf, config, "numpy")
    assert occluded.sum() > 1000
    for backend in ("numpy", "kernels"):
        f_uv, f_status, f_temperature, f_occluded = map_points(
            points, camera, T, image, zbuf, config, backend
        )
        np.testing.assert_array_equal(f_status, status)
        np.testing.assert_array_equal(f_occluded, occluded)
        np.testing.assert_allclose(f_uv, uv, rtol=1e-12, atol=1e-9, equal_nan=True)
        np.testing.assert_allclose(f_temperature, temperature, rtol=0, atol=1e-9, equal_nan=True)


def test_whole_mapping_is_the_same_with_either_backend(parallax_case: ParallaxCase) -> None:
    case = parallax_case
    results = [
        map_temperatures(
            case.points_lidar, case.frame_k, case.camera, case.T_cam_lidar, ring=case.ring, backend=b
        )
        for b in ("numpy", "kernels")
    ]
    assert results[0].counts == results[1].counts
    np.testing.assert_allclose(results[0].temperature_k, results[1].temperature_k, atol=1e-9, equal_nan=True)
    np.testing.assert_array_equal(results[0].occluded, results[1].occluded)
    np.testing.assert_allclose(results[0].uv, results[1].uv, atol=1e-9, equal_nan=True)


def test_backend_names() -> None:
    assert resolve_backend("numpy") == "numpy"
    assert resolve_backend("kernels") == "kernels"
    assert resolve_backend("auto") == ("kernels" if HAVE_NUMBA else "numpy")
    with pytest.raises(ValueError, match="backend"):
        resolve_backend("cuda")  # type: ignore[arg-type]
