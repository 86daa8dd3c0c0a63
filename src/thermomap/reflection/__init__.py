"""Thermal reflection removal on a marked plate seen from moving viewpoints (seed Appendix B §4.2)."""

from thermomap.reflection.lidar import PlatePose, plate_pose_from_cloud, plate_pose_track, reference_m_per_px
from thermomap.reflection.markers import MarkerDetection, MarkerNotFoundError, MarkerTracker, detect_markers
from thermomap.reflection.metrics import RemovalScore, score_removal
from thermomap.reflection.pipeline import (
    CorrectedFrame,
    Method,
    ReflectionPipeline,
    Remover,
    homography_from_pose,
    make_remover,
)
from thermomap.reflection.refine import Alignment, TextureAligner
from thermomap.reflection.registration import FrameRegistration, PlateView
from thermomap.reflection.remover import AverageRemover, EnvelopeRemover, RemovalStep

__all__ = [
    "Alignment",
    "AverageRemover",
    "CorrectedFrame",
    "EnvelopeRemover",
    "FrameRegistration",
    "MarkerDetection",
    "MarkerNotFoundError",
    "MarkerTracker",
    "Method",
    "PlatePose",
    "PlateView",
    "ReflectionPipeline",
    "RemovalScore",
    "RemovalStep",
    "Remover",
    "TextureAligner",
    "detect_markers",
    "homography_from_pose",
    "make_remover",
    "plate_pose_from_cloud",
    "plate_pose_track",
    "reference_m_per_px",
    "score_removal",
]
