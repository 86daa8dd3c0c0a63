from __future__ import annotations

import numpy as np
import pytest

from thermomap.emissivity.model import THETA_GRID, AngleLookup, EmissivityTable, emissivity_and_gradient
from thermomap.radiometry import directional_emissivity

MATERIALS = [(30.0, 45.0), (4.0, 4.5), (1.5, 0.1), (1.55, 0.05)]


@pytest.mark.parametrize(("n", "k"), MATERIALS)
def test_emissivity_matches_radiometry_and_its_gradient_matches_finite_differences(
    n: float, k: float
) -> None:
    theta = np.radians(np.linspace(0.0, 88.0, 89))
    eps, dn, dk = emissivity_and_gradient(np.cos(theta), n, k)
    np.testing.assert_allclose(eps, directional_emissivity(theta, n, k), atol=1e-14)
    h = 1e-6
    fd_n = (directional_emissivity(theta, n + h, k) - directional_emissivity(theta, n - h, k)) / (2 * h)
    k_lo = max(k - h, 0.0)
    fd_k = (directional_emissivity(theta, n, k + h) - directional_emissivity(theta, n, k_lo)) / (k + h - k_lo)
    np.testing.assert_allclose(dn, fd_n, atol=1e-8 * max(1.0, np.abs(fd_n).max()))
    np.testing.assert_allclose(dk, fd_k, atol=1e-6 * max(1.0, np.abs(fd_k).max()))


def test_gradient_broadcasts_per_pixel_constants() -> None:
    c = np.cos(np.radians([[0.0, 30.0, 60.0], [10.0, 40.0, 70.0]]))
    n = np.array([[30.0], [1.5]])
    k = np.array([[45.0], [0.1]])
    eps, dn, dk = emissivity_and_gradient(c, n, k)
    for row in range(2):
        e_row, dn_row, dk_row = emissivity_and_gradient(c[row], n[row, 0], k[row, 0])
        np.testing.assert_array_equal(eps[row], e_row)
        np.testing.assert_array_equal(dn[row], dn_row)
        np.testing.assert_array_equal(dk[row], dk_row)


@pytest.mark.parametrize(("n", "k"), MATERIALS[:3])
def test_table_interpolates_to_a_few_millionths(n: float, k: float, rng: np.random.Generator) -> None:
    table = EmissivityTable.build(n, k)
    for max_deg, tol in ((70.0, 3e-7), (85.0, 3e-6)):
        theta = rng.uniform(0.0, np.radians(max_deg), 5000)
        exact = directional_emissivity(theta, n, k)
        assert np.max(np.abs(table(theta) / exact - 1.0)) < tol
    lookup = AngleLookup(theta[None, :])
    np.testing.assert_allclose(lookup(table.eps)[0], table(theta), rtol=1e-13)
    # tabulated log-derivatives are n ∂ε/∂n and k ∂ε/∂k
    _, dn, dk = emissivity_and_gradient(np.cos(THETA_GRID[:100]), n, k)
    np.testing.assert_allclose(table.eps_ln_n[:100], n * dn, rtol=1e-12)
    np.testing.assert_allclose(table.eps_ln_k[:100], k * dk, rtol=1e-12)


def test_table_rejects_invalid_constants() -> None:
    with pytest.raises(ValueError, match="positive"):
        EmissivityTable.build(-1.0, 0.0)


def test_sum_matrix_gives_weighted_sums_over_views(rng: np.random.Generator) -> None:
    theta = rng.uniform(0.0, 1.4, (7, 30))
    theta[2, 5] = np.nan  # a missing view has zero weight
    weights = rng.uniform(0.5, 2.0, theta.shape)
    lookup = AngleLookup(theta)
    phi = np.column_stack([np.cos(THETA_GRID) ** 2, THETA_GRID])
    sums = lookup.sum_matrix(weights) @ phi
    valid = np.isfinite(theta)
    for j in range(phi.shape[1]):
        direct = np.where(valid, weights * lookup(phi[:, j]), 0.0).sum(axis=0)  # missing views: zero weight
        np.testing.assert_allclose(sums[:, j], direct, rtol=1e-12)
    exact = np.where(valid, weights * np.nan_to_num(theta), 0.0).sum(axis=0)
    np.testing.assert_allclose(sums[:, 1], exact, rtol=1e-12)  # θ itself interpolates exactly
