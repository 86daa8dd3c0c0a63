"""The examples in the mapping docstrings run and give what they show."""

from __future__ import annotations

import doctest
from types import ModuleType

import pytest

from thermomap.mapping import colormap, fusion, mesh, sampling


@pytest.mark.parametrize("module", [colormap, fusion, mesh, sampling], ids=lambda m: m.__name__)
def test_docstring_examples(module: ModuleType) -> None:
    failed, attempted = doctest.testmod(module, optionflags=doctest.NORMALIZE_WHITESPACE)
    assert attempted > 0 and failed == 0
