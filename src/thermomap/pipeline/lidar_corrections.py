"""The calibration's per-laser range offsets applied to LiDAR clouds before they meet its extrinsic.

``thermomap calibrate --ring-offsets`` estimates one range offset ``o_k`` per laser ring with the
extrinsic and stores them as ``lidarRingRangeOffsets`` (:class:`~thermomap.io.calibration_file.RingRangeOffsets`);
the file's ``extrinsicRotTrans`` then holds for the *corrected* points ``p − o_k p / |p|``. Every stage that
projects clouds with that extrinsic (``thermomap map``, the ``thermal_mapping`` node, ``emissivity
--angles-from lidar``, ``reflections --registration lidar``, the calibrate overlays) corrects each cloud
once as it comes in, with :class:`RingOffsetCorrector`.

A point's ring is the cloud's ``ring`` field when it has one, else the laser whose elevation is nearest to
the point's (:func:`thermomap.calib.ring_offsets.rings_from_elevation`, against the file's elevations;
points off every elevation are refused). Rings the calibration did not estimate carry offset 0 and are
left as they are.
"""

from __future__ import annotations

import logging
import os
from typing import Protocol

import numpy as np
import numpy.typing as npt

from thermomap.calib.ring_offsets import RING_TOLERANCE_DEG, rings_from_elevation, shift_along_rays
from thermomap.errors import InputError
from thermomap.io.calibration_file import RingRangeOffsets
from thermomap.types import PointCloud, ring_numbers

__all__ = ["CloudCorrection", "RingOffsetCorrector", "correct_ring_offsets", "ring_offset_corrector"]

logger = logging.getLogger(__name__)

PathLike = str | os.PathLike[str]


class CloudCorrection(Protocol):
    """What every incoming cloud goes through: ``(cloud, name=None) -> cloud``."""

    def __call__(self, cloud: PointCloud, name: PathLike | None = None) -> PointCloud: ...


def _check_ring_field(ring_field: npt.ArrayLike, num_points: int, num_rings: int) -> npt.NDArray[np.intp]:
    """The (N,) ``ring`` field as indices into the (L,) offset table; ValueError naming what is wrong."""
    ring = ring_numbers(ring_field, num_points)
    if ring.size and ring.max() >= num_rings:
        raise ValueError(
            f"ring field holds rings {int(ring.min())} … {int(ring.max())}, but the calibration's offsets "
            f"cover rings 0 … {num_rings - 1}"
        )
    return ring


class RingOffsetCorrector:
    """Corrects clouds for a calibration's per-ring range offsets (the table is built once).

    Parameters
    ----------
    offsets
        The calibration's ``lidarRingRangeOffsets``.
    source
        The calibration file (named in the log line).
    log
        Log, once, at INFO that the offsets are applied and how many rings carry one.

    Notes
    -----
    Calling it costs one gather, one norm and one subtraction per point (no Python loop over points).
    """

    def __init__(
        self, offsets: RingRangeOffsets, source: PathLike | None = None, *, log: bool = True
    ) -> None:
        table = np.array(offsets.offsets_m, dtype=np.float64)
        table.setflags(write=False)
        self.offsets_m: npt.NDArray[np.float64] = table
        self.elevations_deg: npt.NDArray[np.float64] = offsets.elevations_deg
        self.source = None if source is None else str(source)
        nonzero = table != 0.0
        self.num_applied = int(nonzero.sum())
        if not log:
            return
        largest_mm = 1e3 * float(np.abs(table).max())
        logger.info(
            "%sapplying per-laser range offsets to the LiDAR points: %d of %d rings carry one "
            "(largest %.1f mm)",
            f"{self.source}: " if self.source else "",
            self.num_applied,
            table.size,
            largest_mm,
        )

    @property
    def num_rings(self) -> int:
        return int(self.offsets_m.shape[0])

    def rings(self, cloud: PointCloud, name: PathLike | None = None) -> npt.NDArray[np.intp]:
        """(N,) ring of every point: the ``ring`` field, else from the points' elevations.

        Raises
        ------
        InputError
            A ``ring`` field that does not index the offset table, or (without one) points off every laser
            elevation; the message names ``name`` (the cloud's file or bag) and the cloud's stamp.
        """
        where = f"cloud at {cloud.stamp_ns} ns"
        field = cloud.fields.get("ring")
        try:
            if field is not None:
                return _check_ring_field(field, len(cloud), self.num_rings)
            return rings_from_elevation(cloud.points, self.elevations_deg, RING_TOLERANCE_DEG)
        except InputError as err:
            raise InputError(f"{where}: {err.reason}", name) from err
        except ValueError as err:
            raise InputError(f"{where}: {err}", name) from err

    def __call__(self, cloud: PointCloud, name: PathLike | None = None) -> PointCloud:
        """The cloud with every point moved back along its ray by its ring's offset, ``p − o_k p / |p|``.

        Parameters
        ----------
        cloud
            (N,) points in the LiDAR frame as measured, metres; its fields, stamp and frame are kept.
        name
            Where the cloud comes from (file or bag), for error messages.

        Returns
        -------
        PointCloud
            A new cloud (the input is not modified); the same object when no ring carries an offset.
            Points at the origin stay there.

        Raises
        ------
        InputError
            Rings unknown (see :meth:`rings`).
        """
        if self.num_applied == 0 or len(cloud) == 0:
            return cloud
        corrected = shift_along_rays(cloud.points, self.offsets_m[self.rings(cloud, name)])
        return PointCloud(corrected, dict(cloud.fields), cloud.stamp_ns, cloud.frame_id)


def _unchanged(cloud: PointCloud, name: PathLike | None = None) -> PointCloud:
    return cloud


def ring_offset_corrector(
    offsets: RingRangeOffsets | None, source: PathLike | None = None
) -> CloudCorrection:
    """What to call on every incoming cloud: a :class:`RingOffsetCorrector`, or the identity for ``None``.

    Parameters
    ----------
    offsets
        The calibration's ``ring_offsets`` (``read_calibration(...).ring_offsets``), or ``None``.
    source
        The calibration file, for the log line.

    Returns
    -------
    CloudCorrection
        ``(cloud, name=None) -> cloud``; with ``offsets=None`` it returns its argument itself (no cost).
    """
    if offsets is None:
        return _unchanged
    return RingOffsetCorrector(offsets, source)


def correct_ring_offsets(
    cloud: PointCloud, offsets: RingRangeOffsets | None, name: PathLike | None = None
) -> PointCloud:
    """One cloud corrected for ``offsets`` (``None``: ``cloud`` itself, no cost); no log line. Streams
    should build one corrector with :func:`ring_offset_corrector` (the table once, the INFO line once)."""
    if offsets is None:
        return cloud
    return RingOffsetCorrector(offsets, log=False)(cloud, name)
