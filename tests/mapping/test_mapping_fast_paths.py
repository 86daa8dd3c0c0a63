"""The per-point fast paths (texel table, float32 points, reused outputs) give the direct kernels' results."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
import numpy.typing as npt
import pytest

from thermomap.camera import CameraModel, FisheyeCamera, Intrinsics, PinholeCamera
from thermomap.mapping import OcclusionConfig, lookup_temperatures, scan_depth_image
from thermomap.mapping._kernels import per_point, texel
from thermomap.mapping._kernels.lens import MODEL_PINHOLE
from thermomap.mapping.backends import Backend, _camera_vector, map_points, texel_table
from thermomap.sim.rig import lens_intrinsics
from thermomap.testing.parallax_room import ParallaxCase, random_cloud, random_rig

Array = npt.NDArray[np.float64]
CONFIGS = (OcclusionConfig(), OcclusionConfig(footprint="nearest", relative_tolerance=0.1))


RNG_SEED = 7  # seeds the rng fixture of tests/conftest.py


def _frame(rng: np.random.Generator, width: int, height: int) -> tuple[Array, Array]:
    """A kelvin image with NaN pixels and a z-buffer: a surface at 2.5 m over about a third of the pixels."""
    image = rng.normal(300.0, 2.0, (height, width))
    image[rng.integers(0, height, 40), rng.integers(0, width, 40)] = np.nan
    image[height // 3, : width // 2] = np.nan  # a row of them: readings on it have zero-weight NaN pixels
    zbuf = np.where(rng.random((height, width)) < 0.3, 0.4, 0.0)
    return image, zbuf


def _assert_same(a: tuple[npt.NDArray[Any], ...], b: tuple[npt.NDArray[Any], ...]) -> None:
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(x, y)


@pytest.mark.parametrize("lens", ["smokebot", "fisheye"])
def test_texel_path_equals_the_direct_kernel_and_numpy(rng: np.random.Generator, lens: str) -> None:
    camera: CameraModel = (
        PinholeCamera(lens_intrinsics("smokebot"))
        if lens == "smokebot"
        else FisheyeCamera(lens_intrinsics("fisheye"))
    )
    T = random_rig(rng)
    points = random_cloud(rng, 40_000)
    image, zbuf = _frame(rng, camera.width, camera.height)
    for config in CONFIGS:
        for depth in (zbuf, None):
            direct = map_points(points, camera, T, image, depth, config, "kernels")
            texel = map_points(points, camera, T, image, depth, config, "kernels", texels=True)
            _assert_same(texel, direct)  # same operations on the same values: bit for bit
            table = texel_table(image, depth, config)
            _assert_same(map_points(points, camera, T, image, depth, config, "kernels", texels=table), direct)
            uv, status, temperature, occluded = map_points(points, camera, T, image, depth, config, "numpy")
            np.testing.assert_array_equal(texel[1], status)
            np.testing.assert_array_equal(texel[3], occluded)
            np.testing.assert_allclose(texel[0], uv, rtol=1e-12, atol=1e-9, equal_nan=True)
            np.testing.assert_allclose(texel[2], temperature, rtol=0, atol=1e-6, equal_nan=True)
            assert occluded.any() == (depth is not None)
            in_image = status == per_point.STATUS_IN_IMAGE
            assert 0 < np.isnan(temperature[in_image & ~occluded]).sum() < 0.05 * in_image.sum()  # NaN pixels


def test_texel_records_hold_the_four_pixels_and_the_depth_values(rng: np.random.Generator) -> None:
    height, width = 6, 9
    image, zbuf = _frame(rng, width, height)
    zbuf = zbuf * rng.uniform(0.5, 2.0, zbuf.shape)
    quads = [image[:-1, :-1], image[:-1, 1:], image[1:, :-1], image[1:, 1:]]
    depth_quads = [zbuf[:-1, :-1], zbuf[:-1, 1:], zbuf[1:, :-1], zbuf[1:, 1:]]
    for config, depth in ((CONFIGS[0], zbuf), (CONFIGS[1], zbuf), (CONFIGS[0], None)):
        table = texel_table(image, depth, config)
        assert table.shape == (height * width, 8) and table.ctypes.data % 64 == 0
        records = table.reshape(height, width, 8)[:-1, :-1]
        for slot in range(4):
            np.testing.assert_array_equal(records[..., slot], quads[slot])
        if depth is None:
            assert not records[..., 4:].any()
        elif config.footprint == "nearest":
            for slot in range(4):
                np.testing.assert_array_equal(records[..., 4 + slot], depth_quads[slot])
        else:
            np.testing.assert_array_equal(records[..., 4], np.max(depth_quads, axis=0))
            assert not records[..., 5:].any()
    with pytest.raises(ValueError, match=r"texels must have shape \(54, 8\)"):
        camera = PinholeCamera(Intrinsics("pinhole", np.diag([5.0, 5.0, 1.0]), np.zeros(5), width, height))
        map_points(
            random_cloud(rng, 10),
            camera,
            random_rig(rng),
            image,
            zbuf,
            None,
            "kernels",
            texels=np.zeros((10, 8)),
        )


def test_nearest_depth_pixel_on_ties_and_image_edges(rng: np.random.Generator) -> None:
    """The texel read of round(u), round(v) is the direct read, at half pixels and at the image borders."""
    height, width = 7, 11
    zbuf = rng.uniform(0.1, 1.0, (height, width))
    image = rng.normal(300.0, 1.0, (height, width))
    u = np.concatenate([np.arange(-0.5, width - 0.5, 0.5), rng.uniform(-0.5, width - 0.5, 200)])
    v = np.concatenate([np.arange(-0.5, height - 0.5, 0.25)[: u.size], rng.uniform(-0.5, height - 0.5, 400)])
    u, v = np.meshgrid(u[:60], v[:60])
    bu, bv = u.ravel()[: per_point.BLOCK].copy(), v.ravel()[: per_point.BLOCK].copy()
    m = bu.size
    bs = np.full(m, per_point.STATUS_IN_IMAGE, dtype=np.int8)
    bs[::5] = per_point.STATUS_OUTSIDE_IMAGE
    row = np.clip(np.rint(bv), 0, height - 1).astype(int)
    col = np.clip(np.rint(bu), 0, width - 1).astype(int)
    bw = 1.0 / zbuf[row, col]
    bw = bw * rng.choice([0.5, 2.0], m)  # half of them well behind their nearest pixel's surface
    footprints = (np.empty(m, np.uint64), np.empty(m), np.empty(m))
    per_point.footprint_block(bu, bv, bs, m, width, height, footprints)
    table = texel_table(image, zbuf, CONFIGS[1])
    direct = (np.empty(m), np.empty(m, bool))
    from_texels = (np.empty(m), np.empty(m, bool))
    depth_test = (True, True, 0.05, 0.0)
    gathered = np.empty((5, m))
    per_point.read_block(footprints, (bu, bv, bw, bs), m, image, zbuf, depth_test, gathered, *direct)
    args = (footprints, (bu, bv, bw, bs), m, table, (width, height), depth_test)
    texel.texel_lookup_block(*args, *from_texels)
    _assert_same(from_texels, direct)
    assert 0.3 < direct[1].mean() < 0.5  # about half of the 4 in 5 that are in the image


def _plain(fn: Callable[..., Any]) -> Callable[..., Any]:
    py_func: Callable[..., Any] = getattr(fn, "py_func", fn)
    return py_func


def test_texel_kernels_as_plain_python_agree_with_their_compiled_form(rng: np.random.Generator) -> None:
    K = np.array([[60.0, 0.0, 40.5], [0.0, 61.0, 29.5], [0.0, 0.0, 1.0]])
    camera = PinholeCamera(Intrinsics("pinhole", K, np.array([-0.1, 0.02, 0.001, -0.001, 0.0]), 80, 60))
    T = random_rig(rng)
    points = random_cloud(rng, 2500)  # more than two blocks
    image, zbuf = _frame(rng, 80, 60)
    for config in CONFIGS:
        table = texel_table(image, zbuf, config)
        plain_table = np.zeros_like(table)
        _plain(texel.texel_table_kernel)(image, zbuf, True, config.footprint == "nearest", plain_table)
        records = table.reshape(60, 80, 8)[:-1, :-1]
        np.testing.assert_array_equal(plain_table.reshape(60, 80, 8)[:-1, :-1], records)
        compiled = map_points(points, camera, T, image, zbuf, config, "kernels", texels=table)
        plain = (np.empty((2500, 2)), np.empty(2500, np.int8), np.empty(2500), np.empty(2500, bool))
        noise = float(config.tolerance_m(0.0))
        nearest = config.footprint == "nearest"
        _plain(texel.map_points_texel_kernel)(
            MODEL_PINHOLE, _camera_vector(camera, T), points, table, (80, 60),
            (True, nearest, noise, config.relative_tolerance), plain,
        )  # fmt: skip
        _assert_same(plain, compiled)
        assert (compiled[1] == per_point.STATUS_IN_IMAGE).sum() > 200


def test_texel_path_on_the_simulated_room(parallax_case: ParallaxCase) -> None:
    case = parallax_case
    args = (case.points_lidar, case.frame_k, case.camera, case.T_cam_lidar)
    zbuf = scan_depth_image(*args, ring=case.ring)
    direct = map_points(case.points_lidar, case.camera, case.T_cam_lidar, case.frame_k, zbuf, None, "kernels")
    texel = map_points(
        case.points_lidar, case.camera, case.T_cam_lidar, case.frame_k, zbuf, None, "kernels", texels=True
    )
    _assert_same(texel, direct)
    numpy_path = lookup_temperatures(*args, zbuf, backend="numpy")
    np.testing.assert_allclose(texel[2], numpy_path.temperature_k, rtol=0, atol=1e-6, equal_nan=True)
    np.testing.assert_array_equal(texel[3], numpy_path.occluded)
    assert texel[3].sum() > 100 and np.isfinite(texel[2]).sum() > 1000


@pytest.mark.parametrize("backend", ["kernels", "numpy"])
def test_float32_points_read_as_their_float64_values(rng: np.random.Generator, backend: str) -> None:
    camera = PinholeCamera(lens_intrinsics("smokebot"))
    T = random_rig(rng)
    points32 = random_cloud(rng, 20_000).astype(np.float32)
    image, zbuf = _frame(rng, camera.width, camera.height)
    narrow = lookup_temperatures(points32, image, camera, T, zbuf, backend=backend)  # type: ignore[arg-type]
    wide = lookup_temperatures(points32.astype(np.float64), image, camera, T, zbuf, backend=backend)  # type: ignore[arg-type]
    for a, b in ((narrow.temperature_k, wide.temperature_k), (narrow.uv, wide.uv)):
        assert a.dtype == np.float64
        np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(narrow.occluded, wide.occluded)
    np.testing.assert_array_equal(narrow.in_image, wide.in_image)
    assert narrow.occluded.sum() > 100 and np.isfinite(narrow.temperature_k).sum() > 1000
    with pytest.raises(ValueError, match=r"\(N, 3\)"):
        lookup_temperatures(points32[:, :2], image, camera, T, zbuf)


@pytest.mark.parametrize("backend", ["kernels", "numpy"])
def test_outputs_written_into_reused_arrays(rng: np.random.Generator, backend: Backend) -> None:
    camera = PinholeCamera(lens_intrinsics("smokebot"))
    T = random_rig(rng)
    image, zbuf = _frame(rng, camera.width, camera.height)
    n = 5000
    out = (np.empty((n, 2)), np.empty(n, np.int8), np.empty(n), np.empty(n, bool))
    for _ in range(2):  # the second cloud overwrites everything the first one wrote
        points = random_cloud(rng, n)
        fresh = map_points(points, camera, T, image, zbuf, None, backend)
        written = map_points(points, camera, T, image, zbuf, None, backend, out=out)
        assert all(a is b for a, b in zip(written, out, strict=True))
        _assert_same(written, fresh)
        assert np.isfinite(fresh[2]).sum() > 200
    bad: Any = (np.empty((n, 2)), np.empty(n, np.int8), np.empty(n, np.float32), np.empty(n, bool))
    with pytest.raises(
        ValueError, match=r"out temperature_k must be a \(5000,\) float64 array, got \(5000,\) float32"
    ):
        map_points(points, camera, T, image, zbuf, None, backend, out=bad)
    with pytest.raises(ValueError, match=r"out uv must be a \(4999, 2\) float64 array, got \(5000, 2\)"):
        map_points(points[1:], camera, T, image, zbuf, None, backend, out=out)
    strided = (np.empty((n, 4))[:, :2], *out[1:])
    with pytest.raises(ValueError, match="C-contiguous"):
        map_points(points, camera, T, image, zbuf, None, backend, out=strided)


def test_kernels_refuse_an_image_of_another_size_than_the_camera(rng: np.random.Generator) -> None:
    """The footprints index the image by the camera's size: a smaller image must not be read past its end."""
    camera = PinholeCamera(lens_intrinsics("smokebot"))
    image, zbuf = _frame(rng, camera.width // 2, camera.height // 2)
    for texels in (False, True):
        with pytest.raises(ValueError, match="camera's size"):
            map_points(
                random_cloud(rng, 100), camera, random_rig(rng), image, zbuf, None, "kernels", texels=texels
            )
