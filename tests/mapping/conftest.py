"""Fixtures of the mapping tests; the scene and its helpers are in :mod:`thermomap.testing.parallax_room`."""

from __future__ import annotations

import numpy as np
import pytest

from thermomap.camera import PinholeCamera
from thermomap.sim.rig import lens_intrinsics, random_T_cam_lidar
from thermomap.testing.parallax_room import ParallaxCase, make_case, parallax_scene


@pytest.fixture(scope="session")
def parallax_case() -> ParallaxCase:
    """The scene from the rig at rest, smokebot lens (640×480, strong distortion)."""
    rng = np.random.default_rng(20261213)
    T_cam_lidar = random_T_cam_lidar(rng)
    return make_case(rng, parallax_scene(), PinholeCamera(lens_intrinsics("smokebot")), T_cam_lidar)
