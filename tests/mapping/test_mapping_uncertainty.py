"""Per-point temperature σ against the truth of a simulated room, with calibrations drawn from their covariance.

Every case maps the room's scan with extrinsics drawn from the stated covariance (the truth moved by a
draw), so the errors are what the σ promises; the RMS of error/σ pools every point of every draw.
The main configuration is the smokebot lens (640×480, strong distortion); the second a 320×240 lens with
another covariance and other rigs.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest

from thermomap.camera import CameraModel, PinholeCamera
from thermomap.geometry import Transform, so3_exp
from thermomap.mapping import VoxelMap, map_temperatures
from thermomap.mapping.uncertainty import UncertaintyModel, pixel_covariance, temperature_sigma
from thermomap.sim.rig import lens_intrinsics, random_T_cam_lidar
from thermomap.testing.parallax_room import make_case, parallax_scene, small_camera

DRAWS = 3


@dataclass
class Pooled:
    z: np.ndarray  # error / σ of every mapped point of every draw
    top_flagged: float  # fraction of the 2 % largest errors (per draw) that are flagged, pooled
    flagged: float  # fraction of the mapped points flagged


def _covariance(rot_deg: float, trans_mm: float) -> np.ndarray:
    return np.diag([np.radians(rot_deg) ** 2] * 3 + [(trans_mm / 1000.0) ** 2] * 3)


def _pool(camera: CameraModel, seeds: tuple[int, ...], C: np.ndarray) -> Pooled:
    zs, top, flagged = [], [], []
    for seed in seeds:
        rng = np.random.default_rng(seed)
        T = random_T_cam_lidar(rng)
        case = make_case(rng, parallax_scene(), camera, T)
        for _ in range(DRAWS):
            d = rng.multivariate_normal(np.zeros(6), C)
            # the estimate the covariance describes: R_true = exp(ω) R, t_true = t + δt
            estimate = Transform(so3_exp(-d[:3]) @ T.R, T.t - d[3:])
            result = map_temperatures(case.points_lidar, case.frame_k, camera, estimate, ring=case.ring)
            mapped = np.isfinite(result.temperature_k)
            u = temperature_sigma(
                case.points_lidar, result.uv, case.frame_k, camera, estimate, C, mapped=mapped
            )
            assert np.isfinite(u.sigma_k[mapped]).all() and np.isnan(u.sigma_k[~mapped]).all()
            err = np.abs(result.temperature_k - case.truth_k)[mapped]
            zs.append(err / u.sigma_k[mapped])
            big = err >= np.quantile(err, 0.98)
            top.append(u.flagged[mapped][big])
            flagged.append(u.flagged[mapped])
    return Pooled(
        np.concatenate(zs), float(np.concatenate(top).mean()), float(np.concatenate(flagged).mean())
    )


@pytest.fixture(scope="module")
def main_config() -> Pooled:
    return _pool(PinholeCamera(lens_intrinsics("smokebot")), (100, 101), _covariance(0.1, 3.0))


@pytest.fixture(scope="module")
def second_config() -> Pooled:
    return _pool(small_camera(), (7, 8), _covariance(0.2, 6.0))


@pytest.mark.parametrize("config", ["main_config", "second_config"])
def test_error_over_sigma_is_near_one(config: str, request: pytest.FixtureRequest) -> None:
    pooled: Pooled = request.getfixturevalue(config)
    rms = float(np.sqrt(np.mean(pooled.z**2)))
    assert 0.7 <= rms <= 1.5, rms
    assert np.mean(pooled.z > 3.0) < 0.01  # few points beyond 3 σ


@pytest.mark.parametrize("config", ["main_config", "second_config"])
def test_largest_errors_are_flagged(config: str, request: pytest.FixtureRequest) -> None:
    pooled: Pooled = request.getfixturevalue(config)
    assert pooled.top_flagged >= 0.8, pooled.top_flagged
    # the flag is not on everything (this room is full of depth edges: pillar, pipe, person, crate)
    assert pooled.flagged <= 0.35, pooled.flagged


def test_pixel_covariance_matches_monte_carlo(rng: np.random.Generator) -> None:
    """The linearised pixel covariance of the extrinsic against the spread of projections of drawn extrinsics."""
    camera = PinholeCamera(lens_intrinsics("smokebot"))
    T = random_T_cam_lidar(rng)
    points = T.inverse().apply(np.column_stack([rng.uniform(-1, 1, (50, 2)), rng.uniform(2.0, 6.0, 50)]))
    C = _covariance(0.2, 5.0)
    model = UncertaintyModel(range_sigma_m=0.0, blur_px=0.0)
    S = pixel_covariance(points, camera, T, C, model) - np.eye(2) / 12.0
    draws = rng.multivariate_normal(np.zeros(6), C, size=2000)
    uv = np.stack([camera.project(Transform(so3_exp(d[:3]), d[3:]).apply(T.apply(points)))[0] for d in draws])
    empirical = np.einsum("kni,knj->nij", uv - uv.mean(0), uv - uv.mean(0)) / (len(draws) - 1)
    # 2000 draws estimate a variance to ~3 % and a correlation to ~0.02
    np.testing.assert_allclose(np.sqrt(S[:, [0, 1], [0, 1]]), np.sqrt(empirical[:, [0, 1], [0, 1]]), rtol=0.1)
    corr = S[:, 0, 1] / np.sqrt(S[:, 0, 0] * S[:, 1, 1])
    corr_mc = empirical[:, 0, 1] / np.sqrt(empirical[:, 0, 0] * empirical[:, 1, 1])
    np.testing.assert_allclose(corr, corr_mc, atol=0.1)


def test_range_noise_moves_the_pixel_by_the_parallax(rng: np.random.Generator) -> None:
    """A point straight ahead of a LiDAR 10 cm below the camera: range noise σ_r moves it f·b·σ_r / z²."""
    camera = PinholeCamera(lens_intrinsics("smokebot"))
    T = Transform(np.array([[0.0, -1, 0], [0, 0, -1], [1, 0, 0]]), np.array([0.0, 0.1, 0.0]))
    points = np.array([[2.0, 0.0, 0.0], [4.0, 0.0, 0.0]])
    model = UncertaintyModel(range_sigma_m=0.02, blur_px=0.0)
    S = pixel_covariance(points, camera, T, None, model) - np.eye(2) / 12.0
    fy = camera.intrinsics.K[1, 1]
    expected = fy * 0.1 * 0.02 / np.array([2.0, 4.0]) ** 2
    np.testing.assert_allclose(np.sqrt(S[:, 1, 1]), expected, rtol=0.05)
    assert np.all(S[:, 0, 0] < 1e-6)


def test_fused_sigma_is_the_weighted_rms_of_the_views() -> None:
    vmap = VoxelMap(voxel_m=1.0)
    points = [[0.2, 0.2, 0.2], [0.4, 0.3, 0.1], [3.5, 0.5, 0.5]]
    vmap.add(points, [300.0, 301.0, 310.0], [1.0, 3.0, 1.0], [0.1, 0.3, np.nan])
    vmap.add([[0.5, 0.5, 0.5]], [300.5], [2.0], [0.2])
    fused = vmap.finalize()
    expected = np.sqrt((1 * 0.1**2 + 3 * 0.3**2 + 2 * 0.2**2) / 6.0)
    np.testing.assert_allclose(fused.sigma_k[0], expected, rtol=1e-9)
    assert np.isnan(fused.sigma_k[1])  # the voxel whose only view carried no σ
