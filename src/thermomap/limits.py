"""The stated limits of bad input, in one place, and the check of a numeric option against them.

Every stage checks the values it uses against these (library callers get the same refusal as the
command line); the CLI may call :func:`check_number` early, only to fail fast. Nothing heavy is
imported here: the CLI's argument parsing stays fast.
"""

from __future__ import annotations

import math
import os
import tempfile
from pathlib import Path

from thermomap.errors import InputError

__all__ = [
    "CHECK_TOLERANCE_DEG",
    "CHECK_TOLERANCE_M",
    "MAX_COORDINATE_M",
    "MAX_DISTORTION",
    "MAX_FRAMES",
    "MAX_IMAGE_SIDE_PX",
    "MAX_KELVIN",
    "MAX_POSES",
    "MAX_RANGE_M",
    "MAX_SEED",
    "MAX_SERVE_SECONDS",
    "MAX_VOXEL_M",
    "MAX_YAML_DEPTH",
    "MIN_FLIR_SIGNAL_GAIN",
    "MIN_IMAGE_SIDE_PX",
    "MIN_VOXEL_M",
    "check_count",
    "check_number",
    "check_output_path",
    "check_yaml_depth",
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
MAX_RANGE_M = 10_000.0
"""Farthest point from the LiDAR a stage maps (and longest baseline of a rig), metres: no LiDAR reaches 10 km."""
MAX_COORDINATE_M = 1.0e7
"""Largest coordinate a cloud file or message may hold, metres: a map in a projected frame (UTM) stays below
10 000 km; beyond, the numbers are corrupt."""
MAX_KELVIN = 5_000.0
"""Hottest temperature a thermal frame may hold, kelvin (radiometric cameras stop near 3300 K)."""
MAX_DISTORTION = 1e4
"""Largest distortion coefficient read (real lenses stay within ±100; beyond 10⁴ the file is corrupt)."""
MAX_SEED = 2**32 - 1
"""Largest random seed (numpy takes 0 … 2³²−1 as one word)."""
MAX_YAML_DEPTH = 64
"""Deepest ``[``/``{`` nesting of a YAML file read (the files thermomap reads nest 3 deep at most)."""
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


def check_yaml_depth(text: str, path: object = None) -> str:
    """Return ``text`` if its flow collections (``[`` / ``{``) nest at most :data:`MAX_YAML_DEPTH` deep.

    A cheap scan before parsing (quoted strings and comments skipped): a file nested thousands deep
    would otherwise cost the YAML parser seconds before it fails on Python's recursion limit.

    Raises
    ------
    InputError
        Naming ``path``.
    """
    depth = 0
    quote = ""
    comment = False
    for ch in text:
        if comment:
            comment = ch != "\n"
        elif quote:
            if ch == quote:
                quote = ""
        elif ch in "\"'":
            quote = ch
        elif ch == "#":
            comment = True
        elif ch in "[{":
            depth += 1
            if depth > MAX_YAML_DEPTH:
                raise InputError(
                    f"not valid YAML: nested deeper than {MAX_YAML_DEPTH} levels",
                    None if path is None else str(path),
                )
        elif ch in "]}":
            depth -= 1
    return text


def check_output_path(path: str | os.PathLike[str], option: str = "--out") -> Path:
    """``path`` as a :class:`~pathlib.Path` if an output can be created there; every stage calls it first.

    Nothing is created: no part of the name may be longer than the file system takes, nor the whole longer
    than the system's limit; no existing part of the way may be a regular file, and the nearest existing
    folder must take a new file (tried with a nameless temporary file).

    Raises
    ------
    InputError
        Naming the output (or the regular file in its way) and what is wrong.
    """
    out = Path(path)
    anchor = next((p for p in (out, *out.parents) if p.exists()), Path())
    try:
        name_max = os.pathconf(anchor if anchor.is_dir() else anchor.parent, "PC_NAME_MAX")
        path_max = os.pathconf(anchor if anchor.is_dir() else anchor.parent, "PC_PATH_MAX")
    except (OSError, ValueError):
        name_max, path_max = 255, 4096
    long_part = next((part for part in out.parts if len(os.fsencode(part)) > name_max), None)
    if long_part is not None:
        raise InputError(
            f"{option}: file name too long ({len(long_part)} characters; at most {name_max})", out
        )
    if len(os.fsencode(out.absolute())) >= path_max:
        raise InputError(f"{option}: file name too long (the path exceeds {path_max} bytes)", out)
    for parent in out.parents:
        if parent.exists() or parent.is_symlink():
            if not parent.is_dir():
                raise InputError(f"{option} {out}: a part of the path is a file, not a folder", parent)
            try:  # tried, not guessed from the modes (root may not write a read-only mount either)
                with tempfile.TemporaryFile(dir=parent):
                    pass
            except OSError as err:
                raise InputError(f"{option}: cannot write in {parent} ({err.strerror})", out) from err
            break
    return out
