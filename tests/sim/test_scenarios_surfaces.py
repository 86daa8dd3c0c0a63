"""The scene, reflection and emissivity scenarios: their truth against independent checks."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest

from thermomap.camera import camera_from_intrinsics
from thermomap.geometry import Transform
from thermomap.io.bags import BagReader
from thermomap.radiometry import apparent_temperature, directional_emissivity
from thermomap.sim.materials import BARE_ALUMINIUM
from thermomap.sim.recording import write_recording
from thermomap.sim.rig import Rig
from thermomap.sim.scenarios import SceneOptions, SurfaceOptions, simulate_scene, simulate_surfaces
from thermomap.sim.scenarios.common import Room
from thermomap.sim.scenarios.scene import scene_primitives
from thermomap.sim.scene import Scene
from thermomap.sim.thermal import render_thermal
from thermomap.topics import DEFAULT_CLOUD_TOPIC as CLOUD_TOPIC
from thermomap.topics import DEFAULT_IMAGE_TOPIC as IMAGE_TOPIC


@pytest.fixture(scope="module")
def scene_rec() -> Any:
    return simulate_scene(SceneOptions(stops=2, hold_s=0.3, move_s=0.4), seed=2)


def test_scene_visibility_truth_agrees_with_an_independent_depth_image(scene_rec: Any) -> None:
    arrays, rig = scene_rec.arrays, scene_rec.rig
    assert isinstance(rig, Rig)
    k = int(np.flatnonzero(arrays["cloud_static"])[0])
    a, b = arrays["cloud_point_offsets"][k], arrays["cloud_point_offsets"][k + 1]
    cloud = scene_rec.clouds[k]
    j = arrays["cloud_pair_image"][k]
    T_map_lidar = Transform.from_matrix(arrays["T_map_lidar_images"][j])
    T_map_cam = T_map_lidar @ rig.T_lidar_cam
    camera = camera_from_intrinsics(rig.intrinsics)
    scene = Scene(scene_primitives(Room())[0], Room().temperature_k)
    depth = render_thermal(
        scene, camera, T_map_cam.matrix, rig.constants, np.random.default_rng(0), supersample=1, netd_k=0.0
    ).range_m
    # The measured points are noisy; the truth is about the noiseless ones: recover them along each ray.
    in_image = arrays["point_in_image"][a:b]
    visible = arrays["point_camera_visible"][a:b]
    p_cam = rig.T_cam_lidar.apply(cloud.points)
    uv, _ = camera.project(p_cam)
    uv = np.nan_to_num(uv, nan=0.0)
    col = np.clip(np.rint(uv[:, 0]), 0, rig.intrinsics.width - 1).astype(int)
    row = np.clip(np.rint(uv[:, 1]), 0, rig.intrinsics.height - 1).astype(int)
    rng_cam = np.linalg.norm(p_cam, axis=1)
    pad = np.pad(depth, 2, mode="edge")
    windows = np.stack(
        [
            pad[2 + dr : 2 + dr + depth.shape[0], 2 + dc : 2 + dc + depth.shape[1]]
            for dr in range(-2, 3)
            for dc in range(-2, 3)
        ]
    )
    smooth = (windows.max(axis=0) - windows.min(axis=0)) < 0.1
    sel = in_image & smooth[row, col]
    by_depth = rng_cam[sel] < depth[row[sel], col[sel]] + 0.06  # 1.5 cm noise, 4 sigma
    agree = by_depth == visible[sel]
    assert sel.sum() > 2000 and (~visible[in_image]).sum() > 50
    assert agree.mean() > 0.995, agree.mean()


def test_scene_point_temperatures_and_files(scene_rec: Any, tmp_path: Path) -> None:
    arrays = scene_rec.arrays
    hot = arrays["point_primitive"] == scene_rec.truth["objects"]["hot_panel"]["first_primitive"]
    np.testing.assert_allclose(arrays["point_true_temperature_k"][hot], 335.0)
    assert hot.sum() > 100
    out = write_recording(scene_rec, tmp_path / "scene")
    with BagReader(out / "scene.bag") as bag:
        tf = list(bag.transforms())
        n_points = sum(len(c) for c in bag.clouds(CLOUD_TOPIC))
    assert n_points == arrays["cloud_point_offsets"][-1] == len(arrays["point_true_temperature_k"])
    assert tf and tf[0].parent == "map" and tf[0].child == "velodyne"
    np.testing.assert_allclose(tf[0].T, arrays["T_map_lidar_images"][0], atol=1e-9)


def test_reflection_truth(tmp_path: Path) -> None:
    rec = simulate_surfaces("reflection", SurfaceOptions(frames=4), seed=1)
    mask, clean = rec.arrays["reflection_mask_images"], rec.arrays["clean_k_images"]
    raw = np.stack([f.temperature_k() for f in rec.images])
    # The reflection is there, inside the plate, and moves between frames.
    counts = mask.sum(axis=(1, 2))
    assert (counts > 500).all()
    centroids = np.array([np.argwhere(m).mean(axis=0) for m in mask])
    assert np.linalg.norm(centroids[-1] - centroids[0]) > 20
    # Outside the mask the clean frame is the raw frame up to noise and quantisation.
    diff = (raw - clean)[~mask]
    assert abs(diff.mean()) < 0.01 and diff.std() < 0.05
    assert ((raw - clean)[mask]).mean() > 2.0
    write_recording(rec, tmp_path / "refl")
    with BagReader(tmp_path / "refl" / "reflection.bag") as bag:
        assert bag.message_count(IMAGE_TOPIC) == 4


def test_emissivity_truth_follows_fresnel() -> None:
    options = SurfaceOptions(frames=4)
    rec = simulate_surfaces("emissivity", options, seed=4)
    angles = rec.arrays["viewing_angle_deg_centre"]
    assert angles[0] < 3.0 and angles[-1] > 67.0 and (np.diff(angles) > 0).all()
    # The plate centre is bare aluminium: it reads near the ambient, as the seed's 297 K on a 317 K plate.
    first = rec.images[0].temperature_k()
    h, w = first.shape
    material = rec.arrays["material_id_images"][0]
    metal = material == 4  # bare_aluminium in the default table
    assert metal.sum() > 2000
    eps = directional_emissivity(np.radians(angles[0]), BARE_ALUMINIUM.n, BARE_ALUMINIUM.k)
    expected = apparent_temperature(options.plate_temperature_k, options.ambient_k, eps)
    assert abs(np.median(first[metal]) - expected) < 0.3
    assert 295.5 < expected < 298.0
    tape = material == 1
    assert abs(np.median(first[tape]) - 315.4) < 0.6
    assert rec.arrays["plate_taped"].mean() > 0.05
    assert h == 480 and w == 640
