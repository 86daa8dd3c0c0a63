"""Per-laser range offsets estimated with the extrinsic (calib.ring_offsets), against simulated truth.

The plate sets and their truth are those of :mod:`thermomap.testing.ring_offset_plates`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest

from thermomap.calib import PlaneObservation
from thermomap.calib.dataset_solve import errors_to
from thermomap.calib.ring_offsets import (
    VLP16_RING_ELEVATIONS_DEG,
    RingOffsetSolution,
    apply_ring_offsets,
    gauge_basis,
    rings_from_elevation,
    solve_with_ring_offsets,
)
from thermomap.errors import InputError
from thermomap.sim.lidar import VLP16, VLP16_ELEVATIONS_DEG
from thermomap.sim.primitives import Rectangle
from thermomap.sim.scene import Scene
from thermomap.testing.ring_offset_plates import ELEVATIONS, PlateSet, gauge_free_truth, simulate_plates


@dataclass(frozen=True)
class Case:
    plates: PlateSet
    solution: RingOffsetSolution


SEED = 3


@pytest.fixture(scope="module")
def without_offsets() -> Case:
    plates = simulate_plates(np.random.default_rng(SEED), np.zeros(ELEVATIONS.size))
    return Case(plates, solve_with_ring_offsets(plates.observations, plates.rings))


@pytest.fixture(scope="module")
def with_offsets(without_offsets: Case) -> Case:
    truth = gauge_free_truth(np.random.default_rng(1000 + SEED), without_offsets.plates)
    plates = simulate_plates(np.random.default_rng(SEED), truth)  # same plates, rays and noise
    return Case(plates, solve_with_ring_offsets(plates.observations, plates.rings))


def test_known_offsets_are_recovered(with_offsets: Case) -> None:
    """Over seeds 3–10 the largest error is 0.6–1.8 mm (RMS 0.4–0.7 mm) and the errors over their σ have a
    mean square of 0.6–2.0 (the σ are about right); the bound takes 2 mm, a fifth of the offsets."""
    o = with_offsets.solution.offsets
    truth = with_offsets.plates.offsets_by_ring_m
    assert o.estimated.all() and with_offsets.solution.converged
    error = o.offsets_m - truth
    assert np.abs(error).max() < 0.002
    assert float(np.mean((error / o.std_m) ** 2)) < 3.0
    assert np.all(o.std_m < 0.001)
    # The estimate obeys its gauge: no common offset, no linear trend over the points.
    weights = o.counts * o.estimated
    assert abs(float(weights @ o.offsets_m)) < 1e-9 * weights.sum()
    assert abs(float((weights * ELEVATIONS) @ o.offsets_m)) < 1e-9 * weights.sum() * 15.0


def test_the_extrinsic_is_as_good_as_without_offsets(without_offsets: Case, with_offsets: Case) -> None:
    """Estimating the offsets gives back the extrinsic of the same LiDAR without offsets (same rays, same
    noise): its error to the truth is within 0.02° and 1 mm of that one's (measured within 0.013° and
    0.2 mm over seeds 3–10), while ignoring the offsets moves the solution (by up to 0.3° and 6 mm over
    those seeds, sometimes by luck towards the truth), and the RMS is that of a LiDAR without offsets."""
    truth = with_offsets.plates.T_true
    T_none = without_offsets.solution.baseline.T_cam_lidar
    estimated = errors_to(with_offsets.solution.result.T_cam_lidar, truth)
    none = errors_to(T_none, truth)
    assert estimated[0] <= none[0] + 0.02 and estimated[1] <= none[1] + 0.001
    moved_ignored = errors_to(with_offsets.solution.baseline.T_cam_lidar, T_none)
    moved_estimated = errors_to(with_offsets.solution.result.T_cam_lidar, T_none)
    assert moved_estimated[0] < 0.5 * moved_ignored[0] and moved_estimated[1] < 0.5 * moved_ignored[1]
    before, after = with_offsets.solution.rms_before_m, with_offsets.solution.rms_after_m
    assert after < before - 0.001
    assert after == pytest.approx(without_offsets.solution.rms_before_m, abs=0.0003)


def test_zero_offsets_give_no_invented_structure(without_offsets: Case) -> None:
    """With exact lasers the estimates are noise: within their σ (mean square of offset/σ measured 0.6–2.0
    over seeds 3–10) and 0.4–0.7 mm RMS, against the ±10 mm the other test recovers."""
    o = without_offsets.solution.offsets
    assert float(np.mean((o.offsets_m / o.std_m) ** 2)) < 3.0
    assert float(np.sqrt(np.mean(o.offsets_m**2))) < 0.001
    # And the extrinsic is the one without offsets, to a fraction of its uncertainty.
    base, joint = without_offsets.solution.baseline, without_offsets.solution.result
    rotation_deg, translation_m = errors_to(joint.T_cam_lidar, base.T_cam_lidar)
    assert rotation_deg < 0.5 * base.std_rotation_total_deg
    assert translation_m < 0.5 * float(np.linalg.norm(base.std_translation_m))


def test_rings_from_elevation_match_the_ring_field(with_offsets: Case) -> None:
    plates = with_offsets.plates
    for o, ring in zip(plates.observations, plates.rings, strict=True):
        np.testing.assert_array_equal(rings_from_elevation(o.points_lidar), ring)
    # And the sim's firing-order table is the same set of elevations.
    assert sorted(VLP16_ELEVATIONS_DEG) == list(VLP16_RING_ELEVATIONS_DEG)


def test_points_off_the_laser_elevations_are_refused(rng: np.random.Generator) -> None:
    el = np.radians(np.array([1.0, 3.0, 3.5]))
    points = 2.0 * np.column_stack([np.cos(el), np.zeros(3), np.sin(el)])
    with pytest.raises(InputError, match=r"1 of 3 points are not within 0.4° of a laser elevation"):
        rings_from_elevation(points)
    np.testing.assert_array_equal(rings_from_elevation(points[:2]), [8, 9])
    with pytest.raises(ValueError, match=r"points_lidar"):
        rings_from_elevation(rng.normal(size=(4, 2)))


def test_offsets_applied_to_simulated_points_give_the_true_ranges(rng: np.random.Generator) -> None:
    """The sim adds each laser's offset to its ranges; subtracting it along the ray restores the surface."""
    truth = rng.uniform(-0.02, 0.02, ELEVATIONS.size)
    lidar = VLP16(range_noise_m=0.0, range_offsets_m=tuple(truth[VLP16().rings]))
    plate = Rectangle.from_corner([2.0, -1.0, -0.6], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0], (2.0, 1.2))
    scan = lidar.scan(Scene([plate]), np.eye(4))
    points = scan.points_lidar.astype(np.float64)
    np.testing.assert_allclose(points[:, 0] - 2.0, np.zeros(len(scan)) + 0.0, atol=0.03)
    ranges = np.linalg.norm(points, axis=1) - np.linalg.norm(scan.true_points_lidar, axis=1)
    np.testing.assert_allclose(ranges, truth[scan.ring], atol=1e-6)  # float32 points
    corrected = apply_ring_offsets(points, scan.ring, truth)
    np.testing.assert_allclose(corrected, scan.true_points_lidar, atol=1e-5)
    # No offsets: bit for bit the scan of before.
    plain = VLP16(range_noise_m=0.0).scan(Scene([plate]), np.eye(4))
    zeros = VLP16(range_noise_m=0.0, range_offsets_m=()).scan(Scene([plate]), np.eye(4))
    assert np.array_equal(plain.points_lidar, zeros.points_lidar)
    with pytest.raises(ValueError, match="range_offsets_m must hold 16"):
        VLP16(range_offsets_m=(0.01, 0.02))


def test_gauge_basis_spans_the_offsets_free_of_a_line(rng: np.random.Generator) -> None:
    counts = rng.integers(0, 500, ELEVATIONS.size)
    counts[[0, 15]] = 0
    B = gauge_basis(ELEVATIONS, counts, 1)
    assert B.shape == (16, 14 - 2)
    np.testing.assert_allclose(B.T @ (counts * np.ones(16)), 0.0, atol=1e-9)
    np.testing.assert_allclose(B.T @ (counts * ELEVATIONS), 0.0, atol=1e-7)
    np.testing.assert_array_equal(B[[0, 15]], 0.0)
    assert np.linalg.matrix_rank(B) == 12
    with pytest.raises(ValueError, match="leave nothing to estimate"):
        gauge_basis(ELEVATIONS, np.r_[np.ones(2), np.zeros(14)], 1)


def test_too_few_rings_are_refused(with_offsets: Case) -> None:
    plates = with_offsets.plates
    keep = [np.isin(r, (7, 8)) for r in plates.rings]
    obs = [
        PlaneObservation(o.normal_cam, o.distance_cam_m, o.points_lidar[k], pair_id=o.pair_id)
        for o, k in zip(plates.observations, keep, strict=True)
        if k.sum() >= 3
    ]
    rings = [r[k] for r, k in zip(plates.rings, keep, strict=True) if k.sum() >= 3]
    with pytest.raises(InputError, match=r"only 2 laser rings have >= 50 points"):
        solve_with_ring_offsets(obs, rings)


def test_rings_of_the_wrong_shape_are_refused(with_offsets: Case) -> None:
    plates = with_offsets.plates
    with pytest.raises(ValueError, match=r"rings must hold 16 arrays"):
        solve_with_ring_offsets(plates.observations, plates.rings[:3])
    bad = [r[:-1] if k == 0 else r for k, r in enumerate(plates.rings)]
    with pytest.raises(ValueError, match=r"rings\[0\] must be"):
        solve_with_ring_offsets(plates.observations, bad)


RNG_SEED = 5  # seeds the rng fixture of tests/conftest.py
