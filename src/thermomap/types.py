"""Plain data carried between the stages: point clouds and thermal frames.

These are frozen dataclasses over numpy arrays; they carry units in their names
(``stamp_ns`` in integer nanoseconds, points in metres, temperatures in kelvin).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import numpy as np
import numpy.typing as npt

from thermomap.errors import InputError
from thermomap.topics import DEFAULT_KELVIN_PER_COUNT

__all__ = [
    "DEFAULT_KELVIN_PER_COUNT",
    "RADIOMETRIC_ENCODINGS",
    "ImageEncoding",
    "PointCloud",
    "ThermalFrame",
    "physical_kelvin",
    "physical_points",
    "ring_numbers",
]

ImageEncoding = Literal["mono8", "mono16", "32FC1", "bgr8", "rgb8"]
RADIOMETRIC_ENCODINGS: frozenset[str] = frozenset({"mono16", "32FC1"})


def physical_kelvin(kelvin: npt.NDArray[np.float64], name: object = None) -> npt.NDArray[np.float64]:
    """Return ``kelvin`` (an image in kelvin) if it is a frame a stage can use; the stages' one check.

    Raises
    ------
    InputError
        The image is smaller than 2×2 pixels (:data:`~thermomap.limits.MIN_IMAGE_SIDE_PX`) or holds a
        finite temperature at or below 0 K (physically impossible: a wrong
        ``--kelvin-per-count`` or an image that is not radiometric).
    """
    from thermomap.limits import MAX_KELVIN, MIN_IMAGE_SIDE_PX

    where = None if name is None else str(name)
    if kelvin.ndim != 2 or min(kelvin.shape) < MIN_IMAGE_SIDE_PX:
        raise InputError(
            f"a {'x'.join(map(str, kelvin.shape[::-1]))} image is no thermal frame "
            f"(at least {MIN_IMAGE_SIDE_PX}x{MIN_IMAGE_SIDE_PX} pixels needed)",
            where,
        )
    finite = np.isfinite(kelvin)  # NaN pixels carry no temperature; a frame of them maps no point
    if not finite.any():
        raise InputError("the thermal image holds no finite temperature (every pixel NaN or infinite)", where)
    lowest = float(np.min(kelvin, where=finite, initial=np.inf))
    if lowest <= 0.0:
        raise InputError(
            f"the thermal image holds a temperature of {lowest:g} K (at or below absolute zero); "
            "check --kelvin-per-count and that the image is radiometric",
            where,
        )
    highest = float(np.max(kelvin, where=finite, initial=-np.inf))
    if highest > MAX_KELVIN:
        raise InputError(
            f"the thermal image holds a temperature of {highest:g} K (above the {MAX_KELVIN:g} K any thermal "
            "camera measures); check --kelvin-per-count and that the image is radiometric",
            where,
        )
    return kelvin


def physical_points(
    points: npt.NDArray[np.float64], name: object = None, *, from_sensor: bool = False
) -> npt.NDArray[np.float64]:
    """Return ``points`` (N, 3 metres) if no finite coordinate is beyond what a cloud can hold.

    Any cloud: :data:`~thermomap.limits.MAX_COORDINATE_M` (a map in a projected frame fits); a cloud in the
    LiDAR's own frame (``from_sensor``): :data:`~thermomap.limits.MAX_RANGE_M`. Non-finite points are left
    alone (readers drop them as "no return").

    Raises
    ------
    InputError
        Naming ``name`` (the file), the first point too far and the limit.
    """
    from thermomap.limits import MAX_COORDINATE_M, MAX_RANGE_M

    limit = MAX_RANGE_M if from_sensor else MAX_COORDINATE_M
    with np.errstate(invalid="ignore"):
        far = np.isfinite(points) & (np.abs(points) > limit)
    if far.any():
        k = int(np.flatnonzero(far.any(axis=1))[0])
        what = "from the LiDAR: no LiDAR reaches that far" if from_sensor else "(the numbers are corrupt)"
        raise InputError(
            f"point {k} at ({', '.join(f'{v:.3g}' for v in points[k])}) m lies beyond {limit:g} m {what} "
            f"({int(far.any(axis=1).sum())} such points)",
            None if name is None else str(name),
        )
    return points


def ring_numbers(ring_field: npt.ArrayLike, num_points: int) -> npt.NDArray[np.intp]:
    """A cloud's ``ring`` field as (N,) laser numbers (ring 0 the lowest beam), checked once for every stage.

    Parameters
    ----------
    ring_field
        The field as read (any integer dtype, or floats holding whole numbers).
    num_points
        N, the cloud's number of points.

    Raises
    ------
    ValueError
        The shape is not ``(N,)``, or a value is not a whole number >= 0 (NaN included).

    >>> ring_numbers(np.array([0.0, 15.0]), 2).tolist()
    [0, 15]
    """
    ring = np.asarray(ring_field)
    if ring.shape != (num_points,):
        raise ValueError(f"ring must have shape ({num_points},), got {ring.shape}")
    if ring.dtype.kind in "iu":
        whole = ring.size == 0 or int(ring.min()) >= 0
    elif ring.dtype.kind == "f":
        whole = bool(np.all(np.isfinite(ring) & (ring == np.round(ring)) & (ring >= 0)))
    else:
        whole = False
    if not whole:
        raise ValueError(f"ring must hold laser numbers (whole numbers >= 0), got dtype {ring.dtype}")
    return ring.astype(np.intp)


@dataclass(frozen=True)
class PointCloud:
    """An unorganised point cloud.

    Attributes
    ----------
    points
        (N, 3) float64 coordinates in metres, in the frame ``frame_id``.
    fields
        Extra per-point fields, each an (N,) array: ``intensity``, ``ring``, ``time``,
        ``rgb`` (uint32 packed 0x00RRGGBB), ``temperature`` (kelvin), ...
    stamp_ns
        Acquisition time in integer nanoseconds (0 when unknown).
    frame_id
        The ROS frame the points are expressed in.
    """

    points: npt.NDArray[np.float64]
    fields: dict[str, npt.NDArray[np.generic]] = field(default_factory=dict)
    stamp_ns: int = 0
    frame_id: str = ""

    def __post_init__(self) -> None:
        pts = np.asarray(self.points, dtype=np.float64)
        if pts.ndim != 2 or pts.shape[1] != 3:
            raise ValueError(f"points must have shape (N, 3), got {pts.shape}")
        object.__setattr__(self, "points", pts)
        for name, values in self.fields.items():
            if np.asarray(values).shape[:1] != (pts.shape[0],):
                raise ValueError(
                    f"field {name!r} must have {pts.shape[0]} entries, got shape {np.asarray(values).shape}"
                )

    def __len__(self) -> int:
        return int(self.points.shape[0])

    def select(self, mask: npt.NDArray[np.bool_] | npt.NDArray[np.intp]) -> PointCloud:
        """Return the cloud restricted to a boolean mask or an index array."""
        return PointCloud(
            self.points[mask],
            {k: np.asarray(v)[mask] for k, v in self.fields.items()},
            self.stamp_ns,
            self.frame_id,
        )

    def with_fields(self, **fields: npt.NDArray[np.generic]) -> PointCloud:
        """Return a copy with fields added or replaced."""
        merged = dict(self.fields)
        merged.update(fields)
        return PointCloud(self.points, merged, self.stamp_ns, self.frame_id)


@dataclass(frozen=True)
class ThermalFrame:
    """One camera image as received, plus what is needed to read kelvin from it.

    Attributes
    ----------
    image
        (H, W) for mono encodings, (H, W, 3) for colour; indexed ``[row, col]``.
    encoding
        ROS encoding: ``mono16`` (temperature-linear counts), ``32FC1`` (kelvin),
        ``mono8``/``bgr8``/``rgb8`` (not radiometric: pattern detection only).
    stamp_ns
        Acquisition time in integer nanoseconds.
    kelvin_per_count
        Scale of ``mono16`` counts (FLIR high-resolution TLinear: 0.01 K/count).
    """

    image: npt.NDArray[np.generic]
    encoding: str
    stamp_ns: int = 0
    frame_id: str = ""
    kelvin_per_count: float = DEFAULT_KELVIN_PER_COUNT

    @property
    def is_radiometric(self) -> bool:
        return self.encoding in RADIOMETRIC_ENCODINGS

    @property
    def height(self) -> int:
        return int(self.image.shape[0])

    @property
    def width(self) -> int:
        return int(self.image.shape[1])

    def temperature_k(self) -> npt.NDArray[np.float64]:
        """Return the (H, W) image in kelvin.

        Raises
        ------
        InputError
            If the encoding carries no temperature (8-bit or colour images).
        """
        if self.encoding == "mono16":
            return np.asarray(self.image, dtype=np.float64) * self.kelvin_per_count
        if self.encoding == "32FC1":
            return np.asarray(self.image, dtype=np.float64)
        raise InputError(f"encoding {self.encoding!r} is not radiometric; no temperature can be read from it")

    def gray(self) -> npt.NDArray[np.float64]:
        """Return a single-channel float image for pattern detection (any encoding)."""
        img = np.asarray(self.image)
        gray: npt.NDArray[np.float64] = np.asarray(img, dtype=np.float64)
        return gray.mean(axis=2) if gray.ndim == 3 else gray
