"""``thermomap emissivity INPUT --target target.yml --calibration calibration_file.yml --out OUT``.

INPUT is a bag with frames of a ``marked_plate`` target seen from several viewing angles. Writes
``OUT/materials.png`` and ``.npy``, ``OUT/corrected_k.tiff`` and ``OUT/sigma_k.tiff`` (float32
kelvin), ``OUT/before_after.png``, ``OUT/summary.yml`` and ``OUT/poses.npy``; see docs/emissivity.md.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from thermomap.topics import DEFAULT_CLOUD_TOPIC, DEFAULT_IMAGE_TOPIC

__all__ = ["add_arguments", "run"]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("input", type=Path, help="a .bag file or ROS 2 bag folder with thermal frames")
    parser.add_argument("--target", type=Path, required=True, help="target.yml of a marked_plate")
    parser.add_argument("--calibration", type=Path, required=True, help="intrinsics or calibration .yml")
    parser.add_argument("--out", type=Path, required=True, help="output folder (must not exist)")
    parser.add_argument(
        "--contact-sigma-k",
        type=float,
        default=None,
        help="regions are in thermal contact: prior sigma of their mean temperature difference, kelvin",
    )
    parser.add_argument("--ambient-k", type=float, default=None, help="known reflected temperature, kelvin")
    parser.add_argument(
        "--ambient-sigma-k", type=float, default=None, help="sigma of the --ambient-k prior, kelvin (inf)"
    )
    parser.add_argument(
        "--angles-from",
        choices=("markers", "lidar"),
        default="markers",
        help="viewing angles from the markers' plate poses or from the LiDAR's plate plane (needs the extrinsic)",
    )
    parser.add_argument("--image-topic", default=DEFAULT_IMAGE_TOPIC, help="image topic")
    parser.add_argument(
        "--cloud-topic", default=DEFAULT_CLOUD_TOPIC, help="point cloud topic (--angles-from lidar)"
    )
    parser.add_argument("--max-frames", type=int, default=None, help="use at most this many frames")
    parser.add_argument(
        "--baseline-stride",
        type=int,
        default=None,
        metavar="N",
        help="also run the seed's per-pixel method on every N-th row/column (baseline_k.tiff)",
    )


def run(args: argparse.Namespace) -> int:
    from thermomap.errors import InputError
    from thermomap.pipeline.emissivity import EmissivityRunOptions, run_emissivity

    try:
        options = EmissivityRunOptions(
            image_topic=args.image_topic,
            max_frames=args.max_frames,
            contact_sigma_k=args.contact_sigma_k,
            ambient_k=args.ambient_k,
            ambient_sigma_k=float("inf") if args.ambient_sigma_k is None else args.ambient_sigma_k,
            baseline_stride=args.baseline_stride,
            angles_from=args.angles_from,
            cloud_topic=args.cloud_topic,
        )
        from thermomap.emissivity import FitOptions

        FitOptions(  # check the priors before reading the bag
            contact_sigma_k=options.contact_sigma_k,
            ambient_k=options.ambient_k,
            ambient_sigma_k=options.ambient_sigma_k,
        )
    except ValueError as err:
        raise InputError(str(err)) from err
    result = run_emissivity(args.input, args.target, args.calibration, args.out, options)
    for line in _summary_lines(args.out, result.summary):
        print(line)
    return 0


def _summary_lines(out: Path, info: dict[str, Any]) -> list[str]:
    frames = info["frames"]
    lines = [
        f"{out}: {frames['used']} frames used, {frames['skipped']} skipped (markers not found); "
        f"T_amb {info['ambient_k']:.2f} ± {info['sigma_ambient_k']:.3f} K, noise {info['noise_k']:.3f} K"
    ]
    angles = info.get("viewing_angles", {})
    if angles.get("source") == "lidar":
        lines.append(
            f"  viewing angles from the LiDAR: plate found in {angles['plate_planes']} of {angles['clouds']} clouds, "
            f"{angles['frames_without']} frames without a plane around them; "
            f"median |LiDAR - markers| {angles['median_abs_difference_to_markers_deg']:.2f} deg"
        )
    for m in info["materials"]:
        corrected = info["classes"][m["label"]].get("corrected_k", {})
        median = f"{corrected['median']:.2f} K" if "median" in corrected else "n/a"
        lines.append(
            f"  {m['label']:<10} {m['pixels']:>7} px  n {m['n']:.3g}  k {m['k']:.3g}  "
            f"eps {m['normal_emissivity']:.3f} ± {m['sigma_normal_emissivity']:.3f}  "
            f"median corrected {median}"
        )
    base = info.get("baseline")
    if base is not None:
        parts = [
            f"{name} {base[name]['median_k']:.2f} K ({base[name]['pixels']} px)"
            for name in ("metal", "dielectric")
            if "median_k" in base[name]
        ]
        lines.append(f"  seed per-pixel baseline (every {base['stride_px']} px): median " + ", ".join(parts))
    return lines
