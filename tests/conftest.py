"""Fixtures shared by every test folder.

``rng`` is a fresh generator for each test, seeded by the test module's ``RNG_SEED`` (0 when it sets none);
a folder whose modules share one seed overrides ``rng_seed`` in its conftest. Helpers that build synthetic
cases are in :mod:`thermomap.testing`.
"""

from __future__ import annotations

import numpy as np
import pytest


@pytest.fixture
def rng_seed(request: pytest.FixtureRequest) -> int:
    """The test module's ``RNG_SEED``, 0 when it sets none."""
    return int(getattr(request.module, "RNG_SEED", 0))


@pytest.fixture
def rng(rng_seed: int) -> np.random.Generator:
    """A generator seeded by :func:`rng_seed`, new for every test."""
    return np.random.default_rng(rng_seed)
