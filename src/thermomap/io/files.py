"""Checks every reader makes of its input file before it opens it."""

from __future__ import annotations

import os
from pathlib import Path

from thermomap.errors import InputError

__all__ = ["existing_file"]


def existing_file(path: str | os.PathLike[str]) -> Path:
    """``path`` as a :class:`~pathlib.Path` if it names a non-empty regular file.

    Raises
    ------
    InputError
        The path does not exist, is not a file (a folder, say) or is empty.
    """
    file = Path(path)
    if not file.exists():
        raise InputError("no such file", file)
    if not file.is_file():
        raise InputError("not a file", file)
    if file.stat().st_size == 0:
        raise InputError("empty file", file)
    return file
