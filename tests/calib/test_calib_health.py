"""The edge-alignment score of :mod:`thermomap.calib.health` on a synthetic scene with known geometry."""

from __future__ import annotations

import math

import numpy as np
import pytest

from thermomap.calib.health import alignment_score, check_extrinsic, edge_frame, perturbed
from thermomap.camera import Intrinsics, PinholeCamera
from thermomap.geometry import Transform

K = np.array([[400.0, 0.0, 160.0], [0.0, 400.0, 120.0], [0.0, 0.0, 1.0]])
CAMERA = PinholeCamera(Intrinsics("pinhole", K, np.zeros(5), 320, 240))
# LiDAR x forward, y left, z up -> camera x right, y down, z forward; the camera 10 cm above
T_TRUE = Transform(np.array([[0.0, -1, 0], [0, 0, -1], [1, 0, 0]]), np.array([0.0, 0.1, 0.0]))


def _scan(seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Rings of points on a wall at 6 m with posts at 2-3 m in front of it (vertical depth edges)."""
    rng = np.random.default_rng(seed)
    posts = rng.uniform(-0.35, 0.35, 5)  # azimuths of the posts, rad
    pts, rings = [], []
    for ring, el in enumerate(np.radians(np.arange(-15.0, 15.1, 2.0))):
        az = np.arange(-0.6, 0.6, math.radians(0.2))
        r = np.full(az.shape, 6.0)
        for k, a in enumerate(posts):
            r = np.where(np.abs(az - a) < 0.04, 2.0 + 0.25 * k, r)
        pts.append(
            np.column_stack([r * np.cos(el) * np.cos(az), r * np.cos(el) * np.sin(az), r * np.sin(el)])
        )
        rings.append(np.full(az.shape, ring))
    return np.concatenate(pts), np.concatenate(rings), posts


def _image(posts: np.ndarray) -> np.ndarray:
    """A thermal image where the posts are 10 K warmer than the wall (the camera at the LiDAR's azimuth)."""
    image = np.full((240, 320), 295.0)
    _, uu = np.mgrid[0:240, 0:320]
    az_px = np.arctan2(-(uu - 160.0), 400.0)  # the azimuth every image column looks along
    for a in posts:
        image[np.abs(az_px - a) < 0.04] = 305.0
    return image


@pytest.fixture(scope="module")
def frames() -> list:
    out = []
    for seed in range(8):
        P, ring, posts = _scan(seed)
        out.append(edge_frame(P, ring, _image(posts)))
    return out


def test_edge_frame_keeps_the_near_side_of_depth_jumps(frames: list) -> None:
    for frame in frames:
        assert frame.points.shape[0] >= 2 * 16 * 2  # both sides of at least 2 posts on 16 rings
        assert np.all(np.linalg.norm(frame.points, axis=1) < 4.0)  # the posts, not the wall
        assert frame.edge_map.max() == pytest.approx(1.0)


def test_score_peaks_at_the_true_extrinsic(frames: list) -> None:
    at_truth = alignment_score(frames, CAMERA, T_TRUE)
    for delta in (
        [0, math.radians(0.5), 0, 0, 0, 0],
        [0, 0, 0, 0.02, 0, 0],
        [0, math.radians(-0.5), 0, 0, 0, 0],
    ):
        assert alignment_score(frames, CAMERA, T_TRUE, delta) < at_truth - 0.02


def test_check_finds_a_sideways_rotation_and_its_direction(frames: list) -> None:
    assert check_extrinsic(frames, CAMERA, T_TRUE).consistent
    delta = np.array([0.0, math.radians(0.5), 0.0, 0.0, 0.0, 0.0])  # about the camera's y axis: sideways
    result = check_extrinsic(frames, CAMERA, perturbed(T_TRUE, delta))
    assert not result.consistent
    assert result.drift[1] == pytest.approx(-delta[1], abs=math.radians(0.1))


def test_check_needs_edges() -> None:
    P, ring, _ = _scan(0)
    flat = edge_frame(P * 0 + [5.0, 0.0, 0.0] + P * [0, 1, 1], ring, np.full((240, 320), 295.0))
    with pytest.raises(ValueError, match="depth edges"):
        check_extrinsic([flat] * 8, CAMERA, T_TRUE)
