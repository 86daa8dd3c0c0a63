"""Uncertainty of the extrinsic calibration: Monte-Carlo calibration of the two-level covariance,
degeneracy detection with the weak direction in words, and leave-one-out spread."""

from __future__ import annotations

import re

import numpy as np
import numpy.typing as npt
import pytest

from thermomap.calib import (
    ExtrinsicProblem,
    ExtrinsicResult,
    PlaneObservation,
    check_observability,
    iid_covariance,
    leave_one_out,
    refine_extrinsic,
    translation_covariance,
    two_level_covariance,
)
from thermomap.calib.observability import MIN_OBSERVABILITY_RATIO, name_direction
from thermomap.errors import DegenerateError
from thermomap.geometry import Transform, so3_exp, so3_log
from thermomap.testing.extrinsic_views import (
    EXACT,
    Noise,
    make_plate_observations,
    make_trihedron_observations,
    perturbed,
    true_transform,
)

Array = npt.NDArray[np.float64]

# The camera-plane errors of item 5 of the brief (PnP at the far end of the range, or a noisy detector).
MC_NOISE = Noise(cam_tilt_rad=float(np.radians(0.3)), cam_offset_m=0.003)


RNG_SEED = 11  # seeds the rng fixture of tests/conftest.py


def normalised_errors(result: ExtrinsicResult, truth: Transform) -> tuple[Array, Array, Array]:
    """Rotation and translation errors divided by the reported sigmas, and the same with the naive model."""
    est = result.T_cam_lidar
    phi = so3_log(est.R @ truth.R.T)
    z_rot = phi / np.radians(result.std_rotation_deg)
    z_t = (est.t - truth.t) / result.std_translation_m
    stacked = result.problem.stacked
    q = stacked.transformed(est)
    naive = iid_covariance(stacked.jacobian(q), stacked.pair_weights(result.inliers), result.residuals_m)
    z_naive = phi / np.sqrt(np.diag(naive)[3:])
    return z_rot, z_t, z_naive


@pytest.mark.parametrize(("kind", "poses"), [("plate", 8), ("trihedron", 4)])
def test_reported_sigmas_match_monte_carlo_errors(kind: str, poses: int) -> None:
    """Over 40 seeds, errors normalised by the reported sigmas have an RMS near one; the naive iid
    covariance, which ignores the camera-plane error shared by a plane's points, is far too confident."""
    z_rot, z_t, z_naive = [], [], []
    for seed in range(40):  # 120 normalised errors per group: the RMS is known to about ±0.07
        rng = np.random.default_rng(1000 + seed)
        T = true_transform(rng)
        make = make_plate_observations if kind == "plate" else make_trihedron_observations
        obs = make(rng, T, poses, MC_NOISE)
        a, b, c = normalised_errors(ExtrinsicResult.from_estimate(obs), T)
        z_rot.append(a)
        z_t.append(b)
        z_naive.append(c)
    rms_rot = float(np.sqrt(np.mean(np.square(z_rot))))
    rms_t = float(np.sqrt(np.mean(np.square(z_t))))
    assert 0.7 <= rms_rot <= 1.5
    assert 0.7 <= rms_t <= 1.5
    assert float(np.sqrt(np.mean(np.square(z_naive)))) > 3.0


def test_given_camera_sigmas_are_used_and_estimated_ones_are_close(rng: np.random.Generator) -> None:
    T = true_transform(rng)
    obs = make_plate_observations(rng, T, 40, MC_NOISE)
    estimated = refine_extrinsic(obs, T).noise
    # The camera errors are estimated from 40 planes: within 40 % of the truth.
    assert estimated.sigma_cam_m[0] == pytest.approx(MC_NOISE.cam_offset_m, rel=0.4)
    assert estimated.sigma_cam_rad[0] == pytest.approx(MC_NOISE.cam_tilt_rad, rel=0.4)
    # The GLS solve models the noise along the rays: it reports the range noise itself.
    np.testing.assert_allclose(estimated.sigma_lidar_m, MC_NOISE.range_m, rtol=0.2)
    # Plain weighted least squares: the noise along each normal, the range noise times |cos| of the incidence.
    problem = ExtrinsicProblem.of(obs)
    expected = [
        MC_NOISE.range_m
        * np.sqrt(np.mean((o.points_lidar @ o.normal_lidar / np.linalg.norm(o.points_lidar, axis=1)) ** 2))
        for o in problem
    ]
    planes = refine_extrinsic(obs, T, weighting="planes").noise
    np.testing.assert_allclose(planes.sigma_lidar_m, expected, rtol=0.2)

    given = [
        PlaneObservation(
            o.normal_cam,
            o.distance_cam_m,
            o.points_lidar,
            pair_id=o.pair_id,
            sigma_cam_m=0.01,
            sigma_cam_rad=0.02,
        )
        for o in obs
    ]
    result = refine_extrinsic(given, T, extra_camera_noise=False)
    np.testing.assert_allclose(result.noise.sigma_cam_m, 0.01)
    np.testing.assert_allclose(result.noise.sigma_cam_rad, 0.02)
    assert np.all(result.std_rotation_deg > 2 * refine_extrinsic(obs, T).std_rotation_deg)
    # By default the given values are floors, with a common level estimated on top (here: nothing to add).
    floors = refine_extrinsic(given, T).noise
    assert np.all(floors.sigma_cam_m >= 0.01 - 1e-12)
    assert np.all(floors.sigma_cam_rad >= 0.02 - 1e-12)


def test_translation_covariance_propagates_the_left_perturbation(rng: np.random.Generator) -> None:
    """``cov_t = A cov Aᵀ`` with ``A = ∂t(exp(δ) T)/∂δ``, here taken by central differences."""
    T = Transform(so3_exp(rng.normal(size=3)), np.array([0.3, -0.2, 1.5]))
    h = 1e-6
    A = np.column_stack([(Transform.exp(h * e) @ T).t - (Transform.exp(-h * e) @ T).t for e in np.eye(6)]) / (
        2 * h
    )
    M = rng.normal(size=(6, 6))
    cov = M @ M.T
    np.testing.assert_allclose(translation_covariance(cov, T.t), A @ cov @ A.T, rtol=1e-7, atol=1e-9)
    np.testing.assert_allclose(translation_covariance(cov, np.zeros(3)), cov[:3, :3])


def test_well_spread_poses_are_observable(rng: np.random.Generator) -> None:
    T = true_transform(rng)
    stacked = ExtrinsicProblem.of(make_plate_observations(rng, T, 15, Noise())).stacked
    report = check_observability(stacked.jacobian(stacked.transformed(T)), stacked.pair_weights())
    assert report.ratio > MIN_OBSERVABILITY_RATIO
    assert not report.degenerate
    assert report.eigenvalues.shape == (6,)
    assert np.all(np.diff(report.eigenvalues) >= 0)


def test_plates_facing_one_way_raise_with_the_weak_direction(rng: np.random.Generator) -> None:
    """All plate normals within 2° of the LiDAR's forward axis (the camera's optical axis)."""
    T = true_transform(rng)
    obs = make_plate_observations(rng, T, 12, Noise(), max_tilt_deg=2.0, facing=np.array([1.0, 0.0, 0.0]))
    with pytest.raises(DegenerateError) as info:
        refine_extrinsic(obs, T)
    message = str(info.value)
    assert re.search(r"do not constrain (translation along|rotation about) the camera's [xyz] axis", message)
    assert "i.e. the LiDAR's" in message
    assert "the target normals all point within about" in message
    assert "of the camera's z axis (forward)" in message
    assert "add poses with the target turned to face left or right and tilted up or down" in message
    with pytest.raises(DegenerateError):
        ExtrinsicResult.from_estimate(obs)
    # Reported, not raised, on request.
    result = refine_extrinsic(obs, T, require_observable=False)
    assert result.observability_ratio < MIN_OBSERVABILITY_RATIO


def test_rotation_about_the_optical_axis_is_named(rng: np.random.Generator) -> None:
    """Three planes through the optical axis, all containing it: a rotation about z moves no point off
    its plane, and translation along z neither."""
    T = Transform.identity()
    obs = []
    for k, angle in enumerate(np.radians([0.0, 60.0, 120.0])):
        normal = np.array([np.cos(angle), np.sin(angle), 0.0])
        in_plane = np.array([-np.sin(angle), np.cos(angle), 0.0])
        s, z = np.meshgrid(np.linspace(0.2, 1.0, 10), np.linspace(1.0, 3.0, 10))
        points = s.reshape(-1, 1) * in_plane + z.reshape(-1, 1) * [0.0, 0.0, 1.0] + 0.5 * normal
        obs.append(PlaneObservation(normal, 0.5, points, pair_id=str(k)))
    stacked = ExtrinsicProblem.of(obs).stacked
    J = stacked.jacobian(stacked.transformed(T))
    with pytest.raises(DegenerateError, match=r"camera's z axis \(forward\)"):
        check_observability(J, np.ones(J.shape[0]))
    with pytest.raises(ValueError, match="non-negative"):
        check_observability(J, -np.ones(J.shape[0]))


def test_name_direction() -> None:
    assert name_direction([0.0, 0.1, -1.0], "camera") == ("z", "the camera's z axis (forward)")
    assert name_direction([0.0, 1.0, 0.0], "lidar") == ("y", "the LiDAR's y axis (left)")
    assert name_direction([1.0, 1.0, 0.0], "lidar")[0] == ""


def test_leave_one_out_spread_and_an_indispensable_pair(rng: np.random.Generator) -> None:
    """Six plates turned left and right, never tilted, plus one tilted plate: that one is indispensable."""
    T = true_transform(rng)
    obs = []
    for k, yaw in enumerate(np.radians([-35.0, -20.0, -5.0, 10.0, 25.0, 40.0])):
        facing = np.array([np.cos(yaw), np.sin(yaw), 0.0])
        (plate,) = make_plate_observations(rng, T, 1, Noise(), max_tilt_deg=1.0, facing=facing)
        obs.append(relabel(plate, f"yaw{k}"))
    (tilted,) = make_plate_observations(
        rng, T, 1, Noise(), max_tilt_deg=1.0, facing=np.array([1.0, 0.0, 0.8])
    )
    obs.append(relabel(tilted, "tilted"))
    loo = leave_one_out(obs)
    assert loo.degenerate_pairs == ("tilted",)
    assert np.isnan(loo.deltas[-1]).all()
    assert np.isfinite(loo.deltas[:6]).all()
    assert np.all(loo.rotation_deg[:6] < 1.0)
    assert np.all(loo.translation_m[:6] < 0.05)
    with pytest.raises(ValueError, match="at least 2 pairs"):
        leave_one_out(obs[:1])


def test_leave_one_out_agrees_with_the_reported_sigmas(rng: np.random.Generator) -> None:
    T = true_transform(rng)
    obs = make_plate_observations(rng, T, 15, MC_NOISE)
    reference = ExtrinsicResult.from_estimate(obs)
    loo = leave_one_out(obs, reference)
    assert not loo.degenerate_pairs
    ratio = loo.std_translation_m / reference.std_translation_m
    assert np.all((ratio > 0.3) & (ratio < 3.0))
    ratio = loo.std_rotation_deg / reference.std_rotation_deg
    assert np.all((ratio > 0.3) & (ratio < 3.0))
    assert loo.most_influential_pair in reference.problem.pair_ids


def relabel(o: PlaneObservation, pair_id: str) -> PlaneObservation:
    return PlaneObservation(o.normal_cam, o.distance_cam_m, o.points_lidar, pair_id=pair_id)


def test_two_level_covariance_validates_its_inputs(rng: np.random.Generator) -> None:
    T = true_transform(rng)
    stacked = ExtrinsicProblem.of(make_plate_observations(rng, T, 4, EXACT)).stacked
    q = stacked.transformed(perturbed(T, rng, 0.1, 0.01))
    r = stacked.residuals(q)
    w = np.ones(r.shape[0])
    normals, starts = stacked.plane_normals_cam, stacked.starts
    cov, noise = two_level_covariance(q, normals, r, w, starts)
    assert cov.shape == (6, 6)
    np.testing.assert_allclose(cov, cov.T)
    assert np.all(np.linalg.eigvalsh(cov) >= -1e-12 * np.abs(cov).max())
    assert noise.sigma_lidar_m.shape == (4,)
    with pytest.raises(ValueError, match=r"points_cam must have shape \(N, 3\)"):
        two_level_covariance(q[:, :2], normals, r, w, starts)
    with pytest.raises(ValueError, match="weights must have shape"):
        two_level_covariance(q, normals, r, w[:-1], starts)
    with pytest.raises(ValueError, match="starts must be"):
        two_level_covariance(q, normals, r, w, starts[::-1])
    with pytest.raises(ValueError, match="sigma_cam_m must have shape"):
        two_level_covariance(q, normals, r, w, starts, sigma_cam_m=[0.001])


def test_two_level_covariance_matches_a_direct_per_point_computation(rng: np.random.Generator) -> None:
    """The moment-based sums equal the sandwich built point by point from the Jacobian, for given sigmas."""
    T = true_transform(rng)
    obs = make_plate_observations(rng, T, 5, Noise())
    stacked = ExtrinsicProblem.of(obs).stacked
    q = stacked.transformed(T)
    r = stacked.residuals(q)
    w = rng.uniform(0.5, 1.5, r.shape[0])
    sigma_m, sigma_rad = np.full(5, 0.002), np.full(5, 0.004)
    cov, noise = two_level_covariance(
        q, stacked.plane_normals_cam, r, w, stacked.starts, sigma_cam_m=sigma_m, sigma_cam_rad=sigma_rad
    )
    J = stacked.jacobian(q)
    H = J.T @ (w[:, None] * J)
    meat_l = J.T @ ((w * w * noise.sigma_lidar_m[stacked.plane_index] ** 2)[:, None] * J)
    meat = np.zeros((6, 6))
    for j, (start, count) in enumerate(zip(stacked.starts, stacked.counts, strict=True)):
        sl = slice(start, start + count)
        n = stacked.plane_normals_cam[j]
        e1 = np.cross(n, [1.0, 0.0, 0.0] if abs(n[0]) < 0.9 else [0.0, 1.0, 0.0])
        e1 /= np.linalg.norm(e1)
        e2 = np.cross(n, e1)
        d = q[sl] - q[sl].mean(axis=0)
        A = np.column_stack([np.ones(count), d @ e1, d @ e2])
        B = J[sl].T @ (w[sl, None] * A)
        meat += B @ np.diag([sigma_m[j] ** 2, sigma_rad[j] ** 2, sigma_rad[j] ** 2]) @ B.T
    Hinv = np.linalg.inv(H)
    # Only the LiDAR noise is estimated here, with Σ (K_j − 3) degrees of freedom: the Student-t factor.
    v_l, v_c = np.diag(Hinv @ meat_l @ Hinv), np.diag(Hinv @ meat @ Hinv)
    nu = (v_l + v_c) ** 2 / (v_l**2 / float(np.sum(stacked.counts - 3)))
    f = np.sqrt(nu / (nu - 2))
    expected = f[:, None] * (Hinv @ (meat_l + meat) @ Hinv) * f[None, :]
    np.testing.assert_allclose(cov, expected, rtol=1e-8, atol=1e-12 * np.abs(cov).max())
