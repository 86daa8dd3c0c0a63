"""Extrinsic LiDAR→camera refinement on synthetic plates and trihedra with known ground truth.

This module also holds the synthetic data generator used by ``test_initial.py``, ``test_uncertainty.py`` and
``bench/bench_extrinsic.py``.

Noise assumed (a 640×480 thermal camera, f ≈ 800 px, checkerboard corners detected to ≈ 0.1–0.15 px: a
``cv2.solvePnP`` simulation of the 7×9 × 60 mm pattern at 1.5–3.5 m gives normal errors of 0.07–0.3° (total
angle) and centroid offset errors of 0.25–1.3 mm): camera-plane tilt σ = 0.1° about each in-plane axis and
offset σ = 1 mm at the plate centre. LiDAR (VLP-16): 16 rings 2° apart from −15° to +15°, 0.2° azimuth
steps, 1.5 cm range noise along the ray, 3 % stray points (0.05–0.4 m behind the target along the ray, as mixed returns from the background).
"""

from __future__ import annotations

import os
from dataclasses import dataclass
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
from thermomap.geometry import Transform, rotation_from_rpy, so3_exp

Array = npt.NDArray[np.float64]

# LiDAR (x forward, y left, z up) -> camera optical frame (x right, y down, z forward).
R_CAM_LIDAR_NOMINAL = np.array([[0.0, -1.0, 0.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0]])
VLP16_ELEVATIONS_RAD = np.radians(np.arange(-15.0, 15.1, 2.0))
VLP16_AZIMUTH_STEP_RAD = np.radians(0.2)
PLATE_SIZE_M = (0.56, 0.70)
TRIHEDRON_FACE_M = 0.60


@dataclass(frozen=True)
class Noise:
    """Noise levels of a synthetic set."""

    range_m: float = 0.015
    cam_tilt_rad: float = float(np.radians(0.1))
    cam_offset_m: float = 0.001
    outlier_fraction: float = 0.03
    scans: int = 1


def true_transform(rng: np.random.Generator) -> Transform:
    """Camera ~10 cm above the LiDAR looking forward, a few degrees and centimetres off nominal."""
    R = so3_exp(rng.normal(scale=np.radians(2.0), size=3)) @ R_CAM_LIDAR_NOMINAL
    camera_in_lidar = np.array([0.05, 0.0, 0.10]) + rng.normal(scale=0.02, size=3)
    return Transform(R, -R @ camera_in_lidar)


def _cast_rays(
    rng: np.random.Generator,
    faces: list[tuple[Array, Array, Array, float, float]],
    noise: Noise,
) -> list[Array]:
    """Intersect VLP-16 rays with rectangles ``(origin, axis_u, axis_v, size_u, size_v)``; first hit wins.

    Returns the noisy points of each face (LiDAR frame), with stray points injected.
    """
    corners = np.concatenate([[o, o + su * u, o + sv * v, o + su * u + sv * v] for o, u, v, su, sv in faces])
    az = np.arctan2(corners[:, 1], corners[:, 0])
    # Each revolution fires at azimuths shifted by a random fraction of the step.
    steps = np.arange(az.min() - 0.01, az.max() + 0.01, VLP16_AZIMUTH_STEP_RAD)
    azimuths = np.concatenate([steps + rng.uniform(0, VLP16_AZIMUTH_STEP_RAD) for _ in range(noise.scans)])
    el, a = np.meshgrid(VLP16_ELEVATIONS_RAD, azimuths, indexing="ij")
    rays = np.stack([np.cos(el) * np.cos(a), np.cos(el) * np.sin(a), np.sin(el)], axis=-1).reshape(-1, 3)
    best = np.full(rays.shape[0], np.inf)
    owner = np.full(rays.shape[0], -1)
    for f, (o, u, v, su, sv) in enumerate(faces):
        n = np.cross(u, v)
        with np.errstate(divide="ignore", invalid="ignore"):
            s = (o @ n) / (rays @ n)
        p = rays * s[:, None] - o
        inside = (s > 0) & (np.abs(p @ u - su / 2) <= su / 2) & (np.abs(p @ v - sv / 2) <= sv / 2)
        hit = inside & (s < best)
        best[hit] = s[hit]
        owner[hit] = f
    out = []
    for f in range(len(faces)):
        idx = np.flatnonzero(owner == f)
        s = best[idx] + rng.normal(scale=noise.range_m, size=idx.size)
        stray = rng.random(idx.size) < noise.outlier_fraction
        s[stray] += rng.uniform(0.05, 0.4, stray.sum())  # mixed returns from the background behind
        out.append(rays[idx] * s[:, None])
    return out


def _camera_plane(
    rng: np.random.Generator, T: Transform, normal_lidar: Array, centre_lidar: Array, noise: Noise
) -> tuple[Array, float]:
    """The camera's estimate of a plane: tilted about and shifted at the target centre (PnP-like)."""
    n = T.R @ normal_lidar
    c = T.apply(centre_lidar)
    tilt = rng.normal(scale=noise.cam_tilt_rad, size=3)
    tilt -= (tilt @ n) * n
    n_est = so3_exp(tilt) @ n
    c_est = c + rng.normal(scale=noise.cam_offset_m) * n
    return n_est, float(n_est @ c_est)


def _random_orientation(rng: np.random.Generator, facing: Array, max_tilt_deg: float) -> Array:
    """Rotation whose third column points along ``facing`` tilted by up to ``max_tilt_deg`` (any roll)."""
    z = facing / np.linalg.norm(facing)
    x = np.cross([0.0, 0.0, 1.0], z)
    x /= np.linalg.norm(x)
    R0 = np.column_stack([x, np.cross(z, x), z])
    tilt = np.radians(rng.uniform(-max_tilt_deg, max_tilt_deg, 2))
    roll = np.radians(rng.uniform(-30.0, 30.0))
    out: Array = R0 @ so3_exp([tilt[0], tilt[1], roll])
    return out


def make_plate_observations(
    rng: np.random.Generator,
    T_cam_lidar: Transform,
    num_poses: int = 15,
    noise: Noise = Noise(),
    max_tilt_deg: float = 35.0,
    min_points: int = 60,
    facing: Array | None = None,
) -> list[PlaneObservation]:
    """Plates 0.56 × 0.70 m at 1.5–3.5 m with varied orientations, seen by a VLP-16 and the camera.

    The plate normals point away from the sensors, tilted by up to ``max_tilt_deg`` from the line of sight
    (or from ``facing``, LiDAR frame, when given: then all plates face the same way).
    """
    obs: list[PlaneObservation] = []
    while len(obs) < num_poses:
        rng_m = rng.uniform(1.5, 3.5)
        az, el = rng.uniform(-0.35, 0.35), rng.uniform(-0.08, 0.08)
        centre = rng_m * np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
        R = _random_orientation(rng, centre if facing is None else facing, max_tilt_deg)
        u, v, n = R[:, 0], R[:, 1], R[:, 2]
        su, sv = PLATE_SIZE_M
        (points,) = _cast_rays(rng, [(centre - su / 2 * u - sv / 2 * v, u, v, su, sv)], noise)
        if points.shape[0] < min_points:
            continue
        n_c, d_c = _camera_plane(rng, T_cam_lidar, n, centre, noise)
        obs.append(PlaneObservation(n_c, d_c, points, pair_id=f"plate{len(obs):02d}"))
    return obs


def make_trihedron_observations(
    rng: np.random.Generator,
    T_cam_lidar: Transform,
    num_poses: int = 15,
    noise: Noise = Noise(),
    min_points: int = 30,
) -> list[PlaneObservation]:
    """Trihedra (three orthogonal 0.6 m faces meeting in a concave corner) at 1.5–3.5 m."""
    obs: list[PlaneObservation] = []
    pose = 0
    while pose < num_poses:
        rng_m = rng.uniform(1.5, 3.5)
        az, el = rng.uniform(-0.3, 0.3), rng.uniform(-0.1, 0.1)
        corner = rng_m * np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
        # The corner's inner diagonal (1, 1, 1)/√3 points back at the sensors, spun and tilted at random.
        R_face = _random_orientation(rng, -corner, 12.0)
        diag = np.ones(3) / np.sqrt(3.0)
        x = np.cross(diag, [0.0, 0.0, 1.0])
        x /= np.linalg.norm(x)
        B = np.column_stack([x, np.cross(diag, x), diag])  # maps (1,1,1)/√3 to the third axis
        R_lt = R_face @ B.T @ so3_exp([0.0, 0.0, 0.0]) @ so3_exp(diag * rng.uniform(-0.5, 0.5))
        X, Y, Z = R_lt[:, 0], R_lt[:, 1], R_lt[:, 2]
        a = TRIHEDRON_FACE_M
        faces = [(corner, X, Y, a, a), (corner, Y, Z, a, a), (corner, Z, X, a, a)]
        clouds = _cast_rays(rng, faces, noise)
        if min(c.shape[0] for c in clouds) < min_points:
            continue
        for j, ((_, u, v, su, sv), points) in enumerate(zip(faces, clouds, strict=True)):
            normal = np.cross(u, v)
            n_c, d_c = _camera_plane(rng, T_cam_lidar, normal, corner + su / 2 * u + sv / 2 * v, noise)
            obs.append(PlaneObservation(n_c, d_c, points, pair_id=f"tri{pose:02d}", plane_id=j))
        pose += 1
    return obs


# --------------------------------------------------------------------------------------------------------------
# Tests
# --------------------------------------------------------------------------------------------------------------

EXACT = Noise(range_m=0.0, cam_tilt_rad=0.0, cam_offset_m=0.0, outlier_fraction=0.0)


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(20261213)


def perturbed(T: Transform, rng: np.random.Generator, angle_deg: float, shift_m: float) -> Transform:
    """``T`` moved by a random rotation of ``angle_deg`` and a random translation of ``shift_m``."""
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    shift = rng.normal(size=3)
    shift *= shift_m / np.linalg.norm(shift)
    return Transform(so3_exp(np.radians(angle_deg) * axis) @ T.R, T.t + shift)


def errors(estimate: Transform, truth: Transform) -> tuple[float, float]:
    """(rotation error in degrees, translation error in metres)."""
    return float(np.degrees(estimate.rotation_angle_to(truth))), estimate.translation_distance_to(truth)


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


def acfr_data() -> Path:
    root = Path(os.environ.get("THERMOMAP_DATA", Path(__file__).resolve().parents[3] / "shared" / "data"))
    folder = root / "acfr-vlp16"
    if not (folder / "poses.csv").is_file():
        pytest.skip(f"real VLP-16 data not found at {folder} (set THERMOMAP_DATA)")
    return folder


def read_ascii_pcd_xyz(path: Path) -> Array:
    lines = path.read_text().splitlines()
    start = next(i for i, line in enumerate(lines) if line.startswith("DATA")) + 1
    assert lines[start - 1].split()[1] == "ascii"
    return np.loadtxt(lines[start:], usecols=(0, 1, 2), ndmin=2)


def test_real_vlp16_board_poses_agree_with_the_authors_calibration() -> None:
    """The outside check: acfr/cam_lidar_calibration's 20 board poses (their camera board planes from
    ``poses.csv``, their board points from the VLP-16) against the mean of their 50 results."""
    folder = acfr_data()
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
