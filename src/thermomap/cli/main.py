"""The ``thermomap`` command: a thin argparse front over the library.

Each subcommand lives in its own module under :mod:`thermomap.cli` with two functions,
``add_arguments(parser)`` (argparse only, no heavy imports) and ``run(args) -> int``
(imports the library lazily), so that ``thermomap --help`` is instant.
"""

from __future__ import annotations

import argparse
import errno
import importlib
import logging
import sys
from collections.abc import Sequence

__all__ = ["SUBCOMMANDS", "main"]

# name -> (module under thermomap.cli, one-line help)
SUBCOMMANDS: dict[str, tuple[str, str]] = {
    "demo": ("demo", "run the whole chain on simulated data and score it against the truth"),
    "simulate": ("simulate", "simulate a recording of the sensor stack with exact ground truth"),
    "map": ("map", "map thermal images onto LiDAR clouds: coloured and temperature clouds, fused 3D map"),
    "inspect": ("inspect", "summarise a bag, dataset folder, cloud, image, calibration or target file"),
    "acquire": ("acquire", "find valid calibration pairs in a bag or folder and write a dataset folder"),
    "calibrate": ("calibrate", "compute the LiDAR-to-camera calibration of a dataset folder"),
    "reflections": ("reflections", "remove moving thermal reflections from frames of a marked plate"),
    "intrinsics": ("intrinsics", "calibrate the thermal camera's intrinsics from a bag or image folder"),
    "play": ("play", "publish a bag's images and clouds to a running ROS 1 master (for the nodes)"),
    "verify": ("verify", "check a dataset's calibration pairs: report page, accept/reject review"),
    "emissivity": ("emissivity", "classify materials of a marked plate and correct its temperatures"),
    "check": ("check", "check a calibration against any recording, without a target (edge alignment)"),
}


def build_parser() -> argparse.ArgumentParser:
    from thermomap._version import __version__

    parser = argparse.ArgumentParser(
        prog="thermomap",
        description="Thermal camera + 3D LiDAR calibration and 3D surface-temperature mapping.",
    )
    parser.add_argument("--version", action="version", version=f"thermomap {__version__}")
    parser.add_argument("-v", "--verbose", action="count", default=0, help="more log output (-vv for debug)")
    parser.add_argument("-q", "--quiet", action="store_true", help="only errors; no progress bars")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, (module_name, help_text) in SUBCOMMANDS.items():
        module = importlib.import_module(f"thermomap.cli.{module_name}")
        p = sub.add_parser(name, help=help_text, description=help_text)
        module.add_arguments(p)
        p.set_defaults(_module=module_name)
    return parser


def _configure_logging(verbose: int, quiet: bool) -> None:
    level = logging.ERROR if quiet else (logging.WARNING, logging.INFO, logging.DEBUG)[min(verbose + 1, 2)]
    logging.basicConfig(level=level, format="%(levelname)s: %(message)s", stream=sys.stderr)
    logging.captureWarnings(True)


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; return the exit code (0 ok, 1 failure, 2 bad input)."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help()
        return 2
    _configure_logging(args.verbose, args.quiet)
    from thermomap.cli.progress import set_quiet

    set_quiet(args.quiet)
    from thermomap.errors import ThermomapError

    module = importlib.import_module(f"thermomap.cli.{args._module}")
    try:
        return int(module.run(args))
    except ThermomapError as err:
        print(f"thermomap {args.command}: error: {err}", file=sys.stderr)
        return err.exit_code
    except FileNotFoundError as err:
        name = err.filename if err.filename is not None else str(err)
        print(f"thermomap {args.command}: error: {name}: no such file or folder", file=sys.stderr)
        return 2
    except FileExistsError as err:
        name = err.filename if err.filename is not None else str(err)
        print(
            f"thermomap {args.command}: error: {name}: exists already (choose another --out)", file=sys.stderr
        )
        return 2
    except IsADirectoryError as err:
        print(
            f"thermomap {args.command}: error: {err.filename}: is a folder, expected a file", file=sys.stderr
        )
        return 2
    except PermissionError as err:
        print(f"thermomap {args.command}: error: {err.filename}: permission denied", file=sys.stderr)
        return 2
    except NotADirectoryError as err:
        print(
            f"thermomap {args.command}: error: {err.filename}: a part of the path is a file, not a folder",
            file=sys.stderr,
        )
        return 2
    except OSError as err:
        # Bad names (exit 2) and a full disk (exit 1): one line naming the file, no traceback.
        reasons = {
            errno.ENAMETOOLONG: ("file name too long", 2),
            errno.ENOSPC: ("no space left on the disk", 1),
        }
        if err.errno not in reasons:
            raise
        reason, code = reasons[err.errno]
        name = err.filename if err.filename is not None else "output"
        print(f"thermomap {args.command}: error: {name}: {reason}", file=sys.stderr)
        return code
    except KeyboardInterrupt:
        print(f"thermomap {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
