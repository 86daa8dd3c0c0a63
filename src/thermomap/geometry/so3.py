"""Rotations: the SO(3) exponential and logarithm, projections, averaging, Euler angles, quaternions.

A rotation vector ``phi`` (3,) is ``angle * axis`` in radians. Functions marked *batched* accept a
leading batch axis: ``phi`` (N, 3) and ``R`` (N, 3, 3) (any number of leading axes works).
Quaternions are ordered ``(x, y, z, w)`` as in ROS messages.
"""

from __future__ import annotations

import logging

import numpy as np
import numpy.typing as npt

from thermomap.geometry.checks import check_array

logger = logging.getLogger(__name__)

Array = npt.NDArray[np.float64]

# Beyond this angle so3_log reads the axis from the symmetric part of R: the skew part is
# ~sin(angle), which loses the axis to rounding as the angle approaches pi.
_LOG_SYMMETRIC_BRANCH_RAD = 0.75 * np.pi


def _check_trailing(array: npt.ArrayLike, trailing: tuple[int, ...], name: str) -> Array:
    out = np.asarray(array, dtype=np.float64)
    if out.shape[out.ndim - len(trailing) :] != trailing or out.ndim < len(trailing):
        want = ", ".join(str(s) for s in trailing)
        raise ValueError(f"{name} must have shape (..., {want}), got {out.shape}")
    if not np.isfinite(out).all():
        raise ValueError(f"{name} must be finite")
    return out


def hat(phi: npt.ArrayLike) -> Array:
    """Skew-symmetric matrix of a vector, ``hat(a) @ b == cross(a, b)``; batched.

    Parameters
    ----------
    phi
        (..., 3) vectors.

    Returns
    -------
    (..., 3, 3) skew-symmetric matrices.
    """
    p = _check_trailing(phi, (3,), "phi")
    out = np.zeros((*p.shape[:-1], 3, 3))
    x, y, z = p[..., 0], p[..., 1], p[..., 2]
    out[..., 0, 1], out[..., 0, 2] = -z, y
    out[..., 1, 0], out[..., 1, 2] = z, -x
    out[..., 2, 0], out[..., 2, 1] = -y, x
    return out


def vee(Omega: npt.ArrayLike) -> Array:
    """Inverse of :func:`hat`: the vector of the skew-symmetric part of ``Omega``; batched.

    Parameters
    ----------
    Omega
        (..., 3, 3) matrices; only their skew-symmetric part ``(Omega - Omega.T) / 2`` is used.

    Returns
    -------
    (..., 3) vectors.
    """
    M = _check_trailing(Omega, (3, 3), "Omega")
    return 0.5 * np.stack(
        [M[..., 2, 1] - M[..., 1, 2], M[..., 0, 2] - M[..., 2, 0], M[..., 1, 0] - M[..., 0, 1]], axis=-1
    )


def so3_exp(phi: npt.ArrayLike) -> Array:
    """Rotation matrix of a rotation vector (Rodrigues' formula); batched.

    Parameters
    ----------
    phi
        (..., 3) rotation vectors, radians.

    Returns
    -------
    (..., 3, 3) rotation matrices.

    Notes
    -----
    ``R = I + sinc(θ) [φ]× + ½ sinc²(θ/2) [φ]×²`` with the unnormalised sinc, which has no
    cancellation at small angles, so no special case is needed at ``θ = 0``.
    """
    p = _check_trailing(phi, (3,), "phi")
    theta = np.linalg.norm(p, axis=-1)
    a = np.sinc(theta / np.pi)
    b = 0.5 * np.sinc(theta / (2.0 * np.pi)) ** 2
    W = hat(p)
    W2 = W @ W
    R: Array = np.eye(3) + a[..., None, None] * W + b[..., None, None] * W2
    return R


def so3_log(R: npt.ArrayLike) -> Array:
    """Rotation vector of a rotation matrix, angle in ``[0, π]``; batched.

    Parameters
    ----------
    R
        (..., 3, 3) rotation matrices (not re-validated: use :func:`check_rotation` first when unsure).

    Returns
    -------
    (..., 3) rotation vectors ``angle * axis``, radians. At exactly ``π`` either sign is a valid answer.

    Notes
    -----
    The angle is ``atan2(|s|, c)`` with ``s = vee(R)`` (= sin θ · axis) and ``c = (tr R − 1) / 2``,
    accurate everywhere. Below 3π/4 the vector is ``s · θ / sin θ``; above, the axis comes from the
    symmetric part ``(R + Rᵀ)/2 − c I = (1 − c) a aᵀ``, with its sign taken from ``s``.
    """
    M = _check_trailing(R, (3, 3), "R")
    s = vee(M)
    sin_theta = np.linalg.norm(s, axis=-1)
    cos_theta = 0.5 * (np.trace(M, axis1=-2, axis2=-1) - 1.0)
    theta = np.arctan2(sin_theta, cos_theta)
    near_pi = theta > _LOG_SYMMETRIC_BRANCH_RAD
    phi = np.empty_like(s)
    regular = ~near_pi
    phi[regular] = s[regular] / np.sinc(theta[regular] / np.pi)[..., None]
    if np.any(near_pi):
        Mp, sp, cp, tp = M[near_pi], s[near_pi], cos_theta[near_pi], theta[near_pi]
        B = 0.5 * (Mp + np.swapaxes(Mp, -1, -2)) - cp[:, None, None] * np.eye(3)
        k = np.argmax(np.diagonal(B, axis1=-2, axis2=-1), axis=-1)
        axis = np.take_along_axis(B, k[:, None, None], axis=-1)[..., 0]
        axis /= np.linalg.norm(axis, axis=-1, keepdims=True)
        sign = np.where(np.einsum("ni,ni->n", axis, sp) < 0.0, -1.0, 1.0)
        phi[near_pi] = (sign * tp)[:, None] * axis
    return phi


def check_rotation(R: npt.ArrayLike, name: str = "R", atol: float = 1e-6) -> Array:
    """Return ``R`` as a float64 (3, 3) array after checking that it is a proper rotation.

    Parameters
    ----------
    R
        (3, 3) candidate rotation matrix.
    name
        Name used in the error message.
    atol
        Tolerance on ``|RᵀR − I|`` (max entry) and on ``|det R − 1|``.

    Raises
    ------
    ValueError
        On a wrong shape, non-finite entries, a non-orthonormal matrix or a reflection (det −1).
    """
    M = check_array(R, (3, 3), name)
    err = float(np.max(np.abs(M.T @ M - np.eye(3))))
    if err > atol:
        raise ValueError(f"{name} is not orthonormal: max |RᵀR − I| = {err:.3g} > atol {atol:g}")
    det = float(np.linalg.det(M))
    if abs(det - 1.0) > atol:
        kind = "a reflection" if det < 0 else "not a rotation"
        raise ValueError(f"{name} is {kind}: det = {det:.6g}, expected +1")
    return M


def nearest_rotation(M: npt.ArrayLike) -> Array:
    """Closest rotation to ``M`` in the Frobenius norm (SVD projection with det +1); batched.

    Parameters
    ----------
    M
        (..., 3, 3) matrices, e.g. a rotation block fitted without constraints.

    Returns
    -------
    (..., 3, 3) proper rotations ``U diag(1, 1, det(U Vᵀ)) Vᵀ``.
    """
    A = _check_trailing(M, (3, 3), "M")
    U, _, Vt = np.linalg.svd(A)
    d = np.sign(np.linalg.det(U @ Vt))
    d = np.where(d == 0.0, 1.0, d)
    U = U.copy()
    U[..., :, 2] *= d[..., None]
    R: Array = U @ Vt
    return R


def rotation_angle(R_a: npt.ArrayLike, R_b: npt.ArrayLike) -> Array | float:
    """Geodesic distance between rotations: the angle of ``R_aᵀ R_b``, radians in ``[0, π]``; batched.

    Parameters
    ----------
    R_a, R_b
        (..., 3, 3) rotations (broadcast against each other).

    Returns
    -------
    The angle: a float for single rotations, else a (...) array.
    """
    A = _check_trailing(R_a, (3, 3), "R_a")
    B = _check_trailing(R_b, (3, 3), "R_b")
    angle = np.linalg.norm(so3_log(np.swapaxes(A, -1, -2) @ B), axis=-1)
    return float(angle) if angle.ndim == 0 else angle


def average_rotations(
    Rs: npt.ArrayLike,
    weights: npt.ArrayLike | None = None,
    *,
    max_iterations: int = 20,
    tol_rad: float = 1e-12,
) -> Array:
    """Weighted geodesic (Karcher) mean of rotations.

    Starts from the chordal L2 mean (the projection of the weighted mean matrix onto SO(3)),
    then iterates ``R ← R exp(Σ wᵢ log(Rᵀ Rᵢ) / Σ wᵢ)`` until the step is below ``tol_rad``.

    Parameters
    ----------
    Rs
        (N, 3, 3) rotations, N >= 1.
    weights
        (N,) non-negative weights with a positive sum; ``None`` for equal weights.
    max_iterations
        Maximum number of geodesic refinement steps.
    tol_rad
        Stop when the step angle is below this, radians.

    Returns
    -------
    (3, 3) rotation minimising ``Σ wᵢ angle(R, Rᵢ)²`` (locally; the chordal start puts it in the
    right basin whenever the samples lie within a hemisphere of rotations).

    Raises
    ------
    ValueError
        On a wrong shape, non-rotations, or invalid weights.
    """
    A = check_array(Rs, (None, 3, 3), "Rs")
    n = A.shape[0]
    if n == 0:
        raise ValueError("Rs needs at least one rotation, got 0")
    err = np.max(np.abs(np.swapaxes(A, -1, -2) @ A - np.eye(3)), axis=(-2, -1))
    det = np.linalg.det(A)
    bad = (err > 1e-6) | (np.abs(det - 1.0) > 1e-6)
    if bad.any():
        raise ValueError(f"Rs[{int(np.argmax(bad))}] is not a proper rotation ({int(bad.sum())} of {n} bad)")
    if weights is None:
        w = np.full(n, 1.0 / n)
    else:
        w = check_array(weights, (n,), "weights")
        if (w < 0).any() or w.sum() <= 0:
            raise ValueError("weights must be non-negative with a positive sum")
        w = w / w.sum()

    R = nearest_rotation(np.einsum("n,nij->ij", w, A))
    for _ in range(max_iterations):
        step = np.einsum("n,ni->i", w, so3_log(R.T @ A))
        R = nearest_rotation(R @ so3_exp(step))
        if np.linalg.norm(step) < tol_rad:
            break
    else:
        logger.debug("average_rotations: no convergence after %d steps", max_iterations)
    return R


def rotation_from_rpy(roll: npt.ArrayLike, pitch: npt.ArrayLike, yaw: npt.ArrayLike) -> Array:
    """Rotation ``Rz(yaw) · Ry(pitch) · Rx(roll)`` (ROS / aerospace convention); batched.

    Parameters
    ----------
    roll, pitch, yaw
        Angles in radians, scalars or arrays broadcast against each other.

    Returns
    -------
    (..., 3, 3) rotations.
    """
    r, p, y = np.broadcast_arrays(*(np.asarray(a, dtype=np.float64) for a in (roll, pitch, yaw)))
    if not (np.isfinite(r).all() and np.isfinite(p).all() and np.isfinite(y).all()):
        raise ValueError("roll, pitch and yaw must be finite")
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    out = np.empty((*r.shape, 3, 3))
    out[..., 0, 0] = cy * cp
    out[..., 0, 1] = cy * sp * sr - sy * cr
    out[..., 0, 2] = cy * sp * cr + sy * sr
    out[..., 1, 0] = sy * cp
    out[..., 1, 1] = sy * sp * sr + cy * cr
    out[..., 1, 2] = sy * sp * cr - cy * sr
    out[..., 2, 0] = -sp
    out[..., 2, 1] = cp * sr
    out[..., 2, 2] = cp * cr
    return out


def rpy_from_rotation(R: npt.ArrayLike) -> Array:
    """Roll, pitch, yaw (radians) with ``R = Rz(yaw) · Ry(pitch) · Rx(roll)``; batched.

    Parameters
    ----------
    R
        (..., 3, 3) rotations.

    Returns
    -------
    (..., 3) ``(roll, pitch, yaw)`` with roll, yaw in ``(−π, π]`` and pitch in ``[−π/2, π/2]``.
    At gimbal lock (``|pitch| = π/2``) only ``yaw ∓ roll`` is defined; roll is set to 0.
    """
    M = _check_trailing(R, (3, 3), "R")
    cos_pitch = np.hypot(M[..., 0, 0], M[..., 1, 0])
    pitch = np.arctan2(-M[..., 2, 0], cos_pitch)
    locked = cos_pitch < 1e-9
    roll = np.where(locked, 0.0, np.arctan2(M[..., 2, 1], M[..., 2, 2]))
    yaw = np.where(locked, np.arctan2(-M[..., 0, 1], M[..., 1, 1]), np.arctan2(M[..., 1, 0], M[..., 0, 0]))
    return np.stack([roll, pitch, yaw], axis=-1)


def quat_xyzw_from_rotation(R: npt.ArrayLike) -> Array:
    """Unit quaternion ``(x, y, z, w)`` of a rotation, with ``w >= 0``; batched.

    Parameters
    ----------
    R
        (..., 3, 3) rotations.

    Returns
    -------
    (..., 4) unit quaternions, ``w >= 0`` (at ``w = 0`` the sign is arbitrary).

    Notes
    -----
    Shepperd's method: of the four algebraically equivalent formulas, each rotation uses the one
    whose pivot (``4w²``, ``4x²``, ``4y²`` or ``4z²``) is largest, so nothing is divided by a small number.
    """
    M = _check_trailing(R, (3, 3), "R")
    m00, m11, m22 = M[..., 0, 0], M[..., 1, 1], M[..., 2, 2]
    pivots = np.stack(
        [1 + m00 - m11 - m22, 1 - m00 + m11 - m22, 1 - m00 - m11 + m22, 1 + m00 + m11 + m22], axis=-1
    )
    d21, d02, d10 = M[..., 2, 1] - M[..., 1, 2], M[..., 0, 2] - M[..., 2, 0], M[..., 1, 0] - M[..., 0, 1]
    s01, s02, s12 = M[..., 0, 1] + M[..., 1, 0], M[..., 0, 2] + M[..., 2, 0], M[..., 1, 2] + M[..., 2, 1]
    # Rows: 4q·q_k for each pivot k, in (x, y, z, w) order.
    cand = np.stack(
        [
            np.stack([pivots[..., 0], s01, s02, d21], axis=-1),
            np.stack([s01, pivots[..., 1], s12, d02], axis=-1),
            np.stack([s02, s12, pivots[..., 2], d10], axis=-1),
            np.stack([d21, d02, d10, pivots[..., 3]], axis=-1),
        ],
        axis=-2,
    )
    k = np.argmax(pivots, axis=-1)
    q = np.take_along_axis(cand, k[..., None, None], axis=-2)[..., 0, :]
    q /= np.linalg.norm(q, axis=-1, keepdims=True)
    return np.where(q[..., 3:4] < 0.0, -q, q)


def rotation_from_quat_xyzw(q: npt.ArrayLike) -> Array:
    """Rotation matrix of a quaternion ``(x, y, z, w)``, normalised first; batched.

    Parameters
    ----------
    q
        (..., 4) quaternions, any non-zero norm.

    Returns
    -------
    (..., 3, 3) rotations.

    Raises
    ------
    ValueError
        On a wrong shape, non-finite entries or a (near-)zero quaternion.
    """
    Q = _check_trailing(q, (4,), "q")
    norm = np.linalg.norm(Q, axis=-1, keepdims=True)
    if (norm < 1e-12).any():
        raise ValueError("q has zero norm: not a rotation")
    x, y, z, w = np.moveaxis(Q / norm, -1, 0)
    out = np.empty((*Q.shape[:-1], 3, 3))
    out[..., 0, 0] = 1 - 2 * (y * y + z * z)
    out[..., 0, 1] = 2 * (x * y - z * w)
    out[..., 0, 2] = 2 * (x * z + y * w)
    out[..., 1, 0] = 2 * (x * y + z * w)
    out[..., 1, 1] = 1 - 2 * (x * x + z * z)
    out[..., 1, 2] = 2 * (y * z - x * w)
    out[..., 2, 0] = 2 * (x * z - y * w)
    out[..., 2, 1] = 2 * (y * z + x * w)
    out[..., 2, 2] = 1 - 2 * (x * x + y * y)
    return out
