"""The settings of :func:`~thermomap.acquisition.pipeline.acquire`."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from thermomap.acquisition.candidates import MatchTolerance, PlatePoints
from thermomap.acquisition.motion import ChangeOptions
from thermomap.acquisition.sync import check_max_dt_ns
from thermomap.geometry import Transform

__all__ = ["AcquireOptions"]


@dataclass(frozen=True)
class AcquireOptions:
    """Settings of :func:`~thermomap.acquisition.pipeline.acquire`.

    Attributes
    ----------
    max_dt_ns
        Largest time difference between a cloud and its image, nanoseconds.
    aggregate
        One pair per static pose (all its scans and the mean of its images); else one pair per scan.
    match
        How much a still target's plane may scatter between scans.
    max_baseline_m
        Largest distance between the sensors; bounds the difference of a plane's distance from each.
    max_incidence_deg
        Largest difference between the angles at which the two sensors see a plane, degrees.
    max_changed_fraction
        An image shows the target moved when more than this fraction of the target's pixels changed.
    change
        Noise thresholds of the image comparison.
    motion_margin_ns
        Images this long before and after a sweep must show the target still too; ``None``: 1.5 image
        periods or ``max_dt_ns``, whichever is longer.
    plate_points
        Plate points kept for calibration: ``"inliers"`` or ``"inner"`` (see
        :func:`~thermomap.acquisition.candidates.search_cloud`).
    max_candidates
        Candidates kept per scan.
    max_range_m
        LiDAR points farther away are ignored, metres.
    ambiguity_ratio
        When two surfaces agree with the camera at once, the better one wins only if its agreement cost is
        below this fraction of the other's.
    T_guess
        Rough ``T_cam_lidar`` for the trihedron face correspondence (default: the nominal mounting, see
        :mod:`thermomap.detect.faces`).
    seed
        Seed of the segmentation's RANSAC (each scan gets its own stream).
    """

    max_dt_ns: int = 20_000_000
    aggregate: bool = True
    match: MatchTolerance = field(default_factory=MatchTolerance)
    max_baseline_m: float = 0.5
    max_incidence_deg: float = 10.0
    max_changed_fraction: float = 0.01
    change: ChangeOptions = field(default_factory=ChangeOptions)
    motion_margin_ns: int | None = None
    plate_points: PlatePoints = "inner"
    max_candidates: int = 4
    max_range_m: float = 8.0
    ambiguity_ratio: float = 0.5
    T_guess: Transform | None = None
    seed: int = 0

    def __post_init__(self) -> None:
        check_max_dt_ns(self.max_dt_ns)
        for name in ("max_baseline_m", "max_incidence_deg", "max_range_m"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be a positive number, got {value!r}")
        if not 0 < self.max_changed_fraction < 1:
            raise ValueError(f"max_changed_fraction must be in (0, 1), got {self.max_changed_fraction}")
        if not 0 < self.ambiguity_ratio <= 1:
            raise ValueError(f"ambiguity_ratio must be in (0, 1], got {self.ambiguity_ratio}")
        if self.motion_margin_ns is not None and self.motion_margin_ns < 0:
            raise ValueError(f"motion_margin_ns must be >= 0 or None, got {self.motion_margin_ns}")
