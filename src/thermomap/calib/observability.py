"""How well the calibration data determine the six parameters of ``T_cam_lidar``, in numbers and in words.

* Before the solve, :func:`check_observability` looks at the information matrix ``JᵀWJ`` of the
  point-to-plane residuals (translations scaled by the targets' range): a weakest direction much less
  constrained than the strongest is degenerate, refused with a message naming it and the pose to add.
* After the solve, :func:`weakest_combination` finds the least determined combination of the parameters
  in the covariance, and whether the targets see it (a lever-arm trade-off between translation and rotation).
* :func:`name_direction` and :func:`normal_spread_advice` put a direction and a lack of variety in the target
  normals into words (also used by :mod:`thermomap.calib.initial`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
import numpy.typing as npt

from thermomap.errors import DegenerateError
from thermomap.geometry.checks import check_array

__all__ = [
    "MIN_OBSERVABILITY_RATIO",
    "Observability",
    "WeakestCombination",
    "check_observability",
    "name_direction",
    "normal_spread_advice",
    "weakest_combination",
]

Array = npt.NDArray[np.float64]

# Degeneracy threshold on sqrt(λ_min / λ_max) of the information matrix, translations in units of the typical
# range and rotations in radians: the residual change caused by a unit step in the weakest direction relative
# to the strongest. Measured on synthetic VLP-16 sets: 15 plates tilted by up to ±35° give 0.045–0.09,
# 15 trihedra 0.12–0.15, the real acfr VLP-16 board set 0.064; plates all facing one way within ±2° give
# 0.002–0.005 (±10°: 0.017–0.026), plates turned left and right but never tilted 0.001–0.011. Below 0.02 the
# weakest direction is 50 times less constrained than the strongest and the noise decides it.
MIN_OBSERVABILITY_RATIO = 0.02

# Normals whose RMS component along some direction is below this (sin 9°) lack variety along it.
_MIN_NORMAL_SPREAD = 0.15

Frame = Literal["camera", "lidar"]
_AXES: dict[str, tuple[tuple[str, str], ...]] = {
    "camera": (("x", "right"), ("y", "down"), ("z", "forward")),
    "lidar": (("x", "forward"), ("y", "left"), ("z", "up")),
}
_TURN = "add poses with the target turned to face left or right (rotated about its vertical axis)"
_TILT = "add poses with the target tilted up or down (rotated about its horizontal axis)"
_ADVICE: dict[str, dict[str, str]] = {
    "camera": {"x": _TURN, "y": _TILT, "z": "add poses with the target facing the camera squarely"},
    "lidar": {"y": _TURN, "z": _TILT, "x": "add poses with the target facing the sensors squarely"},
}
_GENERIC_ADVICE = "add poses at other distances and places in the field of view, tilted in several directions"


@dataclass(frozen=True, eq=False)
class Observability:
    """Eigen-analysis of the information matrix ``JᵀWJ`` in comparable units.

    Attributes
    ----------
    eigenvalues
        (6,) ascending, of ``S JᵀWJ S`` with ``S = diag(L, L, L, 1, 1, 1)`` (translations in units of L).
    eigenvectors
        (6, 6) columns, in the same scaled coordinates.
    characteristic_range_m
        L, metres.
    ratio
        ``sqrt(eigenvalues[0] / eigenvalues[-1])``.
    weak_direction
        (6,) the weakest direction in physical units ``(ρ [m], φ [rad])``, unit norm in scaled units.
    description
        The weak direction and the pose to add, in words.
    """

    eigenvalues: Array
    eigenvectors: Array
    characteristic_range_m: float
    ratio: float
    weak_direction: Array
    description: str

    @property
    def degenerate(self) -> bool:
        return self.ratio < MIN_OBSERVABILITY_RATIO


def check_observability(
    J: npt.ArrayLike,
    W: npt.ArrayLike,
    *,
    characteristic_range_m: float | None = None,
    R_cam_lidar: npt.ArrayLike | None = None,
    min_ratio: float = MIN_OBSERVABILITY_RATIO,
    raise_on_degenerate: bool = True,
) -> Observability:
    """Check that the point-to-plane residuals constrain all six degrees of freedom.

    Parameters
    ----------
    J
        (N, 6) residual Jacobian (``δ = (ρ, φ)`` in the camera frame; its first three columns are the camera
        normals).
    W
        (N,) non-negative weights.
    characteristic_range_m
        Lever arm used to make translations comparable with rotations (metres); default: the ratio of the RMS
        norms of the rotation and translation columns of ``J``.
    R_cam_lidar
        (3, 3) rotation used to also name the weak direction in LiDAR axes.
    min_ratio
        Threshold on ``sqrt(λ_min / λ_max)`` (see :data:`MIN_OBSERVABILITY_RATIO`).
    raise_on_degenerate
        Raise instead of only reporting.

    Returns
    -------
    Observability

    Raises
    ------
    DegenerateError
        When the ratio is below ``min_ratio`` (and ``raise_on_degenerate``); the message names the weak
        direction in words and the pose to add.
    """
    Jm = check_array(J, (None, 6), "J")
    w = check_array(W, (Jm.shape[0],), "W")
    if np.any(w < 0) or not np.any(w > 0):
        raise ValueError("W must be non-negative with at least one positive weight")
    if characteristic_range_m is None:
        L = float(
            np.sqrt(np.sum(w[:, None] * Jm[:, 3:] ** 2) / max(np.sum(w[:, None] * Jm[:, :3] ** 2), 1e-300))
        )
    else:
        L = float(characteristic_range_m)
    if not (np.isfinite(L) and L > 0):
        L = 1.0
    scale = np.array([L, L, L, 1.0, 1.0, 1.0])
    Js = Jm * scale
    info = Js.T @ (w[:, None] * Js)
    lam, vec = np.linalg.eigh(info)
    lam = np.clip(lam, 0.0, None)
    ratio = float(np.sqrt(lam[0] / lam[-1])) if lam[-1] > 0 else 0.0
    v = vec[:, 0]
    R = None if R_cam_lidar is None else check_array(R_cam_lidar, (3, 3), "R_cam_lidar")
    description = _describe(v, Jm[:, :3], w, R)
    result = Observability(
        eigenvalues=lam,
        eigenvectors=vec,
        characteristic_range_m=L,
        ratio=ratio,
        weak_direction=v * scale,
        description=description,
    )
    if raise_on_degenerate and ratio < min_ratio:
        raise DegenerateError(
            f"the calibration poses do not constrain {description} "
            f"(information ratio {ratio:.3g} < {min_ratio:g}, translations scaled by {L:.2f} m)"
        )
    return result


def name_direction(v: npt.ArrayLike, frame: Frame = "camera") -> tuple[str, str]:
    """Name a direction in words: ``("z", "the camera's z axis (forward)")`` or ``("", "the camera direction
    (+0.71, +0.00, +0.70)")`` when no axis is within 32° of it (the sign of ``v`` is ignored).
    """
    u = np.asarray(v, dtype=np.float64)
    u = u / np.linalg.norm(u)
    i = int(np.argmax(np.abs(u)))
    label = "camera" if frame == "camera" else "LiDAR"
    if abs(u[i]) >= 0.85:
        letter, word = _AXES[frame][i]
        return letter, f"the {label}'s {letter} axis ({word})"
    return "", f"the {label} direction ({', '.join(f'{c:+.2f}' for c in u)})"


def normal_spread_advice(
    normals: npt.ArrayLike, weights: npt.ArrayLike | None = None, frame: Frame = "camera"
) -> str | None:
    """Say how the target normals lack variety and which pose to add, or None when they vary enough.

    Parameters
    ----------
    normals
        (G, 3) unit normals of the target planes (or one row per point, with ``weights``).
    weights
        (G,) non-negative weights (default equal).
    frame
        ``"camera"`` (x right, y down, z forward) or ``"lidar"`` (x forward, y left, z up).

    Returns
    -------
    A sentence, or None when the normals spread by more than about 9° in every direction.
    """
    N = np.asarray(normals, dtype=np.float64)
    w = np.ones(N.shape[0]) if weights is None else np.asarray(weights, dtype=np.float64)
    moment = N.T @ (w[:, None] * N) / float(np.sum(w))
    lam, vec = np.linalg.eigh(moment)
    spread = np.sqrt(np.clip(lam, 0.0, None))
    if spread[1] < _MIN_NORMAL_SPREAD:
        _, main = name_direction(vec[:, 2], frame)
        cone = np.degrees(np.arcsin(min(float(np.hypot(spread[0], spread[1])), 1.0)))
        return (
            f"the target normals all point within about {cone:.1f}° of {main}: add poses with the target "
            "turned to face left or right and tilted up or down"
        )
    if spread[0] < _MIN_NORMAL_SPREAD:
        letter, weak = name_direction(vec[:, 0], frame)
        advice = _ADVICE[frame].get(letter, f"add poses whose target normal has a component along {weak}")
        deg = np.degrees(np.arcsin(float(spread[0])))
        return f"the target normals barely vary along {weak} (spread {deg:.1f}°): {advice}"
    return None


def _name_combination(combination: Array, R_cam_lidar: Array | None) -> str:
    """A (6,) combination ``(translation, rotation)`` (rotations scaled to be comparable) in words.

    Each part carrying at least a fifth of ``|v|²`` is named, in camera axes and (with ``R_cam_lidar``)
    LiDAR axes.
    """
    v = combination
    parts = []
    total = float(v @ v)
    for block, kind in ((v[:3], "translation along"), (v[3:], "rotation about")):
        if float(block @ block) < 0.2 * total:
            continue
        text = f"{kind} {name_direction(block, 'camera')[1]}"
        if R_cam_lidar is not None:
            text += f", i.e. {name_direction(R_cam_lidar.T @ block, 'lidar')[1]}"
        parts.append(text)
    return " coupled with ".join(parts)


def _describe(direction: Array, normals: Array, weights: Array, R_cam_lidar: Array | None) -> str:
    """The weak ``direction`` in words, then the pose to add (from the spread of the weighted normals)."""
    advice = normal_spread_advice(normals, weights, "camera") or _GENERIC_ADVICE
    return _name_combination(direction, R_cam_lidar) + "; " + advice


@dataclass(frozen=True, eq=False)
class WeakestCombination:
    """The least determined combination of a calibration's six parameters.

    Attributes
    ----------
    sigma_m
        Its standard deviation, metres, with rotations counted at the targets' range (``range_m`` × rad).
    translation_m, rotation_rad
        (3,) one standard deviation of it: the translation and the rotation (left perturbation, camera frame).
    range_m
        The targets' median range from the camera, metres.
    target_rms_m
        RMS displacement this one-σ change causes on the target points, metres: much smaller than
        ``sigma_m`` when translation and rotation cancel on the targets (a lever-arm trade-off).
    frame_R
        (3, 3) ``R_cam_lidar``, to name the directions in the LiDAR frame as well, or None.
    """

    sigma_m: float
    translation_m: Array
    rotation_rad: Array
    range_m: float
    target_rms_m: float
    frame_R: Array | None = None

    @property
    def is_trade_off(self) -> bool:
        """True when the targets barely see it (they move by less than half of ``sigma_m``)."""
        return self.target_rms_m < 0.5 * self.sigma_m

    def describe(self) -> str:
        """One sentence: what the combination is, how uncertain, and what separates it."""
        scaled = np.concatenate([self.translation_m, self.range_m * self.rotation_rad])
        text = (
            f"least determined: {_name_combination(scaled, self.frame_R)}, σ {1000 * self.sigma_m:.1f} mm "
            f"(rotation counted at the targets' median range {self.range_m:.1f} m)"
        )
        if self.is_trade_off:
            text += (
                f"; it moves the target points by only {1000 * self.target_rms_m:.1f} mm RMS, so "
                f"{self._separating_poses()} are what tells the two apart"
            )
        return text

    def _separating_poses(self) -> str:
        """Where targets must also be for a lever-arm trade-off to show (``d(p) = ρ + φ × p`` varies)."""
        axis, _ = name_direction(self.rotation_rad, "camera")
        shift, _ = name_direction(self.translation_m, "camera")
        if axis in ("x", "y"):
            return "targets nearer and farther"
        if axis == "z" and shift == "x":
            return "targets higher and lower in the image"
        if axis == "z" and shift == "y":
            return "targets further left and right in the image"
        return "targets at other distances and places in the image"


def weakest_combination(
    covariance: npt.ArrayLike, points_cam: npt.ArrayLike, R_cam_lidar: npt.ArrayLike | None = None
) -> WeakestCombination:
    """The principal direction of largest variance of a calibration's covariance.

    Parameters
    ----------
    covariance
        (6, 6) covariance of the left perturbation ``δ = (ρ, φ)`` (metres, radians), camera frame.
    points_cam
        (N, 3) the target points in the camera frame, metres (N ≥ 1).
    R_cam_lidar
        (3, 3) rotation of the calibration, to name the translation in the LiDAR frame too (optional).

    Returns
    -------
    :class:`WeakestCombination`. Rotations are scaled by the points' median range so that both kinds are
    in metres at the targets.
    """
    C = check_array(covariance, (6, 6), "covariance")
    P = check_array(points_cam, (None, 3), "points_cam")
    if P.shape[0] == 0:
        raise ValueError("points_cam must hold at least one point")
    L = float(np.median(np.linalg.norm(P, axis=1)))
    if not L > 0:
        raise ValueError("the target points must not all sit at the camera's centre")
    D = np.diag([1.0, 1.0, 1.0, L, L, L])
    lam, vec = np.linalg.eigh(D @ (0.5 * (C + C.T)) @ D)
    sigma = float(np.sqrt(max(lam[-1], 0.0)))
    v = vec[:, -1] * sigma
    if v[int(np.argmax(np.abs(v)))] < 0:
        v = -v
    rho, phi = v[:3], v[3:] / L
    moved = rho[None, :] + np.cross(phi[None, :], P)
    rms = float(np.sqrt(np.mean(np.sum(moved * moved, axis=1))))
    R = None if R_cam_lidar is None else check_array(R_cam_lidar, (3, 3), "R_cam_lidar")
    return WeakestCombination(sigma, rho, phi, L, rms, R)
