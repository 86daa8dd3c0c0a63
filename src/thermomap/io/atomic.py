"""Atomic output: write to a temporary name beside the target, then rename.

Temporaries are named ``.<target name>.<pid>.<random>.tmp…`` after the process that writes them. A run
that was killed (``kill -9``, a power cut) cannot remove its own; the next write beside the same target
removes every temporary of that target whose process is gone (:func:`remove_stale_temporaries`), and
never one of a process still running.

A folder is installed with ``rename``, which fails when another writer got there first: of two runs on
one output, one wins and the other gets :class:`FileExistsError` (the command line's "exists already",
exit 2), nothing of its output left. Only ``overwrite`` replaces an existing target, and then only once the
new one is complete.
"""

from __future__ import annotations

import contextlib
import errno
import os
import re
import shutil
import tempfile
from collections.abc import Iterator
from pathlib import Path

__all__ = [
    "atomic_dir",
    "atomic_path",
    "atomic_write_text",
    "default_file_mode",
    "remove_stale_temporaries",
    "temporary_prefix",
]


def default_file_mode() -> int:
    """The mode a plain ``open()`` would give a new file (0o666 less the umask)."""
    umask = os.umask(0)
    os.umask(umask)
    return 0o666 & ~umask


def temporary_prefix(name: str) -> str:
    """The prefix of this process's temporaries for a target called ``name``: ``.<name>.<pid>.``."""
    return f".{name}.{os.getpid()}."


_SWEPT: set[tuple[str, str]] = set()  # (folder, name) pairs swept by this process already


def _sweep_once(target: Path, name: str) -> None:
    """:func:`remove_stale_temporaries` the first time this process writes ``name`` in a folder (a stage
    writing thousands of files into its own temporary folder lists it once, not once a file)."""
    key = (str(target.parent.absolute()), name)
    if key not in _SWEPT:
        _SWEPT.add(key)
        remove_stale_temporaries(target, name)


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # another user's process
        return True
    return True


def remove_stale_temporaries(target: str | os.PathLike[str], name: str | None = None) -> list[Path]:
    """Remove the temporaries beside ``target`` left by processes that are gone; the paths removed.

    ``name`` is the name the temporaries were made for (default: the target's name). Only entries named
    exactly as :func:`temporary_prefix` makes them are considered, and only those of a process id that no
    longer runs (this process's own are kept).
    """
    path = Path(target)
    pattern = re.compile(rf"\.{re.escape(name or path.name)}\.(\d+)\.[A-Za-z0-9_]+\.tmp")
    removed: list[Path] = []
    try:
        entries = list(path.parent.iterdir())
    except OSError:
        return removed
    for entry in entries:
        match = pattern.match(entry.name)
        if match is None or int(match.group(1)) == os.getpid() or _alive(int(match.group(1))):
            continue
        with contextlib.suppress(OSError):
            if entry.is_dir() and not entry.is_symlink():
                shutil.rmtree(entry)
            else:
                entry.unlink()
            removed.append(entry)
    return removed


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike[str], suffix: str | None = None) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; rename it onto ``path`` on success.

    On an exception the temporary file is removed and ``path`` is left untouched.
    The temporary name keeps the target's suffix (``suffix`` overrides it) so that
    writers which pick a format from the extension still work.
    """
    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    _sweep_once(target, target.stem)
    ext = target.suffix if suffix is None else suffix
    fd, tmp_name = tempfile.mkstemp(
        prefix=temporary_prefix(target.stem), suffix=f".tmp{ext}", dir=target.parent
    )
    os.close(fd)
    tmp = Path(tmp_name)
    tmp.chmod(default_file_mode())  # mkstemp makes files private (0o600)
    try:
        yield tmp
        tmp.replace(target)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            if tmp.is_dir():
                shutil.rmtree(tmp)
            else:
                tmp.unlink()
        raise


@contextlib.contextmanager
def atomic_dir(path: str | os.PathLike[str], *, overwrite: bool = False) -> Iterator[Path]:
    """Yield a temporary folder beside ``path``; rename it onto ``path`` on success.

    ``path`` must not exist (folders are never silently merged), neither when this starts nor when the
    folder is complete (another writer may have finished first): :class:`FileExistsError`, and the
    temporary is removed. With ``overwrite`` an existing ``path`` is replaced, once the new folder is
    complete.
    """
    target = Path(path)
    if target.exists() and not overwrite:
        raise FileExistsError(errno.EEXIST, "exists already", str(target))
    target.parent.mkdir(parents=True, exist_ok=True)
    remove_stale_temporaries(target)
    tmp = Path(tempfile.mkdtemp(prefix=temporary_prefix(target.name), suffix=".tmp", dir=target.parent))
    tmp.chmod(default_file_mode() | ((default_file_mode() & 0o444) >> 2))  # as mkdir would: add x with r
    try:
        yield tmp
        _install_dir(tmp, target, overwrite)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


def _install_dir(tmp: Path, target: Path, overwrite: bool) -> None:
    old = None
    if overwrite and (target.exists() or target.is_symlink()):
        old = Path(tempfile.mkdtemp(prefix=temporary_prefix(target.name), suffix=".tmp", dir=target.parent))
        target.replace(old / target.name)  # move the old one aside (a rename: nothing is lost on failure)
    try:
        # rename(2) fails on an existing non-empty folder; an existing file would be replaced, so check.
        if target.exists() or target.is_symlink():
            raise FileExistsError(errno.EEXIST, "exists already (another run wrote it first)", str(target))
        tmp.rename(target)
    except OSError as err:
        if old is not None:
            with contextlib.suppress(OSError):
                (old / target.name).replace(target)
        if err.errno in (errno.ENOTEMPTY, errno.EEXIST):
            raise FileExistsError(
                errno.EEXIST, "exists already (another run wrote it first)", str(target)
            ) from err
        raise
    finally:
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)


def atomic_write_text(path: str | os.PathLike[str], text: str) -> None:
    """Write ``text`` to ``path`` atomically (UTF-8)."""
    with atomic_path(path) as tmp:
        tmp.write_text(text, encoding="utf-8")
