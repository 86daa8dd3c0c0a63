"""Simulated calibration recordings, acquired through the CLI once per session
(:mod:`thermomap.testing.acquire_runs`)."""

from __future__ import annotations

import pytest

from thermomap.testing.acquire_runs import SimRun, run_scenario


@pytest.fixture(scope="session")
def plate_run(tmp_path_factory: pytest.TempPathFactory) -> SimRun:
    return run_scenario("plate", 4, 11, tmp_path_factory.mktemp("acq_plate"))


@pytest.fixture(scope="session")
def trihedron_run(tmp_path_factory: pytest.TempPathFactory) -> SimRun:
    return run_scenario("trihedron", 3, 12, tmp_path_factory.mktemp("acq_tri"))
