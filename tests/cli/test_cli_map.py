"""``thermomap map`` end to end on a simulated scene, and its bad-input errors."""

from __future__ import annotations

import logging
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from thermomap.cli.main import main
from thermomap.errors import InputError
from thermomap.io.clouds import read_cloud
from thermomap.pipeline.mapping import map_recording
from thermomap.sim.recording import write_recording
from thermomap.sim.scenarios import SceneOptions, simulate_scene


@pytest.fixture(scope="module")
def scene_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    rec = simulate_scene(SceneOptions(stops=2, hold_s=0.3, move_s=0.3), seed=7)
    return write_recording(rec, tmp_path_factory.mktemp("map") / "scene")


def test_map_writes_clouds_pictures_and_a_fused_map(
    scene_dir: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "mapped"
    code = main(
        [
            "-q",
            "map",
            str(scene_dir / "scene.bag"),
            "--calibration",
            str(scene_dir / "true_calibration.yml"),
            "--out",
            str(out),
            "--fuse",
        ]
    )
    assert code == 0, capsys.readouterr().err
    printed = capsys.readouterr().out
    assert "frames mapped" in printed and "fused map" in printed
    truth = np.load(scene_dir / "ground_truth.npz")
    names = sorted((out / "pointcloud_intensity").iterdir())
    assert len(names) == len(truth["cloud_stamps_ns"]) == len(sorted((out / "pointcloud_rgb").iterdir()))
    # A static pair's temperatures agree with the truth where the camera sees the point.
    static_pairs = truth["cloud_static"] & (truth["image_pose_index"][truth["cloud_pair_image"]] >= 0)
    k = int(np.flatnonzero(static_pairs)[0])
    a, b = truth["cloud_point_offsets"][k], truth["cloud_point_offsets"][k + 1]
    cloud = read_cloud(names[k], drop_invalid=False)
    t = cloud.fields["temperature"].astype(np.float64)
    visible = truth["point_camera_visible"][a:b]
    err = np.abs(t[visible] - truth["point_apparent_temperature_k"][a:b][visible])
    assert np.isfinite(t[visible]).mean() > 0.97
    assert np.nanmean(err < 0.5) > 0.95
    np.testing.assert_array_equal(cloud.fields["intensity"], cloud.fields["temperature"])
    # Every temperature has its σ; on the room's static pairs (the true calibration, so only noise and
    # edges) the errors are about as large as the σ says, erring to the safe side (0.73 measured).
    sigma = cloud.fields["temperature_sigma"].astype(np.float64)
    assert np.array_equal(np.isfinite(sigma), np.isfinite(t)) and np.nanmin(sigma) > 0.0
    z = []
    for k in np.flatnonzero(static_pairs):
        a, b = truth["cloud_point_offsets"][k], truth["cloud_point_offsets"][k + 1]
        c = read_cloud(names[k], drop_invalid=False)
        e = c.fields["temperature"].astype(np.float64) - truth["point_apparent_temperature_k"][a:b]
        z.append((e / c.fields["temperature_sigma"])[np.isfinite(e)])
    rms = float(np.sqrt(np.mean(np.concatenate(z) ** 2)))
    assert 0.6 <= rms <= 1.5, rms
    fused = read_cloud(out / "fused_map.ply")
    assert len(fused) > 1000 and {"temperature", "count", "spread", "temperature_sigma"} <= set(fused.fields)
    assert np.isfinite(fused.fields["temperature_sigma"]).mean() > 0.99
    assert (out / "overlay.png").stat().st_size > 10_000 and (out / "cloud_view.png").exists()
    assert (out / "sigma.png").stat().st_size > 10_000


def _one_line_exit_2(code: int, err: str, fragment: str) -> None:
    assert code == 2 and len(err.strip().splitlines()) == 1 and fragment in err, err


def test_map_bad_inputs(scene_dir: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bag, calib = str(scene_dir / "scene.bag"), str(scene_dir / "true_calibration.yml")
    code = main(
        ["map", bag, "--calibration", str(scene_dir / "true_intrinsics.yml"), "--out", str(tmp_path / "a")]
    )
    _one_line_exit_2(code, capsys.readouterr().err, "extrinsicRotTrans")
    code = main(["map", bag, "--calibration", calib, "--out", str(tmp_path / "b"), "--image-topic", "/nope"])
    _one_line_exit_2(code, capsys.readouterr().err, "/nope")
    assert not (tmp_path / "b").exists()  # nothing half-written
    code = main(["map", bag, "--calibration", calib, "--out", str(scene_dir)])
    _one_line_exit_2(code, capsys.readouterr().err, "exists already")
    code = main(["map", bag, "--calibration", calib, "--out", str(tmp_path / "c"), "--max-dt-ms", "0"])
    _one_line_exit_2(code, capsys.readouterr().err, "--max-dt-ms")
    tum = tmp_path / "traj.txt"
    tum.write_text("0 1 2 3\n")
    code = main(
        ["map", bag, "--calibration", calib, "--out", str(tmp_path / "d"), "--fuse", "--poses", str(tum)]
    )
    _one_line_exit_2(code, capsys.readouterr().err, "8 columns")


def test_map_logs_its_colour_range_once(
    scene_dir: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str], caplog: pytest.LogCaptureFixture
) -> None:
    caplog.set_level(logging.INFO, logger="thermomap")
    out = tmp_path / "mapped"
    args = ["map", str(scene_dir / "scene.bag"), "--calibration", str(scene_dir / "true_calibration.yml")]
    code = main([*args, "--out", str(out)])
    assert code == 0, capsys.readouterr().err
    ranges = [r.getMessage() for r in caplog.records if "colour range" in r.getMessage()]
    assert len(ranges) == 1, ranges
    # The one logged is the one the clouds were coloured with and the summary holds.
    lo, hi = yaml.safe_load((out / "summary.yml").read_text())["colour_range_k"]
    assert f"{lo:.2f} K to {hi:.2f} K" in ranges[0]
    assert (out / "overlay.png").stat().st_size > 10_000
    # A fixed --range computes no automatic range at all.
    caplog.clear()
    code = main([*args, "--out", str(tmp_path / "fixed"), "--range", "290", "310"])
    assert code == 0, capsys.readouterr().err
    assert not [r for r in caplog.records if "colour range" in r.getMessage()]


def test_map_refuses_an_existing_out_before_reading_anything(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "out"
    out.mkdir()
    missing = tmp_path / "no_such.bag"
    code = main(["map", str(missing), "--calibration", str(tmp_path / "no_such.yml"), "--out", str(out)])
    _one_line_exit_2(code, capsys.readouterr().err, "exists already (choose another --out)")
    # The application layer checks it first too, before the calibration and the source.
    with pytest.raises(InputError, match="exists already") as caught:
        map_recording(missing, tmp_path / "no_such.yml", out)
    assert caught.value.path == str(out)


def test_map_into_an_existing_out_does_not_load_the_pipeline(tmp_path: Path) -> None:
    out = tmp_path / "out"
    out.mkdir()
    script = (
        "import sys\n"
        "from thermomap.cli.main import main\n"
        f"code = main(['map', 'no_such.bag', '--calibration', 'no_such.yml', '--out', {str(out)!r}])\n"
        "print(code, 'thermomap.pipeline.mapping' in sys.modules, 'numpy' in sys.modules)\n"
    )
    done = subprocess.run(
        [sys.executable, "-c", script], capture_output=True, text=True, check=True, timeout=60, cwd=tmp_path
    )
    assert done.stdout.split() == ["2", "False", "False"], done.stdout + done.stderr
    assert "exists already" in done.stderr


def test_check_tells_the_true_calibration_from_a_rotated_one(
    scene_dir: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """``thermomap check`` on the room: the true extrinsic is consistent (exit 0), ones rotated by 0.5° and
    1° have drifted (exit 1), and the correction it proposes realigns the edges."""
    import math

    from thermomap.calib.health import perturbed
    from thermomap.pipeline.calibration import Calibration

    true_file = scene_dir / "true_calibration.yml"
    picture = tmp_path / "check.png"
    assert (
        main(
            [
                "check",
                str(scene_dir / "scene.bag"),
                "--calibration",
                str(true_file),
                "--picture",
                str(picture),
            ]
        )
        == 0
    )
    out = capsys.readouterr().out
    assert out.startswith("CONSISTENT") and picture.stat().st_size > 10_000
    cal = Calibration.load(true_file)
    assert cal.T_cam_lidar is not None
    rng = np.random.default_rng(3)
    from thermomap.pipeline.check import check_recording

    for _ in range(2):
        axis = rng.normal(size=3)
        axis /= np.linalg.norm(axis)
        delta = np.r_[axis * math.radians(0.5), 0.0, 0.0, 0.0]
        moved = Calibration(cal.intrinsics, perturbed(cal.T_cam_lidar, delta))
        result = check_recording(scene_dir / "scene.bag", moved)
        assert not result.health.consistent, result.summary_lines()
        # the correction brings the edges back into line (as a rotation, or the translation that shifts
        # the edges the same way: these edges, mostly at 1.5-5 m, tell the two apart only weakly)
        assert result.health.best_score > result.health.score + 2 * result.health.score_sigma
    bad = tmp_path / "moved.yml"
    Calibration(cal.intrinsics, perturbed(cal.T_cam_lidar, [0.0, 0.0, math.radians(1.0), 0, 0, 0])).save(bad)
    assert main(["check", str(scene_dir / "scene.bag"), "--calibration", str(bad)]) == 1
    assert capsys.readouterr().out.startswith("DRIFTED")


def test_check_bad_inputs(scene_dir: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bag = str(scene_dir / "scene.bag")
    cal = str(scene_dir / "true_calibration.yml")
    code = main(["check", bag, "--calibration", str(tmp_path / "none.yml")])
    _one_line_exit_2(code, capsys.readouterr().err, "no such file")
    code = main(["check", bag, "--calibration", cal, "--max-frames", "1"])
    _one_line_exit_2(code, capsys.readouterr().err, "--max-frames")
    code = main(["check", str(tmp_path / "none.bag"), "--calibration", cal])
    _one_line_exit_2(code, capsys.readouterr().err, "no such file")
