"""The compiled range-image loops (continuity, normals, silhouette arcs) agree with the NumPy code."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
import pytest

from thermomap.mapping import OcclusionConfig, RangeImage, find_silhouettes
from thermomap.mapping._kernels import surfaces
from thermomap.mapping.backends import silhouette_fractions
from thermomap.testing.parallax_room import ParallaxCase


def _plain(fn: Callable[..., Any]) -> Callable[..., Any]:
    py_func: Callable[..., Any] = getattr(fn, "py_func", fn)
    return py_func


@pytest.fixture(scope="module")
def images(parallax_case: ParallaxCase) -> tuple[RangeImage, RangeImage]:
    case = parallax_case
    return tuple(  # type: ignore[return-value]
        RangeImage.from_points(case.points_lidar, case.ring, compiled=c) for c in (False, True)
    )


def test_compiled_mesh_equals_the_numpy_mesh(images: tuple[RangeImage, RangeImage]) -> None:
    numpy_image, compiled_image = images
    assert not numpy_image.compiled and compiled_image.compiled
    for kind in range(4):
        a, b, joined = numpy_image.joined_neighbours(kind)
        a_k, b_k, joined_k = compiled_image.joined_neighbours(kind)
        np.testing.assert_array_equal(a_k, a)
        np.testing.assert_array_equal(b_k, b)
        np.testing.assert_array_equal(joined_k, joined)
        assert 0 < joined.sum() < joined.size  # both outcomes occur
    np.testing.assert_array_equal(compiled_image.triangles(), numpy_image.triangles())
    normals, normals_k = numpy_image.normals(), compiled_image.normals()
    np.testing.assert_array_equal(np.isnan(normals_k), np.isnan(normals))
    assert 0 < np.isnan(normals[:, 0]).sum() < normals.shape[0] // 2
    np.testing.assert_allclose(normals_k, normals, rtol=0, atol=1e-12, equal_nan=True)
    sil, sil_k = find_silhouettes(numpy_image, normals), find_silhouettes(compiled_image, normals_k)
    np.testing.assert_array_equal(sil_k.near, sil.near)
    np.testing.assert_array_equal(sil_k.strips, sil.strips)


def test_the_mesh_kernels_as_plain_python_agree(images: tuple[RangeImage, RangeImage]) -> None:
    image = images[1]
    a, b = image.neighbours(1)
    a, b = a[:500], b[:500]
    out, out_plain = np.empty(a.size, bool), np.empty(a.size, bool)
    args = (image.azimuth, image.range_m, image.unit, a, b, image.max_gap_rad, np.deg2rad(80.0), 0.06)
    surfaces.joined_kernel(*args, out)
    _plain(surfaces.joined_kernel)(*args, out_plain)
    np.testing.assert_array_equal(out_plain, out)
    rng = np.random.default_rng(5)
    for matrix in (rng.normal(size=(3, 3)), np.diag([1.0, 1.0, 2.0]), np.zeros((3, 3))):
        A = matrix @ matrix.T
        values = surfaces.smallest_eigenvector(A[0, 0], A[0, 1], A[0, 2], A[1, 1], A[1, 2], A[2, 2])
        plain = _plain(surfaces.smallest_eigenvector)(A[0, 0], A[0, 1], A[0, 2], A[1, 1], A[1, 2], A[2, 2])
        np.testing.assert_array_equal(plain, values)
        np.testing.assert_allclose(values[:3], np.linalg.eigvalsh(A), atol=1e-9)
        vector = np.array(values[3:])
        assert np.isclose(np.linalg.norm(vector), 1.0)
        if np.ptp(np.linalg.eigvalsh(A)[:2]) > 1e-9:  # a simple smallest eigenvalue: its eigenvector
            np.testing.assert_allclose(A @ vector, values[0] * vector, atol=1e-9)


def test_compiled_silhouette_fractions_equal_the_numpy_ones(
    parallax_case: ParallaxCase, images: tuple[RangeImage, RangeImage]
) -> None:
    case = parallax_case
    image = images[1]
    silhouettes = find_silhouettes(image, image.normals()).reindexed(image.index)
    fractions = [
        silhouette_fractions(
            case.points_lidar, silhouettes, case.camera, case.T_cam_lidar, case.frame_k, None, b
        )
        for b in ("numpy", "kernels")
    ]
    np.testing.assert_array_equal(fractions[1], fractions[0])
    located = (fractions[0] != 0.5) & (fractions[0] != 1.0)
    assert located.sum() > 50 and (fractions[0] == 0.5).sum() > 50  # edges found; arcs off the image
    cfg = OcclusionConfig(silhouette="midpoint")
    midpoint = silhouette_fractions(
        case.points_lidar, silhouettes, case.camera, case.T_cam_lidar, case.frame_k, cfg, "kernels"
    )
    assert (midpoint == 0.5).all()
