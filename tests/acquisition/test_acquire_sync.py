"""Synchronisation: nearest image stamp within the tolerance, against a brute-force search."""

from __future__ import annotations

import numpy as np
import pytest

from thermomap.acquisition.sync import MAX_DT_NS_LIMIT, check_max_dt_ns, nearest_stamps

RNG_SEED = 7  # seeds the rng fixture of tests/conftest.py


def _brute_force(query: np.ndarray, stamps: np.ndarray, max_dt: int) -> np.ndarray:
    out = np.full(query.size, -1)
    for k, q in enumerate(query):
        dt = np.abs(stamps - q)
        if dt.size and dt.min() <= max_dt:
            best = np.flatnonzero(dt == dt.min())
            out[k] = best[np.argmin(stamps[best])]  # ties: the earlier stamp
    return out


def test_matches_brute_force_on_unsorted_jittered_clocks(rng: np.random.Generator) -> None:
    # 25 Hz images and 10 Hz clouds with millisecond jitter, shuffled (bags need not be in stamp order).
    images = (np.arange(250) * 40_000_000 + rng.integers(-2_000_000, 2_000_000, 250)).astype(np.int64)
    clouds = (np.arange(100) * 100_000_000 + 7_300_000 + rng.integers(-1_000_000, 1_000_000, 100)).astype(
        np.int64
    )
    images = rng.permutation(images)
    clouds = rng.permutation(clouds)
    for max_dt in (0, 5_000_000, 20_000_000, MAX_DT_NS_LIMIT):
        index, dt = nearest_stamps(clouds, images, max_dt)
        expected = _brute_force(clouds, images, max_dt)
        np.testing.assert_array_equal(index, expected)
        found = index >= 0
        np.testing.assert_array_equal(dt[found], images[index[found]] - clouds[found])
        assert np.all(np.abs(dt) <= max_dt) and np.all(dt[~found] == 0)


def test_ties_take_the_earlier_stamp_and_images_can_be_shared() -> None:
    index, dt = nearest_stamps([50, 52, 1000], [100, 0, 48], 60)
    assert index.tolist() == [2, 2, -1]
    assert dt.tolist() == [-2, -4, 0]
    index, _ = nearest_stamps([50], [100, 0], 50)
    assert index.tolist() == [1]


def test_empty_inputs() -> None:
    index, dt = nearest_stamps([1, 2], np.zeros(0, dtype=np.int64), 10)
    assert index.tolist() == [-1, -1] and dt.tolist() == [0, 0]
    index, dt = nearest_stamps(np.zeros(0, dtype=np.int64), [1], 10)
    assert index.shape == (0,) and dt.shape == (0,)


@pytest.mark.parametrize("bad", [-1, MAX_DT_NS_LIMIT + 1, 1.5, True, "20"])
def test_tolerance_is_checked(bad: object) -> None:
    with pytest.raises(ValueError, match="max_dt_ns"):
        check_max_dt_ns(bad)  # type: ignore[arg-type]


def test_stamps_must_be_integer_vectors() -> None:
    with pytest.raises(ValueError, match=r"query_ns must have shape \(N,\), got \(2, 2\)"):
        nearest_stamps([[1, 2], [3, 4]], [1], 10)
    with pytest.raises(ValueError, match="integer nanoseconds, got dtype float64"):
        nearest_stamps([1], [1.5], 10)
