"""Detection: calibration patterns in thermal images, calibration-target planes in LiDAR clouds.

Image side: :func:`prepare` (16-bit-safe normalisation, polarity), :func:`detect_checkerboard`,
:func:`detect_circle_grids`, target poses and camera-frame planes (:func:`plate_pose`,
:func:`trihedron_pose`) and the face correspondence with the LiDAR (:func:`match_faces`).
Cloud side: :func:`segment_plate` and :func:`segment_trihedron` find the target in a whole scan.
"""

from thermomap.detect.checkerboard import CheckerboardDetection, detect_checkerboard
from thermomap.detect.circle_blobs import CircleGridOptions
from thermomap.detect.circles import CircleGridDetection, detect_circle_grids
from thermomap.detect.cloud_planes import (
    AmbiguousTargetError,
    PlateSearch,
    PlateSegment,
    find_plates,
    segment_plate,
)
from thermomap.detect.cloud_trihedron import TrihedronSegment, segment_trihedron
from thermomap.detect.faces import FaceMatch, match_faces
from thermomap.detect.preprocess import PreparedImage, prepare
from thermomap.detect.target_pose import PoseRejection, TargetPose, plate_pose
from thermomap.detect.trihedron_grids import trihedron_pose

__all__ = [
    "AmbiguousTargetError",
    "CheckerboardDetection",
    "CircleGridDetection",
    "CircleGridOptions",
    "FaceMatch",
    "PlateSearch",
    "PlateSegment",
    "PoseRejection",
    "PreparedImage",
    "TargetPose",
    "TrihedronSegment",
    "detect_checkerboard",
    "detect_circle_grids",
    "find_plates",
    "match_faces",
    "plate_pose",
    "prepare",
    "segment_plate",
    "segment_trihedron",
    "trihedron_pose",
]
