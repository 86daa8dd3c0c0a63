"""Calibration: camera intrinsics (OpenCV, view selection) and LiDAR→camera extrinsics (initial guess,
robust refinement, uncertainty, degeneracy, per-laser range offsets)."""

from __future__ import annotations

from thermomap.calib.extrinsic import (
    ExtrinsicProblem,
    ExtrinsicResult,
    PlaneObservation,
    point_to_plane_jacobian,
    point_to_plane_residuals,
    refine_extrinsic,
)
from thermomap.calib.initial import initial_from_planes, initial_from_trihedron, solve_translation
from thermomap.calib.intrinsic import (
    IntrinsicResult,
    SequenceCalibration,
    calibrate_intrinsics,
    calibrate_sequence,
    reprojection_residuals,
)
from thermomap.calib.ring_offsets import (
    VLP16_RING_ELEVATIONS_DEG,
    RingOffsets,
    RingOffsetSolution,
    rings_from_elevation,
    solve_with_ring_offsets,
)
from thermomap.calib.uncertainty import (
    LeaveOneOut,
    NoiseModel,
    Observability,
    check_observability,
    iid_covariance,
    leave_one_out,
    translation_covariance,
    two_level_covariance,
)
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
    "ExtrinsicProblem",
    "ExtrinsicResult",
    "IntrinsicResult",
    "LeaveOneOut",
    "NoiseModel",
    "Observability",
    "PlaneObservation",
    "RingOffsetSolution",
    "RingOffsets",
    "SelectOptions",
    "SequenceCalibration",
    "ViewCandidate",
    "ViewSelection",
    "calibrate_intrinsics",
    "calibrate_sequence",
    "check_observability",
    "collect_views",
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
