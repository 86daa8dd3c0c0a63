"""From a dataset's pairs to an extrinsic calibration: observations, the solve, leave-one-out, errors.

The dataset folder itself is read by :func:`thermomap.acquisition.dataset.read_dataset` (file formats are
``io``'s business, and algorithms import nothing from ``io``); it hands over one :class:`PosePlanes` per
calibration pair, which this module turns into :class:`~thermomap.calib.observation.PlaneObservation` s
and a result.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from thermomap.calib.extrinsic import ExtrinsicResult
from thermomap.calib.jackknife import LeaveOneOut, leave_one_out
from thermomap.calib.observability import MIN_OBSERVABILITY_RATIO, WeakestCombination, weakest_combination
from thermomap.calib.observation import PlaneObservation
from thermomap.calib.ring_offsets import RingOffsetSolution, solve_with_ring_offsets
from thermomap.errors import CalibrationError
from thermomap.geometry import Transform, hat, quat_xyzw_from_rotation, so3_log
from thermomap.geometry.checks import check_array, check_points

__all__ = [
    "DatasetCalibration",
    "PosePlanes",
    "StaticTransform",
    "calibrate_pairs",
    "covariance_rotvec_translation",
    "describe_extrinsic",
    "errors_to",
    "min_pairs_needed",
]

logger = logging.getLogger(__name__)

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True, eq=False)
class PosePlanes:
    """One calibration pair: the target's planes in the camera frame and the LiDAR points on them.

    Attributes
    ----------
    pair_id
        The pair's name (``pose_003``).
    normals_cam
        (G, 3) unit plane normals, camera frame (G = 1 for a plate, 3 for a trihedron).
    distances_cam_m
        (G,) Hesse distances ``n · p = d``, metres.
    points_lidar
        G arrays of (K, 3) LiDAR points, LiDAR frame, metres, K >= 3.
    sigma_cam_m, sigma_cam_rad
        (G,) the camera planes' offset and tilt standard deviations (metres, radians), or None.
    normals_lidar, distances_lidar_m
        (G, 3) and (G,) the planes in the LiDAR frame as the segmentation fitted them, or None (then they
        are fitted from ``points_lidar``). Used by the initial guess only.
    rings
        G arrays of (K,) laser ring indices of the points (the clouds' ``ring`` field), or None (then the
        ring offsets find them from the points' elevations).
    """

    pair_id: str
    normals_cam: FloatArray
    distances_cam_m: FloatArray
    points_lidar: tuple[FloatArray, ...]
    sigma_cam_m: FloatArray | None = None
    sigma_cam_rad: FloatArray | None = None
    normals_lidar: FloatArray | None = None
    distances_lidar_m: FloatArray | None = None
    rings: tuple[npt.NDArray[np.intp], ...] | None = None

    def __post_init__(self) -> None:
        normals = np.asarray(self.normals_cam, dtype=np.float64)
        if normals.ndim != 2 or normals.shape[1] != 3:
            raise ValueError(f"normals_cam must have shape (G, 3), got {normals.shape}")
        g = normals.shape[0]
        object.__setattr__(self, "normals_cam", normals)
        object.__setattr__(
            self, "distances_cam_m", check_array(self.distances_cam_m, (g,), "distances_cam_m")
        )
        if len(self.points_lidar) != g:
            raise ValueError(
                f"points_lidar must hold {g} arrays (one per plane), got {len(self.points_lidar)}"
            )
        object.__setattr__(
            self,
            "points_lidar",
            tuple(
                check_points(p, f"points_lidar[{j}]", min_count=3) for j, p in enumerate(self.points_lidar)
            ),
        )
        for name in ("sigma_cam_m", "sigma_cam_rad"):
            value = getattr(self, name)
            if value is not None:
                object.__setattr__(self, name, check_array(value, (g,), name, finite=False))
        if (self.normals_lidar is None) != (self.distances_lidar_m is None):
            raise ValueError("give both normals_lidar and distances_lidar_m, or neither")
        if self.normals_lidar is not None and self.distances_lidar_m is not None:
            object.__setattr__(
                self, "normals_lidar", check_array(self.normals_lidar, (g, 3), "normals_lidar")
            )
            object.__setattr__(
                self, "distances_lidar_m", check_array(self.distances_lidar_m, (g,), "distances_lidar_m")
            )
        if self.rings is not None:
            if len(self.rings) != g:
                raise ValueError(f"rings must hold {g} arrays (one per plane), got {len(self.rings)}")
            rings = tuple(np.asarray(r) for r in self.rings)
            for j, (r, p) in enumerate(zip(rings, self.points_lidar, strict=True)):
                if r.shape != (p.shape[0],) or r.dtype.kind not in "iu":
                    raise ValueError(f"rings[{j}] must be ({p.shape[0]},) integers, got {r.shape} {r.dtype}")
            object.__setattr__(self, "rings", tuple(r.astype(np.intp) for r in rings))

    @property
    def num_planes(self) -> int:
        return int(self.normals_cam.shape[0])

    def observations(self, use_camera_sigmas: bool = True) -> list[PlaneObservation]:
        """One :class:`PlaneObservation` per plane (``plane_id`` = the plane's index), with the camera
        planes' (PnP) standard deviations unless ``use_camera_sigmas`` is False."""
        out = []
        for j in range(self.num_planes):
            sig_m = (
                None if self.sigma_cam_m is None or not use_camera_sigmas else _positive(self.sigma_cam_m[j])
            )
            sig_r = (
                None
                if self.sigma_cam_rad is None or not use_camera_sigmas
                else _positive(self.sigma_cam_rad[j])
            )
            normal_l = None if self.normals_lidar is None else self.normals_lidar[j]
            distance_l = None if self.distances_lidar_m is None else float(self.distances_lidar_m[j])
            out.append(
                PlaneObservation(
                    self.normals_cam[j],
                    float(self.distances_cam_m[j]),
                    self.points_lidar[j],
                    normal_l,
                    distance_l,
                    pair_id=self.pair_id,
                    plane_id=j,
                    sigma_cam_m=sig_m,
                    sigma_cam_rad=sig_r,
                )
            )
        return out


def _positive(value: float) -> float | None:
    return float(value) if math.isfinite(value) and value > 0 else None


def describe_extrinsic(T_cam_lidar: Transform) -> list[str]:
    """The extrinsic in two lines that do not jump near gimbal lock: its rotation as an angle about an axis with
    the translation, and where the camera sits and looks in the LiDAR frame (x forward, y left, z up).

    >>> R = np.array([[0.0, -1.0, 0.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0]])  # looking along the LiDAR's x
    >>> T = Transform(R, np.array([0.0, 0.1, 0.0]))  # the LiDAR 0.1 m below the camera
    >>> print(describe_extrinsic(T)[1])
    camera in the LiDAR frame: at (0.0, 0.0, 100.0) mm, looking along (1.000, 0.000, 0.000): 0.0° left, 0.0° up of the LiDAR's forward axis
    """
    rotvec = so3_log(T_cam_lidar.R)
    angle = float(np.linalg.norm(rotvec))
    axis = rotvec / angle if angle > 0 else np.array([0.0, 0.0, 1.0])
    t_mm = 1000.0 * T_cam_lidar.t + 0.0  # + 0.0: no "-0.0" in the output
    T_lidar_cam = T_cam_lidar.inverse()
    at_mm = 1000.0 * T_lidar_cam.t + 0.0
    look = T_lidar_cam.R[:, 2] + 0.0  # the camera's optical axis in the LiDAR frame
    left = float(np.degrees(np.arctan2(look[1], look[0]))) + 0.0
    up = float(np.degrees(np.arcsin(np.clip(look[2], -1.0, 1.0)))) + 0.0
    return [
        f"T_cam_lidar: rotation {np.degrees(angle):.3f}° about ({axis[0]:.4f}, {axis[1]:.4f}, {axis[2]:.4f}), "
        f"t ({t_mm[0]:.1f}, {t_mm[1]:.1f}, {t_mm[2]:.1f}) mm",
        f"camera in the LiDAR frame: at ({at_mm[0]:.1f}, {at_mm[1]:.1f}, {at_mm[2]:.1f}) mm, looking along "
        f"({look[0]:.3f}, {look[1]:.3f}, {look[2]:.3f}): {left:.1f}° left, {up:.1f}° up of the LiDAR's forward axis",
    ]


def min_pairs_needed(planes_per_pair: int) -> int:
    """Fewest pairs that can constrain all six degrees of freedom: 3 plates, 1 trihedron."""
    return 1 if planes_per_pair >= 3 else 3


@dataclass(frozen=True, eq=False)
class DatasetCalibration:
    """The calibration of a dataset.

    Attributes
    ----------
    result
        The extrinsic solution, its covariance and residuals.
    loo
        The spread when each pair is left out, if asked for.
    pair_ids
        The pairs used.
    per_pair_rms_m
        Point-to-plane RMS of every pair's inliers at the solution, metres.
    ring_offsets
        The per-laser range offsets estimated with the extrinsic, if asked for (then ``result`` is the
        joint solution, on the corrected points).
    """

    result: ExtrinsicResult
    loo: LeaveOneOut | None
    pair_ids: tuple[str, ...]
    per_pair_rms_m: dict[str, float]
    ring_offsets: RingOffsetSolution | None = None

    @property
    def T_cam_lidar(self) -> Transform:
        return self.result.T_cam_lidar

    @property
    def weakest(self) -> WeakestCombination:
        """The least determined combination of the six parameters (its σ, and whether the targets see it)."""
        r = self.result
        T = r.T_cam_lidar
        points = T.apply(r.problem.stacked.points_lidar_3n.T[r.inliers])
        return weakest_combination(r.covariance, points, T.R)

    def summary_lines(self) -> list[str]:
        """Human-readable lines: the transform, its σ, the residual, leave-one-out."""
        r = self.result
        T = r.T_cam_lidar
        s_rot = r.std_rotation_deg
        s_mm = 1000.0 * r.std_translation_m
        lines = [
            *describe_extrinsic(T),
            f"uncertainty (1 σ): rotation ({s_rot[0]:.3f}, {s_rot[1]:.3f}, {s_rot[2]:.3f})° about the camera's x, y, z; "
            f"translation ({s_mm[0]:.1f}, {s_mm[1]:.1f}, {s_mm[2]:.1f}) mm",
            f"point-to-plane RMS {1000.0 * r.rms_m:.1f} mm over {int(r.inliers.sum())} inliers of "
            f"{r.inliers.size} points, {len(self.pair_ids)} pairs; observability ratio {r.observability_ratio:.3f} "
            f"(how evenly the poses constrain the six parameters: 1 is even, below {MIN_OBSERVABILITY_RATIO} refused)",
            self.weakest.describe(),
        ]
        if self.loo is not None:
            loo = self.loo
            worst = loo.most_influential_pair if np.isfinite(loo.rotation_deg).any() else "-"
            lines.append(
                f"leave-one-out: σ rotation ({', '.join(f'{v:.3f}' for v in loo.std_rotation_deg)})°, "
                f"σ translation ({', '.join(f'{1000 * v:.1f}' for v in loo.std_translation_m)}) mm; "
                f"largest change {np.nanmax(loo.rotation_deg):.3f}° / {1000 * np.nanmax(loo.translation_m):.1f} mm "
                f"without {worst}"
            )
            if loo.degenerate_pairs:
                lines.append(
                    f"  indispensable pairs (degenerate without them): {', '.join(loo.degenerate_pairs)}"
                )
        if self.ring_offsets is not None:
            lines.extend(self.ring_offsets.summary_lines())
        return lines


def calibrate_pairs(
    pairs: Sequence[PosePlanes],
    *,
    with_leave_one_out: bool = False,
    use_camera_sigmas: bool = False,
    initial: Transform | None = None,
    ring_offsets: bool = False,
    **refine_kwargs: Any,
) -> DatasetCalibration:
    """Calibrate from a dataset's pairs.

    Parameters
    ----------
    pairs
        One :class:`PosePlanes` per calibration pair (unique ``pair_id``).
    with_leave_one_out
        Also re-solve with each pair left out (:func:`~thermomap.calib.jackknife.leave_one_out`).
    use_camera_sigmas
        Trust the camera planes' own (PnP) standard deviations alone. By default they are per-plane floors
        (they weight the planes, :mod:`thermomap.calib.gls`) and a camera-plane error level common to all
        planes is estimated from the residuals on top: it covers what PnP cannot see (errors of the
        intrinsics; on the real acfr set the PnP σ alone makes the rotation σ ten times smaller than the
        spread of leave-one-out solutions) and LiDAR errors shared by a plane's points.
    initial
        Starting transform (default: the closed-form initial guess).
    ring_offsets
        Also estimate one range offset per laser ring, jointly with the extrinsic
        (:func:`~thermomap.calib.ring_offsets.solve_with_ring_offsets`: no common offset and no linear
        trend in elevation, those stay in the extrinsic). The rings are the pairs' ``rings`` when every
        pair has them, else found from the points' elevations. Leave-one-out then keeps the offsets fixed.
    **refine_kwargs
        Passed to :meth:`ExtrinsicResult.from_estimate` (``loss``, ``loss_scale_m``, ...).

    Raises
    ------
    InputError
        With ``ring_offsets``: points off every VLP-16 elevation, or too few rings with enough points.
    CalibrationError
        Too few pairs for the target type.
    DegenerateError
        The pairs leave a direction unconstrained (the message names it).
    ValueError
        Duplicate pair ids.
    """
    ids = [p.pair_id for p in pairs]
    if len(set(ids)) != len(ids):
        dup = sorted({i for i in ids if ids.count(i) > 1})
        raise ValueError(f"pair ids must be unique, got duplicates {dup}")
    if not pairs:
        raise CalibrationError("no calibration pairs")
    planes = max(p.num_planes for p in pairs)
    need = min_pairs_needed(planes)
    if len(pairs) < need:
        kind = "trihedron" if planes >= 3 else "plate"
        raise CalibrationError(
            f"{len(pairs)} {kind} pair(s) cannot constrain the calibration; need at least {need}"
        )
    observations = [o for p in pairs for o in p.observations()]
    refine_kwargs.setdefault("extra_camera_noise", not use_camera_sigmas)
    solution = None
    if ring_offsets:
        have_rings = all(p.rings is not None for p in pairs)
        rings = [r for p in pairs for r in (p.rings or ())] if have_rings else None
        solution = solve_with_ring_offsets(observations, rings, initial, **refine_kwargs)
        result = solution.result
    else:
        result = ExtrinsicResult.from_estimate(observations, initial, **refine_kwargs)
    loo = None
    if with_leave_one_out and len(pairs) >= 2:
        loo = leave_one_out(result.problem, result, **refine_kwargs)
    per_pair: dict[str, list[float]] = {}
    for (pid, _), rms in zip(result.plane_keys, result.per_plane_rms_m.tolist(), strict=True):
        per_pair.setdefault(pid, []).append(rms)
    per_pair_rms = {pid: float(np.sqrt(np.mean(np.square(v)))) for pid, v in per_pair.items()}
    return DatasetCalibration(result, loo, tuple(ids), per_pair_rms, solution)


def errors_to(T_cam_lidar: Transform, T_true: Transform) -> tuple[float, float]:
    """Rotation angle (degrees) and translation distance (metres) between an estimate and the truth."""
    return math.degrees(T_cam_lidar.rotation_angle_to(T_true)), T_cam_lidar.translation_distance_to(T_true)


@dataclass(frozen=True)
class StaticTransform:
    """The calibration as a ROS static transform, with the frame direction spelled out.

    Attributes
    ----------
    parent_frame, child_frame
        ``velodyne`` and ``thermal_camera`` by default.
    translation_m
        (3,) position of the camera's optical centre in the LiDAR frame, metres (the translation of
        ``T_lidar_cam``).
    quat_xyzw
        (4,) orientation of the camera frame in the LiDAR frame (the rotation of ``T_lidar_cam``).
    """

    parent_frame: str
    child_frame: str
    translation_m: FloatArray
    quat_xyzw: FloatArray

    @classmethod
    def from_calibration(
        cls, T_cam_lidar: Transform, parent_frame: str = "velodyne", child_frame: str = "thermal_camera"
    ) -> StaticTransform:
        """``static_transform_publisher`` takes the pose of the child in the parent frame: ``T_lidar_cam = T_cam_lidar⁻¹``."""
        T_lidar_cam = T_cam_lidar.inverse()
        return cls(parent_frame, child_frame, np.array(T_lidar_cam.t), quat_xyzw_from_rotation(T_lidar_cam.R))

    def _numbers(self) -> list[str]:
        return [f"{v:.6f}" for v in self.translation_m] + [f"{v:.9f}" for v in self.quat_xyzw]

    def ros1_command(self) -> str:
        """``rosrun tf2_ros static_transform_publisher x y z qx qy qz qw parent child``."""
        return "rosrun tf2_ros static_transform_publisher " + " ".join(
            [*self._numbers(), self.parent_frame, self.child_frame]
        )

    def ros2_command(self) -> str:
        """The ROS 2 form with named arguments."""
        x, y, z, qx, qy, qz, qw = self._numbers()
        return (
            f"ros2 run tf2_ros static_transform_publisher --x {x} --y {y} --z {z} --qx {qx} --qy {qy} --qz {qz} "
            f"--qw {qw} --frame-id {self.parent_frame} --child-frame-id {self.child_frame}"
        )

    def explanation(self) -> str:
        return (
            f"static_transform_publisher takes the pose of the child frame ({self.child_frame}) in the parent "
            f"frame ({self.parent_frame}): T_lidar_cam, the inverse of the calibration's T_cam_lidar "
            "(extrinsicRotTrans maps LiDAR points into the camera frame)."
        )

    def launch_xml(self) -> str:
        """A ROS 1 launch file publishing the transform."""
        args = " ".join([*self._numbers(), self.parent_frame, self.child_frame])
        return (
            "<launch>\n"
            f"  <!-- {self.explanation()} -->\n"
            f"  <!-- ROS 2: {self.ros2_command()} -->\n"
            f'  <node pkg="tf2_ros" type="static_transform_publisher" name="{self.child_frame}_to_'
            f'{self.parent_frame}" args="{args}" />\n'
            "</launch>\n"
        )


def covariance_rotvec_translation(result: ExtrinsicResult) -> FloatArray:
    """(6, 6) covariance of ``(ωx, ωy, ωz, tx, ty, tz)`` (rad, m) for ``calibration_file.yml``.

    ``ω`` is the rotation error as a left perturbation in the camera frame (``R_true = exp(ω) R``) and
    ``t`` the translation vector: from the result's ``δ = (ρ, φ)``, ``ω = φ`` and ``δt = ρ − [t]× φ``.
    """
    t = result.T_cam_lidar.t
    G = np.zeros((6, 6))
    G[:3, 3:] = np.eye(3)
    G[3:, :3] = np.eye(3)
    G[3:, 3:] = -hat(t)
    out: FloatArray = G @ result.covariance @ G.T
    symmetric: FloatArray = 0.5 * (out + out.T)
    return symmetric
