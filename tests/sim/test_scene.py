from __future__ import annotations

import numpy as np
import numpy.typing as npt
import pytest
from scipy.optimize import brentq
from scipy.spatial.transform import Rotation

from thermomap.geometry import Transform
from thermomap.radiometry import directional_emissivity
from thermomap.sim import raycast
from thermomap.sim.materials import (
    ALUMINIUM_PAINT,
    BARE_ALUMINIUM,
    DEFAULT_MATERIALS,
    DUCT_TAPE,
    FABRIC,
    PVC,
    SKIN,
    WALL_PAINT,
    Material,
    material_index,
)
from thermomap.sim.poses import check_pose
from thermomap.sim.primitives import Box, Cylinder, Disc, Group, Rectangle
from thermomap.sim.scene import Scene
from thermomap.sim.textures import Texture, disc_mask, polygon_mask, polyline_mask, rectangle_mask

Array = npt.NDArray[np.float64]


RNG_SEED = 7  # seeds the rng fixture of tests/conftest.py


def _pose(rng: np.random.Generator, spread_m: float = 1.0) -> Array:
    T = np.eye(4)
    T[:3, :3] = Rotation.random(random_state=rng).as_matrix()
    T[:3, 3] = rng.uniform(-spread_m, spread_m, 3)
    return T


def _rays_towards(rng: np.random.Generator, target: Array, n: int, spread_m: float) -> tuple[Array, Array]:
    """Rays from a shell around ``target`` aimed at points scattered around it."""
    origins = target + rng.normal(size=(n, 3)) * 3.0
    aims = target + rng.uniform(-spread_m, spread_m, (n, 3))
    return origins, aims - origins


def _plane_solve(origins: Array, dirs: Array, corner: Array, a: Array, b: Array) -> Array:
    """Solve o + t d = corner + s a + u b for (t, s, u), one 3x3 system per ray."""
    M = np.stack([dirs, -np.broadcast_to(a, dirs.shape), -np.broadcast_to(b, dirs.shape)], axis=2)
    solution = np.asarray(np.linalg.solve(M, (corner - origins)[:, :, None])[:, :, 0], dtype=np.float64)
    return solution


# ------------------------------------------------------------------------------------------- materials


def test_material_constants_have_the_documented_emissivities() -> None:
    for dielectric in (PVC, DUCT_TAPE, WALL_PAINT):
        assert 0.94 <= dielectric.normal_emissivity <= 0.96
    for body in (SKIN, FABRIC):
        assert 0.965 <= body.normal_emissivity <= 0.98
    assert 0.30 <= ALUMINIUM_PAINT.normal_emissivity <= 0.40
    assert 0.035 <= BARE_ALUMINIUM.normal_emissivity <= 0.045
    theta = np.radians([0.0, 45.0, 80.0, 88.0])
    np.testing.assert_allclose(BARE_ALUMINIUM.emissivity(theta), directional_emissivity(theta, 30.0, 45.0))
    # dielectric falls with angle, metal rises towards grazing
    assert PVC.emissivity(np.radians(75.0)) < PVC.normal_emissivity
    assert BARE_ALUMINIUM.emissivity(np.radians(85.0)) > 3 * BARE_ALUMINIUM.normal_emissivity
    assert len({m.name for m in DEFAULT_MATERIALS}) == len(DEFAULT_MATERIALS)
    assert DEFAULT_MATERIALS[material_index(DEFAULT_MATERIALS, "skin")] is SKIN
    with pytest.raises(KeyError, match="no material named"):
        material_index(DEFAULT_MATERIALS, "granite")
    with pytest.raises(ValueError, match="n > 0"):
        Material("bad", n=0.0, k=1.0, lidar_reflectivity=0.5)
    with pytest.raises(ValueError, match="lidar_reflectivity"):
        Material("bad", n=1.5, k=0.0, lidar_reflectivity=1.5)


# ---------------------------------------------------------------------------------------- intersections


def test_rectangle_hits_match_a_linear_solve(rng: np.random.Generator) -> None:
    T = _pose(rng)
    w, h = 0.8, 0.5
    rect = Rectangle((w, h), Texture(0, 300.0), T)
    centre = T[:3, 3] + T[:3, :3] @ [w / 2, h / 2, 0.0]
    o, d = _rays_towards(rng, centre, 2000, 0.4)
    hits = Scene([rect]).cast(o, d)
    d_unit = d / np.linalg.norm(d, axis=1, keepdims=True)
    t, s, u = _plane_solve(o, d_unit, T[:3, 3], T[:3, 0], T[:3, 1]).T
    expected = (t > 0) & (s >= 0) & (s <= w) & (u >= 0) & (u <= h)
    assert 0.2 < expected.mean() < 0.9  # both hits and misses are exercised
    np.testing.assert_array_equal(hits.hit, expected)
    np.testing.assert_allclose(hits.t[expected], t[expected], rtol=1e-10)
    np.testing.assert_allclose(hits.surface_coords[expected], np.column_stack([s, u])[expected], atol=1e-10)
    np.testing.assert_allclose(hits.point[expected], (o + t[:, None] * d_unit)[expected], atol=1e-10)
    # the normal is the plane's, turned towards the incoming ray
    n = hits.normal[expected]
    np.testing.assert_allclose(np.abs(n @ T[:3, 2]), 1.0, atol=1e-12)
    assert np.all(np.einsum("ij,ij->i", n, d_unit[expected]) < 0)
    assert np.all(hits.primitive_id[expected] == 0) and np.all(hits.primitive_id[~expected] == -1)
    assert np.all(np.isinf(hits.t[~expected])) and np.all(np.isnan(hits.point[~expected]))
    assert np.all(hits.temperature_k[expected] == 300.0) and np.all(hits.material_id[~expected] == -1)


def test_one_sided_rectangle_is_seen_from_its_side_only() -> None:
    front = Scene([Rectangle((1.0, 1.0), sides="+z")])
    back = Scene([Rectangle((1.0, 1.0), sides="-z")])
    down = np.array([[0.5, 0.5, 2.0]]), np.array([[0.0, 0.0, -1.0]])
    up = np.array([[0.5, 0.5, -2.0]]), np.array([[0.0, 0.0, 1.0]])
    assert front.cast(*down).hit[0] and not front.cast(*up).hit[0]
    assert back.cast(*up).hit[0] and not back.cast(*down).hit[0]


def test_disc_hits_match_a_linear_solve(rng: np.random.Generator) -> None:
    T = _pose(rng)
    disc = Disc(0.4, Texture(1, 310.0), T)
    o, d = _rays_towards(rng, T[:3, 3], 2000, 0.6)
    hits = Scene([disc]).cast(o, d)
    d_unit = d / np.linalg.norm(d, axis=1, keepdims=True)
    t, s, u = _plane_solve(o, d_unit, T[:3, 3], T[:3, 0], T[:3, 1]).T
    expected = (t > 0) & (s**2 + u**2 <= 0.16)
    assert 0.2 < expected.mean() < 0.9
    np.testing.assert_array_equal(hits.hit, expected)
    np.testing.assert_allclose(hits.t[expected], t[expected], rtol=1e-10)
    np.testing.assert_allclose(hits.surface_coords[expected], np.column_stack([s, u])[expected], atol=1e-10)


def _box_brute_force(o: Array, d: Array, size: Array, T: Array) -> tuple[Array, npt.NDArray[np.intp]]:
    """Nearest hit over the six faces, each solved as a rectangle."""
    R, c = T[:3, :3], T[:3, 3]
    best = np.full(len(o), np.inf)
    face = np.full(len(o), -1)
    for f in range(6):
        axis, upper = divmod(f, 2)
        a_ax, b_ax = (axis + 1) % 3, (axis + 2) % 3
        corner = c + R[:, axis] * (size[axis] if upper else 0.0)
        with np.errstate(all="ignore"):
            t, s, u = _plane_solve(o, d, corner, R[:, a_ax], R[:, b_ax]).T
        ok = (t > 0) & (s >= 0) & (s <= size[a_ax]) & (u >= 0) & (u <= size[b_ax]) & (t < best)
        best[ok] = t[ok]
        face[ok] = f
    return best, face


def test_box_hits_match_its_faces_from_outside_and_inside(rng: np.random.Generator) -> None:
    size = np.array([0.6, 1.1, 0.4])
    T = _pose(rng)
    textures = tuple(Texture(0, 290.0 + f) for f in range(6))
    box = Box(tuple(size), textures, T)
    centre = T[:3, 3] + T[:3, :3] @ (size / 2)
    o_out, d_out = _rays_towards(rng, centre, 1500, 0.9)
    inside = centre + (rng.uniform(-0.45, 0.45, (500, 3)) * size) @ T[:3, :3].T
    o = np.vstack([o_out, inside])
    d = np.vstack([d_out, rng.normal(size=(500, 3))])
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    hits = Scene([box]).cast(o, d)
    t_ref, face_ref = _box_brute_force(o, d, size, T)
    np.testing.assert_array_equal(hits.hit, np.isfinite(t_ref))
    assert np.all(hits.hit[1500:])  # from inside every ray leaves through a face
    m = hits.hit
    np.testing.assert_allclose(hits.t[m], t_ref[m], rtol=1e-10)
    np.testing.assert_array_equal(hits.face_id[m], face_ref[m])
    np.testing.assert_allclose(hits.temperature_k[m], 290.0 + face_ref[m])  # the face's own texture
    assert np.all(np.einsum("ij,ij->i", hits.normal[m], d[m]) < 0)


def test_cylinder_hits_match_a_root_search(rng: np.random.Generator) -> None:
    radius, height = 0.3, 1.2
    T = _pose(rng)
    cyl = Cylinder(radius, height, Texture(0, 305.0), T, cap_texture=Texture(1, 300.0))
    centre = T[:3, 3] + T[:3, 2] * height / 2
    o, d = _rays_towards(rng, centre, 250, 0.8)
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    hits = Scene([cyl]).cast(o, d)
    R, c = T[:3, :3], T[:3, 3]
    for i in range(len(o)):
        o_l, d_l = R.T @ (o[i] - c), R.T @ d[i]

        def side(t: float, o_l: Array = o_l, d_l: Array = d_l) -> float:
            p = o_l + t * d_l
            return float(p[0] ** 2 + p[1] ** 2 - radius**2)

        candidates = []
        grid = np.linspace(0.0, 12.0, 6001)
        p_grid = o_l + grid[:, None] * d_l
        values = p_grid[:, 0] ** 2 + p_grid[:, 1] ** 2 - radius**2
        for j in np.flatnonzero(np.sign(values[:-1]) != np.sign(values[1:])):
            t = brentq(side, grid[j], grid[j + 1], xtol=1e-14)
            if 0.0 <= (o_l + t * d_l)[2] <= height:
                candidates.append(t)
        for z_cap in (0.0, height):
            if d_l[2] != 0:
                t = (z_cap - o_l[2]) / d_l[2]
                p = o_l + t * d_l
                if t > 0 and p[0] ** 2 + p[1] ** 2 <= radius**2:
                    candidates.append(t)
        if candidates:
            assert hits.t[i] == pytest.approx(min(candidates), abs=1e-9)
        else:
            assert not hits.hit[i]
    m = hits.hit
    assert 0.2 < m.mean() < 0.95
    p_local = (hits.point[m] - c) @ R
    lateral = hits.face_id[m] == 0
    np.testing.assert_allclose(np.hypot(p_local[lateral, 0], p_local[lateral, 1]), radius, atol=1e-10)
    np.testing.assert_allclose(hits.temperature_k[m], np.where(lateral, 305.0, 300.0))
    # lateral surface coordinates: arc length and height
    s, t = hits.surface_coords[m][lateral].T
    np.testing.assert_allclose(t, p_local[lateral, 2], atol=1e-10)
    phi = np.mod(np.arctan2(p_local[lateral, 1], p_local[lateral, 0]), 2 * np.pi)
    np.testing.assert_allclose(s, radius * phi, atol=1e-10)


def test_nearest_hit_over_many_primitives_is_independent_of_packets(rng: np.random.Generator) -> None:
    prims = [
        Rectangle((1.0, 0.7), Texture(0, 300.0), _pose(rng)),
        Disc(0.5, Texture(1, 301.0), _pose(rng)),
        Box((0.5, 0.4, 0.3), Texture(2, 302.0), _pose(rng)),
        Cylinder(0.2, 0.9, Texture(3, 303.0), _pose(rng)),
        Rectangle((0.3, 2.0), Texture(4, 304.0), _pose(rng)),
    ]
    scene = Scene(prims, 290.0)
    o, d = _rays_towards(rng, np.zeros(3), 3000, 1.2)
    reference = scene.cast(o, d, packet_size=1)
    singles = np.stack([Scene([p]).cast(o, d).t for p in prims])
    np.testing.assert_allclose(reference.t, singles.min(axis=0), rtol=1e-12)
    hit = reference.hit
    np.testing.assert_array_equal(reference.primitive_id[hit], np.argmin(singles, axis=0)[hit])
    np.testing.assert_allclose(reference.temperature_k[hit], 300.0 + reference.primitive_id[hit])
    order = np.argsort(np.arctan2(d[:, 1], d[:, 0]))  # coherent and incoherent orders, several packet sizes
    for size in (7, 64, 256, 100000):
        for perm in (np.arange(len(o)), order):
            hits = scene.cast(o[perm], d[perm], packet_size=size)
            # packets vectorise differently: equal to rounding, not bit for bit
            np.testing.assert_allclose(hits.t, reference.t[perm], rtol=1e-12)
            np.testing.assert_array_equal(hits.primitive_id, reference.primitive_id[perm])
    shared = scene.cast(np.array([0.3, -2.5, 0.4]), d, packet_size=128)
    separate = scene.cast(np.tile([0.3, -2.5, 0.4], (len(d), 1)), d, packet_size=1)
    np.testing.assert_allclose(shared.t, separate.t, rtol=1e-12)


# ------------------------------------------------------------------------------------- textures and poses


def test_checkerboard_texture_layout() -> None:
    tex = Texture.checkerboard(
        (7, 9), 0.06, (0.10, 0.08), pattern_material=3, base_material=0, temperature_k=315.0
    )
    s = np.array(
        [0.07, 0.13, 0.07, 0.10 + 5 * 0.06 + 0.03, 0.10 + 6 * 0.06 + 0.03, 0.02, 0.10 + 7 * 0.06 + 0.01, 0.13]
    )
    t = np.array([0.05, 0.05, 0.11, 0.05, 0.05, 0.05, 0.05, 0.11])
    # square (0, 0), outside the first inner corner, is painted; squares alternate; off the board: base
    np.testing.assert_array_equal(tex.material_at(s, t), [3, 0, 0, 3, 0, 0, 0, 3])
    np.testing.assert_array_equal(tex.temperature_at(s, t), np.full(8, 315.0))
    with pytest.raises(ValueError, match="inner_corners"):
        Texture.checkerboard((0, 9), 0.06, (0.1, 0.1), 3, 0, 300.0)


def test_circle_grid_gradient_and_overlays() -> None:
    grid = Texture.circle_grid(
        (4, 4), 0.08, 0.04, (0.14, 0.14), pattern_material=3, base_material=0, temperature_k=320.0
    )
    s = np.array([0.14, 0.14 + 0.019, 0.14 + 0.021, 0.14 + 3 * 0.08, 0.14 + 4 * 0.08, 0.18])
    t = np.full(6, 0.14)
    np.testing.assert_array_equal(grid.material_at(s, t), [3, 3, 0, 3, 0, 0])
    ramp = Texture.gradient(2, 330.0, 300.0, length_m=0.5, along=1, offset_m=0.1)
    np.testing.assert_allclose(
        ramp.temperature_at(np.zeros(4), np.array([0.0, 0.1, 0.35, 0.9])), [330, 330, 315, 300]
    )
    base = Texture(4, 317.0)
    triangle = [(0.1, 0.1), (0.5, 0.1), (0.3, 0.45)]
    taped = base.overlay(polyline_mask(triangle, 0.04), material=1)
    pts_s = np.array([0.3, 0.3, 0.3, 0.2, 0.9, 0.13])
    pts_t = np.array([0.11, 0.25, 0.43, 0.275, 0.9, 0.3])
    np.testing.assert_array_equal(taped.material_at(pts_s, pts_t), [1, 4, 1, 1, 4, 4])
    inside = polygon_mask(triangle)(pts_s, pts_t)
    np.testing.assert_array_equal(inside, [True, True, True, True, False, False])
    hot = base.overlay(disc_mask((0.5, 0.5), 0.1, inner_radius_m=0.05), material=5, temperature_k=350.0)
    np.testing.assert_allclose(
        hot.temperature_at(np.array([0.5, 0.58, 0.7]), np.full(3, 0.5)), [317, 350, 317]
    )
    np.testing.assert_array_equal(
        rectangle_mask((0, 0), (1, 2))(np.array([0.5, 1.5]), np.array([1.0, 1.0])), [1, 0]
    )


def test_group_poses_compose(rng: np.random.Generator) -> None:
    plate = Rectangle((0.5, 0.7), Texture(0, 300.0), _pose(rng, 0.3))
    stand = Cylinder(0.05, 1.0, Texture(1, 295.0), _pose(rng, 0.3))
    T_world_group = _pose(rng)
    group = Group((plate, Group((stand,), np.eye(4))), T_world_group)
    composed = Scene([plate.placed(T_world_group @ plate.pose), stand.moved(T_world_group)])
    o, d = _rays_towards(rng, T_world_group[:3, 3], 2000, 0.6)
    a, b = Scene([group]).cast(o, d), composed.cast(o, d)
    assert a.hit.mean() > 0.1
    np.testing.assert_allclose(a.t, b.t, rtol=1e-12)
    np.testing.assert_array_equal(a.primitive_id, b.primitive_id)
    moved = group.placed(np.eye(4))
    assert np.allclose(Scene([moved]).primitives[0].pose, plate.pose)
    np.testing.assert_allclose(check_pose(Transform.from_matrix(T_world_group)), T_world_group, atol=1e-15)


def test_validation_errors() -> None:
    with pytest.raises(ValueError, match=r"\(4, 4\)"):
        check_pose(np.eye(3))
    skewed = np.eye(4)
    skewed[0, 1] = 0.1
    with pytest.raises(ValueError, match="orthonormal"):
        Rectangle((1.0, 1.0), pose=skewed)
    with pytest.raises(ValueError, match="positive length"):
        Cylinder(-0.1, 1.0)
    with pytest.raises(ValueError, match="1 or 6 textures"):
        Box((1.0, 1.0, 1.0), (Texture(), Texture()))
    with pytest.raises(ValueError, match="sides"):
        Disc(1.0, sides="top")  # type: ignore[arg-type]
    scene = Scene([Rectangle((1.0, 1.0), Texture(99, 300.0))])
    with pytest.raises(ValueError, match="directions must have shape"):
        scene.cast(np.zeros(3), np.zeros((4, 2)))
    with pytest.raises(ValueError, match="origins must have shape"):
        scene.cast(np.zeros((2, 3)), np.ones((4, 3)))
    with pytest.raises(ValueError, match="non-zero"):
        scene.cast(np.zeros(3), np.zeros((1, 3)))
    with pytest.raises(ValueError, match="material index out of range"):
        scene.cast(np.array([0.5, 0.5, 1.0]), np.array([[0.0, 0.0, -1.0]]))
    with pytest.raises(TypeError, match="primitives or groups"):
        Scene([np.eye(4)])  # type: ignore[list-item]


def test_rays_from_inside_a_room_of_rectangles_match_brute_force(rng: np.random.Generator) -> None:
    # six walls as separate rectangles (as scenarios build rooms): packet culling by bounding spheres
    # and by plane side must never drop a wall a ray can reach
    lo, size = np.array([-2.0, -1.5, 0.0]), np.array([5.0, 3.0, 2.5])
    ex, ey, ez = np.eye(3)
    walls = [
        (lo, ex, ey, (size[0], size[1])),
        (lo + size[2] * ez, ex, ey, (size[0], size[1])),
        (lo, ey, ez, (size[1], size[2])),
        (lo + size[0] * ex, ey, ez, (size[1], size[2])),
        (lo, ex, ez, (size[0], size[2])),
        (lo + size[1] * ey, ex, ez, (size[0], size[2])),
    ]
    scene = Scene(
        [Rectangle.from_corner(c, a, b, s, Texture(0, 290.0 + i)) for i, (c, a, b, s) in enumerate(walls)]
    )
    # coherent bundles: rays from a few points near the walls, fanning out in narrow cones
    starts = lo + rng.uniform(0.02, 0.98, (40, 3)) * size
    axes = rng.normal(size=(40, 3))
    o = np.repeat(starts, 64, axis=0) + rng.normal(scale=0.01, size=(2560, 3))
    d = np.repeat(axes, 64, axis=0) / np.linalg.norm(np.repeat(axes, 64, axis=0), axis=1, keepdims=True)
    d += rng.normal(scale=0.05, size=d.shape)
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    best = np.full(len(o), np.inf)
    for c, a, b, (w, h) in walls:
        t, s, u = _plane_solve(o, d, np.asarray(c), a, b).T
        ok = (t > 0) & (s >= 0) & (s <= w) & (u >= 0) & (u <= h)
        best = np.where(ok & (t < best), t, best)
    assert np.all(np.isfinite(best))
    for packet_size in (16, 64, 256):
        hits = scene.cast(o, d, packet_size=packet_size)
        np.testing.assert_allclose(hits.t, best, rtol=1e-10)


def test_packet_culling_never_drops_a_packet_with_a_hit(rng: np.random.Generator) -> None:
    for _ in range(20):
        origins = rng.normal(size=3)[:, None] * 3 + rng.normal(size=(3, 1024)) * rng.uniform(0.0, 0.5)
        axis = rng.normal(size=3)
        d = axis[:, None] / np.linalg.norm(axis) + rng.normal(size=(3, 1024)) * rng.uniform(0.001, 0.6)
        d /= np.linalg.norm(d, axis=0)
        bounds = raycast.packet_bounds(origins, d, 32)
        centres = rng.normal(size=(30, 3)) * 3
        radii = rng.uniform(0.05, 1.0, 30)
        near = raycast.packets_near_spheres(bounds, centres, radii, np.arange(30))
        # exact ray-sphere test of every ray
        rel = centres[:, :, None] - origins[None, :, :]  # (K, 3, N)
        along = np.einsum("kjn,jn->kn", rel, d)
        closest2 = np.einsum("kjn,kjn->kn", rel, rel) - along**2
        inside = np.einsum("kjn,kjn->kn", rel, rel) <= radii[:, None] ** 2
        hit = inside | ((closest2 <= radii[:, None] ** 2) & (along > 0))
        hit_packets = hit.reshape(30, -1, 32).any(axis=2).T  # (P, K)
        assert not np.any(hit_packets & ~near)
        normals = rng.normal(size=(10, 3))
        normals /= np.linalg.norm(normals, axis=1, keepdims=True)
        points = rng.normal(size=(10, 3)) * 3
        crossing = raycast.packets_crossing_planes(bounds, normals, points)
        side = normals @ origins - np.einsum("gj,gj->g", points, normals)[:, None]  # (G, N)
        speed = normals @ d
        reaches = (-side / np.where(speed == 0, np.nan, speed)) > 0  # t > 0 at the plane
        reach_packets = reaches.reshape(10, -1, 32).any(axis=2).T
        assert not np.any(reach_packets & ~crossing)
        assert near.mean() < 1.0 or crossing.mean() < 1.0  # the culling does prune something
