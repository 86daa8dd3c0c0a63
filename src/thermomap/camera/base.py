"""The camera model seam: a :class:`CameraModel` protocol, the models' shared base class and helpers.

Conventions: points are in the camera optical frame (``x`` right, ``y`` down, ``z`` forward, metres);
pixels are ``(u, v) = (column, row)`` with the origin at the centre of the top-left pixel, so the
image covers ``u ∈ [−0.5, width − 0.5)`` and ``v ∈ [−0.5, height − 0.5)``.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np
import numpy.typing as npt

from thermomap.camera.intrinsics import Intrinsics
from thermomap.geometry.checks import check_array, check_points

__all__ = ["CameraModel", "check_uv"]

Array = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]

# project/unproject work through large inputs in chunks of this many rows, which bounds the
# temporaries (a few dozen arrays of the chunk's length) and keeps them in cache.
_CHUNK = 1 << 16


@runtime_checkable
class CameraModel(Protocol):
    """What every camera model offers; implemented by ``PinholeCamera`` and ``FisheyeCamera``."""

    @property
    def intrinsics(self) -> Intrinsics:
        """The parameters the model was built from."""
        ...

    @property
    def width(self) -> int:
        """Image width in pixels (0 when unknown)."""
        ...

    @property
    def height(self) -> int:
        """Image height in pixels (0 when unknown)."""
        ...

    @property
    def max_incidence_rad(self) -> float:
        """Largest angle between a valid ray and the optical axis, radians (< π/2)."""
        ...

    def project(self, points_cam: npt.ArrayLike) -> tuple[Array, BoolArray]:
        """Project points to pixels.

        Parameters
        ----------
        points_cam
            (N, 3) points in the camera optical frame, metres. NaN points are invalid.

        Returns
        -------
        uv
            (N, 2) float64 pixel coordinates ``(u, v)``; NaN where not valid.
        valid
            (N,) bool: in front of the camera (z > 0) and inside the model's valid field of view,
            where the distortion is invertible. Not a test against the image bounds (see :meth:`in_image`).
        """
        ...

    def project_with_jacobian(self, points_cam: npt.ArrayLike) -> tuple[Array, BoolArray, Array]:
        """:meth:`project` plus the analytic Jacobian ``d(uv)/d(points_cam)``.

        Returns
        -------
        uv, valid
            As :meth:`project`.
        jacobian
            (N, 2, 3) pixels per metre, NaN where not valid.
        """
        ...

    def unproject(self, uv: npt.ArrayLike) -> Array:
        """Unit rays through pixels.

        Parameters
        ----------
        uv
            (N, 2) pixel coordinates ``(u, v)``.

        Returns
        -------
        (N, 3) unit vectors in the camera optical frame with z > 0; NaN rows where the pixel lies outside
        the region where the distortion can be inverted.
        """
        ...

    def in_image(self, uv: npt.ArrayLike, margin_px: float = 0.0) -> BoolArray:
        """(N,) bool: ``uv`` (N, 2) lies at least ``margin_px`` inside the image; NaN is outside."""
        ...

    def pixel_rays(self) -> Array:
        """(height, width, 3) unit rays through every pixel centre (exact inverse of the distortion)."""
        ...


def check_uv(uv: npt.ArrayLike, name: str = "uv") -> Array:
    """Return ``uv`` as a float64 (N, 2) array; NaN entries are allowed.

    Raises
    ------
    ValueError
        When the shape is not (N, 2).
    """
    return check_array(uv, (None, 2), name, finite=False)


def check_camera_matrix(K: Array) -> tuple[float, float, float, float, float]:
    """``(fx, fy, skew, cx, cy)`` of an upper-triangular camera matrix with ``K[2] = (0, 0, 1)``."""
    if K[1, 0] != 0.0 or not np.array_equal(K[2], [0.0, 0.0, 1.0]):
        raise ValueError(f"K must be [[fx, s, cx], [0, fy, cy], [0, 0, 1]], got {K.tolist()}")
    return float(K[0, 0]), float(K[1, 1]), float(K[0, 1]), float(K[0, 2]), float(K[1, 2])


def in_image(uv: npt.ArrayLike, width: int, height: int, margin_px: float) -> BoolArray:
    """Shared implementation of :meth:`CameraModel.in_image`."""
    if width <= 0 or height <= 0:
        raise ValueError(f"image size is unknown ({width}×{height}): set Intrinsics.width and height")
    p = check_uv(uv)
    u, v = p[:, 0], p[:, 1]
    lo = -0.5 + margin_px
    inside: BoolArray = (u >= lo) & (u < width - 0.5 - margin_px) & (v >= lo) & (v < height - 0.5 - margin_px)
    return inside


def pixel_grid(width: int, height: int) -> Array:
    """(height · width, 2) ``(u, v)`` of every pixel centre, row-major."""
    if width <= 0 or height <= 0:
        raise ValueError(f"image size is unknown ({width}×{height}): set Intrinsics.width and height")
    v, u = np.mgrid[0:height, 0:width].astype(np.float64)
    return np.column_stack([u.ravel(), v.ravel()])


class BaseCamera:
    """Shared state and image-bound helpers of the concrete models (not part of the protocol)."""

    model: str = ""

    def __init__(self, intrinsics: Intrinsics) -> None:
        if not isinstance(intrinsics, Intrinsics):
            raise ValueError(f"intrinsics must be an Intrinsics, got {type(intrinsics).__name__}")
        if intrinsics.model != self.model:
            raise ValueError(f"{type(self).__name__} needs a {self.model!r} model, got {intrinsics.model!r}")
        self._intrinsics = intrinsics
        self._fx, self._fy, self._skew, self._cx, self._cy = check_camera_matrix(intrinsics.K)

    @property
    def intrinsics(self) -> Intrinsics:
        return self._intrinsics

    @property
    def width(self) -> int:
        return self._intrinsics.width

    @property
    def height(self) -> int:
        return self._intrinsics.height

    def project(self, points_cam: npt.ArrayLike) -> tuple[Array, BoolArray]:
        """Project points to pixels, as :meth:`CameraModel.project` (valid field of view: the class notes)."""
        P = check_points(points_cam, "points_cam", finite=False)
        n = P.shape[0]
        uv, valid = np.empty((n, 2)), np.empty(n, dtype=bool)
        for start in range(0, n, _CHUNK):
            chunk = slice(start, start + _CHUNK)
            uv[chunk], valid[chunk], _ = self._project_chunk(P[chunk], jacobian=False)
        return uv, valid

    def project_with_jacobian(self, points_cam: npt.ArrayLike) -> tuple[Array, BoolArray, Array]:
        """:meth:`project` plus the analytic Jacobian.

        Returns
        -------
        uv
            (N, 2) pixels, NaN where not valid.
        valid
            (N,) bool.
        jacobian
            (N, 2, 3) ``d(u, v)/d(X, Y, Z)``, pixels per metre, NaN where not valid.
        """
        P = check_points(points_cam, "points_cam", finite=False)
        n = P.shape[0]
        uv, valid, J = np.empty((n, 2)), np.empty(n, dtype=bool), np.empty((n, 2, 3))
        for start in range(0, n, _CHUNK):
            chunk = slice(start, start + _CHUNK)
            uv[chunk], valid[chunk], J_chunk = self._project_chunk(P[chunk], jacobian=True)
            assert J_chunk is not None
            J[chunk] = J_chunk
        return uv, valid, J

    def unproject(self, uv: npt.ArrayLike) -> Array:
        """Unit rays through pixels, the exact inverse of the distortion (method: see the class notes).

        Parameters
        ----------
        uv
            (N, 2) pixels ``(u, v)``.

        Returns
        -------
        (N, 3) unit rays (z > 0) in the camera optical frame; NaN rows for pixels outside the region
        where the distortion is invertible.
        """
        p = check_uv(uv)
        n = p.shape[0]
        rays = np.empty((n, 3))
        for start in range(0, n, _CHUNK):
            chunk = slice(start, start + _CHUNK)
            rays[chunk] = self._unproject_chunk(p[chunk])
        return rays

    def _project_chunk(self, P: Array, jacobian: bool) -> tuple[Array, BoolArray, Array | None]:
        """``(uv, valid, J)`` of validated (n, 3) points; ``J`` is None unless ``jacobian``."""
        raise NotImplementedError

    def _unproject_chunk(self, uv: Array) -> Array:
        """Rays of validated (n, 2) pixels."""
        raise NotImplementedError

    def in_image(self, uv: npt.ArrayLike, margin_px: float = 0.0) -> BoolArray:
        """(N,) bool: ``uv`` (N, 2) lies at least ``margin_px`` inside the image; NaN is outside.

        Raises
        ------
        ValueError
            When the image size is unknown (0) or ``uv`` is not (N, 2).
        """
        return in_image(uv, self.width, self.height, margin_px)

    def pixel_rays(self) -> Array:
        """(height, width, 3) unit rays through every pixel centre; NaN where not invertible.

        Raises
        ------
        ValueError
            When the image size is unknown (0).
        """
        rays = self.unproject(pixel_grid(self.width, self.height))
        return rays.reshape(self.height, self.width, 3)

    def _pixels(self, xd: Array, yd: Array) -> Array:
        """(N, 2) pixels of distorted normalised coordinates."""
        return np.column_stack([self._fx * xd + self._skew * yd + self._cx, self._fy * yd + self._cy])

    def _normalised(self, uv: Array) -> tuple[Array, Array]:
        """Distorted normalised coordinates of pixels, the inverse of :meth:`_pixels`."""
        yd = (uv[:, 1] - self._cy) / self._fy
        xd = (uv[:, 0] - self._cx - self._skew * yd) / self._fx
        return xd, yd

    def __repr__(self) -> str:
        i = self._intrinsics
        return (
            f"{type(self).__name__}({i.width}×{i.height}, fx={i.fx:.6g}, fy={i.fy:.6g}, "
            f"cx={i.cx:.6g}, cy={i.cy:.6g}, dist={np.array2string(i.dist, precision=6)})"
        )
