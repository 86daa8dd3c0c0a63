"""False colours for temperatures: a perceptual colour map packed as ``rgb`` point fields.

The default map is matplotlib's ``inferno`` (perceptually uniform, monotonic in lightness, black →
purple → orange → pale yellow: the "ironbow" look of thermal cameras without its non-monotonic hues),
sampled once into a 256-entry table the first time it is used. Any matplotlib colour map name works.

Colours are packed as ``uint32`` ``0x00RRGGBB``, the layout of the ``rgb`` field of PCL / ROS point
clouds (stored as uint32, see DESIGN: pypcd4 loses float-packed rgb in ASCII PCD). Points without a
temperature (NaN) are drawn in neutral grey ``0x808080`` (:data:`NAN_RGB`), which no sequential map
reaches with zero saturation, so they stay recognisable.
"""

from __future__ import annotations

import functools
import logging

import numpy as np
import numpy.typing as npt

__all__ = ["DEFAULT_PERCENTILES", "NAN_RGB", "colorize", "colormap_lut", "unpack_rgb"]

logger = logging.getLogger(__name__)

FloatArray = npt.NDArray[np.float64]
U32Array = npt.NDArray[np.uint32]

NAN_RGB = 0x808080
DEFAULT_PERCENTILES = (1.0, 99.0)
_LUT_SIZE = 256


@functools.cache
def colormap_lut(name: str = "inferno") -> npt.NDArray[np.uint8]:
    """(256, 3) uint8 RGB table of a matplotlib colour map, sampled at ``i / 255``.

    Raises
    ------
    ValueError
        For an unknown colour map name.
    """
    from matplotlib import colormaps  # lazy: matplotlib is only needed once, when colouring

    try:
        cmap = colormaps[name]
    except KeyError as err:
        raise ValueError(f"unknown colour map {name!r}") from err
    rgba = np.asarray(cmap(np.linspace(0.0, 1.0, _LUT_SIZE)), dtype=np.float64)
    lut = np.rint(rgba[:, :3] * 255.0).astype(np.uint8)
    lut.setflags(write=False)
    return lut


def _auto_range(temperature_k: FloatArray, percentiles: tuple[float, float]) -> tuple[float, float]:
    finite = temperature_k[np.isfinite(temperature_k)]
    if finite.size == 0:
        return (float("nan"), float("nan"))
    lo, hi = np.percentile(finite, percentiles)
    return float(lo), float(hi)


def colorize(
    temperature_k: npt.ArrayLike,
    range_k: tuple[float, float] | None = None,
    *,
    percentiles: tuple[float, float] = DEFAULT_PERCENTILES,
    cmap: str = "inferno",
) -> tuple[U32Array, tuple[float, float]]:
    """False colours of temperatures.

    Parameters
    ----------
    temperature_k
        (N,) temperatures in kelvin; NaN for points without one.
    range_k
        ``(lo, hi)`` kelvin mapped to the two ends of the colour map (values beyond are clipped), or
        ``None`` for an automatic range: the ``percentiles`` of the finite temperatures (robust to a few
        outliers). A range narrower than 1 mK is widened to ±0.5 K about its centre.
    percentiles
        Lower and upper percentiles (0-100) of the automatic range.
    cmap
        A matplotlib colour map name.

    Returns
    -------
    rgb
        (N,) uint32 packed ``0x00RRGGBB``; :data:`NAN_RGB` (grey) where the temperature is NaN.
    range_k
        The ``(lo, hi)`` used, kelvin (for the legend; NaN, NaN when there is no finite temperature).

    Raises
    ------
    ValueError
        On a bad shape, a range with ``lo > hi`` or non-finite ends, or bad percentiles.

    Examples
    --------
    >>> rgb, used = colorize(np.array([290.0, 300.0, np.nan]), (290.0, 300.0))
    >>> [hex(c) for c in rgb], used
    (['0x4', '0xfcffa4', '0x808080'], (290.0, 300.0))
    """
    t = np.asarray(temperature_k, dtype=np.float64)
    if t.ndim != 1:
        raise ValueError(f"temperature_k must have shape (N,), got {t.shape}")
    lo_p, hi_p = (float(p) for p in percentiles)
    if not 0.0 <= lo_p <= hi_p <= 100.0:
        raise ValueError(f"percentiles must satisfy 0 <= lo <= hi <= 100, got {percentiles}")
    if range_k is None:
        lo, hi = _auto_range(t, (lo_p, hi_p))
        logger.info("colour range %.2f K to %.2f K (percentiles %g-%g)", lo, hi, lo_p, hi_p)
    else:
        lo, hi = (float(x) for x in range_k)
        if not (np.isfinite(lo) and np.isfinite(hi) and lo <= hi):
            raise ValueError(f"range_k must be finite with lo <= hi, got {range_k}")
    used = (lo, hi)
    rgb = np.full(t.shape, NAN_RGB, dtype=np.uint32)
    finite = np.isfinite(t)
    if not finite.any():
        return rgb, used
    if hi - lo < 1e-3:
        lo, hi = 0.5 * (lo + hi) - 0.5, 0.5 * (lo + hi) + 0.5
        used = (lo, hi)
    lut = colormap_lut(cmap).astype(np.uint32)
    packed = (lut[:, 0] << 16) | (lut[:, 1] << 8) | lut[:, 2]
    scaled = (t[finite] - lo) * ((_LUT_SIZE - 1) / (hi - lo))
    rgb[finite] = packed[np.clip(np.rint(scaled), 0, _LUT_SIZE - 1).astype(np.intp)]
    return rgb, used


def unpack_rgb(rgb: npt.ArrayLike) -> npt.NDArray[np.uint8]:
    """(N, 3) uint8 ``(r, g, b)`` of packed ``0x00RRGGBB`` colours (N,)."""
    c = np.asarray(rgb).astype(np.uint32).reshape(-1)
    return np.column_stack([(c >> 16) & 0xFF, (c >> 8) & 0xFF, c & 0xFF]).astype(np.uint8)
