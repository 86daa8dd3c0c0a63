from __future__ import annotations

import numpy as np
import numpy.typing as npt
import pytest

import thermomap.mapping.raster as raster
from thermomap.camera import Intrinsics, PinholeCamera
from thermomap.mapping.raster import rasterize_splats, rasterize_triangles

Array = npt.NDArray[np.float64]
WIDTH, HEIGHT = 64, 48


RNG_SEED = 9  # seeds the rng fixture of tests/conftest.py


def _brute_force(uv: Array, w: Array, tri: npt.NDArray[np.intp]) -> tuple[Array, npt.NDArray[np.bool_]]:
    """Largest plane value per pixel centre over the triangles containing it, and an 'on an edge' mask."""
    v, u = np.mgrid[0:HEIGHT, 0:WIDTH].astype(np.float64)
    best = np.zeros((HEIGHT, WIDTH))
    edge = np.zeros((HEIGHT, WIDTH), dtype=bool)
    for a, b, c in tri:
        (ua, va), (ub, vb), (uc, vc) = uv[a], uv[b], uv[c]
        area = (ub - ua) * (vc - va) - (uc - ua) * (vb - va)
        b1 = ((u - ua) * (vc - va) - (v - va) * (uc - ua)) / area
        b2 = ((ub - ua) * (v - va) - (vb - va) * (u - ua)) / area
        b0 = 1.0 - b1 - b2
        low = np.minimum(np.minimum(b0, b1), b2)
        inside = low >= 0.0
        edge |= np.abs(low) < 1e-6
        best = np.where(inside, np.maximum(best, b0 * w[a] + b1 * w[b] + b2 * w[c]), best)
    return best, edge


def test_triangles_match_a_brute_force_rasteriser(rng: np.random.Generator) -> None:
    uv = rng.uniform([-10.0, -10.0], [WIDTH + 10.0, HEIGHT + 10.0], size=(60, 2))
    w = rng.uniform(0.1, 1.0, 60)
    tri = rng.integers(0, 60, size=(25, 3))
    tri = tri[(tri[:, 0] != tri[:, 1]) & (tri[:, 1] != tri[:, 2]) & (tri[:, 0] != tri[:, 2])]
    got = rasterize_triangles(uv, w, tri, WIDTH, HEIGHT)
    expected, edge = _brute_force(uv, w, tri)
    assert (expected > 0).mean() > 0.3
    np.testing.assert_allclose(got[~edge], expected[~edge], rtol=0, atol=1e-12)


def test_batches_give_the_same_image(rng: np.random.Generator, monkeypatch: pytest.MonkeyPatch) -> None:
    uv = rng.uniform([0.0, 0.0], [WIDTH, HEIGHT], size=(40, 2))
    w = rng.uniform(0.1, 1.0, 40)
    radius = rng.uniform(0.0, 5.0, 40)
    tri = np.array([rng.choice(40, 3, replace=False) for _ in range(30)])
    whole = rasterize_triangles(uv, w, tri, WIDTH, HEIGHT)
    splats = rasterize_splats(uv, w, radius, WIDTH, HEIGHT)
    monkeypatch.setattr(raster, "_MAX_CANDIDATES", 7)
    np.testing.assert_array_equal(rasterize_triangles(uv, w, tri, WIDTH, HEIGHT), whole)
    np.testing.assert_array_equal(rasterize_splats(uv, w, radius, WIDTH, HEIGHT), splats)
    split = rasterize_triangles(uv, w, tri[:10], WIDTH, HEIGHT)
    rasterize_triangles(uv, w, tri[10:], WIDTH, HEIGHT, out=split)  # merging into a buffer
    np.testing.assert_array_equal(split, whole)


def test_inverse_depth_is_exact_for_a_plane_seen_by_a_pinhole() -> None:
    K = np.array([[50.0, 0.0, 31.5], [0.0, 50.0, 23.5], [0.0, 0.0, 1.0]])
    camera = PinholeCamera(Intrinsics("pinhole", K, np.zeros(5), WIDTH, HEIGHT))
    normal = np.array([0.3, -0.2, -1.0])
    normal /= np.linalg.norm(normal)
    offset = -3.0  # plane: normal · p = offset, about 3 m in front, oblique
    corners = camera.unproject([[-3.0, -2.0], [70.0, 5.0], [10.0, 55.0]])
    points = corners * (offset / (corners @ normal))[:, None]
    uv, _ = camera.project(points)
    got = rasterize_triangles(uv, 1.0 / points[:, 2], [[0, 1, 2]], WIDTH, HEIGHT)
    covered = got > 0
    assert covered.mean() > 0.4
    v, u = np.nonzero(covered)
    rays = camera.unproject(np.column_stack([u, v]).astype(np.float64))
    z = (rays * (offset / (rays @ normal))[:, None])[:, 2]
    np.testing.assert_allclose(got[covered], 1.0 / z, rtol=1e-12)


def test_splats_cover_squares_and_keep_the_nearest() -> None:
    got = rasterize_splats(
        [[10.3, 5.6], [11.0, 6.0], [np.nan, 1.0]], [0.5, 0.25, 1.0], [2.0, 0.0, 1.0], 20, 12
    )
    expected = np.zeros((12, 20))
    expected[4:8, 9:13] = 0.5  # centre pixels within 2 px of (10.3, 5.6) along both axes
    np.testing.assert_array_equal(got, expected)  # the farther splat at (11, 6) loses; NaN is skipped


def test_bad_buffers_and_indices() -> None:
    with pytest.raises(ValueError, match="C-contiguous float64"):
        rasterize_triangles(np.zeros((3, 2)), np.ones(3), [[0, 1, 2]], 4, 4, out=np.zeros((4, 4), np.float32))
    with pytest.raises(ValueError, match="C-contiguous"):
        rasterize_splats(np.zeros((1, 2)), np.ones(1), 1.0, 4, 4, out=np.zeros((4, 8))[:, ::2])
    with pytest.raises(ValueError, match="triangle indices"):
        rasterize_triangles(np.zeros((3, 2)), np.ones(3), [[0, 1, 3]], 4, 4)
    with pytest.raises(ValueError, match="image size"):
        rasterize_splats(np.zeros((1, 2)), np.ones(1), 1.0, 0, 4)
