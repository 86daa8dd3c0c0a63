"""``thermomap intrinsics INPUT --target target.yml --out thermal_intrinsics.yml``: calibrate the thermal camera.

INPUT is a bag (its image topic) or a folder of 16-bit/8-bit images (sorted by name). The frames
are split into still runs, the board is detected once per run, views are selected and the camera
calibrated (:func:`thermomap.calib.intrinsic.calibrate_sequence`). ``--frames auto`` decides from
the data: snapshots (frames more than 0.5 s apart, file names that are indices such as ``0000.png``,
or no still run at all) make every image a view (``--frames snapshots``); a recorded sequence of a
held board is split into still runs of 3 frames or more (``--frames sequence``). Writes the calibration file
(the SmokeBot calibration file layout plus ``imageSize``, ``distortionModel``, ``rms``, the parameters' standard
deviations and per-view errors), ``<out stem>_report.png`` beside it, and optionally a ROS
camera_info YAML; prints a short summary.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import TYPE_CHECKING

from thermomap.cli.options import add_kelvin_per_count, add_topic_arguments

if TYPE_CHECKING:
    pass

__all__ = ["add_arguments", "run"]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("input", type=Path, help="a .bag file, a ROS 2 bag folder, or a folder of images")
    parser.add_argument("--target", type=Path, required=True, help="target.yml of the checkerboard plate")
    parser.add_argument(
        "--out", type=Path, required=True, help="calibration file to write (thermal_intrinsics.yml)"
    )
    parser.add_argument(
        "--initial",
        type=Path,
        default=None,
        help="initial guess (initial_intrinsics.yml; default: none, OpenCV's own start)",
    )
    parser.add_argument(
        "--model",
        choices=("pinhole", "fisheye"),
        default=None,
        help="camera model (default: the initial guess's distortionModel, else pinhole)",
    )
    add_topic_arguments(parser, cloud_use=None)
    add_kelvin_per_count(parser)
    parser.add_argument(
        "--polarity",
        choices=("target", "auto", "cold", "hot"),
        default="target",
        help="how the painted squares look (default: as target.yml says)",
    )
    parser.add_argument(
        "--clahe", action="store_true", help="equalise the detector's 8-bit picture (low contrast)"
    )
    parser.add_argument("--min-views", type=int, default=8, help="fewest usable views (default %(default)s)")
    parser.add_argument("--max-views", type=int, default=40, help="most views kept (default %(default)s)")
    parser.add_argument(
        "--frames",
        choices=("auto", "sequence", "snapshots"),
        default="auto",
        help="a recorded sequence (views must stay still for 3 frames) or snapshots (every image a view); "
        "auto: snapshots when frames are over 0.5 s apart, file names are indices, or no frame is still "
        "(default: %(default)s)",
    )
    parser.add_argument(
        "--camera-info", type=Path, default=None, help="also write ROS camera_info YAML here (default: none)"
    )
    parser.add_argument(
        "--accept-poor",
        action="store_true",
        help="write a calibration that fails the trust checks (fit RMS > 1 px, held-out error > 1.5 px, "
        "large parameter sigma, little image coverage), marked 'quality: poor' (default: refuse it)",
    )
    parser.add_argument("--no-report", action="store_true", help="do not write the report picture")
    parser.add_argument(
        "--overwrite", action="store_true", help="replace existing output files (default: refuse them)"
    )


def run(args: argparse.Namespace) -> int:
    from thermomap.pipeline.intrinsics import calibrate_intrinsics, check_intrinsics_out, save_intrinsics

    # At once, before the calibration's minutes (save_intrinsics checks again).
    check_intrinsics_out(
        args.out, camera_info=args.camera_info, report=not args.no_report, overwrite=args.overwrite
    )
    from thermomap.cli.progress import bar

    with bar("intrinsics", unit="frame") as tick:
        run = calibrate_intrinsics(
            args.input,
            args.target,
            model=args.model,
            initial=args.initial,
            polarity=None if args.polarity == "target" else args.polarity,
            clahe=args.clahe,
            frames=args.frames,
            min_views=args.min_views,
            max_views=args.max_views,
            image_topic=args.image_topic,
            kelvin_per_count=args.kelvin_per_count,
            accept_poor=args.accept_poor,
            progress=tick,
        )
    saved = save_intrinsics(
        run, args.out, camera_info=args.camera_info, report=not args.no_report, overwrite=args.overwrite
    )
    lines = run.summary_lines()
    print(f"{args.out}: {lines[0]}")
    for line in lines[1:]:
        print(line)
    print(f"  wrote {', '.join(str(p) for p in saved.paths)}")
    return 0
