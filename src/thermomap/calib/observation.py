"""One plane of one calibration pair, seen by both sensors: :class:`PlaneObservation`.

The camera gives the plane's Hesse form ``(n_c, d_c)`` in the camera frame (from the pattern and PnP), the
LiDAR the points on it; the LiDAR-frame plane is fitted from the points when not given.
"""

from __future__ import annotations

from dataclasses import KW_ONLY, dataclass

import numpy as np
import numpy.typing as npt

from thermomap.geometry import Plane
from thermomap.geometry.checks import check_array, check_points

__all__ = ["MAD_TO_SIGMA", "PlaneObservation", "check_unit_plane"]

Array = npt.NDArray[np.float64]

#: The standard deviation of normal data is 1.4826 times its median absolute deviation (MAD).
MAD_TO_SIGMA = 1.4826
# Trimmed refits of a LiDAR plane fitted from the points: drop points beyond this many robust sigmas.
_LIDAR_FIT_SIGMAS = 3.0


def check_unit_plane(normal: npt.ArrayLike, distance: float, name: str) -> tuple[Array, float]:
    """Return ``(n, d)`` scaled so that ``|n| = 1`` and sign-canonical (``d >= 0``).

    ``n · p = d`` is homogeneous, so any non-zero normal is accepted and both are divided by its norm.

    Raises
    ------
    ValueError
        If the normal is not a finite (3,) non-zero vector or the distance is not finite.
    """
    return _hesse_form(Plane(check_array(normal, (3,), f"{name} normal"), float(distance)))


@dataclass(frozen=True, eq=False)
class PlaneObservation:
    """One plane of one calibration pair, seen by both sensors.

    Attributes
    ----------
    normal_cam
        (3,) unit normal of the plane in the camera optical frame (from the pattern and PnP).
    distance_cam_m
        Its Hesse distance ``n_c · p = d_c`` in the camera frame, metres. ``(n_c, d_c)`` are rescaled to a
        unit normal and made sign-canonical (``d_c >= 0``) on construction.
    points_lidar
        (K, 3) LiDAR points on the plane, LiDAR frame, metres, K >= 3.
    normal_lidar, distance_lidar_m
        The plane fitted in the LiDAR frame; when not given it is fitted from ``points_lidar`` by least
        squares with two trimmed refits (points beyond 3 robust sigmas dropped). Used by the initial guess.
    pair_id
        Identifier of the calibration pair (keyword only); planes with the same ``pair_id`` were seen
        together.
    plane_id
        Index of the plane within the pair (trihedron face 0, 1, 2; 0 for a plate), keyword only.
    sigma_cam_m
        Standard deviation of the camera plane's offset along its normal at the target (metres), when
        known; otherwise :mod:`thermomap.calib.uncertainty` estimates it from the data.
    sigma_cam_rad
        Standard deviation of the camera plane's tilt about each in-plane axis (radians), when known.
    """

    normal_cam: Array
    distance_cam_m: float
    points_lidar: Array
    normal_lidar: Array | None = None
    distance_lidar_m: float | None = None
    _: KW_ONLY
    pair_id: str
    plane_id: int = 0
    sigma_cam_m: float | None = None
    sigma_cam_rad: float | None = None

    def __post_init__(self) -> None:
        n_c, d_c = check_unit_plane(self.normal_cam, self.distance_cam_m, "camera plane")
        points = check_points(self.points_lidar, "points_lidar", min_count=3).copy()
        if (self.normal_lidar is None) != (self.distance_lidar_m is None):
            raise ValueError("give both normal_lidar and distance_lidar_m, or neither")
        if self.normal_lidar is None or self.distance_lidar_m is None:
            n_l, d_l = _fit_lidar_plane(points)
        else:
            n_l, d_l = check_unit_plane(self.normal_lidar, self.distance_lidar_m, "LiDAR plane")
        for name in ("sigma_cam_m", "sigma_cam_rad"):
            value = getattr(self, name)
            if value is not None and not (np.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be a positive finite number or None, got {value}")
        for array in (n_c, points, n_l):
            array.setflags(write=False)
        object.__setattr__(self, "normal_cam", n_c)
        object.__setattr__(self, "distance_cam_m", d_c)
        object.__setattr__(self, "points_lidar", points)
        object.__setattr__(self, "normal_lidar", n_l)
        object.__setattr__(self, "distance_lidar_m", d_l)
        object.__setattr__(self, "pair_id", str(self.pair_id))
        object.__setattr__(self, "plane_id", int(self.plane_id))

    @property
    def num_points(self) -> int:
        return int(self.points_lidar.shape[0])

    @property
    def plane_lidar(self) -> Plane:
        """The LiDAR-frame plane (given or fitted)."""
        assert self.normal_lidar is not None and self.distance_lidar_m is not None
        return Plane(self.normal_lidar, self.distance_lidar_m)

    @property
    def plane_cam(self) -> Plane:
        """The camera-frame plane."""
        return Plane(self.normal_cam, self.distance_cam_m)

    @property
    def centroid_lidar(self) -> Array:
        """(3,) mean of the LiDAR points, metres."""
        centroid: Array = self.points_lidar.mean(axis=0)
        return centroid


def _fit_lidar_plane(points_lidar: Array) -> tuple[Array, float]:
    """The plane through (K, 3) points by least squares, refitted twice without the points beyond 3 robust
    sigmas."""
    plane = Plane.from_points(points_lidar)
    for _ in range(2):
        dist = np.abs(plane.signed_distance(points_lidar))
        sigma = MAD_TO_SIGMA * float(np.median(dist))
        keep = dist <= max(_LIDAR_FIT_SIGMAS * sigma, 1e-9)
        if keep.sum() < 3 or keep.all():
            break
        plane = Plane.from_points(points_lidar[keep])
    return _hesse_form(plane)


def _hesse_form(plane: Plane) -> tuple[Array, float]:
    """``(n, d)`` of a plane as a new (3,) array and a float."""
    return np.array(plane.normal), float(plane.distance)
