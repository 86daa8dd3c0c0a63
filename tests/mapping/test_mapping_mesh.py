from __future__ import annotations

import numpy as np
import numpy.typing as npt
import pytest

from thermomap.mapping import MeshOptions, RangeImage, find_silhouettes, triangulate_rings, vertex_normals
from thermomap.mapping.mesh import smallest_eigenvector

Array = npt.NDArray[np.float64]
ELEVATIONS_DEG = np.arange(-15.0, 16.0, 2.0)  # ring r at ELEVATIONS_DEG[r]
FIRING_ORDER_DEG = (-15, 1, -13, 3, -11, 5, -9, 7, -7, 9, -5, 11, -3, 13, -1, 15)  # VLP-16 laser ids


def _rays(azimuth_deg: Array, elevation_deg: Array = ELEVATIONS_DEG) -> tuple[Array, Array, Array]:
    """Unit rays of a ring × azimuth grid (flattened ring-major), with their ring and column indices."""
    e, a = np.meshgrid(np.deg2rad(elevation_deg), np.deg2rad(azimuth_deg), indexing="ij")
    rays = np.column_stack(
        [(np.cos(e) * np.cos(a)).ravel(), (np.cos(e) * np.sin(a)).ravel(), np.sin(e).ravel()]
    )
    ring, col = np.meshgrid(np.arange(len(elevation_deg)), np.arange(len(azimuth_deg)), indexing="ij")
    return rays, ring.ravel(), col.ravel()


def _wall(rays: Array, x_m: float) -> Array:
    """Points where rays meet the plane x = x_m."""
    out: Array = rays * (x_m / rays[:, 0])[:, None]
    return out


def _edge_set(triangles: npt.NDArray[np.intp]) -> set[frozenset[int]]:
    return {frozenset(t) for t in triangles.tolist()}


def test_a_wall_is_triangulated_completely() -> None:
    azimuth = np.arange(-5.0, 5.0 + 1e-9, 0.2)
    rays, ring, col = _rays(azimuth)
    tri = triangulate_rings(_wall(rays, 4.0), ring)
    rings, cols = len(ELEVATIONS_DEG), len(azimuth)
    assert tri.shape == (2 * (rings - 1) * (cols - 1), 3)
    assert len(_edge_set(tri)) == tri.shape[0]  # no triangle twice
    assert np.ptp(ring[tri], axis=1).max() == 1 and np.ptp(col[tri], axis=1).max() == 1
    # the triangles tile the (azimuth, elevation) grid: their areas add up to the grid's
    a, e = np.deg2rad(azimuth)[col], np.deg2rad(ELEVATIONS_DEG)[ring]
    da1, da2 = a[tri[:, 1]] - a[tri[:, 0]], a[tri[:, 2]] - a[tri[:, 0]]
    de1, de2 = e[tri[:, 1]] - e[tri[:, 0]], e[tri[:, 2]] - e[tri[:, 0]]
    area = 0.5 * np.abs(da1 * de2 - da2 * de1).sum()
    np.testing.assert_allclose(area, np.deg2rad(10.0) * np.deg2rad(30.0), rtol=1e-9)


def test_no_triangle_bridges_a_silhouette(rng: np.random.Generator) -> None:
    azimuth = np.arange(-10.0, 10.0, 0.2)
    rays, ring, _ = _rays(azimuth)
    near = (np.rad2deg(np.arctan2(rays[:, 1], rays[:, 0])) < 0.1) & (rays[:, 2] > np.sin(np.deg2rad(4.0)))
    points = np.where(near[:, None], _wall(rays, 1.5), _wall(rays, 4.0))
    points += rays * rng.normal(0.0, 0.015, len(rays))[:, None]  # VLP-16 range noise
    tri = triangulate_rings(points, ring)
    assert not np.any(near[tri].any(axis=1) & ~near[tri].all(axis=1))
    near_rings = int((ELEVATIONS_DEG > 4.0).sum())
    near_cols = int((azimuth < 0.1).sum())
    assert near[tri].all(axis=1).sum() == 2 * (near_rings - 1) * (near_cols - 1)  # the bar, noise and all


def test_missing_returns_break_the_mesh_only_beyond_the_gap_limit() -> None:
    azimuth = np.arange(-5.0, 5.0, 0.2)
    rays, ring, col = _rays(azimuth)
    points = _wall(rays, 4.0)
    one_missing = col != 20
    tri = triangulate_rings(points[one_missing], ring[one_missing])
    kept_col = col[one_missing]
    assert np.ptp(kept_col[tri], axis=1).max() == 2  # a 2-step gap is joined (max_gap_steps 2.5)
    three_missing = (col < 20) | (col > 22)
    tri = triangulate_rings(points[three_missing], ring[three_missing])
    kept_col = col[three_missing]
    assert np.ptp(kept_col[tri], axis=1).max() == 1
    tight = triangulate_rings(points[one_missing], ring[one_missing], MeshOptions(max_gap_steps=1.5))
    assert np.ptp(col[one_missing][tight], axis=1).max() == 1


def test_ring_numbering_does_not_matter(rng: np.random.Generator) -> None:
    """Rings are ordered by elevation: laser ids in firing order, or any labels, give the same mesh."""
    azimuth = np.arange(-3.0, 3.0, 0.2)
    rays, ring, _ = _rays(azimuth)
    points = _wall(rays, 3.0) + rays * rng.normal(0.0, 0.01, len(rays))[:, None]
    reference = _edge_set(triangulate_rings(points, ring))
    laser_id = np.argsort(FIRING_ORDER_DEG)[ring]  # laser id of each ring
    np.testing.assert_array_equal(np.asarray(FIRING_ORDER_DEG)[laser_id], ELEVATIONS_DEG[ring])
    assert _edge_set(triangulate_rings(points, laser_id)) == reference
    labels = rng.permutation(1000)[:16] * 7
    order = rng.permutation(len(points))  # and any point order
    shuffled = triangulate_rings(points[order], labels[ring][order])
    assert _edge_set(order[shuffled]) == reference


def test_the_sweep_is_cut_at_the_seam() -> None:
    azimuth = np.arange(-180.0, 180.0, 0.4)
    rays, ring, _ = _rays(azimuth, ELEVATIONS_DEG[:3])
    points = rays * (3.0 / np.hypot(rays[:, 0], rays[:, 1]))[:, None]  # a round room around the sensor
    for seam_deg in (180.0, 90.0):
        tri = triangulate_rings(points, ring, seam_azimuth_rad=np.deg2rad(seam_deg))
        az = np.mod(np.rad2deg(np.arctan2(points[:, 1], points[:, 0])) - seam_deg, 360.0)
        assert np.ptp(az[tri], axis=1).max() < 1.0  # no triangle wraps around
        assert tri.shape[0] == 2 * 2 * (len(azimuth) - 1)


def test_vertex_normals_of_a_wall_face_the_sensor() -> None:
    rays, ring, _ = _rays(np.arange(-5.0, 5.0, 0.2))
    points = _wall(rays, 4.0)
    normals = vertex_normals(points, triangulate_rings(points, ring))
    np.testing.assert_allclose(normals, np.tile([-1.0, 0.0, 0.0], (len(points), 1)), atol=1e-9)
    lonely = vertex_normals(points, np.zeros((0, 3), np.intp))
    assert np.isnan(lonely).all()
    with pytest.raises(ValueError, match="triangle indices"):
        vertex_normals(points, [[0, 1, len(points)]])


def test_silhouettes_of_a_bar_in_front_of_a_wall() -> None:
    """A bar over rings 9-11 (3°-7°) and azimuths below 0 at 1.5 m, in front of a wall at 4 m."""
    azimuth = np.arange(-6.0, 6.0, 0.2)
    rays, ring, col = _rays(azimuth)
    on_bar = (ring >= 9) & (ring <= 11) & (azimuth[col] < -0.1)
    points = np.where(on_bar[:, None], _wall(rays, 1.5), _wall(rays, 4.0))
    image = RangeImage.from_points(points, ring)
    np.testing.assert_allclose(image.step_rad, np.deg2rad(0.2))
    np.testing.assert_allclose(image.ring_spacing_rad, np.deg2rad(2.0))
    tri = image.triangles()
    sil = find_silhouettes(image, vertex_normals(points, tri))
    real = sil.far >= 0
    assert on_bar[sil.near[real]].all() and not on_bar[sil.far[real]].any()
    across = real & (ring[sil.near] != ring[np.maximum(sil.far, 0)])
    along = real & ~across
    assert set(ring[sil.near[across]].tolist()) == {9, 11}
    assert set(ring[sil.far[across]].tolist()) == {8, 12}
    assert across.sum() == 2 * (azimuth < -0.1).sum()
    np.testing.assert_array_equal(np.sort(ring[sil.near[along]]), [9, 10, 11])  # the bar's end at 0°
    # every point of the bottom and top rings faces a virtual neighbour one ring spacing beyond
    virtual = ~real
    assert sorted(set(ring[sil.near[virtual]].tolist())) == [0, 15]
    elevation = np.rad2deg(np.arcsin(sil.far_unit[virtual, 2]))
    np.testing.assert_allclose(np.abs(elevation), 17.0, atol=1e-9)
    # strips join neighbours of one kind: along the bar's edges, up the bar's end, along the outer rings
    i, j = sil.strips.T
    same_ring = ring[sil.near[i]] == ring[sil.near[j]]
    np.testing.assert_array_equal(np.abs(col[sil.near[i]] - col[sil.near[j]])[same_ring], 1)
    np.testing.assert_array_equal(ring[sil.near[j]][~same_ring] - ring[sil.near[i]][~same_ring], 1)
    assert (~same_ring).sum() == 2  # 9 → 10 → 11 at the bar's end


def test_a_floor_seen_grazing_is_not_a_silhouette() -> None:
    """Far away, a floor's rings are too far apart to be joined, but the floor does not end there."""
    rays, ring, _ = _rays(np.arange(-5.0, 5.0, 0.2), ELEVATIONS_DEG[:8])  # all below the horizon
    points = rays * (-0.75 / rays[:, 2])[:, None]  # floor 0.75 m below the sensor
    image = RangeImage.from_points(points, ring)
    tri = image.triangles()
    assert set(ring[tri].ravel().tolist()) == {0, 1, 2}  # -15°, -13°, -11°: beyond, incidence > 80°
    sil = find_silhouettes(image, vertex_normals(points, tri))
    assert len(sil) > 0 and (sil.far < 0).all()  # only the virtual ones at the outermost rings


def test_mesh_options_refuse_a_grazing_limit() -> None:
    with pytest.raises(ValueError, match="max_incidence_deg"):
        MeshOptions(max_incidence_deg=90.0)


RNG_SEED = 77  # seeds the rng fixture of tests/conftest.py


def test_closed_form_eigenvectors_match_lapack(rng: np.random.Generator) -> None:
    q, _ = np.linalg.qr(rng.normal(size=(500, 3, 3)))
    values = np.sort(rng.uniform(1e-6, 1.0, (500, 3)), axis=1) * rng.uniform(1e-4, 1e4, (500, 1))
    values[:100, 0] *= 1e-4  # planar patches: one eigenvalue far below the others
    matrices = np.einsum("nij,nj,nkj->nik", q, values, q)
    got_values, got_vector = smallest_eigenvector(matrices)
    ref_values, ref_vectors = np.linalg.eigh(matrices)
    error = np.abs(got_values - ref_values) / values[:, 2:]  # relative to each matrix's scale
    assert error.max() < 1e-9
    separated = values[:, 1] > 1.01 * values[:, 0]
    alignment = np.abs(np.einsum("ij,ij->i", got_vector, ref_vectors[:, :, 0]))
    np.testing.assert_allclose(alignment[separated], 1.0, atol=1e-6)
    diagonal_values, diagonal_vector = smallest_eigenvector(np.diag([3.0, 1.0, 2.0])[None])
    np.testing.assert_allclose(diagonal_values, [[1.0, 2.0, 3.0]])
    np.testing.assert_allclose(np.abs(diagonal_vector), [[0.0, 1.0, 0.0]])
