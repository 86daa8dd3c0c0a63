from __future__ import annotations

import numpy as np
import numpy.typing as npt
import pytest

from thermomap.camera import CameraModel, FisheyeCamera, Intrinsics, PinholeCamera
from thermomap.errors import InputError
from thermomap.geometry import Transform, so3_exp
from thermomap.mapping import (
    COUNT_KEYS,
    lookup_temperatures,
    map_temperatures,
    sample_bilinear,
    scan_depth_image,
)
from thermomap.sim.rig import lens_intrinsics
from thermomap.testing.parallax_room import ParallaxCase
from thermomap.types import ThermalFrame

Array = npt.NDArray[np.float64]
R_CAM_LIDAR = np.array([[0.0, -1.0, 0.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0]])


RNG_SEED = 4242  # seeds the rng fixture of tests/conftest.py


def _rig(rng: np.random.Generator) -> Transform:
    """LiDAR → camera: the nominal mounting turned by a few degrees, camera ~10 cm above."""
    return Transform(so3_exp(np.deg2rad(2.0) * rng.normal(size=3)) @ R_CAM_LIDAR, [0.01, 0.1, -0.03])


def _affine_image(camera: CameraModel, a: float = 0.05, b: float = -0.03, c: float = 300.0) -> Array:
    v, u = np.mgrid[0 : camera.height, 0 : camera.width].astype(np.float64)
    return a * u + b * v + c


def _points_in_view(rng: np.random.Generator, n: int, T_cam_lidar: Transform, spread: float) -> Array:
    """LiDAR-frame points spread about the camera's optical axis, 1-8 m away."""
    z = rng.uniform(1.0, 8.0, n)
    cam = np.column_stack([rng.uniform(-spread, spread, n) * z, rng.uniform(-spread, spread, n) * z, z])
    return T_cam_lidar.inverse().apply(cam)


@pytest.mark.parametrize("lens", ["smokebot", "fisheye"])
def test_bilinear_lookup_reads_an_affine_image_exactly(rng: np.random.Generator, lens: str) -> None:
    """Bilinear interpolation reproduces an affine image, so every temperature pins down its (u, v)."""
    intrinsics = lens_intrinsics(lens)  # type: ignore[arg-type]
    camera: CameraModel = PinholeCamera(intrinsics) if lens == "smokebot" else FisheyeCamera(intrinsics)
    T = _rig(rng)
    points = _points_in_view(rng, 5000, T, 0.5 if lens == "smokebot" else 1.5)
    result = map_temperatures(points, _affine_image(camera), camera, T, occlusion=False)
    uv, valid = camera.project(T.apply(points))
    inside = valid & camera.in_image(uv)
    assert inside.sum() > 2000 and (~inside).sum() > 100
    np.testing.assert_array_equal(result.in_image, inside)
    expected = 0.05 * uv[:, 0] - 0.03 * uv[:, 1] + 300.0
    # between the outermost pixel centres (the border half-pixel takes the border value)
    interior = inside & camera.in_image(uv, margin_px=0.5)
    np.testing.assert_allclose(result.temperature_k[interior], expected[interior], rtol=0, atol=1e-9)
    assert np.isnan(result.temperature_k[~inside]).all()
    np.testing.assert_allclose(result.uv[valid], uv[valid], rtol=0, atol=1e-9)


def test_sample_bilinear_by_hand_borders_and_nan() -> None:
    image = np.array([[0.0, 10.0, 20.0], [30.0, 40.0, np.nan]])
    uv = np.array([[0.5, 0.5], [-0.5, -0.5], [2.4, 0.0], [0.25, 1.4], [1.5, 0.5], [np.nan, 0.0]])
    got = sample_bilinear(image, uv)
    np.testing.assert_allclose(got[:4], [20.0, 0.0, 20.0, 32.5])
    assert np.isnan(got[4]) and np.isnan(got[5])  # touches the NaN pixel; NaN position


def test_counts_and_masks_by_reason() -> None:
    seed = lens_intrinsics("smokebot")
    camera = PinholeCamera(Intrinsics("pinhole", seed.K, [-0.3, 0.0, 0.0, 0.0, 0.0], 640, 480))
    T = Transform(R_CAM_LIDAR, [0.0, 0.0, 0.0])  # camera at the LiDAR origin, looking along +x
    r_max = camera.max_normalised_radius
    points = np.array(
        [
            [2.0, 0.0, 0.0],  # centre: mapped
            [np.nan, 0.0, 0.0],  # invalid
            [-2.0, 0.0, 0.0],  # behind the camera
            [1.0, -1.05 * r_max, 0.0],  # in front, beyond the lens' valid field of view
            [2.0, -1.2, 0.0],  # valid projection, right of the image
            [3.0, 0.3, 0.2],  # mapped, but the frame has no data there
        ]
    )
    uv, ok = camera.project(T.apply(points))
    assert ok[4] and not camera.in_image(uv[4:5])[0] and not ok[3]
    frame = np.full((480, 640), 301.0)
    col, row = np.rint(uv[5]).astype(int)
    frame[row - 1 : row + 2, col - 1 : col + 2] = np.nan
    result = map_temperatures(points, frame, camera, T, occlusion=False)
    assert result.counts == {
        "total": 6,
        "invalid": 1,
        "behind_camera": 1,
        "outside_fov": 1,
        "outside_image": 1,
        "occluded": 0,
        "no_data": 1,
        "mapped": 1,
    }
    assert tuple(result.counts) == COUNT_KEYS
    assert sum(v for k, v in result.counts.items() if k != "total") == result.counts["total"]
    np.testing.assert_array_equal(result.in_image, [True, False, False, False, False, True])
    np.testing.assert_array_equal(result.visible, result.in_image)
    np.testing.assert_allclose(result.temperature_k[0], 301.0)
    assert np.isnan(result.temperature_k[1:]).all()
    assert np.isnan(result.uv[[1, 2, 3]]).all() and np.isfinite(result.uv[[0, 4, 5]]).all()
    np.testing.assert_allclose(result.range_m[[0, 2]], [2.0, 2.0])
    assert len(result) == 6


def test_frames_of_every_radiometric_kind_give_the_same_temperatures(rng: np.random.Generator) -> None:
    camera = PinholeCamera(lens_intrinsics("mild"))
    T = _rig(rng)
    points = _points_in_view(rng, 500, T, 0.3)
    kelvin = np.round(_affine_image(camera), 2)
    counts = np.rint(kelvin / 0.01).astype(np.uint16)
    as_array = map_temperatures(points, kelvin, camera, T, occlusion=False)
    mono16 = map_temperatures(points, ThermalFrame(counts, "mono16"), camera, T.matrix, occlusion=False)
    float32 = ThermalFrame(kelvin.astype(np.float32), "32FC1")
    as_32fc1 = map_temperatures(points, float32, camera, T, occlusion=False)
    np.testing.assert_allclose(mono16.temperature_k, as_array.temperature_k, atol=1e-9, equal_nan=True)
    np.testing.assert_allclose(as_32fc1.temperature_k, as_array.temperature_k, atol=1e-4, equal_nan=True)


def test_bad_inputs_are_refused(rng: np.random.Generator) -> None:
    camera = PinholeCamera(lens_intrinsics("smokebot"))
    T = _rig(rng)
    points = _points_in_view(rng, 10, T, 0.3)
    frame = np.full((480, 640), 300.0)
    with pytest.raises(InputError, match="not radiometric"):
        map_temperatures(points, ThermalFrame(np.zeros((480, 640), np.uint8), "mono8"), camera, T)
    with pytest.raises(ValueError, match=r"\(480, 640\)"):
        map_temperatures(points, np.zeros((240, 320)), camera, T)
    with pytest.raises(ValueError, match=r"\(N, 3\)"):
        map_temperatures(points[:, :2], frame, camera, T)
    with pytest.raises(ValueError, match=r"ring must have shape \(10,\)"):
        map_temperatures(points, frame, camera, T, ring=np.zeros(9, int))
    with pytest.raises(ValueError, match="whole numbers"):
        map_temperatures(points, frame, camera, T, ring=np.full(10, 0.5))
    with pytest.raises(ValueError, match="occlusion must be"):
        map_temperatures(points, frame, camera, T, occlusion="yes")  # type: ignore[arg-type]
    scaled = np.eye(4)
    scaled[:3, :3] *= 2.0
    with pytest.raises(ValueError, match=r"orthonormal|rotation"):
        map_temperatures(points, frame, camera, scaled)


def test_scan_depth_image_and_lookup_reproduce_map_temperatures(parallax_case: ParallaxCase) -> None:
    """The two public halves of the path: the scan's z-buffer, then a one-pass lookup of any points."""
    case = parallax_case
    args = (case.points_lidar, case.frame_k, case.camera, case.T_cam_lidar)
    whole = map_temperatures(*args, ring=case.ring)
    zbuf = scan_depth_image(*args, ring=case.ring)
    assert zbuf.shape == (480, 640) and (zbuf > 0).mean() > 0.5 and zbuf.max() < 1.0 / 0.3
    for backend in ("numpy", "kernels"):
        looked = lookup_temperatures(*args, zbuf, backend=backend)  # type: ignore[arg-type]
        np.testing.assert_allclose(looked.temperature_k, whole.temperature_k, atol=1e-9, equal_nan=True)
        np.testing.assert_array_equal(looked.occluded, whole.occluded)
        np.testing.assert_array_equal(looked.in_image, whole.in_image)
    without = lookup_temperatures(*args)  # no z-buffer: the naive projection
    assert not without.occluded.any() and np.isfinite(without.temperature_k[case.hidden]).all()
    with pytest.raises(ValueError, match=r"inv_depth must have shape \(480, 640\)"):
        lookup_temperatures(*args, np.zeros((10, 10)))
