"""``thermomap simulate SCENARIO --out DIR``: a simulated recording with exact ground truth."""

from __future__ import annotations

import argparse
from pathlib import Path

__all__ = ["SCENARIOS", "add_arguments", "run"]

SCENARIOS = ("intrinsics", "plate", "trihedron", "scene", "reflection", "emissivity")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("scenario", choices=SCENARIOS, help="what to simulate")
    parser.add_argument(
        "--out", type=Path, required=True, help="output folder (bag, target.yml, ground truth)"
    )
    parser.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    parser.add_argument(
        "--lens", choices=("seed", "mild", "fisheye"), default="seed", help="thermal lens model"
    )
    parser.add_argument(
        "--poses", type=int, default=None, help="number of static target poses (scene: rig stops)"
    )
    parser.add_argument("--frames", type=int, default=None, help="frames (reflection: 48, emissivity: 60)")
    parser.add_argument("--board", choices=("default", "small"), default="default", help="intrinsics board")
    parser.add_argument("--ros2", action="store_true", help="also write a ROS 2 bag (mcap storage)")
    parser.add_argument("--overwrite", action="store_true", help="replace an existing output folder")


def run(args: argparse.Namespace) -> int:
    from thermomap.cli.progress import bar
    from thermomap.errors import InputError
    from thermomap.sim.recording import write_recording
    from thermomap.sim.scenarios import (
        CalibrationOptions,
        IntrinsicsOptions,
        SceneOptions,
        SurfaceOptions,
        simulate_calibration,
        simulate_intrinsics,
        simulate_scene,
        simulate_surfaces,
    )

    if args.poses is not None and args.poses < 3:
        raise InputError(f"--poses must be at least 3, got {args.poses}")
    if args.frames is not None and args.frames < 5:
        raise InputError(f"--frames must be at least 5, got {args.frames}")
    if args.out.exists() and not args.overwrite:
        raise InputError("exists already (use --overwrite to replace it)", args.out)
    with bar(f"simulate {args.scenario}", unit="frame") as tick:
        if args.scenario == "intrinsics":
            opts = IntrinsicsOptions(
                lens=args.lens, board=args.board, **({"poses": args.poses} if args.poses else {})
            )
            rec = simulate_intrinsics(opts, args.seed, tick)
        elif args.scenario in ("reflection", "emissivity"):
            frames = args.frames or (48 if args.scenario == "reflection" else 60)
            rec = simulate_surfaces(
                args.scenario, SurfaceOptions(lens=args.lens, frames=frames), args.seed, tick
            )
        elif args.scenario == "scene":
            rec = simulate_scene(
                SceneOptions(lens=args.lens, **({"stops": args.poses} if args.poses else {})), args.seed, tick
            )
        else:
            copts = CalibrationOptions(lens=args.lens, **({"poses": args.poses} if args.poses else {}))
            rec = simulate_calibration(args.scenario, copts, args.seed, tick)
    out = write_recording(rec, args.out, ros2=args.ros2, overwrite=args.overwrite)
    static = rec.arrays.get("image_pose_index")
    n_static = "" if static is None else f" ({int((static >= 0).sum())} static)"
    print(f"{out}: {args.scenario}, {len(rec.images)} images{n_static}, {len(rec.clouds)} clouds")
    return 0
