"""RANSAC plane fitting with outliers."""

from __future__ import annotations

import logging
import re

import numpy as np
import pytest

from thermomap.geometry.plane import Plane, _distinct_triples, fit_plane_ransac

RNG_SEED = 314  # seeds the rng fixture of tests/conftest.py


def scene(
    rng: np.random.Generator, n: int = 2000, outlier_fraction: float = 0.4, sigma_m: float = 0.005
) -> tuple[Plane, np.ndarray, np.ndarray]:
    """A 1.2 m square target 3 m away plus outliers uniform in a 6 m box; returns truth, points, is_inlier."""
    truth = Plane(np.array([0.9, 0.3, -0.3]), 3.0)
    n_out = round(outlier_fraction * n)
    e1 = np.cross(truth.normal, [0.0, 0.0, 1.0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(truth.normal, e1)
    ab = rng.uniform(-0.6, 0.6, size=(n - n_out, 2))
    on_plane = (
        truth.point
        + ab[:, :1] * e1
        + ab[:, 1:] * e2
        + sigma_m * rng.normal(size=(n - n_out, 1)) * truth.normal
    )
    outliers = rng.uniform(-3.0, 3.0, size=(n_out, 3)) + truth.point
    points = np.vstack([on_plane, outliers])
    is_inlier = np.r_[np.ones(n - n_out, bool), np.zeros(n_out, bool)]
    order = rng.permutation(n)
    return truth, points[order], is_inlier[order]


def test_ransac_recovers_the_plane_with_40_percent_outliers(rng: np.random.Generator) -> None:
    truth, points, is_inlier = scene(rng)
    plane, inliers = fit_plane_ransac(points, threshold_m=0.02, rng=rng)
    assert plane.angle_to(truth) < np.deg2rad(0.2)
    assert plane.distance == pytest.approx(truth.distance, abs=0.002)
    assert inliers.dtype == bool and inliers.shape == (points.shape[0],)
    assert np.count_nonzero(inliers & is_inlier) >= 0.99 * np.count_nonzero(is_inlier)
    # Only outliers that happen to fall in the 4 cm slab around the plane are accepted.
    assert np.count_nonzero(inliers & ~is_inlier) <= 0.03 * np.count_nonzero(~is_inlier)
    np.testing.assert_array_equal(inliers, np.abs(plane.signed_distance(points)) <= 0.02)


def test_ransac_is_reproducible_for_the_same_seed(rng: np.random.Generator) -> None:
    _, points, _ = scene(rng, outlier_fraction=0.7)
    a, mask_a = fit_plane_ransac(points, 0.02, np.random.default_rng(5))
    b, mask_b = fit_plane_ransac(points, 0.02, np.random.default_rng(5))
    np.testing.assert_array_equal(a.normal, b.normal)
    assert a.distance == b.distance
    np.testing.assert_array_equal(mask_a, mask_b)


def test_ransac_iteration_count_adapts_to_the_inlier_ratio(
    rng: np.random.Generator, caplog: pytest.LogCaptureFixture
) -> None:
    def hypotheses_used(points: np.ndarray) -> int:
        caplog.clear()
        with caplog.at_level(logging.DEBUG, logger="thermomap.geometry.plane"):
            fit_plane_ransac(points, 0.02, rng, max_iterations=100_000)
        match = re.search(r"(\d+) hypotheses", caplog.text)
        assert match is not None
        return int(match.group(1))

    clean = hypotheses_used(scene(rng, outlier_fraction=0.0)[1])
    noisy = hypotheses_used(scene(rng, outlier_fraction=0.6)[1])
    # 0.999 confidence needs 1 sample at inlier ratio w = 1 (the first batch of 16 is drawn)
    # and log(0.001) / log(1 - 0.4**3) = 105 at w = 0.4 (batches of 16, 32, 64).
    assert clean == 16
    assert 100 <= noisy <= 112


def test_ransac_raises_when_no_plane_has_enough_inliers(rng: np.random.Generator) -> None:
    cloud = rng.uniform(-1.0, 1.0, size=(300, 3))
    with pytest.raises(ValueError, match="no plane has 200 inliers"):
        fit_plane_ransac(cloud, 0.01, rng, max_iterations=200, min_inliers=200)
    line = np.outer(np.linspace(0.0, 1.0, 20), [1.0, 1.0, 0.0])
    with pytest.raises(ValueError, match="no plane"):
        fit_plane_ransac(line, 0.01, rng, max_iterations=50)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"threshold_m": 0.0}, "threshold_m"),
        ({"confidence": 1.0}, "confidence"),
        ({"max_iterations": 0}, "max_iterations"),
        ({"min_inliers": 2}, "min_inliers"),
    ],
)
def test_ransac_rejects_bad_arguments(
    kwargs: dict[str, float], message: str, rng: np.random.Generator
) -> None:
    args: dict[str, object] = {"threshold_m": 0.01, "rng": rng, **kwargs}
    with pytest.raises(ValueError, match=message):
        fit_plane_ransac(rng.normal(size=(10, 3)), **args)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="at least 3"):
        fit_plane_ransac(np.zeros((2, 3)), 0.01, rng)
    with pytest.raises(ValueError, match="Generator"):
        fit_plane_ransac(rng.normal(size=(10, 3)), 0.01, 42)  # type: ignore[arg-type]


def test_sampled_triples_are_distinct_and_uniform(rng: np.random.Generator) -> None:
    triples = _distinct_triples(7, 70_000, rng)
    assert np.all(triples[:, 0] != triples[:, 1])
    assert np.all(triples[:, 0] != triples[:, 2])
    assert np.all(triples[:, 1] != triples[:, 2])
    for column in triples.T:
        counts = np.bincount(column, minlength=7)
        np.testing.assert_allclose(counts / 10_000, 1.0, atol=0.05)
    assert _distinct_triples(3, 100, rng).min() >= 0 and np.all(
        np.sort(_distinct_triples(3, 100, rng), 1) == [0, 1, 2]
    )


def test_ransac_on_three_points_returns_their_plane(rng: np.random.Generator) -> None:
    points = np.array([[1.0, 0.0, 2.0], [0.0, 1.0, 2.0], [-1.0, -1.0, 2.0]])
    plane, inliers = fit_plane_ransac(points, 1e-6, rng)
    np.testing.assert_allclose(plane.normal, [0.0, 0.0, 1.0], atol=1e-12)
    assert plane.distance == pytest.approx(2.0)
    assert inliers.all()
