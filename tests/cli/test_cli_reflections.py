from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from thermomap.cli.main import main


@pytest.fixture(scope="module")
def recording(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from thermomap.sim.recording import write_recording
    from thermomap.sim.scenarios import SurfaceOptions, simulate_surfaces

    out = tmp_path_factory.mktemp("refl") / "rec"
    write_recording(simulate_surfaces("reflection", SurfaceOptions(frames=12), 3), out)
    return out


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


@pytest.mark.slow
def test_reflections_end_to_end(recording: Path, tmp_path: Path) -> None:
    from thermomap.io import read_image

    out = tmp_path / "out"
    args = ["-q", "reflections", str(recording / "reflection.bag"), "--target", str(recording / "target.yml")]
    args += ["--calibration", str(recording / "true_calibration.yml"), "--out", str(out), "--window", "8"]
    assert main(args) == 0
    corrected = sorted((out / "corrected").glob("*.png"))
    assert len(corrected) == 12 and (out / "before_after.png").exists()
    truth = np.load(recording / "ground_truth.npz")
    clean, mask = truth["clean_k_images"], truth["reflection_mask_images"]
    frames = np.stack([read_image(p).temperature_k() for p in corrected])
    plate = np.isin(truth["material_id_images"], [1, 4])  # duct tape, bare aluminium
    late = slice(6, None)
    inside = mask[late] & plate[late]
    err = frames[late][inside] - clean[late][inside]
    assert inside.sum() > 100
    assert np.sqrt(np.mean(err**2)) < 3.0  # raw error there is ~40 K
