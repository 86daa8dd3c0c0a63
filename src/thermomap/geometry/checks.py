"""Input validation shared by the geometry and camera modules.

Each public function validates its inputs once, with one of these helpers, and raises
:class:`ValueError` naming the expected and the received shape.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

__all__ = ["check_array", "check_points", "check_vector"]


def check_array(
    array: npt.ArrayLike, shape: tuple[int | None, ...], name: str, *, finite: bool = True
) -> npt.NDArray[np.float64]:
    """Return ``array`` as float64 after checking its shape.

    Parameters
    ----------
    array
        Anything :func:`numpy.asarray` accepts.
    shape
        Expected shape; ``None`` stands for any length along that axis.
    name
        Name used in the error message.
    finite
        Also reject NaN and infinite entries.

    Raises
    ------
    ValueError
        When the shape differs from ``shape`` or (``finite``) an entry is not finite.
    """
    try:
        out = np.asarray(array, dtype=np.float64)
    except (TypeError, ValueError) as err:
        raise ValueError(f"{name} must be a numeric array of shape {_fmt(shape)}: {err}") from err
    if out.ndim != len(shape) or any(e is not None and e != s for e, s in zip(shape, out.shape, strict=True)):
        raise ValueError(f"{name} must have shape {_fmt(shape)}, got {out.shape}")
    if finite and not np.isfinite(out).all():
        bad = np.count_nonzero(~np.isfinite(out))
        raise ValueError(f"{name} must be finite, got {bad} non-finite entries")
    return out


def check_points(
    points: npt.ArrayLike, name: str = "points", *, min_count: int = 0, finite: bool = True
) -> npt.NDArray[np.float64]:
    """Return ``points`` as a float64 (N, 3) array.

    Parameters
    ----------
    points
        (N, 3) array-like of 3D points.
    name
        Name used in the error message.
    min_count
        Minimum number of points N.
    finite
        Also reject NaN and infinite coordinates.

    Raises
    ------
    ValueError
        On a wrong shape, too few points or (``finite``) non-finite coordinates.
    """
    out = check_array(points, (None, 3), name, finite=finite)
    if out.shape[0] < min_count:
        raise ValueError(f"{name} needs at least {min_count} points, got {out.shape[0]}")
    return out


def check_vector(vector: npt.ArrayLike, size: int, name: str) -> npt.NDArray[np.float64]:
    """Return a finite float64 vector of shape ``(size,)``; raise :class:`ValueError` otherwise."""
    return check_array(vector, (size,), name)


def _fmt(shape: tuple[int | None, ...]) -> str:
    inner = ", ".join("N" if s is None else str(s) for s in shape)
    return f"({inner},)" if len(shape) == 1 else f"({inner})"
