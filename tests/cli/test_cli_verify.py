"""``thermomap verify`` end to end on a simulated dataset, and its bad-input errors."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

from thermomap.cli.main import main
from thermomap.testing.acquire_runs import plate_dataset


@pytest.fixture
def dataset(tmp_path_factory: pytest.TempPathFactory, tmp_path: Path) -> Path:
    return Path(shutil.copytree(plate_dataset(tmp_path_factory.getbasetemp()), tmp_path / "ds"))


def test_verify_prints_every_pair_and_writes_the_report(
    dataset: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    code = main(["-q", "verify", str(dataset), "--no-leave-one-out"])
    captured = capsys.readouterr()
    assert code == 0, captured.err
    ids = [p.name.removesuffix(".yml") for p in (dataset / "pattern_points").iterdir()]
    assert ids and all(pid in captured.out for pid in ids)
    assert f"report: {dataset / 'verify.html'}" in captured.out
    assert (dataset / "verify.html").is_file()


def test_verify_serve_stops_after_max_seconds(dataset: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code = main(["-q", "verify", str(dataset), "--no-leave-one-out", "--serve", "--max-seconds", "0.5"])
    captured = capsys.readouterr()
    assert code == 0, captured.err
    assert "serving http://127.0.0.1:" in captured.out
    assert "0 decision(s) recorded" in captured.out


@pytest.mark.parametrize(
    ("args", "message"),
    [
        ([], "not a dataset folder"),
        (["--serve", "--max-seconds", "0"], "--max-seconds must be a finite number"),
        (["--serve", "--max-seconds", "inf"], "--max-seconds must be a finite number"),
        (["--serve", "--max-seconds", "nan"], "--max-seconds must be a finite number"),
        (["--serve", "--max-seconds", "1e9"], "--max-seconds must be a finite number"),
        (["--port", "70000"], "--port must be in 0..65535"),
    ],
)
def test_bad_input_is_one_line_and_exit_2(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], args: list[str], message: str
) -> None:
    empty = tmp_path / "empty"
    empty.mkdir()
    code = main(["-q", "verify", str(empty), *args])
    err = capsys.readouterr().err.strip()
    assert code == 2
    assert len(err.splitlines()) == 1 and message in err
