from __future__ import annotations

import numpy as np
import pytest

from thermomap.camera.intrinsics import Intrinsics
from thermomap.errors import InputError, ThermomapError
from thermomap.types import PointCloud, ThermalFrame, ring_numbers


def test_pointcloud_validates_shapes_and_selects_fields() -> None:
    pts = np.arange(12, dtype=np.float32).reshape(4, 3)
    cloud = PointCloud(
        pts, {"ring": np.array([0, 1, 2, 3], dtype=np.uint16)}, stamp_ns=5, frame_id="velodyne"
    )
    assert cloud.points.dtype == np.float64
    sub = cloud.select(np.array([True, False, True, False]))
    assert len(sub) == 2
    np.testing.assert_array_equal(sub.fields["ring"], [0, 2])
    assert sub.stamp_ns == 5 and sub.frame_id == "velodyne"
    with pytest.raises(ValueError, match=r"\(N, 3\)"):
        PointCloud(np.zeros((4, 2)))
    with pytest.raises(ValueError, match="field 'ring' must have 4 entries"):
        PointCloud(pts, {"ring": np.zeros(3)})


def test_thermal_frame_kelvin_by_encoding() -> None:
    counts = np.array([[29315, 30000]], dtype=np.uint16)
    frame = ThermalFrame(counts, "mono16")
    np.testing.assert_allclose(frame.temperature_k(), [[293.15, 300.0]])
    assert ThermalFrame(counts, "mono16", kelvin_per_count=0.1).temperature_k()[0, 1] == pytest.approx(3000.0)
    kelvin = np.array([[300.5]], dtype=np.float32)
    assert ThermalFrame(kelvin, "32FC1").temperature_k()[0, 0] == pytest.approx(300.5)
    with pytest.raises(InputError, match="not radiometric"):
        ThermalFrame(np.zeros((2, 2), np.uint8), "mono8").temperature_k()
    colour = ThermalFrame(np.full((2, 2, 3), 30, np.uint8), "bgr8")
    assert colour.gray().shape == (2, 2) and not colour.is_radiometric


def test_input_error_names_the_file_and_is_a_value_error() -> None:
    err = InputError("truncated after 3 of 10 points", "/data/scan.pcd")
    assert str(err) == "/data/scan.pcd: truncated after 3 of 10 points"
    assert err.exit_code == 2 and isinstance(err, ValueError) and isinstance(err, ThermomapError)
    assert str(InputError("no pairs")) == "no pairs"


def test_intrinsics_validation_and_padding() -> None:
    K = np.array([[800.0, 0, 320], [0, 800, 240], [0, 0, 1]])
    intr = Intrinsics("pinhole", K, [0.1, -0.2], 640, 480)
    assert intr.dist.shape == (5,) and intr.fx == 800.0 and intr.size == (640, 480)
    with pytest.raises(ValueError, match="fisheye needs 4"):
        Intrinsics("fisheye", K, np.zeros(5))
    with pytest.raises(ValueError, match="model"):
        Intrinsics("orthographic", K, np.zeros(5))  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="positive"):
        Intrinsics("pinhole", -K, np.zeros(5))


def test_ring_numbers_checks_the_ring_field_once_for_every_stage() -> None:
    np.testing.assert_array_equal(ring_numbers([1.0, 2.0], 2), [1, 2])
    np.testing.assert_array_equal(ring_numbers(np.array([15, 0], dtype=np.uint16), 2), [15, 0])
    assert ring_numbers(np.array([], dtype=np.float32), 0).dtype == np.intp
    with pytest.raises(ValueError, match=r"ring must have shape \(3,\), got \(2,\)"):
        ring_numbers([1, 2], 3)
    for bad in ([1.5, 2.0], [np.nan, 1.0], [-1.0, 2.0], np.array([-1, 2]), np.array([True, False])):
        with pytest.raises(ValueError, match=r"laser numbers \(whole numbers >= 0\)"):
            ring_numbers(bad, 2)
