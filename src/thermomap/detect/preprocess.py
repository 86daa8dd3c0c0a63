"""Thermal frames made ready for pattern detection, radiometric values untouched.

Thermal frames are 16-bit counts (or float kelvin) whose pattern spans a small part of the range.
Everything here works in float on a copy: the frame's own array is never modified, and nothing is
squeezed to 8 bits before it has been normalised (the counter-example is ROS ``camera_calibration``'s
``mkgray``, which clips 16-bit frames to 8 bits first and leaves a flat grey image).

* :func:`as_gray` turns any frame or array (``uint8``, ``uint16``, float, colour) into float32;
* :func:`robust_range` and :func:`stretch` map the robust range (percentiles) to ``[0, 1]``;
* :func:`apply_polarity` makes the pattern's base material bright (what OpenCV's chessboard
  detectors expect of "black squares on white paper");
* :func:`to_uint8` gives the 8-bit picture those detectors need, optionally with CLAHE;
* :func:`prepare` chains them.

Polarity names how the pattern's painted elements look (see :mod:`thermomap.targets.patterns`):
``cold`` (aluminium paint on a heated high-emissivity plate, the default) or ``hot``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Literal

import cv2
import numpy as np
import numpy.typing as npt

from thermomap.types import ThermalFrame

__all__ = [
    "PolarityChoice",
    "PreparedImage",
    "apply_polarity",
    "as_gray",
    "check_gray_image",
    "prepare",
    "robust_range",
    "stretch",
    "to_uint8",
]

PolarityChoice = Literal["auto", "cold", "hot"]
FloatImage = npt.NDArray[np.float32]
ImageLike = ThermalFrame | npt.NDArray[Any]


def check_gray_image(image: npt.ArrayLike, name: str = "image") -> npt.NDArray[Any]:
    """Validate an image array: ``(H, W)`` or ``(H, W, 3|4)`` of numbers, at least 2×2 pixels.

    Raises
    ------
    ValueError
        Naming the expected and the received shape or dtype.
    """
    array = np.asarray(image)
    if array.dtype.kind not in "uif":
        raise ValueError(f"{name} must hold numbers, got dtype {array.dtype}")
    if not (array.ndim == 2 or (array.ndim == 3 and array.shape[2] in (1, 3, 4))):
        raise ValueError(f"{name} must have shape (H, W) or (H, W, 3), got {array.shape}")
    if array.shape[0] < 2 or array.shape[1] < 2:
        raise ValueError(f"{name} must be at least 2x2 pixels, got {array.shape}")
    return array


def as_gray(image: ImageLike) -> FloatImage:
    """Return a single-channel float32 copy of a frame or an array, values as they are.

    Parameters
    ----------
    image
        A :class:`~thermomap.types.ThermalFrame` or an array ``(H, W)`` of any numeric dtype
        (``mono16`` counts, kelvin, 8-bit grey) or ``(H, W, 3|4)`` colour (channels averaged,
        alpha dropped).

    Returns
    -------
    numpy.ndarray
        (H, W) float32 in the input's own units (counts, kelvin or grey levels); non-finite
        pixels (NaN kelvin of a dead pixel) are replaced by the median of the finite ones.
    """
    array = check_gray_image(image.image if isinstance(image, ThermalFrame) else image)
    gray = array.astype(np.float32)
    if gray.ndim == 3:
        gray = gray[:, :, :3].mean(axis=2, dtype=np.float32) if gray.shape[2] > 1 else gray[:, :, 0]
    finite = np.isfinite(gray)
    if not finite.all():
        fill = float(np.median(gray[finite])) if finite.any() else 0.0
        gray = np.where(finite, gray, np.float32(fill))
    return np.ascontiguousarray(gray, dtype=np.float32)


def robust_range(
    gray: npt.ArrayLike, low_percentile: float = 0.5, high_percentile: float = 99.5
) -> tuple[float, float]:
    """Return ``(low, high)``: the given percentiles of the image, in its own units.

    A flat image gives ``high = low + 1`` so that a stretch of it is well defined (all zeros).
    Percentiles are taken on every 2nd pixel of every 2nd row, which changes them by less than
    the quantisation of a 16-bit frame and is four times faster.
    """
    if not 0.0 <= low_percentile < high_percentile <= 100.0:
        raise ValueError(
            f"percentiles must satisfy 0 <= low < high <= 100, got {low_percentile}, {high_percentile}"
        )
    values = np.asarray(gray, dtype=np.float32)
    sample = values[::2, ::2] if min(values.shape[:2]) >= 8 else values
    low, high = np.percentile(sample, [low_percentile, high_percentile])
    low, high = float(low), float(high)
    if not high > low:
        high = low + 1.0
    return low, high


def stretch(
    gray: npt.ArrayLike,
    value_range: tuple[float, float] | None = None,
    *,
    low_percentile: float = 0.5,
    high_percentile: float = 99.5,
) -> FloatImage:
    """Map ``value_range`` (default: :func:`robust_range`) linearly onto ``[0, 1]`` and clip.

    Parameters
    ----------
    gray
        (H, W) image in any units.
    value_range
        ``(low, high)`` in the image's units; ``None`` takes the robust range.
    low_percentile, high_percentile
        Percentiles of the robust range.

    Returns
    -------
    numpy.ndarray
        (H, W) float32 in ``[0, 1]``; the mapping is monotonic, so corner positions are unchanged.
    """
    values = np.asarray(gray, dtype=np.float32)
    low, high = (
        value_range if value_range is not None else robust_range(values, low_percentile, high_percentile)
    )
    if not high > low:
        raise ValueError(f"value_range must have high > low, got ({low}, {high})")
    out: FloatImage = (values - np.float32(low)) * np.float32(1.0 / (high - low))
    np.clip(out, 0.0, 1.0, out=out)
    return out


def apply_polarity(unit: npt.ArrayLike, polarity: Literal["cold", "hot"]) -> FloatImage:
    """Return a ``[0, 1]`` image with the pattern's base material bright.

    ``cold`` patterns (painted squares colder than the plate) are returned as they are, since
    hot is bright; ``hot`` patterns are inverted.
    """
    values = np.asarray(unit, dtype=np.float32)
    if polarity == "cold":
        return values
    if polarity == "hot":
        inverted: FloatImage = np.float32(1.0) - values
        return inverted
    raise ValueError(f"polarity must be 'cold' or 'hot', got {polarity!r}")


def to_uint8(
    unit: npt.ArrayLike, *, clahe: bool = False, clip_limit: float = 2.0, tile_px: int = 64
) -> npt.NDArray[np.uint8]:
    """Quantise a ``[0, 1]`` image to 8 bits for OpenCV's detectors (display/detection only).

    Parameters
    ----------
    unit
        (H, W) values in ``[0, 1]`` (values outside are clipped).
    clahe
        Apply contrast-limited adaptive histogram equalisation (helps low-contrast boards
        in front of a hot or cold background).
    clip_limit
        CLAHE clip limit.
    tile_px
        CLAHE tile size in pixels (the grid is the image size divided by it, at least 1×1).
    """
    values = np.clip(np.asarray(unit, dtype=np.float32), 0.0, 1.0)
    u8: npt.NDArray[np.uint8] = np.rint(values * 255.0).astype(np.uint8)
    if clahe:
        rows, cols = u8.shape[:2]
        grid = (max(1, round(cols / tile_px)), max(1, round(rows / tile_px)))
        u8 = np.asarray(cv2.createCLAHE(clipLimit=clip_limit, tileGridSize=grid).apply(u8), dtype=np.uint8)
    return u8


@dataclass(frozen=True)
class PreparedImage:
    """A frame made ready for detection.

    Attributes
    ----------
    gray
        (H, W) float32 in the frame's own units (counts, kelvin, grey levels): what sub-pixel
        refinement fits, so that no quantisation touches the corner positions.
    unit
        (H, W) float32 in ``[0, 1]``: the robust stretch of ``gray`` (hot bright).
    value_range
        ``(low, high)`` of the stretch, in the frame's units.
    """

    gray: FloatImage
    unit: FloatImage
    value_range: tuple[float, float]

    def detection_u8(self, polarity: Literal["cold", "hot"], *, clahe: bool = False) -> npt.NDArray[np.uint8]:
        """The 8-bit picture for OpenCV: base material bright for the given polarity."""
        return to_uint8(apply_polarity(self.unit, polarity), clahe=clahe)


def prepare(image: ImageLike, *, low_percentile: float = 0.5, high_percentile: float = 99.5) -> PreparedImage:
    """Convert and stretch a frame or array for detection (see :class:`PreparedImage`)."""
    gray = as_gray(image)
    value_range = robust_range(gray, low_percentile, high_percentile)
    return PreparedImage(gray, stretch(gray, value_range), value_range)
