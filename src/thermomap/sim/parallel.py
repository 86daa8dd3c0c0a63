"""Render many frames on all cores: fork-based workers that inherit the scene builders.

Scenes hold closures (textures are vectorised callables), which do not pickle; forked workers
inherit them instead. Only job indices go to the workers and only result arrays come back.
Falls back to a plain loop where ``fork`` is unavailable or one process is asked for.
"""

from __future__ import annotations

import multiprocessing
import os
from collections.abc import Callable, Sequence
from typing import Any, TypeVar

__all__ = ["parallel_map"]

R = TypeVar("R")
_JOB: Callable[[int], Any] | None = None


def _run(index: int) -> Any:
    assert _JOB is not None
    return _JOB(index)


def parallel_map(
    fn: Callable[[int], R],
    n: int,
    *,
    processes: int | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> list[R]:
    """``[fn(0), ..., fn(n - 1)]``, computed in forked worker processes, in order.

    ``fn`` must be deterministic given its index (seed any randomness from the index), so the
    result does not depend on the number of processes.
    """
    global _JOB
    procs = min(processes or os.cpu_count() or 1, n)
    if procs <= 1 or "fork" not in multiprocessing.get_all_start_methods():
        results = []
        for i in range(n):
            results.append(fn(i))
            if progress:
                progress(i + 1, n)
        return results
    _JOB = fn
    try:
        with multiprocessing.get_context("fork").Pool(procs) as pool:
            results = []
            for i, r in enumerate(pool.imap(_run, range(n), chunksize=1)):
                results.append(r)
                if progress:
                    progress(i + 1, n)
            return results
    finally:
        _JOB = None


def seeds_for(seed: int, n: int, stream: int) -> Sequence[int]:
    """Independent per-job seeds derived from a scenario seed (reproducible for any process count)."""
    import numpy as np

    ss = np.random.SeedSequence([seed, stream])
    return [int(s.generate_state(1)[0]) for s in ss.spawn(n)]
