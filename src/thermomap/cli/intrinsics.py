"""``thermomap intrinsics INPUT --target target.yml --out thermal_intrinsics.yml``: calibrate the thermal camera.

INPUT is a bag (its image topic) or a folder of 16-bit/8-bit images (sorted by name). The frames
are split into still runs, the board is detected once per run, views are selected and the camera
calibrated (:func:`thermomap.calib.intrinsic.calibrate_sequence`). A folder whose file names are
not all time stamps holds snapshots (images saved one by one, e.g. the seed's ``raw_images``): each
image is a view of its own (``--frames snapshots``); time-stamped names are a recorded sequence, in
which a view must stay still for 3 frames (``--frames sequence``). Writes the calibration file
(the seed's layout plus ``imageSize``, ``distortionModel``, ``rms``, the parameters' standard
deviations and per-view errors), ``<out stem>_report.png`` beside it, and optionally a ROS
camera_info YAML; prints a short summary.
"""

from __future__ import annotations

import argparse
from collections.abc import Iterator
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from thermomap.types import ThermalFrame

__all__ = ["add_arguments", "run"]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("input", type=Path, help="a .bag file, a ROS 2 bag folder, or a folder of images")
    parser.add_argument("--target", type=Path, required=True, help="target.yml of the checkerboard plate")
    parser.add_argument(
        "--out", type=Path, required=True, help="calibration file to write (thermal_intrinsics.yml)"
    )
    parser.add_argument("--initial", type=Path, default=None, help="initial guess (initial_intrinsics.yml)")
    parser.add_argument(
        "--model",
        choices=("pinhole", "fisheye"),
        default=None,
        help="camera model (default: the initial guess's distortionModel, else pinhole)",
    )
    parser.add_argument(
        "--image-topic", default="/camnode/image_raw", help="image topic (bags; default %(default)s)"
    )
    parser.add_argument(
        "--kelvin-per-count", type=float, default=0.01, help="scale of mono16 counts (default %(default)s)"
    )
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
        "auto: bags and time-stamped file names are sequences",
    )
    parser.add_argument("--camera-info", type=Path, default=None, help="also write ROS camera_info YAML here")
    parser.add_argument("--no-report", action="store_true", help="do not write the report picture")


def _is_bag(path: Path) -> bool:
    return path.suffix == ".bag" or (path.is_dir() and (path / "metadata.yaml").exists())


def _folder_images(folder: Path) -> list[Path]:
    from thermomap.errors import InputError
    from thermomap.io.folders import IMAGE_SUFFIXES, natural_key

    try:
        entries = sorted(folder.iterdir(), key=lambda p: natural_key(p.name))
    except OSError as err:
        raise InputError(f"cannot read the folder: {err.strerror or err}", folder) from err
    images = [
        p
        for p in entries
        if p.is_file() and not p.name.startswith(".") and p.suffix.lower() in IMAGE_SUFFIXES
    ]
    if not images:
        raise InputError(f"no images ({', '.join(IMAGE_SUFFIXES)}) in the folder", folder)
    return images


def _read_folder(images: list[Path], kelvin_per_count: float) -> Iterator[ThermalFrame]:
    from thermomap.io.images import read_image

    for path in images:
        yield read_image(path, kelvin_per_count)


def run(args: argparse.Namespace) -> int:
    import contextlib

    import numpy as np

    from thermomap.calib.intrinsic import calibrate_sequence
    from thermomap.calib.views import REASONS, CollectOptions, SelectOptions
    from thermomap.camera import Intrinsics
    from thermomap.cli.progress import bar
    from thermomap.errors import InputError
    from thermomap.io.bags import BagReader
    from thermomap.io.calibration_file import read_intrinsics, write_intrinsics
    from thermomap.io.camera_info import write_camera_info
    from thermomap.io.folders import parse_stamp_ns
    from thermomap.report.intrinsics_report import report_path_for, write_intrinsics_report
    from thermomap.targets import PlateTarget, load_target

    source: Path = args.input
    if not source.exists():
        raise InputError("no such file or folder", source)
    if args.min_views < 3 or args.max_views < args.min_views:
        raise InputError(f"need 3 <= --min-views <= --max-views, got {args.min_views} and {args.max_views}")
    if not args.kelvin_per_count > 0:
        raise InputError(f"--kelvin-per-count must be positive, got {args.kelvin_per_count}")
    target = load_target(args.target)
    if not isinstance(target, PlateTarget):
        raise InputError(
            f"intrinsic calibration needs a checkerboard plate target, got type {target.type}", args.target
        )
    initial = read_intrinsics(args.initial, allow_missing_dist=True) if args.initial is not None else None
    model = args.model or (initial.model if initial is not None else "pinhole")
    if initial is not None and initial.model != model:
        if initial.dist.any():
            raise InputError(
                f"the initial guess is a {initial.model} model, --model is {model}", args.initial
            )
        # a bare camera matrix (the seed's initial_intrinsics.yml) seeds either model
        initial = Intrinsics(
            model, initial.K, np.zeros(4 if model == "fisheye" else 5), initial.width, initial.height
        )
    if args.out.exists() and args.out.is_dir():
        raise InputError("is a folder, expected a file name", args.out)
    polarity = None if args.polarity == "target" else args.polarity
    select = SelectOptions(min_views=args.min_views, max_views=args.max_views)
    snapshots = args.frames == "snapshots"

    with contextlib.ExitStack() as stack:
        if _is_bag(source):
            bag = stack.enter_context(BagReader(source))
            total = bag.message_count(args.image_topic)
            frames: Iterator[ThermalFrame] = iter(bag.images(args.image_topic, args.kelvin_per_count))
        elif source.is_dir():
            images = _folder_images(source)
            total = len(images)
            if args.frames == "auto":
                snapshots = any(parse_stamp_ns(p.stem) is None for p in images)
            frames = _read_folder(images, args.kelvin_per_count)
        else:
            raise InputError("expected a .bag file, a ROS 2 bag folder or a folder of images", source)
        tick = stack.enter_context(bar("intrinsics", unit="frame"))
        try:
            calibration = calibrate_sequence(
                frames,
                target,
                model=model,
                initial=initial,
                polarity=polarity,
                clahe=args.clahe,
                collect_options=CollectOptions(min_run_frames=1) if snapshots else None,
                select_options=select,
                progress=tick,
                total=total,
            )
        except InputError as err:
            if err.path is None:
                raise InputError(err.reason, source) from err
            raise

    result = calibration.result
    intr = result.intrinsics
    extra = {
        "stdDeviationsIntrinsics": result.std,
        "perViewErrors": result.per_view_rms_px,
        "parameterNames": " ".join(result.parameter_names),
        "viewsUsed": len(result.used),
        "viewsRejectedOutliers": len(result.rejected),
        "framesRead": calibration.n_frames,
    }
    # The calibration file last: a failure before it leaves no calibration behind (each file is atomic).
    written = []
    if not args.no_report:
        written.append(str(write_intrinsics_report(calibration, report_path_for(args.out))))
    if args.camera_info is not None:
        write_camera_info(args.camera_info, intr)
        written.append(str(args.camera_info))
    write_intrinsics(args.out, intr, rms=result.rms_px, extra=extra)
    written.insert(0, str(args.out))

    std = dict(zip(result.parameter_names, result.std, strict=True))
    print(f"{args.out}: {intr.model} {intr.width}x{intr.height}, RMS {result.rms_px:.3f} px")
    print(
        f"  fx {intr.fx:.2f} ± {std['fx']:.2f}  fy {intr.fy:.2f} ± {std['fy']:.2f}  "
        f"cx {intr.cx:.2f} ± {std['cx']:.2f}  cy {intr.cy:.2f} ± {std['cy']:.2f} px"
    )
    print(f"  dist {' '.join(f'{d:.5g}' for d in intr.dist)}")
    counts = calibration.selection.frame_counts()
    views = calibration.selection.view_counts()
    used_frames = counts.pop("used", 0)
    kind = "snapshots" if snapshots else "a sequence"
    print(f"  {len(result.used)} views used ({used_frames} of {calibration.n_frames} frames, read as {kind})")
    for reason, n in sorted(counts.items(), key=lambda kv: -kv[1]):
        print(f"  rejected: {views.get(reason, 0)} runs, {n} frames: {REASONS.get(reason, reason)}")
    print(f"  wrote {', '.join(written)}")
    return 0
