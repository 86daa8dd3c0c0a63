"""Fixtures of the calibration tests."""

from __future__ import annotations

import os
from pathlib import Path

import pytest


@pytest.fixture(scope="session")
def acfr_data() -> Path:
    """The real acfr VLP-16 board set (``<repo>/../shared/data`` or ``$THERMOMAP_DATA``); skips when absent."""
    root = Path(os.environ.get("THERMOMAP_DATA", Path(__file__).resolve().parents[3] / "shared" / "data"))
    folder = root / "acfr-vlp16"
    if not (folder / "poses.csv").is_file():
        pytest.skip(f"real VLP-16 data not found at {folder} (set THERMOMAP_DATA)")
    return folder
