"""Progress display for long work: the CLI's only place that draws progress bars.

Library functions take an optional ``progress(done, total)`` callback; the CLI passes the one
:func:`bar` yields, which draws a tqdm bar on stderr (nothing with ``--quiet``).
"""

from __future__ import annotations

import contextlib
import sys
from collections.abc import Callable, Iterator

__all__ = ["bar", "set_quiet"]

_QUIET = False


def set_quiet(quiet: bool) -> None:
    global _QUIET
    _QUIET = quiet


@contextlib.contextmanager
def bar(desc: str, unit: str = "it") -> Iterator[Callable[[int, int], None]]:
    """Yield a ``progress(done, total)`` callback drawing a bar on stderr."""
    if _QUIET:
        yield lambda done, total: None
        return
    from tqdm import tqdm

    state: dict[str, tqdm[None]] = {}

    def tick(done: int, total: int) -> None:
        if "bar" not in state:
            state["bar"] = tqdm(
                total=total, desc=desc, unit=unit, file=sys.stderr, leave=False, mininterval=0.5
            )
        b = state["bar"]
        b.total = total
        b.update(done - b.n)

    try:
        yield tick
    finally:
        if "bar" in state:
            state["bar"].close()
