"""The exception hierarchy: one root, a few meaningful subclasses.

The CLI turns every :class:`ThermomapError` into one line on stderr and exit code 2
(bad input) or 1 (a computation that failed), never a traceback.
"""

from __future__ import annotations

from os import PathLike

__all__ = ["CalibrationError", "DegenerateError", "InputError", "ThermomapError"]


class ThermomapError(Exception):
    """Root of every error thermomap raises on purpose."""

    exit_code = 1


class InputError(ThermomapError, ValueError):
    """Bad input: a file that is missing, truncated, malformed or inconsistent.

    Parameters
    ----------
    message
        What is wrong, in one line.
    path
        The file or folder concerned, if any; it is prefixed to the message.
    """

    exit_code = 2

    def __init__(self, message: str, path: str | PathLike[str] | None = None) -> None:
        self.path = None if path is None else str(path)
        self.reason = message
        super().__init__(f"{self.path}: {message}" if self.path is not None else message)


class CalibrationError(ThermomapError):
    """A calibration could not be computed (too few views, no convergence)."""


class DegenerateError(CalibrationError):
    """The data do not constrain every parameter; the message names the weak direction."""
