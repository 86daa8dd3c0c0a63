"""Plate planes between LiDAR scans: interpolation to image stamps and the choice among candidates."""

from __future__ import annotations

import numpy as np
import pytest

from thermomap.geometry import Plane
from thermomap.pipeline.emissivity import planes_at_stamps

MS = 1_000_000


def _plane(angle_rad: float, distance_m: float) -> Plane:
    return Plane(np.array([np.sin(angle_rad), 0.0, np.cos(angle_rad)]), distance_m)


def test_a_plane_turning_at_a_constant_rate_is_interpolated_exactly() -> None:
    rate, speed = np.radians(30.0), 0.2  # rad/s, m/s
    plane_stamps = np.arange(5) * 100 * MS
    planes = [_plane(rate * t / 1e9, 1.5 + speed * t / 1e9) for t in plane_stamps]
    stamps = np.array([0, 40, 137, 250, 399]) * MS
    out = planes_at_stamps(stamps, plane_stamps, planes, max_gap_ns=150 * MS)
    for stamp, plane in zip(stamps, out, strict=True):
        assert plane is not None
        truth = _plane(rate * stamp / 1e9, 1.5 + speed * stamp / 1e9)
        assert plane.angle_to(truth) < 1e-9
        assert abs(plane.distance - truth.distance) < 1e-9


def test_stamps_far_from_any_plane_get_none() -> None:
    plane_stamps = np.array([0, 100, 400]) * MS  # a scan missing between 100 and 400 ms
    planes = [_plane(0.0, 1.0), _plane(0.1, 1.0), _plane(0.4, 1.0)]
    stamps = np.array([-50, -10, 260, 410, 500]) * MS
    out = planes_at_stamps(stamps, plane_stamps, planes, max_gap_ns=150 * MS)
    assert (
        out[0] is None and out[2] is None and out[4] is None
    )  # 50 ms outside, 160 ms into a 300 ms hole, 100 ms outside
    assert out[1] is planes[0] and out[3] is planes[2]  # within a fifth of the gap: the nearest plane


def test_bad_plane_stamps_raise() -> None:
    planes = [_plane(0.0, 1.0), _plane(0.1, 1.0)]
    with pytest.raises(ValueError, match="strictly increasing"):
        planes_at_stamps([0], np.array([100, 100]), planes, max_gap_ns=MS)
    with pytest.raises(ValueError, match="shape"):
        planes_at_stamps([0], np.array([100]), planes, max_gap_ns=MS)
