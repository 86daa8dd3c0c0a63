"""Rigid poses of the simulator: a 4×4 array or a :class:`~thermomap.geometry.Transform`, validated."""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from thermomap.geometry import Transform

__all__ = ["PoseLike", "check_pose"]

FloatArray = npt.NDArray[np.float64]
PoseLike = npt.ArrayLike | Transform


def check_pose(pose: PoseLike, name: str = "pose") -> FloatArray:
    """Return ``pose`` (a 4×4 array or a :class:`~thermomap.geometry.Transform`) as a read-only (4, 4) array.

    Raises
    ------
    ValueError
        If the shape is not (4, 4), the last row is not ``[0, 0, 0, 1]`` or the rotation block is
        not orthonormal with determinant +1 (to 1e-9).
    """
    T = pose.matrix if isinstance(pose, Transform) else np.array(pose, dtype=np.float64)
    if T.shape != (4, 4):
        raise ValueError(f"{name} must be a (4, 4) transform, got shape {T.shape}")
    if not np.all(np.isfinite(T)):
        raise ValueError(f"{name} must be finite")
    if not np.allclose(T[3], [0.0, 0.0, 0.0, 1.0], atol=1e-12):
        raise ValueError(f"{name} must have last row [0, 0, 0, 1], got {T[3]}")
    R = T[:3, :3]
    if not np.allclose(R.T @ R, np.eye(3), atol=1e-9) or np.linalg.det(R) < 0:
        raise ValueError(f"{name} rotation block must be orthonormal with det +1")
    T.setflags(write=False)
    return T
