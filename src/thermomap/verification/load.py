"""Reading what the checks need from a dataset folder: the dataset and each pair's pattern points."""

from __future__ import annotations

import logging
import os
from typing import Any

import yaml

from thermomap.acquisition.dataset import Dataset, read_dataset

__all__ = ["load_for_verify", "read_patterns"]

logger = logging.getLogger(__name__)


def load_for_verify(path: str | os.PathLike[str]) -> tuple[Dataset, list[dict[str, Any] | None]]:
    """Read a dataset and, per pair, its ``pattern_points`` mapping (None when unreadable).

    Raises
    ------
    InputError
        ``path`` is not a dataset folder, or a file the manifest lists is missing or malformed.
    """
    dataset = read_dataset(path)
    return dataset, read_patterns(dataset)


def read_patterns(dataset: Dataset) -> list[dict[str, Any] | None]:
    """Per pair of ``dataset``, its ``pattern_points`` mapping (None when unreadable, with a warning)."""
    patterns: list[dict[str, Any] | None] = []
    for pair in dataset.pairs:
        name = pair.entry.get("pattern_points")
        content: Any = None
        if isinstance(name, str):
            try:
                content = yaml.safe_load((dataset.root / name).read_text(encoding="utf-8"))
            except (OSError, yaml.YAMLError) as err:
                logger.warning("pair %s: cannot read its pattern points: %s", pair.pair_id, err)
        patterns.append(content if isinstance(content, dict) else None)
    return patterns
