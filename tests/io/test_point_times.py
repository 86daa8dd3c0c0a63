"""Per-point capture times from each driver's time field, and the refusals of bad ones."""

from __future__ import annotations

import numpy as np
import pytest

from thermomap.errors import InputError
from thermomap.io.point_times import point_times_ns, time_field
from thermomap.types import PointCloud

STAMP = 1_700_000_000_000_000_000
N_COLUMNS, N_RINGS = 50, 4


def _cloud(field: str, values: np.ndarray, stamp: int = STAMP, ring: bool = True) -> PointCloud:
    n = values.shape[0]
    fields = {field: values}
    if ring:
        fields["ring"] = np.tile(np.arange(N_RINGS, dtype=np.uint16), n // N_RINGS)
    return PointCloud(np.ones((n, 3)), fields, stamp, "lidar")


def _true_offsets_ns() -> np.ndarray:
    """Column-major firing order over 0.1 s: N_COLUMNS columns of N_RINGS firings 2 µs apart."""
    column = np.repeat(np.arange(N_COLUMNS) * 2_000_000, N_RINGS)
    return column + np.tile(np.arange(N_RINGS) * 2_000, N_COLUMNS)


def test_every_driver_convention_gives_the_same_absolute_times() -> None:
    offsets = _true_offsets_ns()
    truth = STAMP + offsets
    end_stamp = STAMP + int(offsets.max())
    cases = [
        (_cloud("time", (offsets / 1e9).astype(np.float32)), "start"),  # Velodyne
        (_cloud("t", offsets.astype(np.uint32)), "start"),  # Ouster, stamp at start
        (_cloud("t", offsets.astype(np.uint32), stamp=end_stamp), "end"),  # Ouster, stamp at the end
        (_cloud("offset_time", offsets.astype(np.uint32)), "start"),  # Livox
        (_cloud("timestamp", (truth / 1e9).astype(np.float64), stamp=0), "start"),  # Hesai, seconds
        (_cloud("timestamp", truth.astype(np.float64), stamp=0), "start"),  # Livox, nanoseconds
    ]
    for cloud, stamp_at in cases:
        got = point_times_ns(cloud, stamp_at=stamp_at, sweep_period_ns=100_000_000)  # type: ignore[arg-type]
        tolerance = 2_000 if time_field(cloud) == "timestamp" else 10  # float64 seconds: ~0.2 µs at 1.7e9 s
        assert np.abs(got - truth).max() <= tolerance, time_field(cloud)


def test_a_cloud_without_a_time_field_is_refused_in_one_line() -> None:
    with pytest.raises(InputError, match="no per-point time field") as err:
        point_times_ns(
            PointCloud(np.ones((4, 3)), {"intensity": np.ones(4, np.float32)}, STAMP), name="x.bag"
        )
    assert "\n" not in str(err.value) and "x.bag" in str(err.value)


def test_times_going_back_along_a_ring_are_refused() -> None:
    offsets = _true_offsets_ns()
    scrambled = offsets.copy()
    scrambled[40], scrambled[80] = scrambled[80], scrambled[40]  # same ring (index % 4 == 0)
    with pytest.raises(InputError, match="goes back"):
        point_times_ns(_cloud("t", scrambled.astype(np.uint32)))
    # Ring-major storage (Ouster's organised rows) is firing order along every ring: accepted.
    order = np.argsort(np.tile(np.arange(N_RINGS), N_COLUMNS), kind="stable")
    cloud = _cloud("t", offsets.astype(np.uint32))
    assert point_times_ns(cloud.select(order)).size == offsets.size


def test_a_span_longer_than_the_sweep_is_refused() -> None:
    offsets_s = _true_offsets_ns() / 1e9
    milliseconds_as_seconds = _cloud("time", (offsets_s * 1000.0).astype(np.float32))  # wrong unit
    with pytest.raises(InputError, match=r"spans .* more than a sweep"):
        point_times_ns(milliseconds_as_seconds, sweep_period_ns=100_000_000)
