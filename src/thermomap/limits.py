"""The stated limits of bad input, in one place, and the check of a numeric option against them.

Every stage checks the values it uses against these (library callers get the same refusal as the
command line); the CLI may call :func:`check_number` early, only to fail fast. Nothing heavy is
imported here: the CLI's argument parsing stays fast.
"""

from __future__ import annotations

import math

from thermomap.errors import InputError

__all__ = [
    "CHECK_TOLERANCE_DEG",
    "CHECK_TOLERANCE_M",
    "MAX_FRAMES",
    "MAX_IMAGE_SIDE_PX",
    "MAX_POSES",
    "MAX_SEED",
    "MAX_SERVE_SECONDS",
    "MAX_VOXEL_M",
    "MIN_FLIR_SIGNAL_GAIN",
    "MIN_IMAGE_SIDE_PX",
    "MIN_VOXEL_M",
    "check_count",
    "check_number",
]

MAX_IMAGE_SIDE_PX = 16384
"""Largest image side read, pixels (a header claiming more is refused before decoding)."""
MIN_IMAGE_SIDE_PX = 2
"""Smallest image side of a frame a stage maps, calibrates or corrects (a 1×1 image is no frame)."""
MIN_VOXEL_M = 1e-3
"""Smallest voxel of a fused map, metres (below 1 mm the map is only memory)."""
MAX_VOXEL_M = 100.0
"""Largest voxel of a fused map, metres."""
MAX_POSES = 1_000
"""Most target poses (or rig stops) ``simulate`` renders (the recording is held in memory: ~1 GB)."""
MAX_FRAMES = 5_000
"""Most frames ``simulate`` renders (the recording is held in memory: ~1 MB a frame, ~5 GB)."""
MAX_SEED = 2**32 - 1
"""Largest random seed (numpy takes 0 … 2³²−1 as one word)."""
MAX_SERVE_SECONDS = 7 * 24 * 3600.0
"""Longest ``verify --serve --max-seconds``: one week."""
MIN_FLIR_SIGNAL_GAIN = 1e-3
"""Smallest emissivity × window × air transmission from which FLIR's conversion recovers an object
temperature (below it one raw count is more than a thousand counts of object signal)."""


def check_number(
    name: str,
    value: float,
    lo: float,
    hi: float,
    *,
    lo_open: bool = True,
    unit: str = "",
) -> float:
    """Return ``value`` if it is a finite number in ``(lo, hi]`` (``[lo, hi]`` with ``lo_open=False``).

    Raises
    ------
    InputError
        Naming the option ``name`` (``--voxel-m``), the range and the value given.
    """
    v = float(value)
    low_ok = v > lo if lo_open else v >= lo
    if not (math.isfinite(v) and low_ok and v <= hi):
        left = "(" if lo_open else "["
        unit_s = f" {unit}" if unit else ""
        raise InputError(f"{name} must be a finite number in {left}{lo:g}, {hi:g}]{unit_s}, got {value!r}")
    return v


def check_count(name: str, value: int, lo: int, hi: int) -> int:
    """Return ``value`` if it is an integer in ``[lo, hi]``.

    Raises
    ------
    InputError
        Naming the option ``name``, the range and the value given.
    """
    if isinstance(value, bool) or int(value) != value or not lo <= int(value) <= hi:
        raise InputError(f"{name} must be an integer in {lo}..{hi}, got {value!r}")
    return int(value)


# The calibration health check's resolution (``thermomap check``): drifts below these are not reported.
CHECK_TOLERANCE_DEG = 0.12
CHECK_TOLERANCE_M = 0.006
