"""The names of the simulator's scenarios (``thermomap simulate SCENARIO``), with no imports.

One home for the command's choices and :func:`thermomap.pipeline.simulate`'s type; what each scenario
simulates is in ``docs/simulator.md``.
"""

from __future__ import annotations

from typing import Literal, get_args

__all__ = ["SCENARIOS", "Scenario"]

Scenario = Literal[
    "intrinsics",
    "plate",
    "trihedron",
    "scene",
    "reflection",
    "reflection-fine",
    "emissivity",
    "drive",
    "drive-weave",
]
SCENARIOS: tuple[Scenario, ...] = get_args(Scenario)
