from __future__ import annotations

import numpy as np
import numpy.typing as npt
import pytest
from scipy.optimize import least_squares

from thermomap.emissivity import DIELECTRIC, METAL, MaterialPrior, batched_least_squares
from thermomap.emissivity.perpixel import PixelResiduals, starting_points
from thermomap.radiometry import DEFAULT_CONSTANTS, apparent_temperature, directional_emissivity

Array = npt.NDArray[np.float64]


def _decay_problem(rng: np.random.Generator, P: int = 40, M: int = 25) -> tuple[Array, Array, Array]:
    """P independent fits of ``a·exp(−b t) + c`` to noisy samples."""
    t = np.linspace(0.0, 4.0, M)
    truth = np.column_stack([rng.uniform(1, 3, P), rng.uniform(0.3, 2.0, P), rng.uniform(-1, 1, P)])
    y = truth[:, :1] * np.exp(-truth[:, 1:2] * t) + truth[:, 2:3] + rng.normal(0, 0.01, (P, M))
    return t, y, truth


def test_batched_lm_matches_scipy_on_independent_decay_fits(rng: np.random.Generator) -> None:
    t, y, truth = _decay_problem(rng)

    def fun(x: Array, idx: npt.NDArray[np.intp]) -> tuple[Array, Array]:
        e = np.exp(-x[:, 1:2] * t)
        r = x[:, :1] * e + x[:, 2:3] - y[idx]
        J = np.stack([e, -x[:, :1] * t * e, np.ones_like(e)], axis=2)
        return r, J

    x0 = np.tile([1.0, 1.0, 0.0], (y.shape[0], 1))
    res = batched_least_squares(fun, x0)
    assert res.converged.all()
    for p in range(y.shape[0]):
        ref = least_squares(
            lambda x, p=p: x[0] * np.exp(-x[1] * t) + x[2] - y[p], x0[p], method="lm", xtol=1e-14, ftol=1e-14
        )
        np.testing.assert_allclose(res.x[p], ref.x, rtol=1e-6, atol=1e-8)
        assert res.cost[p] == pytest.approx(ref.cost, rel=1e-9)
    np.testing.assert_allclose(res.x, truth, atol=0.1)  # and the fits are right


def test_batched_lm_matches_scipy_on_the_seeds_per_pixel_model(rng: np.random.Generator) -> None:
    """Equation 9 on dielectric and aluminium-paint pixels, conditioned by 3 mK noise and views to 85°.

    Same minimum as SciPy's MINPACK from the same start, and close to the truth.
    """
    F = 60
    theta = np.radians(np.linspace(0.0, 85.0, F))[None, :] + rng.uniform(0, 0.05, (6, 1))
    nk = np.array([[1.5, 0.1], [1.6, 0.2], [1.45, 0.05], [4.0, 4.5], [3.5, 5.0], [5.0, 4.0]])
    T_obj = rng.uniform(310.0, 330.0, (6, 1))
    eps = directional_emissivity(theta, nk[:, :1], nk[:, 1:])
    T = apparent_temperature(T_obj, 295.0, eps) + rng.normal(0, 0.003, theta.shape)
    fun = PixelResiduals(T, theta, DEFAULT_CONSTANTS)
    labels = np.array([DIELECTRIC] * 3 + [METAL] * 3)
    x0 = starting_points(
        fun,
        labels,
        {METAL: MaterialPrior(4.0, 5.0, 1.0, 1.0), DIELECTRIC: MaterialPrior(1.5, 0.1, 1.0, 1.0)},
        294.0,
        DEFAULT_CONSTANTS,
    )
    res = batched_least_squares(fun, x0, max_iter=500, ftol=1e-15, xtol=1e-12)
    for p in range(6):

        def single(x: Array, p: int = p) -> Array:
            return fun(x[None, :], np.array([p]))[0][0]

        def jac(x: Array, p: int = p) -> Array:
            return fun(x[None, :], np.array([p]))[1][0]

        ref = least_squares(
            single, x0[p], jac=jac, method="lm", xtol=1e-15, ftol=1e-15, gtol=1e-15, max_nfev=5000
        )
        assert res.cost[p] <= ref.cost * (1 + 1e-6) + 1e-12
        np.testing.assert_allclose(res.x[p, 2:], ref.x[2:], atol=1e-4)  # temperatures agree to 0.1 mK
        np.testing.assert_allclose(np.exp(res.x[p, :2]), np.exp(ref.x[:2]), rtol=1e-4)
    assert res.converged.all()
    np.testing.assert_allclose(res.x[:, 2], T_obj[:, 0], atol=0.1)
    np.testing.assert_allclose(res.x[:, 3], 295.0, atol=0.1)


def test_batched_lm_rejects_bad_starts_and_shapes() -> None:
    def fun(x: Array, idx: npt.NDArray[np.intp]) -> tuple[Array, Array]:
        return x - 1.0, np.ones((x.shape[0], 1, 1))

    with pytest.raises(ValueError, match=r"\(P, D\)"):
        batched_least_squares(fun, np.zeros(3))
    with pytest.raises(ValueError, match="finite"):
        batched_least_squares(fun, np.array([[np.nan]]))

    def wrong(x: Array, idx: npt.NDArray[np.intp]) -> tuple[Array, Array]:
        return x - 1.0, np.ones((x.shape[0], 2, 1))

    with pytest.raises(ValueError, match="Jacobian"):
        batched_least_squares(wrong, np.zeros((2, 1)))


def test_batched_lm_rejects_steps_into_invalid_regions() -> None:
    """A residual that is NaN for x < 0 (a domain bound): the solver never lands there."""

    def fun(x: Array, idx: npt.NDArray[np.intp]) -> tuple[Array, Array]:
        with np.errstate(invalid="ignore"):
            r = np.sqrt(x) - 0.1  # minimum at x = 0.01, close to the bound
        return r, (0.5 / np.sqrt(np.abs(x) + 1e-300))[:, :, None]

    res = batched_least_squares(fun, np.array([[4.0], [9.0]]))
    assert res.converged.all()
    np.testing.assert_allclose(res.x[:, 0], 0.01, rtol=1e-6)
