"""``thermomap reflections`` end to end on a short ``simulate reflection`` recording.

One 8-frame recording (module fixture, ~15 s of simulation) serves every test. With 8 frames the camera
moves 14 cm between frames, so the can's reflection dwells on a plate pixel for 1-2 frames only: a
4-frame envelope is warm from frame 3 on (the 48-frame numbers are in docs/reflection.md).
"""

from __future__ import annotations

import re
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from thermomap.cli.main import main

FRAMES, WINDOW, WARM = 8, 4, 3


@pytest.fixture(scope="module")
def recording(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from thermomap.sim.recording import write_recording
    from thermomap.sim.scenarios import SurfaceOptions, simulate_surfaces

    out = tmp_path_factory.mktemp("refl") / "rec"
    write_recording(simulate_surfaces("reflection", SurfaceOptions(frames=FRAMES), 3), out)
    return out


def _run(recording: Path, out: Path, *extra: str) -> int:
    args = ["-q", "reflections", str(recording / "reflection.bag"), "--target", str(recording / "target.yml")]
    args += ["--calibration", str(recording / "true_calibration.yml"), "--out", str(out), *extra]
    return main(args)


def _frames(folder: Path) -> tuple[np.ndarray, np.ndarray]:
    """Stamps (F,) and temperatures (F, H, W) of the PNGs in a folder, in stamp order."""
    from thermomap.io import read_image

    files = sorted(folder.glob("*.png"), key=lambda p: int(p.stem))
    return np.array([int(p.stem) for p in files]), np.stack([read_image(p).temperature_k() for p in files])


def _masks(folder: Path) -> np.ndarray:
    """(F, H, W) bool masks of the 8-bit PNGs in a folder, in stamp order."""
    from thermomap.io import read_image

    files = sorted(folder.glob("*.png"), key=lambda p: int(p.stem))
    return np.stack([np.asarray(read_image(p).image) > 127 for p in files])


def _with_images(recording: Path, folder: Path, replace: Callable[[np.ndarray], np.ndarray]) -> Path:
    """A copy of the recording in ``folder`` whose every frame's pixels are ``replace(pixels)``."""
    import dataclasses

    from thermomap.io import BagReader
    from thermomap.io.bags import BagWriter

    folder.mkdir()
    for name in ("target.yml", "true_calibration.yml"):
        (folder / name).write_bytes((recording / name).read_bytes())
    with BagReader(recording / "reflection.bag") as bag, BagWriter(folder / "reflection.bag") as out:
        for frame in bag.images("/camnode/image_raw"):
            out.write_image("/camnode/image_raw", dataclasses.replace(frame, image=replace(frame.image)))
    return folder


def _far_change(frames: np.ndarray, raw: np.ndarray, true_mask: np.ndarray) -> np.ndarray:
    """Per frame, the largest change outside the true mask dilated by 2 px, kelvin."""
    import cv2

    kernel = np.ones((5, 5), np.uint8)
    return np.array(
        [
            np.abs(f - r)[cv2.dilate(m.astype(np.uint8), kernel) == 0].max()
            for f, r, m in zip(frames, raw, true_mask, strict=True)
        ]
    )


def _raw(recording: Path) -> np.ndarray:
    from thermomap.io import BagReader

    with BagReader(recording / "reflection.bag") as bag:
        return np.stack([f.temperature_k() for f in bag.images("/camnode/image_raw")]).astype(np.float64)


def test_wrong_target_type_exits_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    target = tmp_path / "t.yml"
    target.write_text(
        "type: plate\nplate_size_m: [0.56, 0.70]\n"
        "pattern: {kind: checkerboard, inner_corners: [7, 9], square_m: 0.06, origin_m: [0.10, 0.08]}\n"
    )
    bag = tmp_path / "x.bag"
    bag.write_bytes(b"")
    assert main(["reflections", str(bag), "--target", str(target), "--out", str(tmp_path / "o")]) == 2
    assert "marked_plate" in capsys.readouterr().err


def test_lidar_registration_needs_extrinsics(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    import yaml

    from thermomap.camera.intrinsics import Intrinsics
    from thermomap.io import write_intrinsics
    from thermomap.sim.scenarios.surfaces import marked_plate
    from thermomap.targets.schema import target_to_dict

    (tmp_path / "target.yml").write_text(yaml.safe_dump(target_to_dict(marked_plate())))
    K = np.array([[800.0, 0, 320], [0, 800.0, 240], [0, 0, 1]])
    write_intrinsics(tmp_path / "intrinsics.yml", Intrinsics("pinhole", K, np.zeros(5), 640, 480))
    (tmp_path / "x.bag").write_bytes(b"")
    args = ["reflections", str(tmp_path / "x.bag"), "--target", str(tmp_path / "target.yml")]
    args += ["--calibration", str(tmp_path / "intrinsics.yml"), "--out", str(tmp_path / "o")]
    assert main([*args, "--registration", "lidar"]) == 2
    assert "extrinsicRotTrans" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()


@pytest.mark.slow  # the module's simulation (~15 s) is shared by the tests that need it
def test_reflections_end_to_end_meets_done_when(recording: Path, tmp_path: Path) -> None:
    out = tmp_path / "out"
    assert _run(recording, out, "--window", str(WINDOW), "--bag") == 0
    stamps, frames = _frames(out / "corrected")
    assert len(frames) == FRAMES and (out / "before_after.png").exists() and (out / "corrected.bag").exists()
    masks = _masks(out / "masks")
    truth = np.load(recording / "ground_truth.npz")
    assert np.array_equal(stamps, truth["image_stamps_ns"])
    clean, true_mask = truth["clean_k_images"], truth["reflection_mask_images"]
    raw = _raw(recording)
    plate = np.isin(truth["material_id_images"], [1, 4])  # duct tape, bare aluminium
    late = slice(WARM, None)
    inside = true_mask[late] & plate[late]
    outside = ~true_mask[late] & plate[late]
    assert inside.sum() > 1000
    raw_rms = np.sqrt(np.mean((raw[late][inside] - clean[late][inside]) ** 2))
    corrected_rms = np.sqrt(np.mean((frames[late][inside] - clean[late][inside]) ** 2))
    added_rms = np.sqrt(np.mean((frames[late][outside] - raw[late][outside]) ** 2))
    assert raw_rms > 20.0  # the can's reflection is there
    assert corrected_rms < 0.1 * raw_rms  # done when: >= 90 % less RMS error inside the true mask
    assert added_rms <= 0.1  # done when: at most 0.1 K RMS added outside it
    assert (_far_change(frames[late], raw[late], true_mask[late]) <= 0.5).all()  # done when
    # Untouched pixels keep their input values (to the PNG's 0.01 K step), masked ones are filled.
    untouched = ~masks
    assert np.abs(frames[untouched] - raw[untouched]).max() <= 0.006
    assert np.abs(frames[late][inside] - raw[late][inside]).mean() > 10.0


@pytest.mark.slow  # shares the module's simulation
def test_reflections_registered_by_lidar(recording: Path, tmp_path: Path) -> None:
    out = tmp_path / "lidar"
    assert _run(recording, out, "--window", str(WINDOW), "--registration", "lidar") == 0
    stamps, frames = _frames(out / "corrected")
    masks = _masks(out / "masks")
    truth = np.load(recording / "ground_truth.npz")
    index = np.searchsorted(truth["image_stamps_ns"], stamps)
    assert len(frames) >= FRAMES - 2  # frames farther than 150 ms from a scan are rejected
    raw = _raw(recording)[index]
    clean, true_mask = truth["clean_k_images"][index], truth["reflection_mask_images"][index]
    plate = np.isin(truth["material_id_images"][index], [1, 4])
    late = slice(WARM, None)
    inside = true_mask[late] & plate[late]
    raw_rms = np.sqrt(np.mean((raw[late][inside] - clean[late][inside]) ** 2))
    corrected_rms = np.sqrt(np.mean((frames[late][inside] - clean[late][inside]) ** 2))
    # With 8 frames there are only 2 scans for 8 images: the interpolated LiDAR poses are off by up to
    # 50 px, beyond what the texture refinement (ECC) accepts (25 px), so those frames keep the LiDAR
    # registration: a weaker bound here. The 48-frame numbers (99 %, 0.04 K) are in docs/reflection.md.
    assert corrected_rms < 0.5 * raw_rms
    untouched = ~masks
    assert np.abs(frames[untouched] - raw[untouched]).max() <= 0.006


def test_frames_at_absolute_zero_are_refused(
    recording: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    bad = _with_images(recording, tmp_path / "bad", np.zeros_like)
    code = _run(bad, tmp_path / "o")
    err = capsys.readouterr().err
    assert code == 2 and len(err.strip().splitlines()) == 1, err
    assert "absolute zero" in err and str(bad / "reflection.bag") in err
    assert not (tmp_path / "o").exists()


def test_a_bag_without_the_marked_plate_is_one_line_and_no_output(
    recording: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    bad = _with_images(recording, tmp_path / "bad", lambda image: np.full_like(image, 30000))
    code = _run(bad, tmp_path / "o")
    err = capsys.readouterr().err
    assert code == 2 and len(err.strip().splitlines()) == 1 and "Traceback" not in err, (code, err)
    assert "no frame was corrected" in err and str(bad / "reflection.bag") in err
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize(
    ("option", "value", "message"),
    [
        ("--w-fast", "nan", r"w_fast must be a finite number in \(0, 1\]"),
        ("--w-slow", "1.5", r"w_slow must be a finite number in \(0, 1\]"),
        ("--threshold-k", "inf", r"threshold_k must be a finite number in \(0, 100\] K"),
        ("--window", "1", r"window must be an integer in 2\.\.10000"),
        ("--edge-px", "nan", r"edge_px must be a finite number in \[0, 100\] px"),
        ("--tolerance-px", "21", r"tolerance_px must be an integer in 0\.\.20"),
    ],
)
def test_remover_settings_outside_their_range_are_one_line(
    recording: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str], option: str, value: str, message: str
) -> None:
    method = ["--method", "paper"] if option.startswith("--w-") else []
    out = tmp_path / "out"
    assert _run(recording, out, *method, option, value) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and re.search(message, err), err
    assert not out.exists()
