"""Fixtures of the emissivity tests: the folder's seed and the default plate stack of
:mod:`thermomap.testing.emissivity_plate`."""

from __future__ import annotations

import numpy as np
import pytest

from thermomap.testing.emissivity_plate import Stack, make_stack


@pytest.fixture
def rng_seed() -> int:
    """The seed of every emissivity test's ``rng`` (tests/conftest.py)."""
    return 20161


@pytest.fixture(scope="module")
def plate_stack() -> Stack:
    """The default stack: 160×120 pixels, 60 views from 0 to 70°, 30 mK NETD."""
    return make_stack(np.random.default_rng(317))
