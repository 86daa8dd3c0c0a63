"""Intrinsics on real 8-bit thermal images (czha626: 47 JPEGs of a heated 6 x 5 board, 640 x 480).

There is no ground truth. What is checked is what a user without one can check: the defaults calibrate,
the error on views left out of the fit is at most 1 px, and two disjoint halves of the views agree on
fx, fy, cx and cy within 3 σ (σ of the difference from each half's own parameter σ). Skipped when the
data folder is absent (set ``THERMOMAP_DATA``).
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

from thermomap.calib.intrinsic import calibrate_intrinsics as fit_views
from thermomap.pipeline import calibrate_intrinsics
from thermomap.targets import PlateTarget, load_target

ROOT = Path(__file__).resolve().parents[2]
CZHA626 = (
    Path(os.environ.get("THERMOMAP_DATA", ROOT.parent / "shared" / "data")) / "czha626-thermal-checkerboard"
)

pytestmark = pytest.mark.skipif(
    not (CZHA626 / "target.yml").is_file(), reason=f"real data not found at {CZHA626} (set THERMOMAP_DATA)"
)


@pytest.mark.slow
def test_real_8bit_thermal_images_calibrate_and_their_halves_agree() -> None:
    run = calibrate_intrinsics(CZHA626 / "images", CZHA626 / "target.yml")
    result = run.sequence.result
    assert run.snapshots and not run.problems
    assert len(result.used) >= 30 and result.rms_px < 1.0
    assert run.held_out is not None and run.held_out.rms_px <= 1.0, run.held_out
    assert run.held_out.rms_px >= 0.9 * result.rms_px  # left-out views are not fitted better than fitted ones
    views = [v.detection.corners_uv for v in run.sequence.selection.selected if v.detection is not None]
    target = load_target(CZHA626 / "target.yml")
    assert isinstance(target, PlateTarget)
    size = (run.intrinsics.width, run.intrinsics.height)
    halves = [fit_views(views[h::2], target.pattern.object_points(), size, min_views=6) for h in (0, 1)]
    for name in ("fx", "fy", "cx", "cy"):
        a, b = (half.parameters[half.parameter_names.index(name)] for half in halves)
        sigma = float(np.hypot(halves[0].std_of(name), halves[1].std_of(name)))
        assert abs(a - b) <= 3.0 * sigma, (name, a, b, sigma)
