"""``thermomap simulate`` refuses counts it cannot honour before rendering anything."""

from __future__ import annotations

from pathlib import Path

import pytest

from thermomap.cli.main import main
from thermomap.limits import MAX_FRAMES, MAX_POSES


@pytest.mark.parametrize(
    ("args", "option"),
    [
        (["plate", "--seed", "-1"], "--seed"),
        (["plate", "--seed", str(2**40)], "--seed"),
        (["plate", "--poses", "100000000"], "--poses"),
        (["scene", "--poses", str(MAX_POSES + 1)], "--poses"),
        (["plate", "--poses", "2"], "--poses"),
        (["reflection", "--frames", "1000000000"], "--frames"),
        (["emissivity", "--frames", str(MAX_FRAMES + 1)], "--frames"),
        (["reflection", "--frames", "4"], "--frames"),
    ],
)
def test_simulate_refuses_counts_out_of_range(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], args: list[str], option: str
) -> None:
    out = tmp_path / "sim"
    code = main(["-q", "simulate", *args, "--out", str(out)])
    err = capsys.readouterr().err
    assert code == 2 and len(err.strip().splitlines()) == 1, err
    assert f"{option} must be an integer in" in err, err
    assert not out.exists() and list(tmp_path.iterdir()) == []
