"""``thermomap simulate SCENARIO --out DIR``: a simulated recording with exact ground truth."""

from __future__ import annotations

import argparse
from pathlib import Path

from thermomap.scenarios import SCENARIOS

__all__ = ["SCENARIOS", "add_arguments", "run"]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("scenario", choices=SCENARIOS, help="what to simulate")
    parser.add_argument(
        "--out", type=Path, required=True, help="output folder (bag, target.yml, ground truth)"
    )
    parser.add_argument("--seed", type=int, default=0, help="random seed (default: %(default)s)")
    parser.add_argument(
        "--lens",
        choices=("smokebot", "mild", "fisheye"),
        default="smokebot",
        help="thermal lens model (default: %(default)s)",
    )
    parser.add_argument(
        "--poses",
        type=int,
        default=None,
        help="number of static target poses (scene: rig stops; default: the scenario's)",
    )
    parser.add_argument(
        "--frames",
        type=int,
        default=None,
        help="frames (default: reflection, reflection-fine 48, emissivity 60, drive 50 = 2 s)",
    )
    parser.add_argument(
        "--board",
        choices=("default", "small"),
        default="default",
        help="intrinsics board (default: %(default)s)",
    )
    parser.add_argument(
        "--snapshots",
        action="store_true",
        help="intrinsics: one still frame per board pose, 1 s apart (default: a held board, 25 Hz)",
    )
    parser.add_argument(
        "--realities",
        action="store_true",
        help="intrinsics: a coded marker over the board on every 4th pose, boards half out of the image, "
        "uneven heating, vignetting, 8-bit automatic-gain frames (default: none of these)",
    )
    parser.add_argument("--ros2", action="store_true", help="also write a ROS 2 bag (mcap storage)")
    parser.add_argument("--overwrite", action="store_true", help="replace an existing output folder")


def run(args: argparse.Namespace) -> int:
    from thermomap.cli.progress import bar
    from thermomap.pipeline.simulate import check_recording_out, save_recording, simulate

    check_recording_out(args.out, args.overwrite)
    with bar(f"simulate {args.scenario}", unit="frame") as tick:
        rec = simulate(
            args.scenario,
            seed=args.seed,
            lens=args.lens,
            poses=args.poses,
            frames=args.frames,
            board=args.board,
            snapshots=args.snapshots,
            realities=args.realities,
            progress=tick,
        )
    out = save_recording(rec, args.out, ros2=args.ros2, overwrite=args.overwrite)
    static = rec.arrays.get("image_pose_index")
    n_static = "" if static is None else f" ({int((static >= 0).sum())} static)"
    print(f"{out}: {args.scenario}, {len(rec.images)} images{n_static}, {len(rec.clouds)} clouds")
    return 0
