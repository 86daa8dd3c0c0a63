"""Fixtures of the mapping tests; the scene and its helpers are in ``mapping_cases.py`` (a module of its own
name, so that `from mapping_cases import ...` works whatever other test folders are collected with this one)."""

from __future__ import annotations

import numpy as np
import pytest
from mapping_cases import ParallaxCase, make_case, parallax_scene

from thermomap.camera import PinholeCamera
from thermomap.sim.rig import lens_intrinsics, random_T_cam_lidar


@pytest.fixture(scope="session")
def parallax_case() -> ParallaxCase:
    """The scene from the rig at rest, seed lens (640×480, strong distortion)."""
    rng = np.random.default_rng(20261213)
    T_cam_lidar = random_T_cam_lidar(rng)
    return make_case(rng, parallax_scene(), PinholeCamera(lens_intrinsics("seed")), T_cam_lidar)
