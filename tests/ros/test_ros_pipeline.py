"""MappingPipeline, PairRecorder and the genpy conversions, without a ROS master."""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
import yaml

from thermomap.camera import camera_from_intrinsics
from thermomap.io.clouds import read_cloud
from thermomap.io.images import read_image
from thermomap.mapping import map_temperatures
from thermomap.mapping.colormap import NAN_RGB, unpack_rgb
from thermomap.pipeline.calibration import Calibration
from thermomap.ros import MappingParams, MappingPipeline, PairRecorder
from thermomap.ros.convert import cloud_from_genpy, image_from_genpy, stamp_ns_of
from thermomap.testing import ros_wall as fx


def test_pipeline_clouds_carry_the_mapped_temperatures(tmp_path: Path) -> None:
    rng = np.random.default_rng(11)
    _, calib_path = fx.write_wall_recording(tmp_path, duration_s=0.0, seed=1)
    pipeline = MappingPipeline(Calibration.load(calib_path), MappingParams(range_k=(290.0, 310.0)))
    cloud, frame = fx.wall_cloud(fx.T0_NS, rng, n_azimuth=600), fx.frame(2, fx.T0_NS)
    out = pipeline.process(frame, cloud)
    truth = map_temperatures(
        cloud.points,
        frame,
        camera_from_intrinsics(fx.intrinsics()),
        fx.T_CAM_LIDAR,
        ring=cloud.fields["ring"],
    )
    mapped = np.isfinite(truth.temperature_k)
    assert out.result.counts["occluded"] > 0  # the post hides part of the wall
    np.testing.assert_array_equal(out.intensity.points, cloud.points[mapped])
    np.testing.assert_allclose(out.intensity.fields["intensity"], truth.temperature_k[mapped], atol=1e-4)
    # The image is 290 K + 0.02 K/px * u + 0.01 K/px * v + 2 K: warmer to the right (LiDAR -y).
    t, y = out.intensity.fields["intensity"], out.intensity.points[:, 1]
    assert np.corrcoef(t, -y)[0, 1] > 0.9
    assert (out.rgb.stamp_ns, out.rgb.frame_id) == (cloud.stamp_ns, "velodyne")
    red = unpack_rgb(out.rgb.fields["rgb"])[:, 0].astype(float)
    assert np.corrcoef(red, t)[0, 1] > 0.8  # inferno: redder when warmer
    everything = MappingPipeline(pipeline.calibration, MappingParams(keep_unmapped=True))
    full = everything.process(frame, cloud)
    assert len(full.rgb) == len(cloud)
    assert np.all(full.rgb.fields["rgb"][~mapped] == NAN_RGB)


def test_pipeline_rejects_bad_settings() -> None:
    with pytest.raises(ValueError, match="range_k"):
        MappingParams(range_k=(300.0, 290.0))
    with pytest.raises(ValueError, match="extrinsicRotTrans"):
        MappingPipeline(Calibration(fx.intrinsics()))


def test_recorder_writes_the_dataset_layout(tmp_path: Path) -> None:
    rng = np.random.default_rng(5)
    recorder = PairRecorder(tmp_path / "data", min_pairs=2)
    frames = [fx.frame(i, fx.T0_NS + i) for i in range(2)]
    clouds = [fx.wall_cloud(fx.T0_NS + i, rng, n_azimuth=90) for i in range(2)]
    recorder.take(frames[0], clouds[0])
    with pytest.raises(ValueError, match="at least 2"):
        recorder.save()
    recorder.take(frames[1], clouds[1])
    folder = recorder.save(now=0.0)
    assert len(recorder) == 0
    assert {p.name for p in folder.iterdir()} == {
        "pointclouds",
        "raw_images",
        "pattern_points",
        "dataset.yml",
    }
    manifest = yaml.safe_load((folder / "dataset.yml").read_text())
    assert [p["cloud_stamp_ns"] for p in manifest["pairs"]] == [c.stamp_ns for c in clouds]
    for entry, frame, cloud in zip(manifest["pairs"], frames, clouds, strict=True):
        np.testing.assert_array_equal(read_image(folder / entry["image"]).image, frame.image)
        back = read_cloud(folder / entry["cloud"])
        np.testing.assert_allclose(back.points, cloud.points, atol=1e-5)
        np.testing.assert_array_equal(back.fields["ring"], cloud.fields["ring"])


def _genpy_like_image(frame_data: bytes, secs: int, nsecs: int) -> SimpleNamespace:
    header = SimpleNamespace(stamp=SimpleNamespace(secs=secs, nsecs=nsecs), frame_id="cam", seq=0)
    return SimpleNamespace(
        header=header, height=2, width=3, encoding="mono16", is_bigendian=0, step=6, data=frame_data
    )


def test_genpy_stamps_and_payloads_decode() -> None:
    pixels = np.arange(6, dtype="<u2").reshape(2, 3)
    msg = _genpy_like_image(pixels.tobytes(), 12, 345)
    assert stamp_ns_of(msg) == 12_000_000_345
    frame = image_from_genpy(msg, kelvin_per_count=0.02)
    np.testing.assert_array_equal(frame.image, pixels)
    assert (frame.stamp_ns, frame.frame_id, frame.kelvin_per_count) == (12_000_000_345, "cam", 0.02)
    records = np.zeros(2, dtype=[("x", "<f4"), ("y", "<f4"), ("z", "<f4")])
    records["x"] = [1.0, 0.0]
    fields = [SimpleNamespace(name=n, offset=4 * i, datatype=7, count=1) for i, n in enumerate("xyz")]
    cloud_msg = SimpleNamespace(
        header=msg.header,
        height=1,
        width=2,
        fields=fields,
        is_bigendian=False,
        point_step=12,
        row_step=24,
        data=records.tobytes(),
        is_dense=True,
    )
    cloud = cloud_from_genpy(cloud_msg)  # the zero-range point is dropped
    np.testing.assert_array_equal(cloud.points, [[1.0, 0.0, 0.0]])
