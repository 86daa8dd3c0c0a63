"""Scoring of stage outputs against the simulator's ground truth (used by the demo and the tests)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from thermomap.io.clouds import read_cloud

__all__ = ["MappingScore", "MotionScore", "score_mapping", "score_motion"]


def _mapped_by_stamp(mapped_dir: Path) -> dict[int, Path]:
    """The per-frame temperature clouds of a ``map`` output (``NNNNNN_<stamp>.pcd``) by cloud stamp."""
    return {int(p.stem.split("_")[1]): p for p in (mapped_dir / "pointcloud_intensity").iterdir()}


@dataclass(frozen=True)
class MappingScore:
    """How well the mapped temperatures of a ``scene`` run match the truth (static pairs only)."""

    pairs: int
    visible_points: int
    visible_within_half_k: float  # fraction of camera-visible points within 0.5 K of the apparent truth
    hidden_points: int
    hidden_coloured: float  # fraction of in-image points hidden by parallax that still got a temperature
    median_abs_error_k: float


def score_mapping(mapped_dir: Path, truth_dir: Path) -> MappingScore:
    """Score ``thermomap map`` output of a simulated ``scene`` against ``ground_truth.npz``."""
    truth = np.load(truth_dir / "ground_truth.npz")
    by_stamp = _mapped_by_stamp(mapped_dir)
    paired_static = truth["image_pose_index"][truth["cloud_pair_image"]] >= 0
    use = np.flatnonzero(truth["cloud_static"] & paired_static)
    errors, hidden_hits = [], []
    for k in use:
        a, b = truth["cloud_point_offsets"][k], truth["cloud_point_offsets"][k + 1]
        path = by_stamp.get(int(truth["cloud_stamps_ns"][k]))
        t = (
            read_cloud(path, drop_invalid=False).fields["temperature"].astype(np.float64)
            if path is not None
            else np.full(b - a, np.nan)  # a cloud the run skipped: every point counts as wrong
        )
        visible = truth["point_camera_visible"][a:b]
        hidden = truth["point_in_image"][a:b] & ~visible
        errors.append(np.abs(t[visible] - truth["point_apparent_temperature_k"][a:b][visible]))
        hidden_hits.append(np.isfinite(t[hidden]))
    err = np.concatenate(errors) if errors else np.zeros(0)
    hid = np.concatenate(hidden_hits) if hidden_hits else np.zeros(0, bool)
    within = float(np.mean(np.nan_to_num(err, nan=np.inf) <= 0.5)) if err.size else float("nan")
    return MappingScore(
        pairs=len(use),
        visible_points=int(err.size),
        visible_within_half_k=within,
        hidden_points=int(hid.size),
        hidden_coloured=float(hid.mean()) if hid.size else float("nan"),
        median_abs_error_k=float(np.nanmedian(err)) if err.size else float("nan"),
    )


@dataclass(frozen=True)
class MotionScore:
    """How well the mapped temperatures of a ``drive`` run match the truth (every cloud).

    Fractions are of the camera-visible points (within 0.5 K of the apparent truth), of the visible points in
    smooth regions (the true image varies by less than 1 K within 2 px), and of the in-image points hidden by
    parallax that still got a temperature.
    """

    clouds: int
    visible_points: int
    visible_within_half_k: float
    smooth_points: int
    smooth_within_half_k: float
    hidden_points: int
    hidden_coloured: float
    median_abs_error_k: float


def score_motion(mapped_dir: Path, truth_dir: Path) -> MotionScore:
    """Score ``thermomap map`` output of a simulated ``drive`` recording against ``ground_truth.npz``.

    Output clouds are matched to the truth by the cloud stamp in their file names (clouds the run skipped
    count as all wrong).
    """
    truth = np.load(truth_dir / "ground_truth.npz")
    by_stamp = _mapped_by_stamp(mapped_dir)
    offsets = truth["cloud_point_offsets"]
    ok, smooth_ok, hidden_hits, errors = [], [], [], []
    for k, stamp in enumerate(truth["cloud_stamps_ns"]):
        a, b = offsets[k], offsets[k + 1]
        path = by_stamp.get(int(stamp))
        t = (
            read_cloud(path, drop_invalid=False).fields["temperature"].astype(np.float64)
            if path is not None
            else np.full(b - a, np.nan)
        )
        visible = truth["point_camera_visible"][a:b]
        hidden = truth["point_in_image"][a:b] & ~visible
        smooth = visible & truth["point_smooth"][a:b]
        err = np.nan_to_num(np.abs(t - truth["point_apparent_temperature_k"][a:b]), nan=np.inf)
        ok.append(err[visible] <= 0.5)
        smooth_ok.append(err[smooth] <= 0.5)
        errors.append(err[visible])
        hidden_hits.append(np.isfinite(t[hidden]))
    v, s, h, e = (np.concatenate(x) for x in (ok, smooth_ok, hidden_hits, errors))
    return MotionScore(
        clouds=len(offsets) - 1,
        visible_points=int(v.size),
        visible_within_half_k=float(v.mean()) if v.size else float("nan"),
        smooth_points=int(s.size),
        smooth_within_half_k=float(s.mean()) if s.size else float("nan"),
        hidden_points=int(h.size),
        hidden_coloured=float(h.mean()) if h.size else float("nan"),
        median_abs_error_k=float(np.median(e)) if e.size else float("nan"),
    )
