"""``thermomap demo`` hands --keep-bags to the demo and prints the table and where report.md is."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest

from thermomap.cli.main import main
from thermomap.pipeline import demo
from thermomap.pipeline.demo import DemoReport, DemoRow


@pytest.mark.parametrize(("flag", "kept"), [([], False), (["--keep-bags"], True)])
def test_demo_command_passes_keep_bags(
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
    flag: list[str],
    kept: bool,
) -> None:
    seen: dict[str, Any] = {}

    def fake_run_demo(out_dir: Path, **kwargs: Any) -> DemoReport:
        seen.update(kwargs)
        return DemoReport(out_dir, [DemoRow("verify", "report verify.html", 1.0)])

    monkeypatch.setattr(demo, "run_demo", fake_run_demo)
    assert main(["demo", "--out", str(tmp_path / "d"), *flag]) == 0
    assert seen["keep_bags"] is kept
    out = capsys.readouterr().out
    assert "report verify.html" in out and str(tmp_path / "d" / "report.md") in out
