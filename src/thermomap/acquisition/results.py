"""What :func:`~thermomap.acquisition.pipeline.acquire` finds: each scan's status and the calibration pairs."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np
import numpy.typing as npt

from thermomap.acquisition.options import AcquireOptions
from thermomap.acquisition.pattern import Agreement, PatternView
from thermomap.camera import Intrinsics
from thermomap.geometry import Plane
from thermomap.targets import Target
from thermomap.types import ThermalFrame

__all__ = ["Acquisition", "PairRecord", "PairStatus", "PosePair"]

FloatArray = npt.NDArray[np.float64]
PairStatus = Literal["valid", "rejected"]


@dataclass(frozen=True)
class PairRecord:
    """One synchronised cloud and image, and what became of them.

    Attributes
    ----------
    cloud_index, image_index
        Their numbers in the recording (order of arrival per topic; ``image_index`` None without an image).
    cloud_stamp_ns, image_stamp_ns, dt_ns
        Header stamps and ``image - cloud``, nanoseconds.
    status
        ``"valid"`` or ``"rejected"``.
    reason
        Why it was rejected (``"category: details"``), empty when valid.
    pair_id
        The calibration pair (static pose) it belongs to, when valid.
    key
        The file stem, for a folder.
    """

    cloud_index: int
    cloud_stamp_ns: int
    image_index: int | None
    image_stamp_ns: int | None
    dt_ns: int | None
    status: PairStatus
    reason: str = ""
    pair_id: str | None = None
    key: str | None = None

    @property
    def category(self) -> str:
        return self.reason.split(":", 1)[0]


@dataclass(frozen=True, eq=False)
class PosePair:
    """One calibration pair: the target at one pose, seen by both sensors.

    Attributes
    ----------
    pair_id
        ``pose_000``, ... in time order (or the folder key of a snapshot).
    cloud_indices
        The scans whose target points it holds.
    image_indices
        The images averaged into ``mean_image`` (or the one image used).
    view
        The pattern and the target's planes in the camera frame (from the mean image when aggregated).
    points_lidar
        Per camera plane (plate; trihedron faces 0, 1, 2), the (K, 3) LiDAR points on it, metres.
    planes_lidar
        Per camera plane, the segmentation's plane in the LiDAR frame (fitted on the whole surface, edges
        included, of the pose's middle scan): better conditioned than a fit of ``points_lidar`` when the
        inner points come from few rings.
    point_scan
        Per plane, the (K,) cloud index each point came from.
    image
        One image as received (the reference frame of the pose).
    mean_image
        (H, W) or (H, W, 3) float64 mean of the still images, in the frame's units; None for one image.
    reference_cloud_index
        The scan at the pose's middle (for overlays).
    span_ns
        First and last stamp of the pose's scans, nanoseconds.
    agreement
        The camera–LiDAR agreement that identified the target.
    face_permutation
        For camera face ``k``, the index of the LiDAR plane (in the segmentation's order) matched to it.
    face_margin_deg
        Margin of the trihedron face correspondence, degrees (inf for a plate).
    point_ring
        Per plane, the (K,) ``ring`` (uint16 laser number) of each point in its scan, in the order of
        ``points_lidar``; None unless every scan of the pair has a ``ring`` field.
    """

    pair_id: str
    cloud_indices: tuple[int, ...]
    image_indices: tuple[int, ...]
    view: PatternView
    points_lidar: tuple[FloatArray, ...]
    planes_lidar: tuple[Plane, ...]
    point_scan: tuple[npt.NDArray[np.int64], ...]
    image: ThermalFrame
    mean_image: FloatArray | None
    reference_cloud_index: int
    span_ns: tuple[int, int]
    agreement: Agreement
    face_permutation: tuple[int, ...]
    face_margin_deg: float = math.inf
    point_ring: tuple[npt.NDArray[np.uint16], ...] | None = None


@dataclass(frozen=True, eq=False)
class Acquisition:
    """What :func:`~thermomap.acquisition.pipeline.acquire` found.

    Attributes
    ----------
    target, intrinsics
        What was looked for, and the camera.
    source
        The source's description (for ``dataset.yml``).
    options
        The settings used.
    pairs
        Every synchronised pair (one per cloud), in time order.
    poses
        The calibration pairs.
    duration_ns
        Time spanned by the clouds, nanoseconds.
    timings_s
        Wall time of the stages, seconds (``segmentation``, ``detection``, ``total``, ...).
    """

    target: Target
    intrinsics: Intrinsics
    source: dict[str, object]
    options: AcquireOptions
    pairs: tuple[PairRecord, ...]
    poses: tuple[PosePair, ...]
    duration_ns: int
    timings_s: dict[str, float]

    @property
    def n_valid(self) -> int:
        return sum(p.status == "valid" for p in self.pairs)

    def rejections(self) -> dict[str, int]:
        """Rejected pairs per reason category, most frequent first."""
        counts: dict[str, int] = {}
        for p in self.pairs:
            if p.status == "rejected":
                counts[p.category] = counts.get(p.category, 0) + 1
        return dict(sorted(counts.items(), key=lambda kv: (-kv[1], kv[0])))

    def summary(self) -> str:
        """One line: poses, valid pairs, and the rejections by reason."""
        rejected = "; ".join(f"{n} {reason}" for reason, n in self.rejections().items()) or "none"
        return (
            f"{len(self.poses)} calibration pairs from {self.n_valid} of {len(self.pairs)} synchronised "
            f"scan/image pairs; rejected: {rejected}"
        )
