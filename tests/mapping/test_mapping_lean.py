"""The lean per-point path (float32, temperature + code only) against the float64 path it approximates."""

from __future__ import annotations

import numpy as np
import numpy.typing as npt
import pytest

from thermomap.camera import CameraModel, FisheyeCamera, Intrinsics, PinholeCamera
from thermomap.geometry import Transform
from thermomap.mapping import OcclusionConfig, lookup_temperatures, lookup_temperatures_lean, scan_depth_image
from thermomap.mapping._kernels import lean, per_point
from thermomap.mapping.backends import (
    LEAN_CODES,
    Backend,
    _camera_vector,
    lean_codes,
    lean_frame,
    map_points,
    map_points_lean,
)
from thermomap.sim.rig import lens_intrinsics
from thermomap.testing.parallax_room import ParallaxCase, random_cloud, random_rig

Array = npt.NDArray[np.float64]
CONFIGS = (OcclusionConfig(), OcclusionConfig(footprint="nearest", relative_tolerance=0.1))
# Measured (float32 vs float64 path, 10⁶ points each): at most 1.04e-3 K on three room draws, 8.3e-4 K on
# the random frames; at most 2 codes in 10⁶ differ (border / depth-tolerance ties). Bounds with margin:
MAX_DIFF_K = 2e-3
MAX_CODE_FRACTION = 1e-4
OK = LEAN_CODES["ok"]


RNG_SEED = 11  # seeds the rng fixture of tests/conftest.py


def _frame(rng: np.random.Generator, width: int, height: int) -> tuple[Array, Array]:
    """Kelvin image with NaN pixels (scattered and a half row) and a z-buffer at 2.5 m over ~30 % of it."""
    image = rng.normal(300.0, 2.0, (height, width))
    image[rng.integers(0, height, 40), rng.integers(0, width, 40)] = np.nan
    image[height // 3, : width // 2] = np.nan
    zbuf = np.where(rng.random((height, width)) < 0.3, 0.4, 0.0)
    return image, zbuf


def _compare(
    lean: tuple[npt.NDArray[np.float32], npt.NDArray[np.uint8]],
    wide: tuple[Array, npt.NDArray[np.int8], Array, npt.NDArray[np.bool_]],
) -> tuple[float, int]:
    """Largest temperature difference where both are ok, and how many codes differ."""
    temperature, code = lean
    expected_code = lean_codes(wide[1], wide[3], wide[2])
    np.testing.assert_array_equal(np.isnan(temperature), code != OK)  # NaN exactly where not ok
    both = (code == OK) & (expected_code == OK)
    diff = float(np.max(np.abs(temperature[both].astype(np.float64) - wide[2][both]), initial=0.0))
    return diff, int(np.count_nonzero(code != expected_code))


def test_lean_matches_float64_path_on_the_room(parallax_case: ParallaxCase, rng: np.random.Generator) -> None:
    case = parallax_case
    zbuf = scan_depth_image(case.points_lidar, case.frame_k, case.camera, case.T_cam_lidar, ring=case.ring)
    source = case.points_lidar[case.in_image]
    dense = source[np.sort(rng.integers(0, source.shape[0], 200_000))] + rng.normal(0.0, 0.01, (200_000, 3))
    points = np.concatenate([case.points_lidar, dense])  # the whole scan (behind, outside) + the view
    frame = lean_frame(case.frame_k, zbuf, None)
    wide = map_points(points, case.camera, case.T_cam_lidar, case.frame_k, zbuf, None)
    lean = map_points_lean(points, case.camera, case.T_cam_lidar, frame)
    diff, differing = _compare(lean, wide)
    assert diff < MAX_DIFF_K
    assert differing <= MAX_CODE_FRACTION * points.shape[0]
    code = lean[1]
    for name in ("ok", "outside", "behind", "occluded"):  # the room exercises every geometric outcome
        assert np.any(code == LEAN_CODES[name]), name


@pytest.mark.parametrize("config", CONFIGS, ids=["bilinear", "nearest"])
def test_lean_matches_float64_path_on_random_frames(
    rng: np.random.Generator, config: OcclusionConfig
) -> None:
    camera = PinholeCamera(lens_intrinsics("smokebot"))
    image, zbuf = _frame(rng, camera.width, camera.height)
    points = random_cloud(rng, 100_000, inf_rows=2)
    T = random_rig(rng)
    wide = map_points(points, camera, T, image, zbuf, config)
    lean = map_points_lean(points, camera, T, lean_frame(image, zbuf, config))
    diff, differing = _compare(lean, wide)
    assert diff < MAX_DIFF_K
    assert differing <= MAX_CODE_FRACTION * points.shape[0]
    for name in LEAN_CODES:  # invalid rows, NaN pixels and the z-buffer give every code here
        assert np.any(lean[1] == LEAN_CODES[name]), name


def test_lean_without_depth_test_never_occludes(rng: np.random.Generator) -> None:
    camera = PinholeCamera(lens_intrinsics("smokebot"))
    image, _ = _frame(rng, camera.width, camera.height)
    points, T = random_cloud(rng, 20_000, inf_rows=2), random_rig(rng)
    temperature, code = map_points_lean(points, camera, T, lean_frame(image, None, None))
    wide = map_points(points, camera, T, image, None, None)
    assert not np.any(code == LEAN_CODES["occluded"])
    diff, differing = _compare((temperature, code), wide)
    assert diff < MAX_DIFF_K and differing <= MAX_CODE_FRACTION * points.shape[0]


def test_float32_points_give_their_float64_values_results(rng: np.random.Generator) -> None:
    camera = PinholeCamera(lens_intrinsics("smokebot"))
    image, zbuf = _frame(rng, camera.width, camera.height)
    points32 = random_cloud(rng, 30_000, inf_rows=2).astype(np.float32)
    T, frame = random_rig(rng), lean_frame(image, zbuf, None)
    narrow = map_points_lean(points32, camera, T, frame)
    widened = map_points_lean(points32.astype(np.float64), camera, T, frame)
    np.testing.assert_array_equal(narrow[0], widened[0])
    np.testing.assert_array_equal(narrow[1], widened[1])


def test_known_codes_and_a_uniform_image() -> None:
    """Points ahead read a uniform 300 K image; behind, off to the side and non-finite get their codes."""
    camera = PinholeCamera(
        Intrinsics("pinhole", np.array([[400.0, 0, 320], [0, 400, 240], [0, 0, 1]]), np.zeros(5), 640, 480)
    )
    T = Transform(np.eye(3), np.zeros(3))
    points = np.array(
        [
            [0.0, 0.0, 2.0],
            [0.3, -0.2, 5.0],
            [0.0, 0.0, -1.0],
            [50.0, 0.0, 1.0],
            [np.nan, 0.0, 1.0],
            [1e39, 0.0, 1.0],
        ]
    )
    image = np.full((480, 640), 300.0)
    temperature, code = map_points_lean(points, camera, T, lean_frame(image, None, None))
    names = ["ok", "ok", "behind", "outside", "invalid", "invalid"]  # 1e39 m is beyond the float32 range
    np.testing.assert_array_equal(code, [LEAN_CODES[n] for n in names])
    np.testing.assert_allclose(temperature[:2], 300.0, atol=1e-4)
    assert np.all(np.isnan(temperature[2:]))


def test_fallbacks_round_the_float64_results(rng: np.random.Generator) -> None:
    """Fisheye cameras and the NumPy backend take the float64 path: its results rounded, its codes."""
    points, T = random_cloud(rng, 5_000, inf_rows=2), random_rig(rng)
    fisheye = FisheyeCamera(lens_intrinsics("fisheye"))
    pinhole = PinholeCamera(lens_intrinsics("smokebot"))
    cases: tuple[tuple[CameraModel, Backend], ...] = ((fisheye, "auto"), (pinhole, "numpy"))
    for camera, backend in cases:
        image, zbuf = _frame(rng, camera.width, camera.height)
        _, status, wide, occluded = map_points(points, camera, T, image, zbuf, None, backend)
        temperature, code = map_points_lean(points, camera, T, lean_frame(image, zbuf, None), backend)
        np.testing.assert_array_equal(temperature, wide.astype(np.float32))
        np.testing.assert_array_equal(code, lean_codes(status, occluded, wide))


def test_out_arrays_are_reused_and_checked(rng: np.random.Generator) -> None:
    camera = PinholeCamera(lens_intrinsics("smokebot"))
    image, zbuf = _frame(rng, camera.width, camera.height)
    points, T, frame = random_cloud(rng, 3_000, inf_rows=2), random_rig(rng), lean_frame(image, zbuf, None)
    out = (np.full(3_000, -1.0, np.float32), np.full(3_000, 99, np.uint8))
    returned = map_points_lean(points, camera, T, frame, out=out)
    assert returned[0] is out[0] and returned[1] is out[1]
    fresh = map_points_lean(points, camera, T, frame)
    np.testing.assert_array_equal(out[0], fresh[0])
    np.testing.assert_array_equal(out[1], fresh[1])
    with pytest.raises(ValueError, match="float32"):
        map_points_lean(points, camera, T, frame, out=(np.empty(3_000), out[1]))  # type: ignore[arg-type]
    with pytest.raises(ValueError, match=r"\(3000,\)"):
        map_points_lean(points, camera, T, frame, out=(out[0][:10], out[1]))
    with pytest.raises(ValueError, match=r"\(N, 3\)"):
        map_points_lean(points[:, :2], camera, T, frame)
    with pytest.raises(ValueError, match="camera's size"):
        map_points_lean(points, camera, T, lean_frame(image[:-1], None, None))
    with pytest.raises(ValueError, match="shape"):
        lean_frame(image, zbuf[:-1], None)


def test_lookup_temperatures_lean_is_the_lean_pass_of_lookup_temperatures(
    parallax_case: ParallaxCase, rng: np.random.Generator
) -> None:
    case = parallax_case
    zbuf = scan_depth_image(case.points_lidar, case.frame_k, case.camera, case.T_cam_lidar, ring=case.ring)
    points32 = case.points_lidar.astype(np.float32)
    temperature, code = lookup_temperatures_lean(points32, case.frame_k, case.camera, case.T_cam_lidar, zbuf)
    direct = map_points_lean(points32, case.camera, case.T_cam_lidar, lean_frame(case.frame_k, zbuf, None))
    np.testing.assert_array_equal(temperature, direct[0])
    np.testing.assert_array_equal(code, direct[1])
    full = lookup_temperatures(points32, case.frame_k, case.camera, case.T_cam_lidar, zbuf)
    np.testing.assert_array_equal(code == OK, np.isfinite(full.temperature_k))  # the room: no code differs
    shown = code == OK
    assert np.max(np.abs(temperature[shown] - full.temperature_k[shown])) < MAX_DIFF_K
    with pytest.raises(ValueError):
        lookup_temperatures_lean(points32, case.frame_k[:-1], case.camera, case.T_cam_lidar)


def test_lean_codes_of_the_float64_outcomes() -> None:
    status = np.array(
        [
            per_point.STATUS_INVALID,
            per_point.STATUS_BEHIND,
            per_point.STATUS_OUTSIDE_FOV,
            per_point.STATUS_OUTSIDE_IMAGE,
        ]
        + [per_point.STATUS_IN_IMAGE] * 3,
        dtype=np.int8,
    )
    occluded = np.array([False] * 4 + [True, False, False])
    temperature = np.array([np.nan] * 5 + [np.nan, 301.0])
    expected = ["invalid", "behind", "outside", "outside", "occluded", "no_data", "ok"]
    np.testing.assert_array_equal(
        lean_codes(status, occluded, temperature), [LEAN_CODES[n] for n in expected]
    )


def test_lean_kernel_as_plain_python_agrees_with_its_compiled_form(rng: np.random.Generator) -> None:
    """What runs without numba: the same block loop, uncompiled (a small camera, several blocks)."""
    K = np.array([[60.0, 0.0, 40.5], [0.0, 61.0, 29.5], [0.0, 0.0, 1.0]])
    camera = PinholeCamera(Intrinsics("pinhole", K, np.array([-0.1, 0.02, 0.001, -0.001, 0.0]), 80, 60))
    points, T = random_cloud(rng, 2 * lean.LEAN_BLOCK + 77, inf_rows=2), random_rig(rng)
    image, zbuf = _frame(rng, 80, 60)
    n = points.shape[0]
    for config in CONFIGS:
        frame = lean_frame(image, zbuf, config)
        compiled = map_points_lean(points, camera, T, frame)
        plain = (np.empty(n, np.float32), np.empty(n, np.uint8))
        kernel = getattr(lean.map_points_lean_kernel, "py_func", lean.map_points_lean_kernel)
        kernel(
            _camera_vector(camera, T).astype(np.float32), points, frame.image_f32, frame.depth_f32,
            (True, config.footprint == "nearest", float(config.tolerance_m(0.0)), config.relative_tolerance),
            *plain,
        )  # fmt: skip
        np.testing.assert_array_equal(plain[0], compiled[0])
        np.testing.assert_array_equal(plain[1], compiled[1])
        assert np.count_nonzero(compiled[1] == OK) > 100  # 173 (bilinear) and 350 (nearest) of 1101
