"""The simulation stage: a recording of the sensor stack with exact ground truth, by scenario name.

:func:`simulate` runs one of the simulator's scenarios (:data:`SCENARIOS`, the names of
``thermomap simulate``) and returns the :class:`~thermomap.sim.recording.Recording` in memory;
:func:`save_recording` writes its folder (the bag, ``target.yml``, the true calibration and
``ground_truth.yml``/``.npz``; see ``docs/simulator.md``).
"""

from __future__ import annotations

import os
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import Literal

from thermomap.errors import InputError
from thermomap.limits import MAX_FRAMES, MAX_POSES, MAX_SEED, check_count, check_output_path
from thermomap.scenarios import SCENARIOS, Scenario
from thermomap.sim.recording import Recording, write_recording
from thermomap.sim.scenarios import (
    CalibrationOptions,
    DriveOptions,
    IntrinsicsOptions,
    SceneOptions,
    SurfaceOptions,
    simulate_calibration,
    simulate_drive,
    simulate_intrinsics,
    simulate_scene,
    simulate_surfaces,
)

__all__ = ["SCENARIOS", "Scenario", "check_recording_out", "save_recording", "simulate"]

_DEFAULT_FRAMES = {"reflection": 48, "reflection-fine": 48, "emissivity": 60, "drive": 50, "drive-weave": 50}
_IMAGE_RATE_HZ = 25.0  # the simulated camera's frame rate (drive: --frames sets the duration)


def simulate(
    scenario: Scenario,
    *,
    seed: int = 0,
    lens: Literal["smokebot", "mild", "fisheye"] = "smokebot",
    poses: int | None = None,
    frames: int | None = None,
    board: Literal["default", "small"] = "default",
    snapshots: bool = False,
    realities: bool = False,
    progress: Callable[[int, int], None] | None = None,
) -> Recording:
    """Simulate one scenario.

    Parameters
    ----------
    scenario
        ``intrinsics`` (a heated checkerboard moved in front of the camera), ``plate`` or ``trihedron``
        (calibration recordings), ``scene`` (a room of known temperatures, the rig stopping and moving),
        ``reflection`` or ``emissivity`` (a marked plate seen from a moving camera), ``drive`` (the room
        mapped from a robot driving at 1 m/s, turning 30 °/s, Velodyne point times) or ``drive-weave``
        (0.5-1.5 m/s, ±45 °/s, the camera rolled 90°, Ouster point times stamped at the sweep's end), ``reflection-fine``
        (another marked plate with finely textured tape, a hot and a cold reflection changing size).
    seed
        Random seed: the same seed gives the same recording.
    lens
        The thermal lens model: ``smokebot`` (the reference camera's distortion), ``mild`` or ``fisheye``.
    poses
        Static target poses (``scene``: rig stops); default the scenario's.
    frames
        Frames (``reflection``, ``reflection-fine``: 48, ``emissivity``: 60; ``drive``: 50 camera frames, i.e. 2 s).
    board
        The intrinsics scenario's checkerboard (``default`` or ``small``).
    snapshots
        The intrinsics scenario as snapshots: one still frame per pose, 1 s apart.
    realities
        The intrinsics scenario with what real thermal recordings have: a coded marker over the board's
        centre on every 4th pose, 3 poses with the board half out of the image, the plate 4 K warmer at
        its right edge than at its left, 3 K of vignetting and 8-bit frames from an automatic gain.
    progress
        ``progress(done, total)``.

    Raises
    ------
    InputError
        An unknown scenario, a seed outside 0 … 2³²−1, poses outside 3 … :data:`~thermomap.limits.MAX_POSES`
        or frames outside 5 … :data:`~thermomap.limits.MAX_FRAMES` (what a recording held in memory can be).
    """
    if scenario not in SCENARIOS:
        raise InputError(f"unknown scenario {scenario!r}; choose one of {', '.join(SCENARIOS)}")
    check_count("--seed", seed, 0, MAX_SEED)
    if poses is not None:
        check_count("--poses", poses, 3, MAX_POSES)
    if frames is not None:
        check_count("--frames", frames, 5, MAX_FRAMES)
    if scenario == "intrinsics":
        options = IntrinsicsOptions(
            lens=lens, board=board, snapshots=snapshots, poses=poses or IntrinsicsOptions.poses
        )
        if realities:
            options = replace(
                options, marker_every=4, half_out=3, heating_gradient_k=4.0, vignetting_k=3.0, auto_gain=True
            )
        return simulate_intrinsics(options, seed, progress)
    if scenario in ("reflection", "reflection-fine", "emissivity"):
        count = frames or _DEFAULT_FRAMES[scenario]
        return simulate_surfaces(scenario, SurfaceOptions(lens=lens, frames=count), seed, progress)
    if scenario in ("drive", "drive-weave"):
        duration = (frames or _DEFAULT_FRAMES[scenario]) / _IMAGE_RATE_HZ
        drive = DriveOptions(lens=lens, duration_s=duration)
        if scenario == "drive-weave":
            drive = DriveOptions(
                lens=lens, duration_s=duration, speed="weave", camera_roll_deg=90.0, time_field="ouster"
            )
        return simulate_drive(drive, seed, progress)
    if scenario == "scene":
        return simulate_scene(SceneOptions(lens=lens, **({"stops": poses} if poses else {})), seed, progress)
    options_c = CalibrationOptions(lens=lens, **({"poses": poses} if poses else {}))
    return simulate_calibration(scenario, options_c, seed, progress)


def save_recording(
    recording: Recording, out_dir: str | os.PathLike[str], *, ros2: bool = False, overwrite: bool = False
) -> Path:
    """Write a simulated recording's folder atomically (a ROS 1 bag, and a ROS 2 mcap bag with ``ros2``).

    Raises
    ------
    InputError
        ``out_dir`` exists and ``overwrite`` is not set.
    """
    return write_recording(recording, check_recording_out(out_dir, overwrite), ros2=ros2, overwrite=overwrite)


def check_recording_out(out_dir: str | os.PathLike[str], overwrite: bool = False) -> Path:
    """``out_dir`` as a path if a recording may be written there (it does not exist, or ``overwrite``)."""
    out = check_output_path(out_dir)
    if out.exists() and not overwrite:
        raise InputError("exists already (use --overwrite to replace it)", out)
    return out
