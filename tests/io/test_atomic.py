from __future__ import annotations

from pathlib import Path

import pytest

from thermomap.io.atomic import atomic_dir, atomic_path, atomic_write_text


def test_atomic_path_renames_on_success_and_keeps_suffix(tmp_path: Path) -> None:
    target = tmp_path / "sub" / "cloud.pcd"
    with atomic_path(target) as tmp:
        assert tmp.suffix == ".pcd" and tmp.parent == target.parent
        tmp.write_text("data")
        assert not target.exists()
    assert target.read_text() == "data"
    assert [p.name for p in target.parent.iterdir()] == ["cloud.pcd"]


def test_atomic_path_leaves_nothing_on_error(tmp_path: Path) -> None:
    target = tmp_path / "calib.yml"
    target.write_text("old")
    with pytest.raises(RuntimeError), atomic_path(target) as tmp:
        tmp.write_text("half")
        raise RuntimeError("boom")
    assert target.read_text() == "old"
    assert [p.name for p in tmp_path.iterdir()] == ["calib.yml"]


def test_atomic_dir(tmp_path: Path) -> None:
    target = tmp_path / "dataset"
    with atomic_dir(target) as tmp:
        (tmp / "a.txt").write_text("x")
    assert (target / "a.txt").read_text() == "x"
    with pytest.raises(FileExistsError):
        atomic_dir(target).__enter__()
    with pytest.raises(ValueError), atomic_dir(tmp_path / "other") as tmp:
        (tmp / "b").write_text("y")
        raise ValueError
    assert sorted(p.name for p in tmp_path.iterdir()) == ["dataset"]


def test_atomic_write_text(tmp_path: Path) -> None:
    atomic_write_text(tmp_path / "t.txt", "héllo")
    assert (tmp_path / "t.txt").read_text(encoding="utf-8") == "héllo"
