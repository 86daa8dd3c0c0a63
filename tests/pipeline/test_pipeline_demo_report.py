"""The demo's report (table, report.md), its bag clean-up and its progress lines, without running the demo."""

from __future__ import annotations

import re
import time
from pathlib import Path

from thermomap.pipeline.demo import DemoReport, DemoRow, StageProgress, finish_demo

MAP_RESULT = (
    "98.09 % of visible points within 0.5 K (median error 0.061 K); 0.0 % of 12345 parallax-hidden points "
    "coloured; 60 frames"
)


def _report(out: Path) -> DemoReport:
    return DemoReport(
        out,
        [
            DemoRow("intrinsics (simulate + calibrate)", "fx -0.025 %, fy -0.036 %", 12.3, "what fx means."),
            DemoRow("map (true calibration, naive projection)", MAP_RESULT, 45.6, "read the hidden column."),
        ],
    )


def _numbers(text: str) -> list[str]:
    return re.findall(r"[-+]?\d+(?:\.\d+)?", text)


def test_table_lines_stay_short_and_keep_every_number(tmp_path: Path) -> None:
    table = _report(tmp_path).table()
    assert all(len(line) <= 120 for line in table.splitlines())
    assert len(table.splitlines()) > 4  # the long result wrapped
    assert not any(
        re.match(r"\s*(%|K)\b", line) for line in table.splitlines()[2:]
    )  # units stay with numbers
    body = " ".join(line.strip() for line in table.splitlines()[2:])
    for row in _report(tmp_path).rows:
        assert " ".join(_numbers(row.result)) in " ".join(_numbers(body))


def _fake_demo(out: Path) -> dict[str, int]:
    sizes = {"sim_plate/plate.bag": 3000, "sim_scene/scene.bag": 2000, "map/cloud.pcd": 500}
    for rel, size in sizes.items():
        (out / rel).parent.mkdir(parents=True, exist_ok=True)
        (out / rel).write_bytes(b"x" * size)
    for rel in ("map/overlay.png", "reflections/before_after.png", "calibration_file_overlay_0003.png"):
        (out / rel).parent.mkdir(parents=True, exist_ok=True)
        (out / rel).write_bytes(b"png")
    return sizes


def test_finish_removes_the_bags_and_writes_report_md(tmp_path: Path) -> None:
    _fake_demo(tmp_path)
    said: list[str] = []
    report = _report(tmp_path)
    path = finish_demo(report, say=said.append)
    assert path == tmp_path / "report.md"
    assert not list(tmp_path.rglob("*.bag")) and (tmp_path / "map/cloud.pcd").exists()
    assert report.removed_bag_bytes == 5000
    text = path.read_text()
    assert report.disk_bytes == 500 + 3 * 3 + len(text.encode())
    assert MAP_RESULT in text and "read the hidden column." in text and "--keep-bags" in text
    links = re.findall(r"!\[[^]]*\]\(([^)]+)\)", text)
    assert sorted(links) == [
        "calibration_file_overlay_0003.png",
        "map/overlay.png",
        "reflections/before_after.png",
    ]
    assert all((tmp_path / link).exists() for link in links)
    assert len(said) == 1 and "MB on disk" in said[0] and "report.md" in said[0]


def test_finish_keeps_the_bags_when_asked(tmp_path: Path) -> None:
    _fake_demo(tmp_path)
    report = _report(tmp_path)
    finish_demo(report, keep_bags=True, say=lambda line: None)
    assert len(list(tmp_path.rglob("*.bag"))) == 2 and report.removed_bag_bytes == 0
    assert report.disk_bytes is not None and report.disk_bytes > 5500
    assert "kept" in (tmp_path / "report.md").read_text()


def test_stage_progress_says_each_step_and_ticks_at_most_every_interval() -> None:
    said: list[str] = []
    start = time.monotonic()
    with StageProgress("stage", said.append, every_s=0.2) as progress:
        progress.step("simulating")
        progress.progress(3, 10)
        time.sleep(0.9)
    elapsed = time.monotonic() - start
    assert said[0] == "[demo]   simulating ..."
    ticks = said[1:]
    assert ticks and all("simulating (3/10)" in t for t in ticks)
    assert len(ticks) <= elapsed / 0.2 + 1
