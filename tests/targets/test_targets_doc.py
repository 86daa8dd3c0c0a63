"""docs/targets.md: every ```yaml example loads, every target type has one, and they are the simulator's targets."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from thermomap.sim.scenarios.calibration import default_target
from thermomap.sim.scenarios.surfaces import marked_plate
from thermomap.targets import Target, load_target

ROOT = Path(__file__).resolve().parents[2]
DOC = ROOT / "docs" / "targets.md"
BLOCKS = re.findall(r"^```yaml\n(.*?)^```", DOC.read_text(encoding="utf-8"), flags=re.S | re.M)


def _load(tmp_path: Path, index: int) -> Target:
    path = tmp_path / f"example_{index}.yml"
    path.write_text(BLOCKS[index], encoding="utf-8")
    return load_target(path)


def test_the_page_has_examples() -> None:
    assert len(BLOCKS) >= 3


@pytest.mark.parametrize("index", range(len(BLOCKS)))
def test_every_yaml_example_loads(tmp_path: Path, index: int) -> None:
    _load(tmp_path, index)


def test_every_target_type_has_an_example(tmp_path: Path) -> None:
    types = {_load(tmp_path, i).type for i in range(len(BLOCKS))}
    assert types == {"plate", "trihedron", "marked_plate"}


def test_the_first_example_of_each_type_is_what_simulate_writes(tmp_path: Path) -> None:
    first: dict[str, Target] = {}
    for i in range(len(BLOCKS)):
        target = _load(tmp_path, i)
        first.setdefault(target.type, target)
    assert first["plate"] == default_target("plate")
    assert first["trihedron"] == default_target("trihedron")
    assert first["marked_plate"] == marked_plate()


def test_the_acfr_board_example_is_the_test_fixture(tmp_path: Path) -> None:
    fixture = load_target(ROOT / "tests" / "targets" / "acfr_board.yml")
    assert any(_load(tmp_path, i) == fixture for i in range(len(BLOCKS)))


def test_the_elliptic_tag_example_is_the_oxidised_plate(tmp_path: Path) -> None:
    from thermomap.sim.scenarios.oxidised import oxidised_plate

    assert any(_load(tmp_path, i) == oxidised_plate() for i in range(len(BLOCKS)))
