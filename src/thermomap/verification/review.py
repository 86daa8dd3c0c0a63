"""A person's accept/reject decisions on pairs, written back into ``dataset.yml`` atomically.

A decision adds ``review: {decision, note, time}`` to the pair's entry and sets its ``status`` to
``rejected`` or ``valid``; every other key of the manifest keeps its value (and the file's leading comment
lines are kept). The write is a temporary file beside the manifest renamed over it, so a reader sees the
old or the new manifest, never a partial one.
"""

from __future__ import annotations

import contextlib
import fcntl
import math
import os
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any, Literal

import yaml

from thermomap.acquisition.dataset import MANIFEST
from thermomap.errors import InputError
from thermomap.io.atomic import atomic_write_text

__all__ = ["DECISIONS", "Decision", "check_decision", "manifest_lock", "record_decision"]

Decision = Literal["accept", "reject"]
DECISIONS: tuple[str, ...] = ("accept", "reject")
MAX_NOTE_CHARS = 2000

_lock = threading.Lock()


@contextlib.contextmanager
def manifest_lock(dataset_root: str | os.PathLike[str]) -> Iterator[None]:
    """Hold the dataset's manifest for one read-merge-write, against threads and other processes alike.

    ``fcntl.flock`` on ``dataset.yml`` itself, inside a lock of this process (``flock`` is per open file,
    so threads would not exclude each other through it alone). A write renames a new file over the
    manifest, so the lock is taken again until the locked file is still the one the name points to.

    Raises
    ------
    InputError
        No manifest.
    """
    path = Path(dataset_root) / MANIFEST
    with _lock:
        while True:
            try:
                fd = os.open(path, os.O_RDONLY)
            except OSError as err:
                raise InputError(f"cannot read the manifest: {err.strerror}", path) from err
            try:
                fcntl.flock(fd, fcntl.LOCK_EX)
                try:
                    current = path.stat()
                except FileNotFoundError:
                    current = None
                locked = os.fstat(fd)
                if current is not None and (current.st_ino, current.st_dev) == (locked.st_ino, locked.st_dev):
                    yield
                    return
            finally:
                os.close(fd)  # releases the flock


class _Dumper(yaml.SafeDumper):
    """Block mappings; flow lists of scalars (as the acquire stage writes them)."""


def _represent_list(dumper: yaml.SafeDumper, data: list[Any]) -> yaml.Node:
    flow = bool(data) and all(not isinstance(v, dict | list) for v in data)
    return dumper.represent_sequence("tag:yaml.org,2002:seq", data, flow_style=flow)


_Dumper.add_representer(list, _represent_list)


def check_decision(payload: Any) -> tuple[str, Decision, str]:
    """Validate a decision payload ``{pair_id, decision: accept|reject, note}``.

    Returns
    -------
    (pair_id, decision, note)

    Raises
    ------
    ValueError
        Not a mapping, a missing or empty ``pair_id``, an unknown decision, a note that is not a string or
        is longer than 2000 characters.
    """
    if not isinstance(payload, dict):
        raise ValueError(f"expected a JSON object, got {type(payload).__name__}")
    pair_id = payload.get("pair_id")
    if not isinstance(pair_id, str) or not pair_id:
        raise ValueError("pair_id must be a non-empty string")
    decision = payload.get("decision")
    if decision not in DECISIONS:
        raise ValueError(f"decision must be one of {list(DECISIONS)}, got {decision!r}")
    note = payload.get("note", "")
    if note is None:
        note = ""
    if not isinstance(note, str) or len(note) > MAX_NOTE_CHARS:
        raise ValueError(f"note must be a string of at most {MAX_NOTE_CHARS} characters")
    return pair_id, decision, note


def _finite(value: Any) -> Any:
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def record_decision(
    dataset_root: str | os.PathLike[str], pair_id: str, decision: Decision, note: str = ""
) -> dict[str, Any]:
    """Write a decision on one pair into ``<dataset_root>/dataset.yml``, atomically.

    Parameters
    ----------
    dataset_root
        The dataset folder.
    pair_id
        The pair's ``id``.
    decision
        ``accept`` (status ``valid``) or ``reject`` (status ``rejected``).
    note
        Free text kept with the decision.

    Returns
    -------
    The pair's updated manifest entry.

    Raises
    ------
    InputError
        No manifest, or no pair of that id in it.
    ValueError
        An unknown decision.
    """
    if decision not in DECISIONS:
        raise ValueError(f"decision must be one of {list(DECISIONS)}, got {decision!r}")
    path = Path(dataset_root) / MANIFEST
    with manifest_lock(dataset_root):  # re-read inside the lock: another server's decisions are kept
        try:
            text = path.read_text(encoding="utf-8")
        except OSError as err:
            raise InputError(f"cannot read the manifest: {err}", path) from err
        manifest = yaml.safe_load(text)
        if not isinstance(manifest, dict) or not isinstance(manifest.get("pairs"), list):
            raise InputError("not a dataset manifest (no pairs list)", path)
        entry = next(
            (e for e in manifest["pairs"] if isinstance(e, dict) and str(e.get("id")) == pair_id), None
        )
        if entry is None:
            raise InputError(f"no pair {pair_id!r} in the manifest", path)
        entry["status"] = "rejected" if decision == "reject" else "valid"
        entry["review"] = {
            "decision": decision,
            "note": note,
            "time": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        }
        header_lines = []
        for line in text.splitlines():
            if not line.startswith("#"):
                break
            header_lines.append(line)
        body = yaml.dump(manifest, Dumper=_Dumper, sort_keys=False, width=120, allow_unicode=True)
        prefix = "".join(line + "\n" for line in header_lines)
        atomic_write_text(path, prefix + body)
        return {k: _finite(v) for k, v in entry.items()}
