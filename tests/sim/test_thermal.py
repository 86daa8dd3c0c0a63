from __future__ import annotations

import cv2
import numpy as np
import numpy.typing as npt
import pytest
from scipy.ndimage import binary_erosion

from thermomap.camera import PinholeCamera
from thermomap.camera.intrinsics import Intrinsics
from thermomap.radiometry import (
    DEFAULT_CONSTANTS,
    apparent_temperature,
    directional_emissivity,
    signal_from_temperature,
    temperature_from_signal,
)
from thermomap.sim.materials import ALUMINIUM_PAINT, BARE_ALUMINIUM, PVC, Material
from thermomap.sim.primitives import Box, Cylinder, Disc, Rectangle
from thermomap.sim.scene import Scene
from thermomap.sim.textures import Texture
from thermomap.sim.thermal import render_thermal, sample_offsets, shade_rays

Array = npt.NDArray[np.float64]
BLACK = Material("black", n=1.0, k=0.0, lidar_reflectivity=0.5)  # n = 1: no reflection, ε = 1 at every angle
MATERIALS = (BLACK, PVC, ALUMINIUM_PAINT, BARE_ALUMINIUM)
I_BLACK, I_PVC, I_PAINT, I_ALU = range(4)


RNG_SEED = 31  # seeds the rng fixture of tests/conftest.py


def _camera(width: int = 160, height: int = 120, f: float = 200.0) -> PinholeCamera:
    K = np.array([[f, 0.0, (width - 1) / 2], [0.0, f, (height - 1) / 2], [0.0, 0.0, 1.0]])
    return PinholeCamera(Intrinsics("pinhole", K, np.zeros(5), width, height))


def _look_at(
    position: npt.ArrayLike, target: npt.ArrayLike, up: tuple[float, float, float] = (0.0, 0.0, 1.0)
) -> Array:
    """T_world_cam of an optical frame (x right, y down, z forward) at ``position`` looking at ``target``."""
    p = np.asarray(position, dtype=np.float64)
    z = np.asarray(target, dtype=np.float64) - p
    z /= np.linalg.norm(z)
    x = np.cross(z, up)
    x /= np.linalg.norm(x)
    T = np.eye(4)
    T[:3, :3] = np.column_stack([x, np.cross(z, x), z])
    T[:3, 3] = p
    return T


def _room(temperature_k: float, size: float = 10.0) -> Box:
    """A closed black room centred on the origin (every reflected ray meets it)."""
    pose = np.eye(4)
    pose[:3, 3] = -size / 2
    return Box((size, size, size), Texture(I_BLACK, temperature_k), pose)


def _floor_plate(material: int, temperature_k: float, size: float = 3.0) -> Rectangle:
    """A horizontal square plate centred on the origin in the plane z = 0."""
    return Rectangle.from_corner(
        (-size / 2, -size / 2, 0.0), (1, 0, 0), (0, 1, 0), (size, size), Texture(material, temperature_k)
    )


def test_black_plate_shows_its_temperature(rng: np.random.Generator) -> None:
    scene = Scene([_room(293.0), _floor_plate(I_BLACK, 311.5)], 293.0, MATERIALS)
    T = _look_at((0.0, -1.0, 1.5), (0.0, 0.0, 0.0))
    out = render_thermal(scene, _camera(), T, DEFAULT_CONSTANTS, rng)
    on_plate = out.hit_primitive == 1
    assert on_plate.mean() > 0.9
    interior = on_plate.copy()
    interior[:3], interior[-3:], interior[:, :3], interior[:, -3:] = False, False, False, False
    np.testing.assert_allclose(out.apparent_k[interior], 311.5, atol=1e-9)
    np.testing.assert_allclose(out.emissivity[on_plate], 1.0, atol=1e-15)
    np.testing.assert_allclose(out.true_surface_k[on_plate], 311.5)
    residual = out.noisy_k[interior] - 311.5
    assert abs(residual.mean()) < 0.002 and residual.std() == pytest.approx(0.03, rel=0.05)
    assert out.counts.dtype == np.uint16
    np.testing.assert_array_equal(out.counts, np.rint(out.noisy_k / 0.01).astype(np.uint16))
    frame = out.to_frame(stamp_ns=17, frame_id="thermal")
    assert frame.encoding == "mono16" and frame.stamp_ns == 17
    assert np.max(np.abs(frame.temperature_k() - out.noisy_k)) <= 0.005 + 1e-9


@pytest.mark.parametrize("material", [I_PVC, I_PAINT, I_ALU])
def test_grey_plate_follows_the_two_source_formula(material: int, rng: np.random.Generator) -> None:
    T_plate, T_walls, T_ambient = 317.0, 295.0, 280.0
    scene = Scene([_room(T_walls), _floor_plate(material, T_plate)], T_ambient, MATERIALS)
    T = _look_at((0.0, -2.5, 1.2), (0.0, 0.0, 0.0))
    out = render_thermal(scene, _camera(), T, DEFAULT_CONSTANTS, rng, blur_sigma_px=0.0, netd_k=0.0)
    on_plate = out.hit_primitive == 1
    assert on_plate.sum() > 5000
    # the pixel-centre ray sees the plate at its viewing angle; its emissivity is Fresnel's
    m = MATERIALS[material]
    eps = directional_emissivity(out.viewing_angle_rad[on_plate], m.n, m.k)
    np.testing.assert_allclose(out.emissivity[on_plate], eps, rtol=1e-12)
    # The mirror direction sees the walls (not the ambient); the diffuse part of the reflection
    # (1 - specularity) is the ambient.
    S = signal_from_temperature
    S_refl = m.specularity * S(T_walls) + (1.0 - m.specularity) * S(T_ambient)
    expected = temperature_from_signal(eps * S(T_plate) + (1.0 - eps) * S_refl)
    # single-sample pixels are exact; supersampled ones inside the plate average a smooth field
    exact = ~out.supersampled[on_plate]
    assert exact.mean() > 0.5
    np.testing.assert_allclose(out.apparent_k[on_plate][exact], expected[exact], atol=1e-9)
    inside = binary_erosion(on_plate, iterations=2)[on_plate]
    np.testing.assert_allclose(out.apparent_k[on_plate][inside], expected[inside], atol=2e-4)
    np.testing.assert_allclose(out.reflected_k[on_plate], temperature_from_signal(S_refl), atol=1e-9)
    angles = np.degrees(out.viewing_angle_rad[on_plate])
    assert angles.min() < 50 and angles.max() > 70  # a range of angles, so the angular law is exercised
    no_reflections = render_thermal(
        scene, _camera(), T, DEFAULT_CONSTANTS, rng, blur_sigma_px=0.0, netd_k=0.0, reflections=False
    )
    np.testing.assert_allclose(
        no_reflections.apparent_k[on_plate][inside],
        apparent_temperature(T_plate, T_ambient, eps)[inside],
        atol=2e-4,
    )


def test_reflection_of_a_hot_object_appears_at_the_mirror_image(rng: np.random.Generator) -> None:
    hot_centre = np.array([0.0, 0.4, 0.6])
    hot = Disc(0.05, Texture(I_BLACK, 350.0), np.eye(4))
    hot = hot.moved(
        _look_at(hot_centre, hot_centre - np.array([0.0, 0.0, 1.0]), up=(0.0, 1.0, 0.0))
    )  # facing the plate
    scene = Scene([_room(295.0), _floor_plate(I_ALU, 317.0), hot], 295.0, MATERIALS)
    camera = _camera(320, 240, 400.0)
    T = _look_at((0.0, -1.2, 0.9), (0.0, 0.2, 0.0))
    out = render_thermal(scene, camera, T, DEFAULT_CONSTANTS, rng, netd_k=0.0)
    # the virtual image of the disc centre below the mirror plane z = 0
    virtual = hot_centre * [1.0, 1.0, -1.0]
    p_cam = (virtual - T[:3, 3]) @ T[:3, :3]
    uv_expected, valid = camera.project(p_cam[None, :])
    assert valid[0]
    on_plate = out.hit_primitive == 1
    assert out.hit_primitive[round(float(uv_expected[0, 1])), round(float(uv_expected[0, 0]))] == 1
    reflected_disc = on_plate & (out.reflected_k > 340.0)
    assert reflected_disc.sum() > 20
    rows, cols = np.nonzero(reflected_disc)
    centroid = np.array([cols.mean(), rows.mean()])
    assert np.linalg.norm(centroid - uv_expected[0]) < 1.0
    # black disc: no second bounce; the diffuse part of the aluminium's reflection is the ambient
    spec = BARE_ALUMINIUM.specularity
    mixed = spec * signal_from_temperature(350.0) + (1 - spec) * signal_from_temperature(295.0)
    np.testing.assert_allclose(out.reflected_k[reflected_disc], temperature_from_signal(mixed), atol=1e-9)
    # the reflection makes the aluminium look much hotter there than elsewhere on the plate
    elsewhere = on_plate & (out.reflected_k < 300.0)
    assert np.median(out.apparent_k[reflected_disc]) > np.median(out.apparent_k[elsewhere]) + 10.0


def test_netd_noise_statistics(rng: np.random.Generator) -> None:
    scene = Scene([_room(293.0), _floor_plate(I_PVC, 305.0)], 293.0, MATERIALS)
    T = _look_at((0.0, -1.0, 1.5), (0.0, 0.0, 0.0))
    a = render_thermal(scene, _camera(), T, DEFAULT_CONSTANTS, np.random.default_rng(1))
    b = render_thermal(scene, _camera(), T, DEFAULT_CONSTANTS, np.random.default_rng(2))
    np.testing.assert_array_equal(a.apparent_k, b.apparent_k)
    diff = a.noisy_k - b.noisy_k
    assert diff.std() == pytest.approx(np.sqrt(2) * 0.03, rel=0.03)
    assert abs(diff.mean()) < 0.002
    c = render_thermal(scene, _camera(), T, DEFAULT_CONSTANTS, rng, netd_k=0.1)
    assert (c.noisy_k - c.apparent_k).std() == pytest.approx(0.1, rel=0.03)


def test_sample_pattern_is_stratified_n_rooks() -> None:
    for n in (1, 2, 3, 4):
        offsets = sample_offsets(n)
        assert offsets.shape == (n * n, 2)
        np.testing.assert_allclose(offsets.mean(axis=0), 0.0, atol=1e-15)
        for axis in (0, 1):
            fine = np.floor((offsets[:, axis] + 0.5) * n * n).astype(int)
            assert sorted(fine) == list(range(n * n))  # one sample per fine row and per fine column
        cells = {(int(np.floor((du + 0.5) * n)), int(np.floor((dv + 0.5) * n))) for du, dv in offsets}
        assert len(cells) == n * n
    assert any(np.all(sample_offsets(3) == 0.0, axis=1))  # odd patterns contain the pixel centre


def test_edge_coverage_is_resolved_to_a_ninth_of_a_pixel(rng: np.random.Generator) -> None:
    # A hot black half-plane x >= x_edge seen straight down: a vertical edge in the image.
    camera = _camera(64, 48, 100.0)
    T = _look_at((0.0, 0.0, 1.0), (0.0, 0.0, 0.0), up=(0.0, 1.0, 0.0))
    S_cold = signal_from_temperature(290.0)
    S_hot = signal_from_temperature(330.0)
    for u_edge in (31.5 + 0.13, 31.5 + 0.5, 31.5 + 0.81, 30.0 + 0.07):
        # pixel u -> world x = (u - cx) / f at unit distance; the camera's x axis is world x
        x_edge = (u_edge - camera.intrinsics.cx) / 100.0
        plate = Rectangle.from_corner(
            (x_edge, -2.0, 0.0), (1, 0, 0), (0, 1, 0), (4.0, 4.0), Texture(I_BLACK, 330.0)
        )
        scene = Scene([_room(290.0), plate], 290.0, MATERIALS)
        out = render_thermal(scene, camera, T, DEFAULT_CONSTANTS, rng, blur_sigma_px=0.0, netd_k=0.0)
        assert np.allclose(T[:3, 0], [1.0, 0.0, 0.0])
        u = int(np.floor(u_edge + 0.5))  # the pixel whose footprint [u - 0.5, u + 0.5) holds the edge
        coverage = u + 0.5 - u_edge
        S = signal_from_temperature(out.apparent_k[10:38, u])
        estimated = (S - S_cold) / (S_hot - S_cold)
        assert np.all(np.abs(estimated - coverage) <= 1.0 / 18.0 + 1e-9)
        assert np.all(out.supersampled[10:38, u])


def test_adaptive_sampling_matches_full_supersampling(rng: np.random.Generator) -> None:
    plate = Rectangle.from_corner(
        (-0.3, -0.2, 0.0),
        (1, 0, 0),
        (0, 1, 0),
        (0.6, 0.5),
        Texture.checkerboard((5, 4), 0.08, (0.1, 0.09), I_PAINT, I_PVC, 318.0),
    )
    can = Cylinder(0.06, 0.25, Texture(I_ALU, 340.0), np.eye(4)).moved(
        np.array([[1, 0, 0, 0.15], [0, 1, 0, 0.35], [0, 0, 1, 0.0], [0, 0, 0, 1.0]])
    )
    hot = Box(
        (0.1, 0.1, 0.2),
        Texture(I_BLACK, 345.0),
        np.array([[1, 0, 0, -0.3], [0, 1, 0, 0.35], [0, 0, 1, 0.0], [0, 0, 0, 1.0]]),
    )
    scene = Scene([_room(296.0), _floor_plate(I_ALU, 312.0), plate, can, hot], 296.0, MATERIALS)
    T = _look_at((0.0, -0.8, 0.7), (0.0, 0.1, 0.0))
    full = render_thermal(
        scene, _camera(), T, DEFAULT_CONSTANTS, rng, adaptive=False, blur_sigma_px=0.0, netd_k=0.0
    )
    fast = render_thermal(
        scene, _camera(), T, DEFAULT_CONSTANTS, rng, adaptive=True, blur_sigma_px=0.0, netd_k=0.0
    )
    assert 0.05 < fast.supersampled.mean() < 0.8
    assert np.max(np.abs(full.apparent_k - fast.apparent_k)) < 2e-3
    single = render_thermal(
        scene, _camera(), T, DEFAULT_CONSTANTS, rng, supersample=1, blur_sigma_px=0.0, netd_k=0.0
    )
    assert np.max(np.abs(full.apparent_k - single.apparent_k)) > 1.0  # aliasing is real, and removed


def test_checkerboard_corners_are_detected_where_they_project(rng: np.random.Generator) -> None:
    # FLIR A655sc-like camera, the DESIGN target: 7x9 inner corners, 6 cm squares, painted on heated PVC.
    width, height, f = 640, 480, 800.0
    K = np.array([[f, 0.0, 319.2], [0.0, f, 241.7], [0.0, 0.0, 1.0]])
    camera = PinholeCamera(Intrinsics("pinhole", K, np.zeros(5), width, height))
    cols, rows, square = 7, 9, 0.06
    origin = np.array([0.10, 0.08])
    texture = Texture.checkerboard((cols, rows), square, (0.10, 0.08), I_PAINT, I_PVC, 318.0)
    # plate frame: x right, y down, z into the plate; tilted about two axes, 1.7 m away
    c, s = np.cos(np.radians(25.0)), np.sin(np.radians(25.0))
    tilt = np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]]) @ np.array(
        [[1.0, 0.0, 0.0], [0.0, np.cos(0.3), -np.sin(0.3)], [0.0, np.sin(0.3), np.cos(0.3)]]
    )
    T_cam_plate = np.eye(4)
    T_cam_plate[:3, :3] = tilt
    T_cam_plate[:3, 3] = [-0.25, -0.33, 1.7]
    T_world_cam = _look_at((0.0, -3.0, 1.4), (0.0, 0.0, 1.4))
    plate = Rectangle((0.56, 0.70), texture, T_world_cam @ T_cam_plate)
    scene = Scene([_room(294.0), plate], 294.0, MATERIALS)
    out = render_thermal(scene, camera, T_world_cam, DEFAULT_CONSTANTS, rng)
    # SB on the normalised 8-bit image, upsampled 2x (its ~0.5 px corner jumps on 10-30 px squares
    # vanish then), refined by cornerSubPix on the float kelvin image
    lo, hi = np.percentile(out.noisy_k, [1.0, 99.0])
    img8 = np.clip((out.noisy_k - lo) / (hi - lo) * 255.0, 0, 255).astype(np.uint8)
    up = cv2.resize(img8, None, fx=2, fy=2, interpolation=cv2.INTER_CUBIC)
    flags = cv2.CALIB_CB_NORMALIZE_IMAGE | cv2.CALIB_CB_EXHAUSTIVE | cv2.CALIB_CB_ACCURACY
    found, corners = cv2.findChessboardCornersSB(up, (cols, rows), flags=flags)
    assert found
    coarse = (corners.reshape(-1, 2).astype(np.float64) + 0.5) / 2.0 - 0.5  # back to original pixels
    criteria = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 50, 1e-4)
    refined = cv2.cornerSubPix(
        out.noisy_k.astype(np.float32),
        coarse.astype(np.float32).reshape(-1, 1, 2),
        (4, 4),
        (-1, -1),
        criteria,
    )
    i, j = np.meshgrid(np.arange(cols), np.arange(rows))
    board = np.column_stack(
        [origin[0] + square * i.ravel(), origin[1] + square * j.ravel(), np.zeros(i.size)]
    )
    truth, valid = camera.project(board @ tilt.T + T_cam_plate[:3, 3])
    assert valid.all()
    for detected, max_mean_px, max_px in (
        (coarse, 0.15, 0.6),
        (refined.reshape(-1, 2).astype(np.float64), 0.15, 0.3),
    ):
        dist = np.linalg.norm(detected[:, None, :] - truth[None, :, :], axis=2)
        nearest = np.argmin(dist, axis=1)
        assert len(set(nearest.tolist())) == cols * rows  # one detection per true corner
        errors = dist[np.arange(len(detected)), nearest]
        assert errors.mean() < max_mean_px and errors.max() < max_px, (errors.mean(), errors.max())


def test_render_validation(rng: np.random.Generator) -> None:
    scene = Scene([_room(293.0)], 293.0, MATERIALS)
    T = np.eye(4)
    with pytest.raises(ValueError, match="image size"):
        render_thermal(scene, _camera(0, 0), T, DEFAULT_CONSTANTS, rng)
    with pytest.raises(ValueError, match=">= 0"):
        render_thermal(scene, _camera(), T, DEFAULT_CONSTANTS, rng, netd_k=-1.0)
    with pytest.raises(ValueError, match="T_world_cam"):
        render_thermal(scene, _camera(), np.eye(3), DEFAULT_CONSTANTS, rng)
    with pytest.raises(ValueError, match="supersample"):
        render_thermal(scene, _camera(), T, DEFAULT_CONSTANTS, rng, supersample=0)
    # inside a uniform black room every pixel reads the room temperature
    out = render_thermal(scene, _camera(), T, DEFAULT_CONSTANTS, rng, netd_k=0.0)
    np.testing.assert_allclose(out.apparent_k, 293.0, atol=1e-9)
    np.testing.assert_allclose(temperature_from_signal(signal_from_temperature(out.apparent_k)), 293.0)


def test_shade_rays_is_the_per_sample_model() -> None:
    plate = _floor_plate(I_PAINT, 320.0, size=9.0)
    scene = Scene([_room(300.0), plate], 270.0, MATERIALS)
    theta = np.radians([0.0, 30.0, 60.0, 75.0])
    directions = np.column_stack([np.sin(theta), np.zeros(4), -np.cos(theta)])
    signal, hits = shade_rays(scene, np.array([0.0, 0.0, 1.0]), directions)
    assert np.all(hits.primitive_id == 1)
    eps = directional_emissivity(theta, ALUMINIUM_PAINT.n, ALUMINIUM_PAINT.k)
    spec = ALUMINIUM_PAINT.specularity
    S_refl = spec * signal_from_temperature(300.0) + (1 - spec) * signal_from_temperature(270.0)
    expected = eps * signal_from_temperature(320.0) + (1 - eps) * S_refl
    np.testing.assert_allclose(signal, expected, rtol=1e-12)
    ambient_only, _ = shade_rays(scene, np.array([0.0, 0.0, 1.0]), directions, reflections=False)
    expected = eps * signal_from_temperature(320.0) + (1 - eps) * signal_from_temperature(270.0)
    np.testing.assert_allclose(ambient_only, expected, rtol=1e-12)
    bad = Scene([Rectangle((1.0, 1.0), Texture(I_BLACK, lambda s, t: s - 0.5))], 290.0, MATERIALS)
    with pytest.raises(ValueError, match="positive kelvin"):
        shade_rays(bad, np.array([0.5, 0.5, 1.0]), np.array([[0.0, 0.0, -1.0], [0.1, 0.0, -1.0]]))
