"""End to end on ray-traced frames: the simulator's thermal renderer (Fresnel ε, one-bounce reflections,
supersampling, optics blur, 30 mK NETD, mono16 quantisation) views a heated aluminium plate with
duct-tape shapes while the camera swings from 0 to 70°; the stack is registered to the first view
with the known plate poses, then classified and corrected.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt
import pytest
from scipy.ndimage import binary_erosion

from thermomap.emissivity import (
    DIELECTRIC,
    METAL,
    UNKNOWN,
    FitOptions,
    classify_paper,
    correct_emissivity,
    fit_per_pixel,
    reference_pixels_in_frames,
    resample_to_reference,
    viewing_angles,
    viewing_angles_from_poses,
)
from thermomap.emissivity.viewing import plate_plane
from thermomap.radiometry import DEFAULT_CONSTANTS
from thermomap.sim.materials import BARE_ALUMINIUM, DUCT_TAPE, Material
from thermomap.sim.primitives import Box, Rectangle
from thermomap.sim.scene import Scene
from thermomap.sim.textures import Texture, disc_mask, rectangle_mask
from thermomap.sim.thermal import render_thermal
from thermomap.testing.emissivity_plate import pinhole

Array = npt.NDArray[np.float64]
BLACK = Material("black", n=1.0, k=0.0, lidar_reflectivity=0.5)
MATERIALS = (BLACK, BARE_ALUMINIUM, DUCT_TAPE)
I_WALL, I_ALU, I_TAPE = range(3)
T_PLATE_K, T_TAPE_K, T_WALL_K = 317.0, 316.0, 295.0
BORDER_PX = 2
N_VIEWS = 30


def _scene() -> Scene:
    texture = Texture(I_ALU, T_PLATE_K)
    texture = texture.overlay(disc_mask((0.28, 0.20), 0.125, 0.075), I_TAPE, T_TAPE_K)
    texture = texture.overlay(rectangle_mask((0.125, 0.40), (0.175, 0.65)), I_TAPE, T_TAPE_K)
    texture = texture.overlay(rectangle_mask((0.30, 0.525), (0.50, 0.575)), I_TAPE, T_TAPE_K)
    plate = Rectangle((0.56, 0.70), texture)  # the plate frame: origin top-left, x right, y down
    room_pose = np.eye(4)
    room_pose[:3, 3] = -5.0
    room = Box((10.0, 10.0, 10.0), Texture(I_WALL, T_WALL_K), room_pose)  # every reflection sees 295 K
    return Scene([room, plate], T_WALL_K, MATERIALS)


def _T_world_cam(angle_rad: float, distance_m: float = 1.4) -> Array:
    """Camera on an arc about the plate's vertical centre line, looking at the centre (from −z)."""
    centre = np.array([0.28, 0.35, 0.0])
    s, c = np.sin(angle_rad), np.cos(angle_rad)
    T = np.eye(4)
    T[:3, 0] = (c, 0.0, s)
    T[:3, 1] = (0.0, 1.0, 0.0)
    T[:3, 2] = (-s, 0.0, c)
    T[:3, 3] = centre - distance_m * T[:3, 2]
    return T


@pytest.fixture(scope="module")
def rendered() -> dict[str, object]:
    camera = pinhole(160, 120)
    scene = _scene()
    rng = np.random.default_rng(5)
    frames, poses, first = [], [], None
    for a in np.radians(np.linspace(0.0, 70.0, N_VIEWS)):
        T_world_cam = _T_world_cam(a)
        out = render_thermal(scene, camera, T_world_cam, DEFAULT_CONSTANTS, rng)
        frames.append(out.to_frame().temperature_k())  # what the camera publishes: mono16, 0.01 K
        poses.append(np.linalg.inv(T_world_cam))  # T_cam_plate (the plate frame is the world frame)
        first = first or out
    pixels = reference_pixels_in_frames(camera, poses)
    stack = resample_to_reference(np.stack(frames), pixels)
    theta = viewing_angles_from_poses(camera, poses)
    assert first is not None
    labels = np.full(first.material_id.shape, UNKNOWN, dtype=np.int8)
    labels[first.material_id == I_ALU] = METAL
    labels[first.material_id == I_TAPE] = DIELECTRIC
    return {
        "camera": camera,
        "poses": poses,
        "first": first,
        "stack": stack,
        "theta": theta,
        "labels": labels,
        "pixels": pixels,
    }


def _interior(labels: npt.NDArray[np.int8], label: int) -> npt.NDArray[np.bool_]:
    return np.asarray(binary_erosion(labels == label, iterations=BORDER_PX))


def test_viewing_angles_match_the_renderers_truth(rendered: dict[str, object]) -> None:
    first, camera, poses = rendered["first"], rendered["camera"], rendered["poses"]
    on_plate = first.hit_primitive == 1  # type: ignore[attr-defined]
    theta = viewing_angles(plate_plane(poses[0]), camera)  # type: ignore[index]
    np.testing.assert_allclose(theta[on_plate], first.viewing_angle_rad[on_plate], atol=1e-9)  # type: ignore[attr-defined]


@pytest.mark.parametrize(
    "options",
    [FitOptions(contact_sigma_k=1.0), FitOptions(ambient_k=T_WALL_K, ambient_sigma_k=0.002)],
    ids=["thermal-contact", "known-ambient"],
)
def test_rendered_plate_is_classified_and_corrected(rendered: dict[str, object], options: FitOptions) -> None:
    """Scored on pixels more than 2 px (reference view) from another material or the plate edge;
    views that bring a pixel within 2 px of a border are dropped by the fit; NaN counts as a miss."""
    stack, theta, labels = rendered["stack"], rendered["theta"], rendered["labels"]
    truth = rendered["first"].true_surface_k  # type: ignore[attr-defined]
    plate = labels != UNKNOWN  # type: ignore[operator]
    seen = plate & np.all(np.isfinite(stack), axis=0)  # type: ignore[call-overload]
    result = correct_emissivity(stack, theta, mask=seen, options=options, view_pixels=rendered["pixels"])
    metal, tape = _interior(labels, METAL) & seen, _interior(labels, DIELECTRIC) & seen  # type: ignore[arg-type]
    scored = metal | tape
    assert scored.sum() > 5000
    assert np.mean(result.labels[scored] == labels[scored]) >= 0.98  # type: ignore[index]
    assert np.mean(classify_paper(stack, theta)[scored] == labels[scored]) >= 0.98  # type: ignore[index, arg-type]
    metal_err = result.corrected_k[metal] - truth[metal]
    tape_err = result.corrected_k[tape] - truth[tape]
    assert np.mean(np.abs(metal_err) <= 2.0) >= 0.9
    assert np.mean(np.abs(tape_err) <= 0.5) >= 0.95
    assert result.noise_k < 0.03  # the NETD, smoothed a little by the optics and the resampling


def test_mixed_views_bias_the_fit_when_kept(rendered: dict[str, object]) -> None:
    """Without dropping the views where oblique foreshortening mixes tape and metal, the fit is biased."""
    stack, theta, labels = rendered["stack"], rendered["theta"], rendered["labels"]
    truth = rendered["first"].true_surface_k  # type: ignore[attr-defined]
    seen = (labels != UNKNOWN) & np.all(np.isfinite(stack), axis=0)  # type: ignore[operator, call-overload]
    options = FitOptions(ambient_k=T_WALL_K, ambient_sigma_k=0.002, max_iter=20)  # the bias shows at once
    kept = correct_emissivity(stack, theta, mask=seen, labels=labels, options=options)
    tape = _interior(labels, DIELECTRIC) & seen  # type: ignore[arg-type]
    assert kept.noise_k > 0.05  # mixed pixels do not follow the model
    assert np.mean(np.abs(kept.corrected_k[tape] - truth[tape]) <= 0.5) < 0.5


def test_per_pixel_baseline_on_the_rendered_plate(rendered: dict[str, object]) -> None:
    """The seed's per-pixel fit on the same stack, on every 4th pixel (it is slow): metal stays wrong."""
    stack, theta, labels = rendered["stack"], rendered["theta"], rendered["labels"]
    truth = rendered["first"].true_surface_k  # type: ignore[attr-defined]
    seen = (labels != UNKNOWN) & np.all(np.isfinite(stack), axis=0)  # type: ignore[operator, call-overload]
    sample = np.zeros_like(seen)
    sample[::4, ::4] = True
    metal = _interior(labels, METAL) & seen & sample  # type: ignore[arg-type]
    base = fit_per_pixel(stack, theta, labels, mask=metal, max_iter=30)
    assert np.mean(np.abs(base.temperature_k[metal] - truth[metal]) <= 2.0) < 0.5
