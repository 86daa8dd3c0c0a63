"""The uncertainty-weighted (GLS) refinement: range noise along the rays, camera planes' own errors."""

from __future__ import annotations

import numpy as np
import numpy.typing as npt
import pytest

from thermomap.calib import ExtrinsicProblem, NoiseModel, PlaneObservation, refine_extrinsic
from thermomap.calib.noise_model import affine_maps, gls_influence
from thermomap.geometry import Transform, so3_log
from thermomap.testing.extrinsic_views import EXACT, Noise, make_plate_observations, true_transform

Array = npt.NDArray[np.float64]


RNG_SEED = 61  # seeds the rng fixture of tests/conftest.py


def with_range_noise(
    obs: list[PlaneObservation], rng: np.random.Generator, range_m: float, **sigmas: float
) -> list[PlaneObservation]:
    """The planes' points moved along their rays by Gaussian range noise (camera planes unchanged)."""
    out = []
    for o in obs:
        p = o.points_lidar
        ray = p / np.linalg.norm(p, axis=1, keepdims=True)
        noisy = p + ray * rng.normal(scale=range_m, size=(p.shape[0], 1))
        out.append(
            PlaneObservation(
                o.normal_cam, o.distance_cam_m, noisy, pair_id=o.pair_id, plane_id=o.plane_id, **sigmas
            )
        )
    return out


def error_vector(T: Transform, truth: Transform) -> Array:
    return np.concatenate([so3_log(T.R @ truth.R.T), T.t - truth.t])


def test_gls_removes_the_rotation_bias_of_noise_along_the_rays(rng: np.random.Generator) -> None:
    """Plain point-to-plane least squares takes its Jacobian at the noisy point, which correlates with the
    range noise and biases the rotation; the GLS solve (Jacobian at the ray's intersection with the plane)
    does not. Same geometry, fresh noise: the mean error of the plain solve is several standard errors off
    zero, that of the GLS solve is not."""
    T = true_transform(rng)
    geometry = make_plate_observations(rng, T, 10, EXACT)
    reps = 8
    errs: dict[str, list[Array]] = {"gls": [], "points": []}
    for _ in range(reps):
        obs = with_range_noise(geometry, rng, 0.05)
        for weighting in errs:
            result = refine_extrinsic(obs, T, weighting=weighting, reject_outliers=False)  # type: ignore[arg-type]
            errs[weighting].append(error_vector(result.T_cam_lidar, T))
    bias = {k: np.linalg.norm(np.mean(v, axis=0)[:3]) for k, v in errs.items()}
    standard_error = {k: np.linalg.norm(np.std(v, axis=0)[:3]) / np.sqrt(reps) for k, v in errs.items()}
    assert bias["points"] > 3.0 * standard_error["points"]
    assert bias["gls"] < 0.35 * bias["points"]
    assert bias["gls"] < 2.5 * standard_error["gls"]


def test_points_count_up_to_what_their_camera_plane_is_worth(rng: np.random.Generator) -> None:
    """Repeating one plane's points ten times: with exact camera planes every point is information and the
    solution moves towards that plane; with poor camera planes (given σ) the plane is worth what its camera
    plane is, and the solution barely moves."""
    T = true_transform(rng)
    obs = make_plate_observations(rng, T, 6, Noise(outlier_fraction=0.0, cam_tilt_rad=0.0, cam_offset_m=0.0))
    # A camera plane error on the first plate, which the heavy copy then pulls the solution towards.
    o = obs[0]
    obs[0] = PlaneObservation(o.normal_cam, o.distance_cam_m + 0.01, o.points_lidar, pair_id=o.pair_id)

    def moved(sigma_cam_m: float, sigma_cam_rad: float) -> float:
        def planes(heavy: bool) -> list[PlaneObservation]:
            return [
                PlaneObservation(
                    p.normal_cam,
                    p.distance_cam_m,
                    np.tile(p.points_lidar, (10, 1)) if heavy and k == 0 else p.points_lidar,
                    pair_id=p.pair_id,
                    sigma_cam_m=sigma_cam_m,
                    sigma_cam_rad=sigma_cam_rad,
                )
                for k, p in enumerate(obs)
            ]

        kw = {"extra_camera_noise": False, "reject_outliers": False}
        a = refine_extrinsic(planes(False), T, **kw).T_cam_lidar  # type: ignore[arg-type]
        b = refine_extrinsic(planes(True), T, **kw).T_cam_lidar  # type: ignore[arg-type]
        return a.translation_distance_to(b)

    precise, poor = moved(1e-6, 1e-6), moved(0.01, 0.01)
    assert precise > 1e-4
    assert poor < 0.2 * precise


def test_gls_maps_match_the_dense_inverse_covariance(rng: np.random.Generator) -> None:
    """``Σ_j C_j Σ_k w x xᵀ`` equals ``Jᵀ (σ² W⁻¹ + A S Aᵀ)⁻¹ J`` built point by point, and zero camera
    errors give plain weighted least squares ``Jᵀ W J / σ²``."""
    T = true_transform(rng)
    obs = make_plate_observations(rng, T, 3, Noise())
    stacked = ExtrinsicProblem.of(obs).stacked
    q = stacked.transformed(T)
    w = rng.uniform(0.5, 1.5, stacked.num_points)
    G = stacked.num_planes
    centroid = np.array(
        [q[s : s + c].mean(axis=0) for s, c in zip(stacked.starts, stacked.counts, strict=True)]
    )
    Mmap = affine_maps(stacked.plane_normals_cam, centroid)
    x = np.einsum("nij,nj->ni", Mmap[stacked.plane_index], np.column_stack([np.ones(len(q)), q]))
    X_w = np.stack(
        [
            (x[s : s + c] * w[s : s + c, None]).T @ x[s : s + c]
            for s, c in zip(stacked.starts, stacked.counts, strict=True)
        ]
    )
    noise = NoiseModel(np.full(G, 0.012), np.full(G, 0.002), np.full(G, 0.003))
    H = np.einsum("gij,gjk->ik", gls_influence(X_w, noise), X_w[:, :, 3:])
    dense = np.zeros((6, 6))
    for j, (s, c) in enumerate(zip(stacked.starts, stacked.counts, strict=True)):
        A, J = x[s : s + c, :3], x[s : s + c, 3:]
        S = np.diag([noise.sigma_cam_m[j] ** 2, noise.sigma_cam_rad[j] ** 2, noise.sigma_cam_rad[j] ** 2])
        cov = noise.sigma_lidar_m[j] ** 2 * np.diag(1.0 / w[s : s + c]) + A @ S @ A.T
        dense += J.T @ np.linalg.solve(cov, J)
    np.testing.assert_allclose(H, dense, rtol=1e-6)
    exact = NoiseModel(np.full(G, 0.012), np.zeros(G), np.zeros(G))
    plain = np.einsum("gij,gjk->ik", gls_influence(X_w, exact), X_w[:, :, 3:])
    np.testing.assert_allclose(plain, X_w[:, 3:, 3:].sum(axis=0) / 0.012**2, rtol=1e-10)
    with pytest.raises(ValueError, match=r"\(G, 9, 9\)"):
        gls_influence(X_w[:, :6], noise)


def one_ring_plate(rng: np.random.Generator, T: Transform, range_m: float) -> PlaneObservation:
    """A plate 2.5 m ahead, tilted 45° about the horizontal axis, crossed by the 1° ring only (3 scans)."""
    normal = np.array([np.cos(np.radians(45.0)), 0.0, -np.sin(np.radians(45.0))])
    centre = np.array([2.5, 0.0, 0.04])
    azimuth = np.tile(np.radians(np.arange(-5.0, 5.0, 0.2)), 3)
    el = np.radians(1.0)
    rays = np.column_stack(
        [np.cos(el) * np.cos(azimuth), np.cos(el) * np.sin(azimuth), np.full(azimuth.size, np.sin(el))]
    )
    true_range = (normal @ centre) / (rays @ normal)
    points = rays * (true_range + rng.normal(scale=range_m, size=azimuth.size))[:, None]
    n_c = T.R @ normal
    return PlaneObservation(n_c, float(n_c @ T.apply(centre)), points, pair_id="ring")


def test_a_plate_crossed_by_one_ring_leaves_the_noise_estimate_alone(
    rng: np.random.Generator, monkeypatch: pytest.MonkeyPatch
) -> None:
    """On a single ring the in-plane spread across it is the range noise itself (a tilted plate moves
    every noisy point across the ring), which a per-plane tilt fit absorbs: the plate's LiDAR noise came
    out ten times too small and the camera tilt estimate, in the acquired simulator sets, 13° instead of
    0.02°. That tilt is left out of the fit."""
    T = true_transform(rng)
    obs = make_plate_observations(rng, T, 20, Noise(outlier_fraction=0.0))
    base = refine_extrinsic(obs, T).noise
    with_ring = [one_ring_plate(rng, T, 0.015), *obs]
    noise = refine_extrinsic(with_ring, T).noise
    assert noise.sigma_lidar_m[0] == pytest.approx(0.015, rel=0.3)
    assert noise.sigma_cam_rad[1] == pytest.approx(base.sigma_cam_rad[0], rel=0.5)
    # The plain least-squares fits see the noisy points (the GLS ones the rays' intersections with the plane).
    plain = refine_extrinsic(with_ring, T, weighting="points").noise
    assert plain.sigma_lidar_m[0] > 0.5 * 0.015 * abs(with_ring[0].normal_cam @ T.R @ [1.0, 0.0, 0.0])
    monkeypatch.setattr("thermomap.calib.uncertainty.MIN_TILT_LEVER_M", 0.0)
    absorbed = refine_extrinsic(with_ring, T, weighting="points").noise
    assert absorbed.sigma_lidar_m[0] < 0.3 * plain.sigma_lidar_m[0]
