"""Registered stacks of views: validation and flattening, pixel samples and chunked, threaded work.

A *registered stack* holds ``F`` views resampled onto one reference pixel grid (see
:mod:`thermomap.emissivity.viewing`): apparent temperatures and viewing angles of shape (F, P) or
(F, H, W). The classification and both fits work on its flattened (F, P) form, in chunks of pixels
small enough that the (F, chunk) temporaries stay in cache.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import numpy.typing as npt

__all__ = ["CHUNK_PIXELS", "check_stack", "run_chunks", "sample_pixels"]

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.intp]
BoolArray = npt.NDArray[np.bool_]

CHUNK_PIXELS = 2048  # pixels per chunk: the (F, chunk) temporaries stay in cache


def check_stack(
    apparent_k: npt.ArrayLike, theta_rad: npt.ArrayLike
) -> tuple[FloatArray, FloatArray, tuple[int, ...]]:
    """Validate a registered stack and flatten it to (F, P).

    Parameters
    ----------
    apparent_k
        (F, P) or (F, H, W) apparent temperatures in kelvin of ``F`` registered views; NaN where a
        pixel is not seen in a view.
    theta_rad
        Viewing angles in radians, same shape; NaN where unknown.

    Returns
    -------
    apparent, theta, pixel_shape
        (F, P) float64 arrays, with NaN in *both* wherever either is missing or the angle lies
        outside [0, π/2); ``pixel_shape`` is ``(P,)`` or ``(H, W)``.

    Raises
    ------
    ValueError
        If the arrays are not 2-D or 3-D, their shapes differ, or there is no view.
    """
    T = np.array(apparent_k, dtype=np.float64)
    th = np.array(theta_rad, dtype=np.float64)
    if T.ndim not in (2, 3) or T.shape[0] == 0:
        raise ValueError(f"apparent_k must have shape (F, P) or (F, H, W) with F >= 1, got {T.shape}")
    if th.shape != T.shape:
        raise ValueError(f"theta_rad must have the shape of apparent_k {T.shape}, got {th.shape}")
    pixel_shape = T.shape[1:]
    T = T.reshape(T.shape[0], -1)
    th = th.reshape(th.shape[0], -1)
    bad = ~(np.isfinite(T) & (T > 0) & np.isfinite(th) & (th >= 0) & (th < np.pi / 2))
    T[bad] = np.nan
    th[bad] = np.nan
    return T, th, pixel_shape


def run_chunks(fn: Callable[[slice], None], n_pixels: int, workers: int | None) -> None:
    """Call ``fn(cols)`` for consecutive slices of ``CHUNK_PIXELS`` of ``n_pixels`` pixels, on threads.

    Parameters
    ----------
    fn
        Work on one chunk of pixel columns (numpy releases the GIL in its array loops).
    n_pixels
        Pixels in all.
    workers
        Threads: ``None`` uses one per CPU, at most 4; 1 runs in the calling thread.

    Raises
    ------
    ValueError
        If ``workers`` is below 1.
    """
    n = min(4, os.cpu_count() or 1) if workers is None else int(workers)
    if n < 1:
        raise ValueError(f"workers must be >= 1, got {workers}")
    chunks = [slice(start, min(start + CHUNK_PIXELS, n_pixels)) for start in range(0, n_pixels, CHUNK_PIXELS)]
    if n == 1:
        for cols in chunks:
            fn(cols)
        return
    with ThreadPoolExecutor(max_workers=n) as pool:
        for future in [pool.submit(fn, cols) for cols in chunks]:
            future.result()


def sample_pixels(eligible: BoolArray, max_pixels: int) -> IntArray:
    """Indices of at most ``max_pixels`` of the ``eligible`` (P,) pixels, evenly spaced among them."""
    idx = np.flatnonzero(eligible)
    if idx.size > max_pixels:
        idx = idx[np.linspace(0, idx.size - 1, max_pixels).round().astype(np.intp)]
    return idx
