"""``thermomap intrinsics``: the default simulated scenario end to end, folders, and bad input.

The done-when check of the issue: on ``thermomap simulate intrinsics`` (defaults: smokebot lens, 7 x 9
board, 25 poses, blur and noise) the focal lengths are within 0.2 % of the truth, the principal
point within 1 px and the RMS at most 0.15 px. Bad input gives one line on stderr and exit 2, and
leaves no output behind.
"""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path

import cv2
import numpy as np
import pytest

from thermomap.cli.main import main
from thermomap.io.bags import BagReader, BagWriter
from thermomap.io.calibration_file import read_calibration, read_intrinsics
from thermomap.io.camera_info import read_camera_info
from thermomap.io.images import write_image
from thermomap.targets import CheckerboardPattern, PlateTarget, TrihedronTarget, save_target
from thermomap.targets.patterns import CircleGridPattern
from thermomap.types import PointCloud, ThermalFrame

ROOT = Path(__file__).resolve().parents[2]
ACFR = Path(os.environ.get("THERMOMAP_DATA", ROOT.parent / "shared" / "data")) / "acfr-vlp16"

INITIAL_INTRINSICS = """%YAML:1.0
calibrationDate: "Mon Jun 13 15:12:33 2016\\n"
cameraMatrix: !!opencv-matrix
   rows: 3
   cols: 3
   dt: d
   data: [ 8.0e+02, 0., 3.2e+02, 0., 8.0e+02, 2.4e+02, 0., 0., 1. ]
"""


def run_cli(args: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str, str]:
    code = main(["-q", *args])
    out, err = capsys.readouterr()
    return code, out, err


def assert_one_line_error(code: int, err: str, fragment: str) -> None:
    assert code == 2, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in err, err
    assert lines[0].startswith("thermomap intrinsics: error:") and fragment in lines[0], lines[0]


@pytest.fixture(scope="module")
def scenario(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """``thermomap simulate intrinsics`` with its defaults, once for this module."""
    folder = tmp_path_factory.mktemp("cli_intrinsics") / "sim"
    assert main(["-q", "simulate", "intrinsics", "--out", str(folder)]) == 0
    return folder


def test_default_scenario_meets_the_targets(
    scenario: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "calib" / "thermal_intrinsics.yml"
    info = tmp_path / "calib" / "camera_info.yml"
    args = ["intrinsics", str(scenario / "intrinsics.bag"), "--target", str(scenario / "target.yml")]
    code, stdout, err = run_cli([*args, "--out", str(out), "--camera-info", str(info)], capsys)
    assert code == 0, err
    truth = read_intrinsics(scenario / "true_intrinsics.yml")
    calib = read_calibration(out)
    intr = calib.intrinsics
    assert abs(intr.fx / truth.fx - 1) < 0.002 and abs(intr.fy / truth.fy - 1) < 0.002, (intr.fx, intr.fy)
    assert abs(intr.cx - truth.cx) < 1.0 and abs(intr.cy - truth.cy) < 1.0, (intr.cx, intr.cy)
    assert calib.rms is not None and calib.rms <= 0.15
    assert intr.model == "pinhole" and intr.size == (truth.width, truth.height)
    # the extra keys: parameter sigmas, per-view errors, counts
    std = np.asarray(calib.extra["stdDeviationsIntrinsics"]).reshape(-1)
    assert std.shape == (9,) and np.all(std > 0) and abs(intr.cx - truth.cx) < 5 * std[2]
    per_view = np.asarray(calib.extra["perViewErrors"]).reshape(-1)
    assert per_view.size == calib.extra["viewsUsed"] and per_view.size >= 18
    assert np.sqrt(np.mean(per_view**2)) == pytest.approx(calib.rms, rel=0.2)
    text = out.read_text()
    assert (
        text.startswith("%YAML:1.0\ncalibrationDate:") and "distortionModel" in text and "imageSize" in text
    )
    np.testing.assert_allclose(read_camera_info(info).K, intr.K)
    report = out.with_name("thermal_intrinsics_report.png")
    assert report.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # the summary: RMS, parameters, views used and why frames were dropped (moving, no board)
    assert "RMS" in stdout and "fx" in stdout and "cy" in stdout
    assert "views used" in stdout and "board moving" in stdout and "no complete board found" in stdout
    assert not [p for p in out.parent.iterdir() if p.name.startswith(".")]  # no temporary files left


def test_folder_of_images_with_an_initial_guess(
    scenario: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    folder = tmp_path / "frames"
    with BagReader(scenario / "intrinsics.bag") as bag:
        for i, frame in enumerate(bag.images()):
            if i % 2 == 0 and i < 150:  # every other frame of the first 10 poses
                write_image(folder / f"{frame.stamp_ns}.png", frame)  # time-stamped names: a sequence
    (folder / "notes.txt").write_text("not an image")
    initial = tmp_path / "initial_intrinsics.yml"
    initial.write_text(INITIAL_INTRINSICS)
    out = tmp_path / "thermal_intrinsics.yml"
    code, stdout, err = run_cli(
        [
            "intrinsics",
            str(folder),
            "--target",
            str(scenario / "target.yml"),
            "--out",
            str(out),
            "--initial",
            str(initial),
            "--min-views",
            "6",
            "--no-report",
        ],
        capsys,
    )
    assert code == 0, err
    truth = read_intrinsics(scenario / "true_intrinsics.yml")
    intr = read_intrinsics(out)
    assert abs(intr.fx / truth.fx - 1) < 0.005 and abs(intr.cx - truth.cx) < 3.0
    assert "read as a sequence" in stdout and not out.with_name("thermal_intrinsics_report.png").exists()


@pytest.mark.slow
@pytest.mark.skipif(
    not (ACFR / "camera_info.yaml").is_file(), reason=f"real data not found at {ACFR} (set THERMOMAP_DATA)"
)
def test_real_fisheye_snapshots_agree_with_the_authors(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """The outside check: 20 RGB snapshots of the acfr board (5 x 7, 95 mm), fisheye model.

    The 20 views keep the board near the image centre, so the distortion and the principal point
    are loosely held; the authors' intrinsics (from their own calibration) are met within 1 % in
    focal length and 15 px in principal point.
    """
    target = tmp_path / "acfr_target.yml"
    save_target(target, PlateTarget((0.61, 0.85), CheckerboardPattern((5, 7), 0.095, (0.115, 0.14))))
    out = tmp_path / "acfr_intrinsics.yml"
    args = [
        "intrinsics",
        str(ACFR / "images"),
        "--target",
        str(target),
        "--out",
        str(out),
        "--model",
        "fisheye",
    ]
    code, stdout, err = run_cli([*args, "--min-views", "10", "--no-report"], capsys)
    assert code == 0, err
    assert "read as snapshots" in stdout
    reference = read_camera_info(ACFR / "camera_info.yaml")
    calib = read_calibration(out)
    intr = calib.intrinsics
    assert intr.model == "fisheye" and intr.size == (1920, 1208)
    assert abs(intr.fx / reference.fx - 1) < 0.01 and abs(intr.fy / reference.fy - 1) < 0.01
    assert abs(intr.cx - reference.cx) < 15 and abs(intr.cy - reference.cy) < 15
    assert calib.rms is not None and calib.rms < 0.3
    assert int(calib.extra["viewsUsed"]) >= 15  # type: ignore[call-overload]


# ----------------------------------------------------------------------------------------- bad input
def blank_frames(n: int) -> list[ThermalFrame]:
    rng = np.random.default_rng(3)
    return [
        ThermalFrame(
            np.rint(29500 + rng.normal(0, 3, (48, 64))).astype(np.uint16), "mono16", 10**9 + 40_000_000 * i
        )
        for i in range(n)
    ]


def plate_target(path: Path) -> Path:
    save_target(path, PlateTarget((0.56, 0.70), CheckerboardPattern((7, 9), 0.06, (0.10, 0.08))))
    return path


def test_no_usable_frame(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bag = tmp_path / "empty_scene.bag"
    with BagWriter(bag) as writer:
        for frame in blank_frames(12):
            writer.write_image("/camnode/image_raw", frame)
    out = tmp_path / "out" / "thermal_intrinsics.yml"
    target = plate_target(tmp_path / "target.yml")
    code, _, err = run_cli(["intrinsics", str(bag), "--target", str(target), "--out", str(out)], capsys)
    assert_one_line_error(code, err, "only 0 usable view(s) of the board, need at least 8")
    assert str(bag) in err and "12 frames no complete board found" in err
    assert not out.exists() and not out.with_name("thermal_intrinsics_report.png").exists()


def test_missing_topic(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bag = tmp_path / "lidar_only.bag"
    with BagWriter(bag) as writer:
        writer.write_cloud("/velodyne_points", PointCloud(np.array([[1.0, 0.0, 0.0]]), stamp_ns=10))
    target = plate_target(tmp_path / "target.yml")
    code, _, err = run_cli(
        ["intrinsics", str(bag), "--target", str(target), "--out", str(tmp_path / "o.yml")], capsys
    )
    assert_one_line_error(code, err, "topic /camnode/image_raw is not in the bag")
    assert "/velodyne_points" in err


@pytest.mark.parametrize("case", ["empty folder", "corrupt image", "not a bag", "missing"])
def test_unreadable_inputs(tmp_path: Path, capsys: pytest.CaptureFixture[str], case: str) -> None:
    target = plate_target(tmp_path / "target.yml")
    source = tmp_path / "input"
    fragment = {
        "empty folder": "no images",
        "corrupt image": "unreadable or corrupt image",
        "not a bag": "expected a .bag file, a ROS 2 bag folder or a folder of images",
        "missing": "no such file or folder",
    }[case]
    if case == "empty folder":
        source.mkdir()
        (source / "readme.txt").write_text("nothing here")
    elif case == "corrupt image":
        source.mkdir()
        for i, frame in enumerate(blank_frames(2)):
            write_image(source / f"f{i}.png", frame)
        (source / "f2.png").write_bytes(b"\x89PNG\r\n\x1a\n truncated")
    elif case == "not a bag":
        source = tmp_path / "recording.mp4"
        source.write_bytes(b"\x00" * 16)
    code, _, err = run_cli(
        ["intrinsics", str(source), "--target", str(target), "--out", str(tmp_path / "o.yml")], capsys
    )
    assert_one_line_error(code, err, fragment)
    assert not (tmp_path / "o.yml").exists()


def test_target_must_be_a_plate(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    target = tmp_path / "trihedron.yml"
    save_target(
        target, TrihedronTarget(0.6, CircleGridPattern("circles_symmetric", (4, 4), 0.08, 0.04, (0.14, 0.14)))
    )
    folder = tmp_path / "frames"
    write_image(folder / "f0.png", blank_frames(1)[0])
    code, _, err = run_cli(
        ["intrinsics", str(folder), "--target", str(target), "--out", str(tmp_path / "o.yml")], capsys
    )
    assert_one_line_error(code, err, "needs a checkerboard plate target")


def test_initial_guess_of_another_model(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    initial = tmp_path / "initial_intrinsics.yml"
    fisheye = (
        "distCoeffs: !!opencv-matrix\n   rows: 4\n   cols: 1\n   dt: d\n   data: [ -0.02, 0.004, 0., 0. ]\n"
    )
    initial.write_text(INITIAL_INTRINSICS + fisheye + 'distortionModel: "fisheye"\n')
    folder = tmp_path / "frames"
    write_image(folder / "f0.png", blank_frames(1)[0])
    target = plate_target(tmp_path / "target.yml")
    code, _, err = run_cli(
        [
            "intrinsics",
            str(folder),
            "--target",
            str(target),
            "--out",
            str(tmp_path / "o.yml"),
            "--initial",
            str(initial),
            "--model",
            "pinhole",
        ],
        capsys,
    )
    assert_one_line_error(code, err, "the initial guess is a fisheye model")


@pytest.mark.parametrize("existing", ["out", "camera_info", "report"])
def test_an_existing_output_is_refused_before_calibrating(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], existing: str
) -> None:
    target = plate_target(tmp_path / "target.yml")
    out, info = tmp_path / "o.yml", tmp_path / "info.yaml"
    path = {"out": out, "camera_info": info, "report": tmp_path / "o_report.png"}[existing]
    path.write_text("keep me\n")
    args = ["intrinsics", str(tmp_path / "no-such.bag"), "--target", str(target), "--out", str(out)]
    code, _, err = run_cli([*args, "--camera-info", str(info)], capsys)
    assert_one_line_error(code, err, "exists already")
    assert str(path) in err and "--overwrite" in err
    assert path.read_text() == "keep me\n"


def test_camera_info_must_be_another_file_than_out(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    target = plate_target(tmp_path / "target.yml")
    out = tmp_path / "o.yml"
    args = ["intrinsics", str(tmp_path), "--target", str(target), "--out", str(out), "--camera-info"]
    code, _, err = run_cli([*args, str(tmp_path / "." / "o.yml")], capsys)
    assert_one_line_error(code, err, "--camera-info must be another file than --out")
    assert not out.exists()


def test_overwrite_lets_existing_outputs_be_replaced(tmp_path: Path) -> None:
    from thermomap.pipeline.intrinsics import check_intrinsics_out

    out = tmp_path / "o.yml"
    out.write_text("old\n")
    assert check_intrinsics_out(out, overwrite=True) == out


# ------------------------------------------------------------------------------------------- snapshots
def snapshot_frames(scenario: Path) -> list[ThermalFrame]:
    """One frame from the middle of every held pose of the scenario, re-stamped 1 s apart (1 Hz)."""
    index = np.load(scenario / "ground_truth.npz")["image_pose_index"]
    with BagReader(scenario / "intrinsics.bag") as bag:
        frames = list(bag.images())
    chosen = [
        int(np.flatnonzero(index == pose)[len(np.flatnonzero(index == pose)) // 2])
        for pose in range(index.max() + 1)
    ]
    start = frames[0].stamp_ns
    return [dataclasses.replace(frames[i], stamp_ns=start + k * 10**9) for k, i in enumerate(chosen)]


def assert_meets_the_bounds(out: Path, truth_file: Path) -> None:
    truth = read_intrinsics(truth_file)
    calib = read_calibration(out)
    intr = calib.intrinsics
    assert abs(intr.fx / truth.fx - 1) < 0.002 and abs(intr.fy / truth.fy - 1) < 0.002, (intr.fx, intr.fy)
    assert abs(intr.cx - truth.cx) < 1.0 and abs(intr.cy - truth.cy) < 1.0, (intr.cx, intr.cy)
    assert calib.rms is not None and calib.rms <= 0.15


@pytest.mark.parametrize("kind", ["bag", "folder"])
def test_snapshots_calibrate_with_the_defaults(
    scenario: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str], kind: str
) -> None:
    """One image per board pose, as a 1 Hz bag or a folder 0000.png ...: every image is a view."""
    frames = snapshot_frames(scenario)
    if kind == "bag":
        source = tmp_path / "snapshots.bag"
        with BagWriter(source) as writer:
            for frame in frames:
                writer.write_image("/camnode/image_raw", frame)
    else:
        source = tmp_path / "snapshots"
        for i, frame in enumerate(frames):
            write_image(source / f"{i:04d}.png", frame)
    out = tmp_path / "thermal_intrinsics.yml"
    args = ["intrinsics", str(source), "--target", str(scenario / "target.yml"), "--out", str(out)]
    code, stdout, err = run_cli([*args, "--no-report"], capsys)
    assert code == 0, err
    assert "read as snapshots" in stdout
    assert_meets_the_bounds(out, scenario / "true_intrinsics.yml")


@pytest.mark.slow
def test_snapshots_of_another_board_lens_and_naming(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """The simulator's own snapshot recording: 5 x 6 board, mild lens, 8-bit ``IMG_<n>.png`` names."""
    sim = tmp_path / "sim"
    code, _, err = run_cli(
        [
            "simulate",
            "intrinsics",
            "--out",
            str(sim),
            "--snapshots",
            "--board",
            "small",
            "--lens",
            "mild",
            "--seed",
            "1",
        ],
        capsys,
    )
    assert code == 0, err
    folder = tmp_path / "camera"
    with BagReader(sim / "intrinsics.bag") as bag:
        for i, frame in enumerate(bag.images()):
            counts = frame.image.astype(np.float64)
            low, high = np.percentile(counts, [0.5, 99.5])
            gray = np.clip(np.rint(255 * (counts - low) / (high - low)), 0, 255).astype(np.uint8)
            write_image(folder / f"IMG_{i + 1}.png", ThermalFrame(gray, "mono8"))  # the camera's own gain
    out = tmp_path / "thermal_intrinsics.yml"
    args = ["intrinsics", str(folder), "--target", str(sim / "target.yml"), "--out", str(out)]
    code, stdout, err = run_cli([*args, "--no-report"], capsys)
    assert code == 0, err
    assert "read as snapshots" in stdout
    assert_meets_the_bounds(out, sim / "true_intrinsics.yml")


def test_frames_mode_is_decided_from_the_data() -> None:
    from thermomap.pipeline.intrinsics import snapshots_from_names, snapshots_from_stamps

    second = 10**9
    assert snapshots_from_stamps([0, second, 2 * second, 3 * second])  # 1 Hz
    assert not snapshots_from_stamps([0, second // 30, 2 * second // 30])  # 30 Hz
    assert snapshots_from_names(["0000", "0001", "0002"])  # indices, not stamps
    assert snapshots_from_names(["IMG_1", "IMG_2"])
    assert not snapshots_from_names(["1700000000.000", "1700000000.040", "1700000000.080"])
    assert snapshots_from_names(["1700000000", "1700000002", "1700000004"])  # 2 s apart


def test_too_few_views_names_the_option(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """A 30 Hz sequence where the board never stays still: the message says which option reads it."""
    rng = np.random.default_rng(5)
    bag = tmp_path / "moving.bag"
    with BagWriter(bag) as writer:
        for i in range(10):
            image = np.full((60, 80), 29500.0)
            image[rng.integers(0, 40) :, rng.integers(0, 60) :] += 800.0  # a warm patch, moving every frame
            writer.write_image(
                "/camnode/image_raw", ThermalFrame(image.astype(np.uint16), "mono16", 10**9 + 33_000_000 * i)
            )
    target = plate_target(tmp_path / "target.yml")
    args = ["intrinsics", str(bag), "--target", str(target), "--out", str(tmp_path / "o.yml")]
    code, _, err = run_cli([*args, "--frames", "sequence"], capsys)
    assert_one_line_error(code, err, "board moving")
    assert "--frames snapshots" in err


def test_an_implausible_calibration_is_refused_unless_accepted(
    scenario: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """Images warped by a wave no lens model holds: the fit RMS is over 1 px, exit 2 with the reasons;
    ``--accept-poor`` writes it, marked poor."""
    bag = tmp_path / "warped.bag"
    with BagWriter(bag) as writer:
        for frame in snapshot_frames(scenario)[:12]:
            image = frame.image.astype(np.float32)
            v, u = np.mgrid[0 : image.shape[0], 0 : image.shape[1]].astype(np.float32)
            map_u = u + 3.0 * np.sin(2 * np.pi * v / 150.0)
            map_v = v + 3.0 * np.sin(2 * np.pi * u / 180.0)
            warped = cv2.remap(image, map_u, map_v, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
            writer.write_image(
                "/camnode/image_raw", dataclasses.replace(frame, image=warped.astype(np.uint16))
            )
    out = tmp_path / "thermal_intrinsics.yml"
    args = [
        "intrinsics",
        str(bag),
        "--target",
        str(scenario / "target.yml"),
        "--out",
        str(out),
        "--no-report",
    ]
    code, _, err = run_cli(args, capsys)
    assert_one_line_error(code, err, "the calibration cannot be trusted")
    assert "fit RMS" in err and "--accept-poor" in err and not out.exists()
    code, stdout, err = run_cli([*args, "--accept-poor"], capsys)
    assert code == 0, err
    calib = read_calibration(out)
    assert calib.rms is not None and calib.rms > 1.0
    assert str(calib.extra["quality"]).startswith("poor: fit RMS") and "POOR" in stdout


@pytest.mark.parametrize("case", ["1x1 images", "mixed sizes", "grid larger than printed"])
def test_bad_folders_give_one_line(
    scenario: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str], case: str
) -> None:
    folder = tmp_path / "images"
    target = scenario / "target.yml"
    if case == "1x1 images":
        for i in range(3):
            write_image(folder / f"{i:04d}.png", ThermalFrame(np.full((1, 1), 30000, np.uint16), "mono16"))
        fragment, culprit = "a 1x1 image is no camera frame", folder / "0000.png"
    elif case == "mixed sizes":
        frames = blank_frames(3)
        write_image(folder / "0000.png", frames[0])
        write_image(folder / "0001.png", dataclasses.replace(frames[1], image=frames[1].image[:40, :50]))
        fragment, culprit = "a 50x40 image among 64x48 ones (0000.png)", folder / "0001.png"
    else:  # the printed board has 7 x 9 inner corners; the target file claims 9 x 11
        for i, frame in enumerate(snapshot_frames(scenario)[:8]):
            write_image(folder / f"{i:04d}.png", frame)
        target = tmp_path / "target.yml"
        save_target(target, PlateTarget((0.8, 0.9), CheckerboardPattern((9, 11), 0.06, (0.1, 0.1))))
        fragment, culprit = "check inner_corners in target.yml", folder
    out = tmp_path / "o.yml"
    code, _, err = run_cli(["intrinsics", str(folder), "--target", str(target), "--out", str(out)], capsys)
    assert_one_line_error(code, err, fragment)
    assert f"error: {culprit}:" in err and not out.exists()


@pytest.mark.slow
def test_thermal_realities_calibrate_or_are_refused(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """Snapshots with a coded marker over the board's centre on every 4th pose, boards half out of the
    image, uneven heating, vignetting and 8-bit automatic-gain frames: the covered and cut boards are
    dropped and the rest meets the bounds; a recording of covered boards only is refused in one line."""
    sim = tmp_path / "sim"
    code, _, err = run_cli(
        [
            "simulate",
            "intrinsics",
            "--out",
            str(sim),
            "--snapshots",
            "--realities",
            "--poses",
            "18",
            "--seed",
            "3",
        ],
        capsys,
    )
    assert code == 0, err
    out = tmp_path / "thermal_intrinsics.yml"
    args = ["intrinsics", str(sim / "intrinsics.bag"), "--target", str(sim / "target.yml"), "--no-report"]
    code, stdout, err = run_cli([*args, "--out", str(out)], capsys)
    assert code == 0, err
    assert_meets_the_bounds(out, sim / "true_intrinsics.yml")
    assert "no complete board found" in stdout and "Traceback" not in err
    kinds = np.load(sim / "ground_truth.npz")["image_kind"]
    covered = tmp_path / "covered.bag"
    with BagReader(sim / "intrinsics.bag") as bag, BagWriter(covered) as writer:
        for frame, kind in zip(bag.images(), kinds, strict=True):
            if kind == "full+marker":
                writer.write_image("/camnode/image_raw", frame)
    args[1] = str(covered)
    code, _, err = run_cli([*args, "--out", str(tmp_path / "covered.yml")], capsys)
    assert_one_line_error(code, err, "usable view(s) of the board")
    assert not (tmp_path / "covered.yml").exists()


def test_a_fast_recording_without_a_still_run_is_read_as_snapshots(
    scenario: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """Every frame another pose, 40 ms apart: no still run at all, so every frame is a view."""
    bag = tmp_path / "fast.bag"
    frames = snapshot_frames(scenario)[:12]
    with BagWriter(bag) as writer:
        for k, frame in enumerate(frames):
            writer.write_image(
                "/camnode/image_raw", dataclasses.replace(frame, stamp_ns=10**9 + 40_000_000 * k)
            )
    out = tmp_path / "thermal_intrinsics.yml"
    args = [
        "intrinsics",
        str(bag),
        "--target",
        str(scenario / "target.yml"),
        "--out",
        str(out),
        "--no-report",
    ]
    code, stdout, err = run_cli(args, capsys)
    assert code == 0, err
    assert "read as snapshots" in stdout and int(read_calibration(out).extra["viewsUsed"]) >= 8  # type: ignore[call-overload]
    code, _, err = run_cli([*args, "--frames", "sequence", "--overwrite"], capsys)
    assert_one_line_error(code, err, "board moving")
