"""Reading a thermal frame in kelvin at sub-pixel positions."""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from thermomap.geometry.checks import check_array
from thermomap.types import ThermalFrame

__all__ = ["check_frame_kelvin", "sample_bilinear"]

FloatArray = npt.NDArray[np.float64]


def check_frame_kelvin(frame: npt.ArrayLike | ThermalFrame, width: int, height: int) -> FloatArray:
    """Return a frame as an (height, width) float64 image in kelvin.

    Parameters
    ----------
    frame
        A radiometric :class:`~thermomap.types.ThermalFrame` (``mono16`` or ``32FC1``) or an (H, W) array
        in kelvin. NaN pixels are allowed (no data there).
    width, height
        The camera's image size, pixels.

    Raises
    ------
    InputError
        When a ThermalFrame is not radiometric (8-bit or colour).
    ValueError
        When the image is not (height, width), or smaller than 2×2.
    """
    image = frame.temperature_k() if isinstance(frame, ThermalFrame) else frame
    out = check_array(image, (height, width), "frame_kelvin", finite=False)
    if width < 2 or height < 2:
        raise ValueError(f"the image must be at least 2×2 pixels, got {width}×{height}")
    return out


def sample_bilinear(image: FloatArray, uv: FloatArray) -> FloatArray:
    """Bilinear interpolation of an image at sub-pixel positions.

    Parameters
    ----------
    image
        (H, W) float64 image, ``H, W >= 2``, indexed ``[row, col]``.
    uv
        (N, 2) positions ``(u, v) = (column, row)``, pixel centres at integers. Positions between the
        outermost pixel centres and the image border (half a pixel) take the border value.

    Returns
    -------
    (N,) interpolated values; NaN where ``uv`` is NaN or a contributing pixel is NaN.

    Examples
    --------
    >>> image = np.array([[0.0, 1.0], [2.0, 3.0]])
    >>> sample_bilinear(image, np.array([[0.5, 0.5], [1.0, 0.0]])).tolist()
    [1.5, 1.0]
    """
    height, width = image.shape
    ok = np.isfinite(uv).all(axis=1)
    u = np.where(ok, uv[:, 0], 0.0)
    v = np.where(ok, uv[:, 1], 0.0)
    u0 = np.clip(np.floor(u), 0, width - 2)
    v0 = np.clip(np.floor(v), 0, height - 2)
    fu = np.clip(u - u0, 0.0, 1.0)
    fv = np.clip(v - v0, 0.0, 1.0)
    flat = image.reshape(-1)
    i00 = v0.astype(np.intp) * width + u0.astype(np.intp)
    top = flat[i00] * (1.0 - fu) + flat[i00 + 1] * fu
    bottom = flat[i00 + width] * (1.0 - fu) + flat[i00 + width + 1] * fu
    out: FloatArray = top * (1.0 - fv) + bottom * fv
    redo = np.flatnonzero(ok & np.isnan(out))
    if redo.size:  # a NaN pixel with zero weight (on a pixel row or column) must not spoil the value
        out[redo] = _careful(flat, i00[redo], fu[redo], fv[redo], width)
    out[~ok] = np.nan
    return out


def _careful(
    flat: FloatArray, i00: npt.NDArray[np.intp], fu: FloatArray, fv: FloatArray, width: int
) -> FloatArray:
    """Bilinear values that leave out neighbours of zero weight."""
    total = np.zeros(i00.size)
    for offset, weight in (
        (0, (1.0 - fu) * (1.0 - fv)),
        (1, fu * (1.0 - fv)),
        (width, (1.0 - fu) * fv),
        (width + 1, fu * fv),
    ):
        total += np.where(weight > 0.0, flat[i00 + offset] * weight, 0.0)
    return total
