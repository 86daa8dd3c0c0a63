"""Mapping from a driving robot: motion compensation against the ``drive`` simulation's per-point truth.

One short drive (0.3 s: 3 clouds, 8 images) at 1 m/s and 30 °/s; the numbers of the full 2 s runs and
of the second configuration are in ``docs/mapping.md``.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from thermomap.cli.main import main
from thermomap.errors import InputError
from thermomap.pipeline.evaluate import MotionScore, score_motion
from thermomap.pipeline.mapping import MapRunOptions, map_recording
from thermomap.sim.recording import Recording, write_recording
from thermomap.sim.scenarios import DriveOptions, simulate_drive


@pytest.fixture(scope="module")
def drive(tmp_path_factory: pytest.TempPathFactory) -> tuple[Recording, Path]:
    rec = simulate_drive(DriveOptions(duration_s=0.3), seed=5)
    return rec, write_recording(rec, tmp_path_factory.mktemp("drive") / "drive")


def test_compensation_recovers_what_the_moving_camera_sees(
    drive: tuple[Recording, Path], tmp_path: Path
) -> None:
    _, folder = drive
    compensated = score_motion_of(folder, tmp_path / "on", deskew="auto")
    baseline = score_motion_of(folder, tmp_path / "off", deskew="off")
    assert compensated.visible_within_half_k >= 0.975
    assert compensated.smooth_within_half_k >= 0.995
    assert baseline.visible_within_half_k < compensated.visible_within_half_k - 0.03


def test_odometry_alone_is_nearly_as_good(drive: tuple[Recording, Path], tmp_path: Path) -> None:
    """KISS-ICP on the clouds alone; over these 3 sweeps (its start-up), over 2 s 98 % (docs)."""
    _, folder = drive
    options = MapRunOptions(trajectory="odometry")
    result = map_recording(folder / "drive.bag", folder / "true_calibration.yml", tmp_path / "o", options)
    assert result.trajectory == "odometry"
    assert score_motion(tmp_path / "o", folder).visible_within_half_k >= 0.96


def score_motion_of(folder: Path, out: Path, deskew: str) -> MotionScore:
    options = MapRunOptions(deskew=deskew, trajectory="tf")
    map_recording(folder / "drive.bag", folder / "true_calibration.yml", out, options)
    return score_motion(out, folder)


def _one_line_exit_2(code: int, err: str, *fragments: str) -> None:
    lines = err.strip().splitlines()
    assert code == 2 and len(lines) == 1 and "Traceback" not in err, err
    for fragment in fragments:
        assert fragment in err, err


def _cli(folder: Path, bag: Path, out: Path, *extra: str) -> int:
    calibration = folder / "true_calibration.yml"
    return main(["-q", "map", str(bag), "--calibration", str(calibration), "--out", str(out), *extra])


def test_bad_motion_input_is_one_line_and_exit_2(
    drive: tuple[Recording, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    rec, folder = drive
    # Clouds without a time field, compensation asked for.
    no_time = dataclasses.replace(rec, clouds=[c.select(np.ones(len(c), bool)) for c in rec.clouds])
    for cloud in no_time.clouds:
        del cloud.fields["time"]
    bare = write_recording(no_time, tmp_path / "bare")
    _one_line_exit_2(
        _cli(folder, bare / "drive.bag", tmp_path / "o1", "--deskew", "on"),
        capsys.readouterr().err,
        "no per-point time field",
    )
    assert not (tmp_path / "o1").exists()
    # A /tf gap longer than a sweep in the middle of the recording.
    stamps = np.array([s for s, _ in rec.transforms])
    middle = (stamps > stamps[0] + 120_000_000) & (stamps < stamps[0] + 260_000_000)
    holed = dataclasses.replace(
        rec, transforms=[t for t, m in zip(rec.transforms, middle, strict=True) if not m]
    )
    gap = write_recording(holed, tmp_path / "gap")
    _one_line_exit_2(
        _cli(folder, gap / "drive.bag", tmp_path / "o2"),
        capsys.readouterr().err,
        "gap of",
        "longer than a sweep",
    )
    # A TUM trajectory of the first 80 ms only: not even the first sweep is covered, nor the second.
    tum = tmp_path / "short.txt"
    rows = [
        f"{s / 1e9:.9f} {T[0][0, 3]} {T[0][1, 3]} {T[0][2, 3]} 0 0 0 1"
        for s, T in ((s, [r.T for r in recs]) for s, recs in rec.transforms[:5])
    ]
    tum.write_text("\n".join(rows) + "\n")
    _one_line_exit_2(
        _cli(folder, folder / "drive.bag", tmp_path / "o3", "--trajectory", str(tum)),
        capsys.readouterr().err,
        "does not cover",
    )
    assert not (tmp_path / "o3").exists()


def test_without_time_fields_auto_maps_as_before(drive: tuple[Recording, Path], tmp_path: Path) -> None:
    rec, folder = drive
    no_time = dataclasses.replace(rec, clouds=[c.select(np.ones(len(c), bool)) for c in rec.clouds])
    for cloud in no_time.clouds:
        del cloud.fields["time"]
    bare = write_recording(no_time, tmp_path / "bare")
    result = map_recording(bare / "drive.bag", folder / "true_calibration.yml", tmp_path / "out")
    assert result.trajectory is None and result.frames == len(rec.clouds)
    with pytest.raises(InputError):
        map_recording(
            bare / "drive.bag", folder / "true_calibration.yml", tmp_path / "o2", MapRunOptions(deskew="on")
        )
