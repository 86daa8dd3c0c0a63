from __future__ import annotations

import numpy as np
import numpy.typing as npt
import pytest

from thermomap.geometry import Transform, so3_exp
from thermomap.mapping import map_temperatures
from thermomap.mapping.fusion import VoxelMap, observation_weights
from thermomap.sim.rig import random_T_cam_lidar
from thermomap.testing.parallax_room import make_case, parallax_scene, small_camera

Array = npt.NDArray[np.float64]


RNG_SEED = 11  # seeds the rng fixture of tests/conftest.py


def _observations(rng: np.random.Generator, n: int, voxels: int = 12) -> tuple[Array, Array, Array, Array]:
    """Points in a few 0.1 m voxels, temperatures at 0.01 K, weights; and each point's voxel index."""
    which = rng.integers(0, voxels, n)
    corner = rng.integers(-30, 30, size=(voxels, 3)) * 0.1
    points = corner[which] + rng.uniform(0.001, 0.099, size=(n, 3))
    temperature = np.round(rng.normal(300.0 + which, 0.5 + 0.1 * which), 2)
    weights = rng.uniform(0.05, 1.0, n)
    return points, temperature, weights, which.astype(np.float64)


def _weighted_median(values: Array, weights: Array) -> float:
    order = np.argsort(values, kind="stable")
    cum = np.cumsum(weights[order])
    return float(values[order][np.searchsorted(cum, 0.5 * cum[-1] * (1 - 1e-9))])


def test_median_count_and_spread_match_a_per_voxel_computation(rng: np.random.Generator) -> None:
    points, temperature, weights, which = _observations(rng, 12_000)
    vmap = VoxelMap(voxel_m=0.1)
    vmap.add(points, temperature, weights)
    fused = vmap.finalize()
    assert len(fused) == 12 and vmap.n_observations == 12_000
    for centre, t, count, spread in zip(*fused, strict=True):
        mine = np.all(np.abs(points - centre) < 0.05, axis=1)
        assert count == mine.sum()
        assert t == pytest.approx(_weighted_median(temperature[mine], weights[mine]), abs=1e-9)
        mad = _weighted_median(np.abs(temperature[mine] - t), weights[mine])
        assert spread == pytest.approx(1.4826 * mad, abs=1e-9)
        sigma = 0.5 + 0.1 * which[mine][0]
        assert spread == pytest.approx(sigma, rel=0.1)  # a robust standard deviation


def test_merging_in_chunks_changes_nothing_and_memory_stays_bounded(rng: np.random.Generator) -> None:
    points, temperature, weights, _ = _observations(rng, 2000)
    whole = VoxelMap(voxel_m=0.1, method="trimmed_mean")
    whole.add(points, temperature, weights)
    chunked = VoxelMap(voxel_m=0.1, method="trimmed_mean", compact_every=100)
    for part in np.array_split(np.arange(2000), 37):
        chunked.add(points[part], temperature[part], weights[part])
    for a, b in zip(whole.finalize(), chunked.finalize(), strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-12)
    bins = chunked.n_bins
    for _ in range(5):  # the same observations again: histograms grow in weight, not in size
        chunked.add(points, temperature, weights)
    chunked.finalize()
    assert chunked.n_bins == bins and chunked.n_observations == 6 * 2000


def test_robust_fusion_ignores_outliers(rng: np.random.Generator) -> None:
    good = rng.normal(300.0, 0.1, 200)
    bad = np.full(20, 350.0)  # e.g. a warm hand in front of the wall in a few frames
    points = np.full((220, 3), 0.02)
    t = np.concatenate([good, bad])
    for method in ("median", "trimmed_mean"):
        vmap = VoxelMap(voxel_m=0.05, method=method)  # type: ignore[arg-type]
        vmap.add(points, t)
        fused = vmap.finalize()
        assert abs(fused.temperature_k[0] - 300.0) < 0.05, method
        np.testing.assert_allclose(fused.centres, [[0.025, 0.025, 0.025]])
    assert t.mean() > 304.0  # what a plain mean would give


def test_skipped_observations_and_bad_inputs() -> None:
    vmap = VoxelMap(voxel_m=0.5)
    empty = vmap.finalize()
    assert len(empty) == 0 and empty.centres.shape == (0, 3)
    vmap.add(
        [[0.1, 0.1, 0.1], [np.nan, 0.0, 0.0], [0.2, 0.2, 0.2], [0.3, 0.3, 0.3]],
        [300.0, 301.0, np.nan, 302.0],
        [1.0, 1.0, 1.0, 0.0],
    )
    assert vmap.n_observations == 1
    with pytest.raises(ValueError, match=">= 0"):
        vmap.add([[0.0, 0.0, 0.0]], [300.0], [-1.0])
    with pytest.raises(ValueError, match=r"temperature_k must have shape \(2,\)"):
        vmap.add(np.zeros((2, 3)), [300.0])
    with pytest.raises(ValueError, match="voxels"):
        VoxelMap(voxel_m=0.001).add([[5000.0, 0.0, 0.0]], [300.0])
    with pytest.raises(ValueError, match="voxel_m"):
        VoxelMap(voxel_m=0.0)
    with pytest.raises(ValueError, match="method"):
        VoxelMap(method="mean")  # type: ignore[arg-type]


def test_observation_weights() -> None:
    w = observation_weights([1.0, 5.0, 10.0, 5.0, 5.0, 5.0, np.nan], [1.0, 1.0, 1.0, 0.5, 0.2, np.nan, 1.0])
    np.testing.assert_allclose(w[:3], [1.0 / 1.04, 0.5, 0.2])  # 1 / (1 + (r / 5 m)²)
    assert w[3] == pytest.approx(0.25)
    assert w[4] == 0.0  # 78° from the normal: beyond 75°
    assert w[5] == pytest.approx(0.25)  # unknown normal: cos taken as 0.5
    assert w[6] == 0.0
    with pytest.raises(ValueError, match="cos_incidence"):
        observation_weights([1.0], [1.0, 1.0])


def test_frames_from_several_poses_fuse_to_the_true_temperatures(rng: np.random.Generator) -> None:
    """Four rig poses around the room; each voxel's fused value against its observations' truth."""
    scene = parallax_scene()
    camera = small_camera()
    T_cam_lidar = random_T_cam_lidar(rng)
    fused_map = VoxelMap(voxel_m=0.1)
    truth_map = VoxelMap(voxel_m=0.1)
    # x, y (m), yaw (°); not nearer the pipe, which would leave the LiDAR's view while the camera sees it
    poses = [(0.0, 0.0, 0.0), (-0.4, -0.5, 12.0), (-0.3, 0.6, -15.0), (-0.6, 0.2, 5.0)]
    for x, y, yaw_deg in poses:
        T_world_lidar = Transform(so3_exp([0.0, 0.0, np.deg2rad(yaw_deg)]), [x, y, 0.0])
        case = make_case(rng, scene, camera, T_cam_lidar, T_world_lidar)
        result = map_temperatures(case.points_lidar, case.frame_k, camera, T_cam_lidar, ring=case.ring)
        weights = observation_weights(result.range_m, result.cos_incidence)
        world = T_world_lidar.apply(case.points_lidar)
        fused_map.add(world, result.temperature_k, weights)
        truth_map.add(world, np.where(np.isfinite(result.temperature_k), case.truth_k, np.nan), weights)
    fused = fused_map.finalize()
    truth = truth_map.finalize()
    np.testing.assert_array_equal(fused.centres, truth.centres)
    assert len(fused) > 1000 and (fused.count >= 2).mean() > 0.3
    error = np.abs(fused.temperature_k - truth.temperature_k)
    # measured: median 0.01 K, 90 % 0.09 K, 93 % within 0.5 K; the rest are voxels on edges seen
    # through pixels that mix two surfaces (at 320×240 a pixel is 1 cm wide at 4 m)
    assert np.median(error) < 0.05
    assert np.percentile(error, 90) < 0.5
    assert np.mean(error <= 0.5) >= 0.9
