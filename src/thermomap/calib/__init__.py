"""Calibration: camera intrinsics (OpenCV, view selection) and LiDAR→camera extrinsics (initial guess,
robust refinement, uncertainty, degeneracy, per-laser range offsets), and the extrinsic calibration of a
dataset's pairs (:func:`calibrate_pairs`)."""

from __future__ import annotations

from thermomap.calib.dataset_solve import (
    DatasetCalibration,
    PosePlanes,
    StaticTransform,
    calibrate_pairs,
    covariance_rotvec_translation,
)
from thermomap.calib.extrinsic import ExtrinsicResult, refine_extrinsic
from thermomap.calib.initial import initial_from_planes, initial_from_trihedron, solve_translation
from thermomap.calib.intrinsic import (
    IntrinsicResult,
    SequenceCalibration,
    calibrate_intrinsics,
    calibrate_sequence,
    reprojection_residuals,
)
from thermomap.calib.jackknife import LeaveOneOut, leave_one_out
from thermomap.calib.noise_model import NoiseModel
from thermomap.calib.observability import Observability, check_observability
from thermomap.calib.observation import PlaneObservation
from thermomap.calib.problem import ExtrinsicProblem, point_to_plane_jacobian, point_to_plane_residuals
from thermomap.calib.ring_offsets import (
    VLP16_RING_ELEVATIONS_DEG,
    RingOffsets,
    RingOffsetSolution,
    rings_from_elevation,
    solve_with_ring_offsets,
)
from thermomap.calib.uncertainty import iid_covariance, translation_covariance, two_level_covariance
from thermomap.calib.views import (
    CollectOptions,
    SelectOptions,
    ViewCandidate,
    ViewSelection,
    collect_views,
    select_views,
)

__all__ = [
    "VLP16_RING_ELEVATIONS_DEG",
    "CollectOptions",
    "DatasetCalibration",
    "ExtrinsicProblem",
    "ExtrinsicResult",
    "IntrinsicResult",
    "LeaveOneOut",
    "NoiseModel",
    "Observability",
    "PlaneObservation",
    "PosePlanes",
    "RingOffsetSolution",
    "RingOffsets",
    "SelectOptions",
    "SequenceCalibration",
    "StaticTransform",
    "ViewCandidate",
    "ViewSelection",
    "calibrate_intrinsics",
    "calibrate_pairs",
    "calibrate_sequence",
    "check_observability",
    "collect_views",
    "covariance_rotvec_translation",
    "iid_covariance",
    "initial_from_planes",
    "initial_from_trihedron",
    "leave_one_out",
    "point_to_plane_jacobian",
    "point_to_plane_residuals",
    "refine_extrinsic",
    "reprojection_residuals",
    "rings_from_elevation",
    "select_views",
    "solve_translation",
    "solve_with_ring_offsets",
    "translation_covariance",
    "two_level_covariance",
]
