"""Options several subcommands share, defined once (argparse only: ``--help`` stays instant)."""

from __future__ import annotations

import argparse
from pathlib import Path

from thermomap.topics import DEFAULT_CLOUD_TOPIC, DEFAULT_IMAGE_TOPIC, DEFAULT_KELVIN_PER_COUNT

__all__ = ["add_cloud_suffix", "add_flir_settings", "add_kelvin_per_count", "add_topic_arguments"]


def add_topic_arguments(
    parser: argparse.ArgumentParser, *, where: str = "bags", cloud_use: str | None = "bags"
) -> None:
    """``--image-topic`` and, unless ``cloud_use`` is None, ``--cloud-topic``, with the default topics.

    ``where`` and ``cloud_use`` say in the help when each topic is read (``bags``, ``--registration lidar``).
    """
    parser.add_argument(
        "--image-topic", default=DEFAULT_IMAGE_TOPIC, help=f"image topic ({where}; default: %(default)s)"
    )
    if cloud_use is not None:
        parser.add_argument(
            "--cloud-topic",
            default=DEFAULT_CLOUD_TOPIC,
            help=f"point cloud topic ({cloud_use}; default: %(default)s)",
        )


def add_kelvin_per_count(parser: argparse.ArgumentParser) -> None:
    """``--kelvin-per-count``: the scale of mono16 images (FLIR's high-resolution TLinear, 0.01 K per count)."""
    parser.add_argument(
        "--kelvin-per-count",
        type=float,
        default=DEFAULT_KELVIN_PER_COUNT,
        help="scale of mono16 images, K/count (default: %(default)g)",
    )


def add_flir_settings(parser: argparse.ArgumentParser) -> None:
    """``--flir-settings``: a YAML of values replacing those stored in FLIR radiometric files."""
    parser.add_argument(
        "--flir-settings",
        type=Path,
        default=None,
        metavar="YAML",
        help="FLIR radiometric files: values replacing the stored ones, e.g. 'object: {emissivity: 0.95, "
        "distance_m: 12}' (sections camera, atmosphere, object; docs/radiometry.md) "
        "(default: each file's own constants and settings)",
    )


def add_cloud_suffix(
    parser: argparse.ArgumentParser,
    text: str = "folders: cloud stem = image stem + suffix (default: detected from the file names)",
) -> None:
    """``--cloud-suffix``: how a folder's cloud file names extend the image names."""
    parser.add_argument("--cloud-suffix", default=None, help=text)
