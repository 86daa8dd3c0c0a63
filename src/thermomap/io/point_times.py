"""Every point's capture time, from the per-point time field its LiDAR driver writes.

Drivers write it differently:

===========  ==========================  ==============================================
driver       field                       meaning
===========  ==========================  ==============================================
Velodyne     ``time`` float32            seconds relative to the cloud's stamp
Ouster       ``t`` uint32                nanoseconds relative to the cloud's stamp
Hesai        ``timestamp`` float64       absolute, seconds (values above 1e11: nanoseconds)
Livox        ``timestamp`` float64/u64   absolute, nanoseconds
Livox        ``offset_time`` uint32      nanoseconds relative to the cloud's stamp
===========  ==========================  ==============================================

Relative fields need the *stamp convention*: ``start`` (the default; the stamp is the sweep's start,
``velodyne_pointcloud`` and ``ouster_ros`` by default) gives ``stamp + offset``; ``end`` (the stamp is the
time of the sweep's last point, as drivers that stamp a cloud when its last packet arrives) gives
``stamp + offset - max(offset)``. Absolute fields need none.

A time field that is absent, non-finite, decreasing along a ring (points are stored in firing order
within each ring: a scrambled or mislabelled field) or spanning more than a sweep period is refused
with :class:`~thermomap.errors.InputError`: deskewing with wrong times gives wrong temperatures
without any sign of it.

>>> import numpy as np
>>> from thermomap.types import PointCloud
>>> cloud = PointCloud(np.ones((3, 3)), {"t": np.array([0, 50_000, 99_000], np.uint32)}, 1_000_000_000)
>>> point_times_ns(cloud).tolist()
[1000000000, 1000050000, 1000099000]
>>> point_times_ns(cloud, stamp_at="end").tolist()
[999901000, 999951000, 1000000000]
"""

from __future__ import annotations

import os
from typing import Literal

import numpy as np
import numpy.typing as npt

from thermomap.errors import InputError
from thermomap.types import PointCloud

__all__ = ["STAMP_CONVENTIONS", "TIME_FIELDS", "StampAt", "point_times_ns", "time_field"]

StampAt = Literal["start", "end"]
STAMP_CONVENTIONS: tuple[StampAt, ...] = ("start", "end")

# field name -> (scale to nanoseconds, absolute?) ; ``timestamp`` is scaled by its magnitude.
TIME_FIELDS: dict[str, tuple[float, bool]] = {
    "time": (1e9, False),
    "t": (1.0, False),
    "offset_time": (1.0, False),
    "timestamp": (0.0, True),
}
# Decreases along a ring smaller than this are rounding (float32 seconds at 0.1 s: ~7 ns).
_MONOTONIC_SLACK_NS = 1_000
_ABSOLUTE_NS_ABOVE = 1e11  # a ``timestamp`` larger than this is nanoseconds (1e11 s is the year 5138)


def time_field(cloud: PointCloud) -> str | None:
    """The name of the cloud's per-point time field (see the module table), or None."""
    for name in TIME_FIELDS:
        if name in cloud.fields:
            return name
    return None


def point_times_ns(
    cloud: PointCloud,
    *,
    stamp_at: StampAt = "start",
    sweep_period_ns: int | None = None,
    name: str | os.PathLike[str] | None = None,
) -> npt.NDArray[np.int64]:
    """(N,) capture time of every point of ``cloud``, integer nanoseconds on the cloud stamp's clock.

    Parameters
    ----------
    cloud
        A cloud with one of the time fields of the module table.
    stamp_at
        What a relative field is relative to: ``start`` (default) or ``end`` of the sweep.
    sweep_period_ns
        The LiDAR's sweep period (100 ms at 10 Hz); times spanning more than it (plus 5 %) are refused.
        None: not checked.
    name
        Where the cloud comes from, named in errors.

    Raises
    ------
    InputError
        No time field, a non-finite time, times that decrease along a ring (or along the cloud, without a
        ``ring`` field), or a span longer than the sweep period.
    """
    if stamp_at not in STAMP_CONVENTIONS:
        raise ValueError(f"stamp_at must be one of {STAMP_CONVENTIONS}, got {stamp_at!r}")
    field = time_field(cloud)
    if field is None:
        have = ", ".join(cloud.fields) or "none"
        raise InputError(
            f"cloud has no per-point time field ({', '.join(TIME_FIELDS)}; fields: {have}); "
            "motion compensation needs one (or turn it off: --deskew off)",
            name,
        )
    raw = np.asarray(cloud.fields[field]).astype(np.float64).reshape(-1)
    if raw.size and not np.all(np.isfinite(raw)):
        raise InputError(f"per-point time field {field!r} holds NaN or inf", name)
    scale, absolute = TIME_FIELDS[field]
    if absolute:
        scale = 1.0 if raw.size and float(np.max(np.abs(raw))) > _ABSOLUTE_NS_ABOVE else 1e9
        times = np.round(raw * scale).astype(np.int64)
    else:
        offsets = np.round(raw * scale).astype(np.int64)
        if stamp_at == "end" and offsets.size:
            offsets = offsets - offsets.max()
        times = int(cloud.stamp_ns) + offsets
    _check_order(times, cloud, field, name)
    if sweep_period_ns is not None and times.size:
        span = int(times.max() - times.min())
        if span > 1.05 * sweep_period_ns:
            raise InputError(
                f"per-point time field {field!r} spans {span / 1e6:.1f} ms, more than a sweep "
                f"({sweep_period_ns / 1e6:.1f} ms): wrong unit or stamp convention?",
                name,
            )
    return times


def _check_order(
    times: npt.NDArray[np.int64], cloud: PointCloud, field: str, name: str | os.PathLike[str] | None
) -> None:
    """Refuse times that decrease along a ring in storage order (firing order in every driver)."""
    if times.size < 2:
        return
    ring = cloud.fields.get("ring")
    if ring is None:
        groups = [np.arange(times.size)]
    else:
        r = np.asarray(ring).reshape(-1)
        order = np.argsort(r, kind="stable")
        bounds = np.flatnonzero(np.diff(r[order])) + 1
        groups = np.split(order, bounds)
    worst = 0
    for idx in groups:
        if idx.size > 1:
            worst = max(worst, int(-np.min(np.diff(times[idx]))))
    if worst > _MONOTONIC_SLACK_NS:
        where = "a ring" if ring is not None else "the cloud"
        raise InputError(
            f"per-point time field {field!r} goes back by up to {worst / 1e6:.3f} ms along {where} "
            "(expected firing order)",
            name,
        )
