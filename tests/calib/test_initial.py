"""Closed-form initial guesses: the seed's trihedron construction and Kabsch + least squares for plates."""

from __future__ import annotations

import numpy as np
import pytest

from thermomap.calib import PlaneObservation, initial_from_planes, initial_from_trihedron, solve_translation
from thermomap.errors import DegenerateError
from thermomap.geometry import so3_exp
from thermomap.testing.extrinsic_views import (
    EXACT,
    Noise,
    errors,
    make_plate_observations,
    make_trihedron_observations,
    true_transform,
)

RNG_SEED = 7  # seeds the rng fixture of tests/conftest.py


def test_trihedron_closed_form_is_exact_on_one_exact_pair(rng: np.random.Generator) -> None:
    T = true_transform(rng)
    obs = make_trihedron_observations(rng, T, 1, EXACT)
    rot_deg, trans_m = errors(initial_from_trihedron(obs), T)
    assert rot_deg < 1e-8
    assert trans_m < 1e-10


def test_trihedron_face_order_does_not_matter(rng: np.random.Generator) -> None:
    """Relabelling the faces (same order in both frames) flips the handedness of both normal matrices."""
    T = true_transform(rng)
    obs = make_trihedron_observations(rng, T, 1, EXACT)
    relabelled = [
        PlaneObservation(o.normal_cam, o.distance_cam_m, o.points_lidar, pair_id=o.pair_id, plane_id=j)
        for o, j in zip(obs, (1, 0, 2), strict=True)
    ]
    assert errors(initial_from_trihedron(relabelled), T)[0] < 1e-8


def test_trihedron_faces_matched_inconsistently_are_refused(rng: np.random.Generator) -> None:
    T = true_transform(rng)
    a, b, c = make_trihedron_observations(rng, T, 1, EXACT)
    swapped = [
        PlaneObservation(b.normal_cam, b.distance_cam_m, a.points_lidar, pair_id="p", plane_id=0),
        PlaneObservation(a.normal_cam, a.distance_cam_m, b.points_lidar, pair_id="p", plane_id=1),
        PlaneObservation(c.normal_cam, c.distance_cam_m, c.points_lidar, pair_id="p", plane_id=2),
    ]
    with pytest.raises(ValueError, match="opposite handedness"):
        initial_from_trihedron(swapped)


def test_trihedron_pairs_need_three_planes(rng: np.random.Generator) -> None:
    T = true_transform(rng)
    obs = make_trihedron_observations(rng, T, 2, EXACT)
    with pytest.raises(ValueError, match="needs 3 planes"):
        initial_from_trihedron(obs[:5])


def test_trihedron_initial_over_noisy_pairs_is_close(rng: np.random.Generator) -> None:
    T = true_transform(rng)
    obs = make_trihedron_observations(rng, T, 15, Noise())
    rot_deg, trans_m = errors(initial_from_trihedron(obs), T)
    assert rot_deg < 0.5
    assert trans_m < 0.02


def test_trihedron_rotation_outlier_pair_is_dropped(rng: np.random.Generator) -> None:
    """One pair whose camera planes are rotated by 10° (a wrong PnP) does not spoil the average."""
    T = true_transform(rng)
    obs = make_trihedron_observations(rng, T, 8, Noise())
    R_bad = so3_exp([0.0, np.radians(10.0), 0.0])
    bad = [
        PlaneObservation(
            R_bad @ o.normal_cam, o.distance_cam_m, o.points_lidar, pair_id=o.pair_id, plane_id=o.plane_id
        )
        for o in obs[:3]
    ]
    assert errors(initial_from_trihedron(bad + obs[3:]), T)[0] < 0.5


def test_plate_initial_is_exact_on_exact_data(rng: np.random.Generator) -> None:
    T = true_transform(rng)
    obs = make_plate_observations(rng, T, 5, EXACT)
    rot_deg, trans_m = errors(initial_from_planes(obs), T)
    assert rot_deg < 1e-8
    assert trans_m < 1e-9


def test_plate_initial_over_noisy_poses_is_close(rng: np.random.Generator) -> None:
    T = true_transform(rng)
    obs = make_plate_observations(rng, T, 15, Noise())
    rot_deg, trans_m = errors(initial_from_planes(obs), T)
    assert rot_deg < 1.0
    assert trans_m < 0.03


def test_solve_translation_recovers_t_given_the_rotation(rng: np.random.Generator) -> None:
    T = true_transform(rng)
    obs = make_plate_observations(rng, T, 6, EXACT)
    np.testing.assert_allclose(solve_translation(obs, T.R), T.t, atol=1e-10)
    with pytest.raises(ValueError, match=r"shape \(3, 3\)"):
        solve_translation(obs, np.eye(2))


def test_plates_all_facing_one_way_are_degenerate(rng: np.random.Generator) -> None:
    T = true_transform(rng)
    obs = make_plate_observations(rng, T, 12, Noise(), max_tilt_deg=2.0, facing=np.array([1.0, 0.0, 0.0]))
    with pytest.raises(DegenerateError) as info:
        initial_from_planes(obs)
    message = str(info.value)
    assert "do not span 3D" in message
    assert "within about" in message and "the LiDAR's x axis (forward)" in message
    assert "turned to face left or right and tilted up or down" in message


def test_plates_lacking_vertical_tilt_name_the_missing_direction(rng: np.random.Generator) -> None:
    """Plates turned left and right but never tilted: the normals have no z (up) component."""
    T = true_transform(rng)
    obs = []
    for k, yaw in enumerate(np.radians([-40.0, -20.0, 0.0, 20.0, 40.0])):
        normal = np.array([np.cos(yaw), np.sin(yaw), 0.0])
        points = 2.0 * normal + np.column_stack(
            [
                -np.sin(yaw) * np.linspace(-0.3, 0.3, 40),
                np.cos(yaw) * np.linspace(-0.3, 0.3, 40),
                np.tile([-0.2, 0.2], 20),
            ]
        )
        n_c = T.R @ normal
        obs.append(PlaneObservation(n_c, float(n_c @ T.apply(points[0])), points, pair_id=str(k)))
    with pytest.raises(DegenerateError, match=r"the LiDAR's z axis \(up\).*tilted up or down"):
        initial_from_planes(obs)


def test_too_few_planes_are_degenerate(rng: np.random.Generator) -> None:
    T = true_transform(rng)
    obs = make_plate_observations(rng, T, 2, EXACT)
    with pytest.raises(DegenerateError, match="at least 3 planes"):
        initial_from_planes(obs)


def test_trihedron_face_crossed_by_one_ring_gets_its_normal_from_the_other_two(
    rng: np.random.Generator,
) -> None:
    """A face hit by a single ring has nearly collinear points whose fitted normal can be far off (in the
    acquired simulator sets up to 55°, which flipped the handedness); its normal comes from the other two."""
    T = true_transform(rng)
    obs = make_trihedron_observations(rng, T, 4, Noise(outlier_fraction=0.0))
    thinned = []
    for o in obs:
        points = o.points_lidar
        if o.plane_id == 0:
            elevation = np.round(np.degrees(np.arcsin(points[:, 2] / np.linalg.norm(points, axis=1))))
            points = points[elevation == np.median(elevation)]
        thinned.append(
            PlaneObservation(o.normal_cam, o.distance_cam_m, points, pair_id=o.pair_id, plane_id=o.plane_id)
        )
    assert errors(initial_from_trihedron(thinned), T)[0] < 0.5


def test_one_inconsistent_trihedron_pair_is_left_out(rng: np.random.Generator) -> None:
    T = true_transform(rng)
    obs = make_trihedron_observations(rng, T, 3, EXACT)
    a, b = obs[0], obs[1]
    swapped = [
        PlaneObservation(b.normal_cam, b.distance_cam_m, a.points_lidar, pair_id=a.pair_id, plane_id=0),
        PlaneObservation(a.normal_cam, a.distance_cam_m, b.points_lidar, pair_id=a.pair_id, plane_id=1),
        obs[2],
    ]
    assert errors(initial_from_trihedron(swapped + obs[3:]), T)[0] < 1e-6
