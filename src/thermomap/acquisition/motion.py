"""Is the target still? The camera's side of the motion check.

A LiDAR sweep takes a tenth of a second and the per-scan plane fits scatter by about half a degree, so a
target that starts to move shows in the images (25 per second, with sub-pixel sensitivity) long before it
shows in the scans. :func:`image_change` measures, inside the target's region of the image, the fraction
of pixels that differ from a reference frame by more than the noise; the noise is estimated from the
whole frame (mostly background, which a moving target does not change), robustly (median absolute
deviation), so no camera-specific threshold is needed.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

__all__ = ["ChangeOptions", "check_roi", "image_change", "to_gray"]

FloatArray = npt.NDArray[np.float64]
_MAD_TO_SIGMA = 1.4826


@dataclass(frozen=True)
class ChangeOptions:
    """Thresholds of :func:`image_change`.

    Attributes
    ----------
    sigmas
        A pixel has changed when it differs from the reference by more than this many noise standard
        deviations (of the difference of two frames).
    min_noise
        Floor of the noise estimate, in image units (integer images have at least quantisation noise).
    """

    sigmas: float = 5.0
    min_noise: float = 0.5

    def __post_init__(self) -> None:
        if not self.sigmas > 0 or not self.min_noise > 0:
            raise ValueError(f"sigmas and min_noise must be positive, got {self.sigmas}, {self.min_noise}")


def to_gray(image: npt.ArrayLike) -> FloatArray:
    """(H, W) float64 copy of an (H, W) or (H, W, 3) image (colour channels averaged)."""
    arr = np.asarray(image)
    if arr.ndim == 3:
        out: FloatArray = arr.astype(np.float64).mean(axis=2)
        return out
    if arr.ndim != 2:
        raise ValueError(f"image must have shape (H, W) or (H, W, 3), got {arr.shape}")
    return arr.astype(np.float64)


def check_roi(roi_px: tuple[int, int, int, int], width: int, height: int) -> tuple[int, int, int, int]:
    """Clip ``(u0, v0, u1, v1)`` to the image; raise :class:`ValueError` if nothing is left."""
    u0, v0, u1, v1 = (int(v) for v in roi_px)
    u0, v0, u1, v1 = max(u0, 0), max(v0, 0), min(u1, width), min(v1, height)
    if u1 <= u0 or v1 <= v0:
        raise ValueError(f"roi_px {roi_px} is empty inside a {width}x{height} image")
    return u0, v0, u1, v1


def image_change(
    image: npt.NDArray[Any],
    reference: npt.NDArray[Any],
    roi_px: tuple[int, int, int, int],
    options: ChangeOptions | None = None,
) -> float:
    """Fraction of the region's pixels that differ from the reference by more than the noise.

    Parameters
    ----------
    image, reference
        (H, W) or (H, W, 3) frames of one camera, same shape, any dtype (counts, kelvin, 8-bit).
    roi_px
        ``(u0, v0, u1, v1)``: the region (columns ``u0 ≤ u < u1``, rows ``v0 ≤ v < v1``), pixels.
    options
        Thresholds.

    Returns
    -------
    float
        In [0, 1]: about 0 for a still target (noise alone exceeds 5 σ in 6e-7 of the pixels), tens of
        percent for a target shifted by a pixel. A global offset between the frames (a flat-field
        correction) is removed first.

    Raises
    ------
    ValueError
        On frames of different shapes or an empty region.
    """
    opts = options or ChangeOptions()
    a, b = np.asarray(image), np.asarray(reference)
    if a.shape != b.shape:
        raise ValueError(f"image and reference must have the same shape, got {a.shape} and {b.shape}")
    if a.ndim not in (2, 3):
        raise ValueError(f"image must have shape (H, W) or (H, W, 3), got {a.shape}")
    u0, v0, u1, v1 = check_roi(roi_px, a.shape[1], a.shape[0])
    # The noise from a regular subsample of the whole frame (~65 000 pixels are plenty), the change in the
    # region only: no full-frame float copies.
    step = max(1, int(np.sqrt(a.shape[0] * a.shape[1] / 65536)))
    sample = to_gray(a[::step, ::step]) - to_gray(b[::step, ::step])
    offset = float(np.median(sample))
    sigma = max(_MAD_TO_SIGMA * float(np.median(np.abs(sample - offset))), opts.min_noise)
    region = to_gray(a[v0:v1, u0:u1]) - to_gray(b[v0:v1, u0:u1]) - offset
    return float(np.mean(np.abs(region) > opts.sigmas * sigma))
