"""Deskewing: points fired from a moving sensor, moved to one reference time, against known geometry."""

from __future__ import annotations

import numpy as np
import pytest

from thermomap.errors import InputError
from thermomap.geometry import PoseTrack, Transform, so3_exp
from thermomap.mapping.motion import check_coverage, deskew

T0 = 1_000_000_000


def _moving_track(speed_mps: float = 1.5, turn_dps: float = 45.0) -> PoseTrack:
    """A sensor driving an arc, sampled at 50 Hz for 0.4 s."""
    stamps = T0 + np.arange(0, 400_000_001, 20_000_000)
    poses = []
    for s in stamps:
        t = (s - T0) / 1e9
        yaw = np.radians(turn_dps) * t
        poses.append(Transform(so3_exp([0.02 * np.sin(8 * t), 0.0, yaw]), [speed_mps * t, 0.3 * t * t, 0.0]))
    return PoseTrack.from_samples(stamps, poses)


def test_deskewed_points_are_where_the_sensor_at_the_reference_time_sees_them() -> None:
    rng = np.random.default_rng(3)
    track = _moving_track()
    world = rng.uniform([-6, -6, -1], [6, 6, 2], (600, 3))
    times = T0 + 50_000_000 + np.sort(rng.integers(0, 100_000_000, world.shape[0]))
    raw = np.stack([track.at(int(t)).inverse().apply(p) for t, p in zip(times, world, strict=True)])
    ref = T0 + 180_000_000  # an image after the sweep
    out = deskew(raw, times, track, ref)
    expected = track.at(ref).inverse().apply(world)
    # Times are grouped to 10 µs: at 1.5 m/s and 45 °/s at 8 m that is < 0.1 mm.
    assert np.abs(out.points - expected).max() < 1e-4
    assert out.max_shift_m > 0.1  # the uncompensated points are off by decimetres
    assert np.abs(raw - expected).max() > 0.1


def test_standing_still_leaves_the_points_untouched() -> None:
    T = Transform(so3_exp([0.1, -0.2, 0.3]), [1.0, 2.0, 3.0])
    track = PoseTrack.from_samples([T0, T0 + 200_000_000], [T, T])
    points = np.random.default_rng(1).normal(size=(500, 3))
    out = deskew(points, np.full(500, T0 + 50_000_000), track, T0 + 120_000_000)
    assert np.array_equal(out.points, points) and out.max_shift_m == 0.0


def test_gaps_and_short_trajectories_are_refused() -> None:
    track = _moving_track()
    check_coverage(track, T0 + 10_000_000, T0 + 300_000_000, 100_000_000)
    with pytest.raises(InputError, match="does not cover"):
        check_coverage(track, T0 + 300_000_000, T0 + 500_000_000, 100_000_000)
    holed = PoseTrack.from_samples(
        [T0, T0 + 20_000_000, T0 + 200_000_000], [track.poses[0], track.poses[1], track.poses[10]]
    )
    with pytest.raises(InputError, match=r"gap of 180\.0 ms"):
        check_coverage(holed, T0 + 10_000_000, T0 + 190_000_000, 100_000_000)


def test_matrices_at_agrees_with_at() -> None:
    track = _moving_track()
    stamps = T0 + np.array([-5, 0, 7_000_000, 20_000_000, 399_999_999, 400_000_000, 400_000_001])
    many = track.matrices_at(stamps)
    for s, M in zip(stamps, many, strict=True):
        one = track.at(int(s))
        if one is None:
            assert np.isnan(M).all()
        else:
            assert np.abs(one.matrix - M).max() < 1e-12
