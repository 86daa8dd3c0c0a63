"""Simulated calibration recordings and their truth, for the acquisition and verification tests.

Small scenarios keep the acquisition tests fast: a plate at 4 static poses and a trihedron at 3, each held
for 0.6 s (6 scans, 15 images) and moved in 0.4 s (:func:`simulate_calibration_run`; the tests acquire them
with the ``thermomap acquire`` command and wrap the result with :func:`sim_run`). The truth
(``ground_truth.yml``/``.npz``) says which stamps are static and where the target was. The verification
and ``thermomap verify`` tests share one 6-pose plate dataset (:func:`plate_dataset`).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
import yaml

from thermomap.acquisition import acquire, open_source
from thermomap.acquisition.dataset import MANIFEST, write_dataset
from thermomap.geometry import Transform
from thermomap.io.calibration_file import read_calibration
from thermomap.sim.recording import write_recording
from thermomap.sim.scenarios import CalibrationOptions, simulate_calibration


@dataclass(frozen=True)
class SimRun:
    """A simulated recording, its acquired dataset and the acquire command's output."""

    folder: Path
    bag: Path
    dataset: Path
    stdout: str
    truth: dict[str, Any]
    arrays: dict[str, npt.NDArray[Any]]

    @property
    def T_true(self) -> Transform:
        calib = read_calibration(self.folder / "true_calibration.yml")
        assert calib.T_cam_lidar is not None
        return Transform.from_matrix(calib.T_cam_lidar)

    def manifest(self) -> dict[str, Any]:
        loaded: dict[str, Any] = yaml.safe_load((self.dataset / "dataset.yml").read_text())
        return loaded


def _simulate(kind: str, poses: int, seed: int, out: Path) -> Path:
    options = CalibrationOptions(poses=poses, hold_s=0.6, move_s=0.4)
    return write_recording(simulate_calibration(kind, options, seed), out / kind)


def simulate_calibration_run(kind: str, poses: int, seed: int, tmp: Path) -> Path:
    """Simulate ``kind`` ("plate" or "trihedron") at ``poses`` short poses into ``tmp``; its folder."""
    return _simulate(kind, poses, seed, tmp)


def sim_run(folder: Path, kind: str, dataset: Path, stdout: str) -> SimRun:
    """The run of a simulated recording, with its truth, once its dataset is acquired."""
    truth = yaml.safe_load((folder / "ground_truth.yml").read_text())
    with np.load(folder / "ground_truth.npz") as npz:
        arrays = {k: npz[k] for k in npz.files}
    return SimRun(folder, folder / f"{kind}.bag", dataset, stdout, truth, arrays)


def plate_dataset(base: Path) -> Path:
    """The dataset of a simulated 6-pose plate recording (seed 11), built once and reused from ``base``.

    Parameters
    ----------
    base : Path
        The folder that holds ``verify_recording`` and ``verify_dataset/d``; pytest's session temp folder,
        so that every test of the session shares one build.

    Returns
    -------
    Path
        The dataset folder ``base / "verify_dataset" / "d"``.
    """
    folder = base / "verify_dataset" / "d"
    if (folder / MANIFEST).is_file():
        return folder
    rec = simulate_calibration("plate", CalibrationOptions(poses=6), 11)
    out = write_recording(rec, base / "verify_recording", overwrite=True)
    source = open_source(out / "plate.bag")
    assert rec.target is not None
    acq = acquire(source, rec.target, rec.rig.intrinsics)
    assert len(acq.poses) == 6, acq.summary()
    return write_dataset(acq, base / "verify_dataset", source, folder_name="d")
