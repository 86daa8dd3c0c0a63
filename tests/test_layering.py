"""The layering rules: algorithms import nothing from io, cli, ros or sim; nothing imports thermomap.testing."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[1] / "src" / "thermomap"
ALGORITHMS = (
    "geometry",
    "camera",
    "radiometry",
    "targets",
    "detect",
    "calib",
    "mapping",
    "reflection",
    "emissivity",
)
FORBIDDEN = ("thermomap.io", "thermomap.cli", "thermomap.ros", "thermomap.sim")


def imported_modules(path: Path, src: Path = SRC) -> set[str]:
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    package = ".".join(path.relative_to(src.parent).with_suffix("").parts[:-1])
    names: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - node.level + 1]
                module = ".".join([*base, node.module] if node.module else base)
            else:
                module = node.module or ""
            names.add(module)
            names.update(f"{module}.{alias.name}" for alias in node.names)
    return names


def violations(package: str, src: Path = SRC) -> list[str]:
    found = []
    for path in sorted((src / package).rglob("*.py")):
        for name in sorted(imported_modules(path, src)):
            if any(name == f or name.startswith(f + ".") for f in FORBIDDEN):
                found.append(f"{path.relative_to(src.parent)} imports {name}")
    return found


@pytest.mark.parametrize("package", ALGORITHMS)
def test_algorithms_do_not_import_io_cli_ros_or_sim(package: str) -> None:
    assert violations(package) == []


def test_checker_sees_a_violation(tmp_path: Path) -> None:
    src = tmp_path / "thermomap"
    (src / "geometry").mkdir(parents=True)
    probe = src / "geometry" / "probe.py"
    probe.write_text(
        "from thermomap.io import atomic\nfrom ..sim import scene\nimport numpy\n", encoding="utf-8"
    )
    assert violations("geometry", src) == [
        "thermomap/geometry/probe.py imports thermomap.io",
        "thermomap/geometry/probe.py imports thermomap.io.atomic",
        "thermomap/geometry/probe.py imports thermomap.sim",
        "thermomap/geometry/probe.py imports thermomap.sim.scene",
    ]


def test_rospy_only_inside_thermomap_ros() -> None:
    offenders = []
    for path in sorted(SRC.rglob("*.py")):
        if path.is_relative_to(SRC / "ros"):
            continue
        if any(n.split(".")[0] in {"rospy", "rosbag", "roslib"} for n in imported_modules(path)):
            offenders.append(str(path.relative_to(SRC.parent)))
    assert offenders == []


def test_nothing_in_thermomap_imports_thermomap_testing() -> None:
    """thermomap.testing is for the tests and the benchmarks only."""
    offenders = []
    for path in sorted(SRC.rglob("*.py")):
        if path.is_relative_to(SRC / "testing"):
            continue
        if any(
            n == "thermomap.testing" or n.startswith("thermomap.testing.") for n in imported_modules(path)
        ):
            offenders.append(str(path.relative_to(SRC.parent)))
    assert offenders == []
