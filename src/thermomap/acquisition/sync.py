"""Time synchronisation: each point cloud with the nearest camera image in time.

Stamps are the messages' header stamps (acquisition times, integer nanoseconds), not the bag's
receive times: the drivers add different latencies to the two sensors (see ``docs/acquisition.md``).
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

__all__ = ["MAX_DT_NS_LIMIT", "check_max_dt_ns", "check_stamps_ns", "median_period_ns", "nearest_stamps"]

MAX_DT_NS_LIMIT = 1_000_000_000
"""Largest accepted synchronisation tolerance: beyond a second, "nearest" pairs are not simultaneous."""

IntArray = npt.NDArray[np.int64]


def check_max_dt_ns(max_dt_ns: int) -> int:
    """Return ``max_dt_ns`` as an int in ``[0, MAX_DT_NS_LIMIT]``; raise :class:`ValueError` otherwise."""
    if isinstance(max_dt_ns, bool) or not isinstance(max_dt_ns, (int, np.integer)):
        raise ValueError(f"max_dt_ns must be an integer number of nanoseconds, got {max_dt_ns!r}")
    value = int(max_dt_ns)
    if not 0 <= value <= MAX_DT_NS_LIMIT:
        raise ValueError(f"max_dt_ns must be in [0, {MAX_DT_NS_LIMIT}] ns, got {value}")
    return value


def check_stamps_ns(stamps_ns: npt.ArrayLike, name: str) -> IntArray:
    """Return (N,) integer stamps as int64; raise :class:`ValueError` naming the expected and received shape."""
    arr = np.asarray(stamps_ns)
    if arr.ndim != 1:
        raise ValueError(f"{name} must have shape (N,), got {arr.shape}")
    if arr.size and not np.issubdtype(arr.dtype, np.integer):
        raise ValueError(f"{name} must hold integer nanoseconds, got dtype {arr.dtype}")
    return arr.astype(np.int64)


def nearest_stamps(
    query_ns: npt.ArrayLike, stamps_ns: npt.ArrayLike, max_dt_ns: int
) -> tuple[npt.NDArray[np.intp], IntArray]:
    """For every query stamp, the index of the nearest stamp within ``max_dt_ns``.

    Parameters
    ----------
    query_ns
        (M,) stamps to match (the clouds'), integer nanoseconds, any order.
    stamps_ns
        (N,) candidate stamps (the images'), integer nanoseconds, any order.
    max_dt_ns
        Largest accepted ``|query - stamp|``, nanoseconds, in ``[0, 1e9]``.

    Returns
    -------
    index : (M,) intp
        Index into ``stamps_ns`` of the nearest stamp, ``-1`` where none lies within ``max_dt_ns``
        (or ``stamps_ns`` is empty). Ties go to the earlier stamp. Several queries may share a stamp.
    dt_ns : (M,) int64
        ``stamp - query`` of the match (0 where there is none).

    Examples
    --------
    >>> index, dt = nearest_stamps([100, 260, 900], [0, 90, 250, 400], 20)
    >>> index.tolist(), dt.tolist()
    ([1, 2, -1], [-10, -10, 0])
    """
    query = check_stamps_ns(query_ns, "query_ns")
    stamps = check_stamps_ns(stamps_ns, "stamps_ns")
    limit = check_max_dt_ns(max_dt_ns)
    index = np.full(query.size, -1, dtype=np.intp)
    dt = np.zeros(query.size, dtype=np.int64)
    if stamps.size == 0 or query.size == 0:
        return index, dt
    order = np.argsort(stamps, kind="stable")
    ordered = stamps[order]
    right = np.clip(np.searchsorted(ordered, query, side="left"), 0, ordered.size - 1)
    left = np.clip(right - 1, 0, ordered.size - 1)
    dt_left = np.abs(query - ordered[left])
    dt_right = np.abs(ordered[right] - query)
    pick = np.where(dt_left <= dt_right, left, right)
    best = np.minimum(dt_left, dt_right)
    ok = best <= limit
    index[ok] = order[pick[ok]]
    dt[ok] = stamps[index[ok]] - query[ok]
    return index, dt


def median_period_ns(stamps_ns: IntArray, default_ns: int) -> int:
    """The median interval between the stamps (any order), nanoseconds; ``default_ns`` with fewer than two."""
    if stamps_ns.size < 2:
        return default_ns
    in_order: IntArray = np.sort(stamps_ns)
    return int(np.median(np.diff(in_order)))
