"""Scores of a reflection removal against a reflection-free truth."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

__all__ = ["RemovalScore", "score_removal"]


@dataclass(frozen=True)
class RemovalScore:
    """RMS errors over a set of frames, kelvin.

    Attributes
    ----------
    raw_inside_k, corrected_inside_k
        RMS of ``raw − clean`` and ``corrected − clean`` inside the true reflection mask.
    raw_outside_k, corrected_outside_k
        The same outside the mask (within the region).
    added_outside_k
        RMS of ``corrected − raw`` outside the true mask: what the removal changed where there was
        nothing to remove.
    reduction
        ``1 − corrected_inside_k / raw_inside_k`` (0.9: the error inside dropped by 90 %).
    pixels_inside, pixels_outside
        Pixel counts.
    """

    raw_inside_k: float
    corrected_inside_k: float
    raw_outside_k: float
    corrected_outside_k: float
    added_outside_k: float
    reduction: float
    pixels_inside: int
    pixels_outside: int


def _rms(x: npt.NDArray[np.float64]) -> float:
    return float(np.sqrt(np.mean(x**2))) if x.size else float("nan")


def score_removal(
    corrected_k: npt.ArrayLike,
    raw_k: npt.ArrayLike,
    clean_k: npt.ArrayLike,
    true_mask: npt.ArrayLike,
    region: npt.ArrayLike | None = None,
) -> RemovalScore:
    """Score corrected frames (F, H, W) or one frame (H, W) against the truth.

    Parameters
    ----------
    corrected_k, raw_k, clean_k
        Corrected, input and reflection-free images, kelvin, all of one shape.
    true_mask
        True where the reflection changes the image (same shape, bool).
    region
        Optional bool mask of the pixels to score (e.g. the plate); default all.
    """
    corr = np.asarray(corrected_k, dtype=np.float64)
    raw = np.asarray(raw_k, dtype=np.float64)
    clean = np.asarray(clean_k, dtype=np.float64)
    mask = np.asarray(true_mask, dtype=bool)
    if not (corr.shape == raw.shape == clean.shape == mask.shape):
        raise ValueError(
            f"corrected, raw, clean and mask must share a shape, got {corr.shape}, {raw.shape}, "
            f"{clean.shape}, {mask.shape}"
        )
    keep = np.ones(mask.shape, dtype=bool) if region is None else np.broadcast_to(region, mask.shape)
    keep = keep & np.isfinite(corr) & np.isfinite(raw) & np.isfinite(clean)
    inside, outside = keep & mask, keep & ~mask
    raw_in = _rms(raw[inside] - clean[inside])
    corr_in = _rms(corr[inside] - clean[inside])
    return RemovalScore(
        raw_inside_k=raw_in,
        corrected_inside_k=corr_in,
        raw_outside_k=_rms(raw[outside] - clean[outside]),
        corrected_outside_k=_rms(corr[outside] - clean[outside]),
        added_outside_k=_rms(corr[outside] - raw[outside]),
        reduction=1.0 - corr_in / raw_in if raw_in > 0 else float("nan"),
        pixels_inside=int(inside.sum()),
        pixels_outside=int(outside.sum()),
    )
