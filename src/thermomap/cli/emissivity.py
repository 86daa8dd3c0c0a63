"""``thermomap emissivity INPUT --target target.yml --calibration calibration_file.yml --out OUT``.

INPUT is a bag with frames of a ``marked_plate`` target seen from several viewing angles. Writes
``OUT/materials.png`` and ``.npy``, ``OUT/corrected_k.tiff`` and ``OUT/sigma_k.tiff`` (float32
kelvin), ``OUT/before_after.png``, ``OUT/summary.yml`` and ``OUT/poses.npy``; see docs/emissivity.md.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from thermomap.cli.options import add_topic_arguments

DEFAULT_CONTACT_SIGMA_K = (
    1.0  # thermomap.emissivity.DEFAULT_CONTACT_SIGMA_K (not imported: --help stays fast)
)

__all__ = ["add_arguments", "run"]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("input", type=Path, help="a .bag file or ROS 2 bag folder with thermal frames")
    parser.add_argument("--target", type=Path, required=True, help="target.yml of a marked_plate")
    parser.add_argument("--calibration", type=Path, required=True, help="intrinsics or calibration .yml")
    parser.add_argument("--out", type=Path, required=True, help="output folder (must not exist)")
    contact = parser.add_mutually_exclusive_group()
    contact.add_argument(
        "--contact-sigma-k",
        type=float,
        default=DEFAULT_CONTACT_SIGMA_K,
        help="the tape is stuck on the plate (one body): prior sigma of the difference of the metal's and "
        "the tape's mean temperatures, kelvin (default: %(default)s)",
    )
    contact.add_argument(
        "--no-contact",
        action="store_true",
        help="the regions are not in thermal contact: no such prior (the metal's temperature then usually "
        "is poorly determined unless --ambient-k is known; the summary says so)",
    )
    parser.add_argument(
        "--ambient-k",
        type=float,
        default=None,
        help="known reflected temperature, kelvin (default: none, estimated)",
    )
    parser.add_argument(
        "--ambient-sigma-k",
        type=float,
        default=None,
        help="sigma of the --ambient-k prior, kelvin (default: inf, only a starting point)",
    )
    parser.add_argument(
        "--angles-from",
        choices=("markers", "lidar"),
        default="markers",
        help="viewing angles from the markers' plate poses or from the LiDAR's plate plane (needs the extrinsic; "
        "default: %(default)s)",
    )
    add_topic_arguments(parser, where="the bag", cloud_use="--angles-from lidar")
    parser.add_argument(
        "--max-frames", type=int, default=None, help="use at most this many frames (default: all)"
    )
    parser.add_argument(
        "--baseline-stride",
        type=int,
        default=None,
        metavar="N",
        help="also run the original SmokeBot per-pixel method on every N-th row/column (baseline_k.tiff; default: not run)",
    )


def run(args: argparse.Namespace) -> int:
    from thermomap.emissivity import FitOptions
    from thermomap.errors import InputError
    from thermomap.pipeline.emissivity import EmissivityRunOptions, correct_temperatures

    try:
        options = EmissivityRunOptions(
            image_topic=args.image_topic,
            max_frames=args.max_frames,
            contact_sigma_k=None if args.no_contact else args.contact_sigma_k,
            ambient_k=args.ambient_k,
            ambient_sigma_k=float("inf") if args.ambient_sigma_k is None else args.ambient_sigma_k,
            baseline_stride=args.baseline_stride,
            angles_from=args.angles_from,
            cloud_topic=args.cloud_topic,
        )
        FitOptions(  # check the priors before reading the bag
            contact_sigma_k=options.contact_sigma_k,
            ambient_k=options.ambient_k,
            ambient_sigma_k=options.ambient_sigma_k,
        )
    except ValueError as err:
        raise InputError(str(err)) from err
    result = correct_temperatures(args.input, args.target, args.calibration, args.out, options)
    lines = result.summary_lines()
    print(f"{args.out}: {lines[0]}")
    for line in lines[1:]:
        print(line)
    return 0
