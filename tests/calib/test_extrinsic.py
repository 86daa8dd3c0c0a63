"""Extrinsic LiDAR→camera refinement on synthetic plates and trihedra with known ground truth.

The synthetic plates and trihedra, and their noise, are those of :mod:`thermomap.testing.extrinsic_views`.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import numpy.typing as npt
import pytest

from thermomap.calib import (
    ExtrinsicProblem,
    ExtrinsicResult,
    PlaneObservation,
    point_to_plane_jacobian,
    point_to_plane_residuals,
    refine_extrinsic,
)
from thermomap.geometry import Transform, rotation_from_rpy
from thermomap.testing.extrinsic_views import (
    EXACT,
    Noise,
    errors,
    make_plate_observations,
    make_trihedron_observations,
    perturbed,
    true_transform,
)

Array = npt.NDArray[np.float64]
RNG_SEED = 20261213  # seeds the rng fixture of tests/conftest.py


def mahalanobis2(result: ExtrinsicResult, truth: Transform) -> float:
    """Squared Mahalanobis distance of the error ``log(T_true T⁻¹)`` under the reported covariance."""
    delta = (truth @ result.T_cam_lidar.inverse()).log()
    return float(delta @ np.linalg.solve(result.covariance, delta))


def test_plane_observation_normalises_and_fits_the_lidar_plane(rng: np.random.Generator) -> None:
    points = np.column_stack([rng.uniform(-1, 1, 200), rng.uniform(-1, 1, 200), np.full(200, 2.0)])
    points[:10, 2] += 0.5  # stray points must not tilt the fitted plane
    obs = PlaneObservation([0.0, 0.0, -2.0], -4.0, points, pair_id="a")
    np.testing.assert_allclose(obs.normal_cam, [0.0, 0.0, 1.0])
    assert obs.distance_cam_m == pytest.approx(2.0)
    assert obs.normal_lidar is not None
    assert abs(obs.normal_lidar[2]) == pytest.approx(1.0, abs=1e-12)
    assert obs.distance_lidar_m == pytest.approx(2.0, abs=1e-12)
    assert not obs.points_lidar.flags.writeable


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"normal_cam": [0.0, 1.0]}, r"shape \(3,\)"),
        ({"normal_cam": [0.0, 0.0, 0.0]}, "non-zero"),
        ({"points_lidar": np.zeros((5, 2))}, r"shape \(N, 3\), got \(5, 2\)"),
        ({"points_lidar": np.zeros((2, 3))}, "at least 3 points"),
        ({"normal_lidar": [0.0, 0.0, 1.0]}, "both normal_lidar and distance_lidar_m"),
        ({"sigma_cam_m": -1.0}, "sigma_cam_m must be a positive"),
    ],
)
def test_plane_observation_rejects_bad_input(kwargs: dict[str, object], match: str) -> None:
    args: dict[str, object] = {
        "normal_cam": [0.0, 0.0, 1.0],
        "distance_cam_m": 2.0,
        "points_lidar": [[1.0, 0.0, 1.0], [0.0, 1.0, 1.0], [1.0, 1.0, 1.0]],
        "pair_id": "a",
    }
    args.update(kwargs)
    with pytest.raises(ValueError, match=match):
        PlaneObservation(**args)  # type: ignore[arg-type]


def test_problem_orders_planes_by_pair_and_rejects_duplicates(rng: np.random.Generator) -> None:
    pts = rng.normal(size=(10, 3))
    a1 = PlaneObservation([0, 0, 1], 1.0, pts, pair_id="a", plane_id=1)
    a0 = PlaneObservation([0, 1, 0], 1.0, pts, pair_id="a", plane_id=0)
    b0 = PlaneObservation([1, 0, 0], 1.0, pts, pair_id="b", plane_id=0)
    problem = ExtrinsicProblem((a1, b0, a0))
    assert [(o.pair_id, o.plane_id) for o in problem] == [("a", 0), ("a", 1), ("b", 0)]
    assert problem.pair_ids == ("a", "b")
    assert problem.planes_per_pair is None
    assert len(problem.without_pair("a")) == 1
    with pytest.raises(ValueError, match="appears more than once"):
        ExtrinsicProblem((a0, a0))
    with pytest.raises(ValueError, match="at least one"):
        ExtrinsicProblem(())


def test_residuals_vanish_at_the_truth_on_exact_data(rng: np.random.Generator) -> None:
    T = true_transform(rng)
    obs = make_plate_observations(rng, T, 5, EXACT)
    assert np.max(np.abs(point_to_plane_residuals(obs, T))) < 1e-12
    assert np.max(np.abs(point_to_plane_residuals(obs, perturbed(T, rng, 1.0, 0.0)))) > 1e-3


def test_analytic_jacobian_matches_finite_differences(rng: np.random.Generator) -> None:
    T = true_transform(rng)
    obs = make_plate_observations(rng, T, 3, Noise())
    T0 = perturbed(T, rng, 3.0, 0.1)
    J = point_to_plane_jacobian(obs, T0)
    h = 1e-6
    J_fd = np.empty_like(J)
    for i in range(6):
        step = np.zeros(6)
        step[i] = h
        plus = point_to_plane_residuals(obs, Transform.exp(step) @ T0)
        minus = point_to_plane_residuals(obs, Transform.exp(-step) @ T0)
        J_fd[:, i] = (plus - minus) / (2 * h)
    assert np.max(np.abs(J - J_fd)) <= 1e-6 * np.max(np.abs(J))


@pytest.mark.parametrize("kind", ["plate", "trihedron"])
def test_exact_data_are_recovered_from_a_poor_start(kind: str, rng: np.random.Generator) -> None:
    T = true_transform(rng)
    obs = (
        make_plate_observations(rng, T, 8, EXACT)
        if kind == "plate"
        else make_trihedron_observations(rng, T, 4, EXACT)
    )
    result = refine_extrinsic(obs, perturbed(T, rng, 2.0, 0.05))
    rot_deg, trans_m = errors(result.T_cam_lidar, T)
    assert rot_deg < 1e-7
    assert trans_m < 1e-9
    assert result.converged
    assert result.cost_history[0] > 1e-3
    assert result.cost_history[-1] < 1e-20
    assert result.rms_m < 1e-10
    assert result.inliers.all()


def test_recovers_plates_with_realistic_single_frame_noise(rng: np.random.Generator) -> None:
    """15 plate poses, one VLP-16 revolution and one thermal frame each.

    This is what the noise allows: the reported covariance (checked by Monte Carlo in test_uncertainty.py)
    puts the RMS rotation error of such a set at ≈ 0.1° and the translation error at ≈ 3 mm, so the bounds
    are about twice that, plus a 99.9 % consistency check against the reported covariance.
    """
    T = true_transform(rng)
    obs = make_plate_observations(rng, T, 15, Noise())
    result = ExtrinsicResult.from_estimate(obs)
    rot_deg, trans_m = errors(result.T_cam_lidar, T)
    assert rot_deg <= 0.25
    assert trans_m <= 0.008
    assert mahalanobis2(result, T) <= 22.5  # χ²(6) at 99.9 %
    assert result.converged
    assert result.observability_ratio > 0.0
    # The LiDAR noise along the normal is at most the range noise; the inliers exclude the stray points.
    assert 0.005 < result.rms_m < 0.015
    assert 0.93 < result.inliers.mean() < 0.99


def test_recovers_trihedra_to_five_hundredths_of_a_degree(rng: np.random.Generator) -> None:
    """15 trihedron poses, each held still: 3 VLP-16 revolutions and camera planes from a few averaged
    frames (tilt σ 0.05°, offset σ 0.5 mm): rotation within 0.05°, translation within 3 mm."""
    T = true_transform(rng)
    obs = make_trihedron_observations(
        rng, T, 15, Noise(cam_tilt_rad=np.radians(0.05), cam_offset_m=5e-4, scans=3)
    )
    result = ExtrinsicResult.from_estimate(obs)
    rot_deg, trans_m = errors(result.T_cam_lidar, T)
    assert rot_deg <= 0.05
    assert trans_m <= 0.003
    assert mahalanobis2(result, T) <= 22.5
    assert result.per_plane_rms_m.shape == (45,)
    assert result.plane_keys[:3] == (("tri00", 0), ("tri00", 1), ("tri00", 2))


def test_robust_losses_beat_least_squares_with_outliers(rng: np.random.Generator) -> None:
    """5 % stray points behind the targets bias plain least squares; Huber and Cauchy resist them."""
    T = true_transform(rng)
    obs = make_trihedron_observations(rng, T, 8, Noise(outlier_fraction=0.05))
    start = perturbed(T, rng, 0.5, 0.02)
    rot = {}
    trans = {}
    for loss in ("linear", "huber", "cauchy"):
        result = refine_extrinsic(obs, start, loss=loss, reject_outliers=False)  # type: ignore[arg-type]
        rot[loss], trans[loss] = errors(result.T_cam_lidar, T)
    for loss in ("huber", "cauchy"):
        assert trans[loss] < 0.5 * trans["linear"]  # the one-sided strays shift the planes back
        assert rot[loss] < rot["linear"] + 0.02  # and no worse in rotation, within the noise
    default = refine_extrinsic(obs, start)  # Huber, then the outliers rejected
    assert errors(default.T_cam_lidar, T)[1] < 0.3 * trans["linear"]


def test_pair_weighting_makes_repeated_points_irrelevant(rng: np.random.Generator) -> None:
    """With pair weighting a plane counts once however many points it has: repeating one plane's points
    ten times leaves the solution unchanged; without it, the solution moves."""
    T = true_transform(rng)
    obs = make_plate_observations(rng, T, 6, Noise(outlier_fraction=0.0))
    heavy = list(obs)
    o = heavy[0]
    heavy[0] = PlaneObservation(
        o.normal_cam, o.distance_cam_m, np.tile(o.points_lidar, (10, 1)), pair_id=o.pair_id
    )
    start = perturbed(T, rng, 0.5, 0.02)
    kwargs = {"loss": "linear", "reject_outliers": False, "weighting": "planes"}
    same = refine_extrinsic(obs, start, **kwargs).T_cam_lidar  # type: ignore[arg-type]
    moved = refine_extrinsic(heavy, start, **kwargs).T_cam_lidar  # type: ignore[arg-type]
    assert same.rotation_angle_to(moved) < 1e-9
    assert same.translation_distance_to(moved) < 1e-9
    a = refine_extrinsic(obs, start, pair_weighting=False, **kwargs).T_cam_lidar  # type: ignore[arg-type]
    b = refine_extrinsic(heavy, start, pair_weighting=False, **kwargs).T_cam_lidar  # type: ignore[arg-type]
    assert a.translation_distance_to(b) > 1e-5


def test_from_estimate_picks_the_trihedron_initial_guess(rng: np.random.Generator) -> None:
    T = true_transform(rng)
    obs = make_trihedron_observations(rng, T, 3, EXACT)
    result = ExtrinsicResult.from_estimate(obs)
    assert errors(result.T_cam_lidar, T)[0] < 1e-7
    assert result.problem.planes_per_pair == 3
    assert result.iterations <= 5  # the closed form is exact on exact data


def test_refine_rejects_bad_arguments(rng: np.random.Generator) -> None:
    T = true_transform(rng)
    obs = make_plate_observations(rng, T, 4, Noise())
    with pytest.raises(ValueError, match="loss must be one of"):
        refine_extrinsic(obs, T, loss="l1")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="loss_scale_m"):
        refine_extrinsic(obs, T, loss_scale_m=-1.0)
    with pytest.raises(ValueError, match="max_iterations"):
        refine_extrinsic(obs, T, max_iterations=0)
    with pytest.raises(ValueError, match="initial must be a Transform"):
        refine_extrinsic(obs, T.matrix)  # type: ignore[arg-type]


def test_auto_loss_scale_follows_the_residual_spread(rng: np.random.Generator) -> None:
    T = true_transform(rng)
    obs = make_plate_observations(rng, T, 8, Noise())
    result = refine_extrinsic(obs, T, loss_scale_m="auto")
    # Huber's 1.345 times the robust sigma of residuals dominated by the 1.5 cm range noise.
    assert 0.008 < result.loss_scale_m < 0.02
    assert errors(result.T_cam_lidar, T)[1] < 0.01


def read_ascii_pcd_xyz(path: Path) -> Array:
    lines = path.read_text().splitlines()
    start = next(i for i, line in enumerate(lines) if line.startswith("DATA")) + 1
    assert lines[start - 1].split()[1] == "ascii"
    return np.loadtxt(lines[start:], usecols=(0, 1, 2), ndmin=2)


def test_real_vlp16_board_poses_agree_with_the_authors_calibration(acfr_data: Path) -> None:
    """The outside check: acfr/cam_lidar_calibration's 20 board poses (their camera board planes from
    ``poses.csv``, their board points from the VLP-16) against the mean of their 50 results."""
    folder = acfr_data
    blocks = np.loadtxt(folder / "poses.csv", delimiter=",").reshape(-1, 19, 3)
    obs = []
    for k in range(1, 21):
        block = blocks[k - 1]
        assert int(block[18, 0]) == k  # the sample number
        centre_cam_m, normal_cam = block[0] / 1000.0, block[1]
        points = read_ascii_pcd_xyz(folder / "pcd" / f"pose{k}_target.pcd")
        obs.append(PlaneObservation(normal_cam, float(normal_cam @ centre_cam_m), points, pair_id=f"pose{k}"))
    authors = np.loadtxt(folder / "calibration_quickstart.csv", delimiter=",", skiprows=1)
    roll, pitch, yaw = authors[:, :3].mean(axis=0)
    T_lidar_cam = Transform(rotation_from_rpy(roll, pitch, yaw), authors[:, 3:].mean(axis=0))

    result = ExtrinsicResult.from_estimate(obs)
    T_cam_lidar = result.T_cam_lidar
    # Their spread across pose subsets: σ = (0.67°, 0.62°, 0.40°), (4.3, 18.3, 29.8) mm; a ~30 mm VLP-16
    # range offset on this board is known.
    assert np.degrees(T_cam_lidar.rotation_angle_to(T_lidar_cam.inverse())) < 1.0
    camera_in_lidar = T_cam_lidar.inverse().t
    assert np.all(np.abs(camera_in_lidar - T_lidar_cam.t) < [0.02, 0.04, 0.06])
    assert result.rms_m < 0.03
    assert result.converged
