"""Simulated calibration recordings, acquired with the ``thermomap acquire`` command once per session
(:mod:`thermomap.testing.acquire_runs`)."""

from __future__ import annotations

import contextlib
import io
from collections.abc import Callable
from pathlib import Path

import pytest

from thermomap.cli.main import main
from thermomap.testing.acquire_runs import SimRun, sim_run, simulate_calibration_run

AcquireCli = Callable[..., tuple[Path, str]]


def _acquire_cli(folder: Path, kind: str, out: Path, *extra: str) -> tuple[Path, str]:
    """Run ``thermomap acquire`` on a simulated recording; return the dataset folder and stdout."""
    args = ["-q", "acquire", str(folder / f"{kind}.bag"), "--target", str(folder / "target.yml")]
    args += ["--intrinsics", str(folder / "true_intrinsics.yml"), "--out", str(out), *extra]
    buffer = io.StringIO()
    with contextlib.redirect_stdout(buffer):
        assert main(args) == 0
    (dataset,) = [p for p in out.iterdir() if (p / "dataset.yml").is_file()]
    return dataset, buffer.getvalue()


def _run(kind: str, poses: int, seed: int, tmp: Path) -> SimRun:
    folder = simulate_calibration_run(kind, poses, seed, tmp)
    dataset, stdout = _acquire_cli(folder, kind, tmp / f"{kind}_dataset")
    return sim_run(folder, kind, dataset, stdout)


@pytest.fixture(scope="session")
def acquire_cli() -> AcquireCli:
    """``acquire_cli(folder, kind, out, *extra_arguments) -> (dataset, stdout)``."""
    return _acquire_cli


@pytest.fixture(scope="session")
def plate_run(tmp_path_factory: pytest.TempPathFactory) -> SimRun:
    return _run("plate", 4, 11, tmp_path_factory.mktemp("acq_plate"))


@pytest.fixture(scope="session")
def trihedron_run(tmp_path_factory: pytest.TempPathFactory) -> SimRun:
    return _run("trihedron", 3, 12, tmp_path_factory.mktemp("acq_tri"))
