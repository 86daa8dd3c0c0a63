"""The camera as the kernels see it: one parameter vector, and the camera models written once.

The camera travels as one vector (:func:`camera_vector`, float64; the lean pass takes a float32 copy):
the LiDAR → camera rotation (9, row-major) and translation (3), ``fx, fy, skew, cx, cy``, the
distortion coefficients (5: ``k1, k2, p1, p2, k3`` for the pinhole model, ``k1, k2, k3, k4, 0`` for the
fisheye model), the validity limit (the squared valid normalised radius of the pinhole model, the valid
incidence angle in radians of the fisheye model), and the image width and height in pixels.
:func:`camera_parameters` unpacks it into tuples before a loop.

The per-point functions are inlined into their callers' loops (``inline="always"``), take their
callers' ``fastmath`` flags and keep those loops SIMD loops. Every expression follows the NumPy models'
order of operations (:mod:`thermomap.camera.pinhole`, :mod:`thermomap.camera.fisheye`), so the kernels
and the NumPy path agree to rounding. :func:`pinhole_distortion` is generic over float32 and float64:
its constants derive from the ``one`` its caller passes, so that float32 arithmetic never widens.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from thermomap.mapping._kernels.jit import jit, jit_inline

__all__ = [
    "CAMERA_VECTOR_SIZE",
    "MODEL_FISHEYE",
    "MODEL_PINHOLE",
    "camera_parameters",
    "camera_vector",
    "check_image_size",
    "fisheye_distortion",
    "pinhole_distortion",
    "to_camera_frame",
    "to_pixels",
]

MODEL_PINHOLE = 0
MODEL_FISHEYE = 1
CAMERA_VECTOR_SIZE = 25
_WIDTH, _HEIGHT = 23, 24  # where the image size sits in the camera vector


def camera_vector(
    rotation: Any,
    translation: Any,
    pixel_parameters: tuple[float, float, float, float, float],
    distortion: Any,
    limit: float,
    width_px: int,
    height_px: int,
) -> Any:
    """The kernels' camera parameters as one (25,) float64 vector (see the module notes).

    Parameters
    ----------
    rotation, translation
        (3, 3) and (3,) LiDAR → camera transform.
    pixel_parameters
        ``(fx, fy, skew, cx, cy)``, pixels.
    distortion
        ``(k1, k2, p1, p2, k3)`` for the pinhole model or ``(k1, k2, k3, k4)`` for the fisheye model.
    limit
        The squared valid normalised radius (pinhole) or the valid incidence angle in radians (fisheye).
    width_px, height_px
        The image size.
    """
    coefficients = list(distortion) + [0.0] * (5 - len(distortion))
    values = [
        *np.asarray(rotation, dtype=np.float64).ravel(),
        *np.asarray(translation, dtype=np.float64),
        *pixel_parameters,
        *coefficients,
        limit,
        width_px,
        height_px,
    ]
    return np.array(values, dtype=np.float64)


@jit_inline
def camera_parameters(camera: Any) -> tuple[Any, Any, Any, Any, Any, Any, Any]:
    """A :func:`camera_vector` (of any float dtype) as ``(rotation, translation, pixel_parameters,
    distortion, limit, width_px, height_px)``: tuples of 9, 3, 5 and 5 values, then three scalars of the
    vector's dtype."""
    rotation = (
        camera[0],
        camera[1],
        camera[2],
        camera[3],
        camera[4],
        camera[5],
        camera[6],
        camera[7],
        camera[8],
    )
    translation = (camera[9], camera[10], camera[11])
    pixel_parameters = (camera[12], camera[13], camera[14], camera[15], camera[16])
    distortion = (camera[17], camera[18], camera[19], camera[20], camera[21])
    return rotation, translation, pixel_parameters, distortion, camera[22], camera[_WIDTH], camera[_HEIGHT]


@jit
def check_image_size(camera: Any, width_px: int, height_px: int) -> None:
    """The footprints index the image by the camera's size: the two must agree (ValueError otherwise)."""
    if width_px != int(camera[_WIDTH]) or height_px != int(camera[_HEIGHT]):
        raise ValueError("the image must have the camera's size")


@jit_inline
def to_camera_frame(x: Any, y: Any, z: Any, rotation: Any, translation: Any) -> tuple[Any, Any, Any]:
    """A LiDAR point in the camera frame: ``R · (x, y, z) + t``, row by row."""
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = rotation
    t0, t1, t2 = translation
    x_cam = x * r00 + y * r01 + z * r02 + t0
    y_cam = x * r10 + y * r11 + z * r12 + t1
    z_cam = x * r20 + y * r21 + z * r22 + t2
    return x_cam, y_cam, z_cam


@jit_inline
def pinhole_distortion(x: Any, y: Any, distortion: Any, one: Any) -> tuple[Any, Any, Any, Any]:
    """OpenCV's radial-tangential distortion of normalised coordinates ``x = X/Z``, ``y = Y/Z``.

    As ``PinholeCamera._distort``. ``distortion`` = ``(k1, k2, p1, p2, k3)``; ``one`` is 1 in the
    arithmetic's dtype (float64 or float32). Returns ``(x_d, y_d, r², det)`` with ``det`` the
    determinant of the distortion's 2×2 Jacobian (the model is valid where it is positive).
    """
    k1, k2, p1, p2, k3 = distortion
    two = one + one  # exact: constants of the caller's dtype, folded by the compiler
    three = two + one
    six = three + three
    xx = x * x
    yy = y * y
    xy = x * y
    s = xx + yy
    radial = one + s * (k1 + s * (k2 + s * k3))
    dradial = k1 + s * (two * k2 + s * (three * k3))  # d radial / d s
    xd = x * radial + two * p1 * xy + p2 * (s + two * xx)
    yd = y * radial + p1 * (s + two * yy) + two * p2 * xy
    j00 = radial + two * xx * dradial + two * p1 * y + six * p2 * x
    j01 = two * xy * dradial + two * p1 * x + two * p2 * y
    j11 = radial + two * yy * dradial + six * p1 * y + two * p2 * x
    return xd, yd, s, j00 * j11 - j01 * j01


@jit_inline
def fisheye_distortion(
    x_cam: float, y_cam: float, z_cam: float, distortion: Any
) -> tuple[float, float, float]:
    """OpenCV's fisheye (equidistant) model of a camera-frame point, float64: ``(x_d, y_d, θ)``.

    As ``FisheyeCamera._project_chunk``: ``θ = atan2(ρ, Z)``,
    ``θ_d = θ (1 + k1 θ² + k2 θ⁴ + k3 θ⁶ + k4 θ⁸)``, ``(x_d, y_d) = θ_d / ρ · (X, Y)`` (``1 / Z`` on the
    axis). ``distortion`` = ``(k1, k2, k3, k4, 0)``.
    """
    k1, k2, k3, k4 = distortion[0], distortion[1], distortion[2], distortion[3]
    rho = math.hypot(x_cam, y_cam)
    theta = math.atan2(rho, z_cam)
    s = theta * theta
    acc = (((k4 * s + k3) * s + k2) * s + k1) * s  # odd_poly's Horner loop, unrolled
    theta_d = theta * (1.0 + acc)
    g = theta_d / rho if rho > 0.0 else 1.0 / z_cam
    return g * x_cam, g * y_cam, theta


@jit_inline
def to_pixels(xd: Any, yd: Any, pixel_parameters: Any) -> tuple[Any, Any]:
    """Pixel ``(u, v)`` of distorted normalised coordinates: ``u = fx x_d + s y_d + cx``,
    ``v = fy y_d + cy``."""
    fx, fy, skew, cx, cy = pixel_parameters
    return fx * xd + skew * yd + cx, fy * yd + cy
