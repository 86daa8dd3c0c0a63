"""Intrinsic parameters of a camera, independent of how they are stored."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
import numpy.typing as npt

__all__ = ["CameraModelName", "Intrinsics"]

CameraModelName = Literal["pinhole", "fisheye"]
_N_DIST = {"pinhole": 5, "fisheye": 4}


@dataclass(frozen=True)
class Intrinsics:
    """Camera matrix, distortion coefficients and image size.

    Attributes
    ----------
    model
        ``"pinhole"``: OpenCV radial-tangential, ``dist = (k1, k2, p1, p2, k3)``;
        ``"fisheye"``: OpenCV fisheye (equidistant), ``dist = (k1, k2, k3, k4)``.
    K
        (3, 3) camera matrix in pixels.
    dist
        Distortion coefficients, 5 (pinhole) or 4 (fisheye).
    width, height
        Image size in pixels (0 when unknown, e.g. the seed's files do not store it).
    """

    model: CameraModelName
    K: npt.NDArray[np.float64]
    dist: npt.NDArray[np.float64]
    width: int = 0
    height: int = 0

    def __post_init__(self) -> None:
        if self.model not in _N_DIST:
            raise ValueError(f"model must be 'pinhole' or 'fisheye', got {self.model!r}")
        K = np.asarray(self.K, dtype=np.float64)
        if K.shape != (3, 3):
            raise ValueError(f"K must have shape (3, 3), got {K.shape}")
        dist = np.asarray(self.dist, dtype=np.float64).reshape(-1)
        n = _N_DIST[self.model]
        if dist.size < n:
            dist = np.concatenate([dist, np.zeros(n - dist.size)])
        if dist.size != n:
            raise ValueError(f"{self.model} needs {n} distortion coefficients, got {dist.size}")
        if not (np.isfinite(K).all() and np.isfinite(dist).all()):
            raise ValueError("K and dist must be finite")
        if K[0, 0] <= 0 or K[1, 1] <= 0:
            raise ValueError(f"focal lengths must be positive, got fx={K[0, 0]}, fy={K[1, 1]}")
        K.setflags(write=False)
        dist.setflags(write=False)
        object.__setattr__(self, "K", K)
        object.__setattr__(self, "dist", dist)

    @property
    def fx(self) -> float:
        return float(self.K[0, 0])

    @property
    def fy(self) -> float:
        return float(self.K[1, 1])

    @property
    def cx(self) -> float:
        return float(self.K[0, 2])

    @property
    def cy(self) -> float:
        return float(self.K[1, 2])

    @property
    def size(self) -> tuple[int, int]:
        """``(width, height)`` in pixels."""
        return (self.width, self.height)
