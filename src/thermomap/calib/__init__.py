"""Calibration: LiDAR→camera extrinsics (initial guess, robust refinement, uncertainty, degeneracy)."""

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

__all__ = [
    "ExtrinsicProblem",
    "ExtrinsicResult",
    "LeaveOneOut",
    "NoiseModel",
    "Observability",
    "PlaneObservation",
    "check_observability",
    "iid_covariance",
    "initial_from_planes",
    "initial_from_trihedron",
    "leave_one_out",
    "point_to_plane_jacobian",
    "point_to_plane_residuals",
    "refine_extrinsic",
    "solve_translation",
    "translation_covariance",
    "two_level_covariance",
]
