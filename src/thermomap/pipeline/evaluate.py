"""Scoring of stage outputs against the simulator's ground truth (used by the demo and the tests)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from thermomap.io.clouds import read_cloud

__all__ = ["MappingScore", "score_mapping"]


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
    names = sorted((mapped_dir / "pointcloud_intensity").iterdir())
    paired_static = truth["image_pose_index"][truth["cloud_pair_image"]] >= 0
    use = np.flatnonzero(truth["cloud_static"] & paired_static)
    errors, hidden_hits = [], []
    for k in use:
        a, b = truth["cloud_point_offsets"][k], truth["cloud_point_offsets"][k + 1]
        t = read_cloud(names[k], drop_invalid=False).fields["temperature"].astype(np.float64)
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
