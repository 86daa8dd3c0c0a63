"""Output names the system refuses: one line naming the file, exit 2, no traceback (every verb, via cli.main)."""

from __future__ import annotations

from pathlib import Path

import pytest

from thermomap.cli.main import main


@pytest.mark.parametrize(
    "args",
    [
        ["map", "in", "--calibration", "c.yml", "--out"],
        ["calibrate", "ds", "--out"],
        ["intrinsics", "in", "--target", "t.yml", "--out"],
    ],
    ids=["map", "calibrate", "intrinsics"],
)
def test_an_over_long_out_name_is_one_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], args: list[str]
) -> None:
    long = tmp_path / ("x" * 300 + ".yml")
    code = main(["-q", *args, str(long)])
    err = capsys.readouterr().err
    assert code == 2 and len(err.strip().splitlines()) == 1 and "Traceback" not in err, err
    assert "file name too long" in err and "x" * 300 in err
    assert list(tmp_path.iterdir()) == []
