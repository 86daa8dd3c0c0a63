from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from scipy.ndimage import binary_erosion

from thermomap.cli.main import main

BORDER_PX = 3
ID_ALUMINIUM, ID_TAPE = 4, 1  # the simulator's material ids in material_id_images
T_PLATE_K, T_TAPE_K = 317.0, 316.0  # SurfaceOptions' defaults


@pytest.fixture(scope="module")
def recording(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from thermomap.sim.recording import write_recording
    from thermomap.sim.scenarios import SurfaceOptions, simulate_surfaces

    out = tmp_path_factory.mktemp("emis") / "rec"
    write_recording(simulate_surfaces("emissivity", SurfaceOptions(frames=12), seed=1), out)
    return out


def test_wrong_target_type_exits_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    target = tmp_path / "t.yml"
    target.write_text(
        "type: plate\nplate_size_m: [0.56, 0.70]\n"
        "pattern: {kind: checkerboard, inner_corners: [7, 9], square_m: 0.06, origin_m: [0.10, 0.08]}\n"
    )
    bag = tmp_path / "x.bag"
    bag.write_bytes(b"")
    cal = tmp_path / "c.yml"
    cal.write_text("")
    out = tmp_path / "o"
    code = main(
        ["emissivity", str(bag), "--target", str(target), "--calibration", str(cal), "--out", str(out)]
    )
    assert code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "marked_plate" in err[0]
    assert not out.exists()


def test_bad_prior_exits_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    args = ["emissivity", str(tmp_path / "x.bag"), "--target", str(tmp_path / "t.yml")]
    args += [
        "--calibration",
        str(tmp_path / "c.yml"),
        "--out",
        str(tmp_path / "o"),
        "--contact-sigma-k",
        "-1",
    ]
    assert main(args) == 2
    assert "contact_sigma_k" in capsys.readouterr().err


def _score(recording: Path, out: Path, plate_k: float, tape_k: float) -> tuple[dict[str, Any], np.ndarray]:
    """Check the issue's numbers on the reference view's pixels more than BORDER_PX from another material
    or the plate edge (pixels left unclassified or uncorrected count as wrong); returns the summary and the
    metal pixels scored."""
    from thermomap.emissivity import DIELECTRIC, METAL
    from thermomap.io import read_image

    truth = np.load(recording / "ground_truth.npz")
    info = yaml.safe_load((out / "summary.yml").read_text())
    ref = int(np.flatnonzero(truth["image_stamps_ns"] == info["frames"]["reference_stamp_ns"])[0])
    material_id = truth["material_id_images"][ref]
    labels = np.load(out / "materials.npy")
    assert labels.shape == material_id.shape
    metal = binary_erosion(material_id == ID_ALUMINIUM, iterations=BORDER_PX)
    tape = binary_erosion(material_id == ID_TAPE, iterations=BORDER_PX)
    scored = metal | tape
    assert scored.sum() > 20000
    expected = np.where(metal, METAL, DIELECTRIC)
    assert np.mean(labels[scored] == expected[scored]) >= 0.98

    corrected_k = read_image(out / "corrected_k.tiff").image
    assert corrected_k.dtype == np.float32 and corrected_k.shape == labels.shape
    assert np.mean(np.abs(corrected_k[metal] - plate_k) <= 2.0) >= 0.90  # NaN counts as a miss
    assert np.mean(np.abs(corrected_k[tape] - tape_k) <= 0.5) >= 0.95
    assert info["constraints"]["contact_sigma_k"] == 1.0  # the default: tape on the plate is one body
    assert all(entry["determined"] for entry in info["determination"].values()), info["determination"]
    return info, metal


@pytest.mark.slow
def test_emissivity_end_to_end(recording: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """The issue's numbers with the defaults on `simulate emissivity` (12 views, 0-70°)."""
    from thermomap.io import read_image

    out = tmp_path / "out"
    args = ["-q", "emissivity", str(recording / "emissivity.bag"), "--target", str(recording / "target.yml")]
    args += ["--calibration", str(recording / "true_calibration.yml"), "--out", str(out)]
    assert main([*args, "--baseline-stride", "6"]) == 0
    printed = capsys.readouterr().out
    assert "12 frames used, 0 skipped" in printed and "metal" in printed and "dielectric" in printed
    assert "seed per-pixel baseline" in printed and "poorly determined" not in printed
    for name in ("materials.png", "materials.npy", "corrected_k.tiff", "sigma_k.tiff", "before_after.png"):
        assert (out / name).stat().st_size > 0, name
    info, metal = _score(recording, out, T_PLATE_K, T_TAPE_K)
    raw_median_k = info["classes"]["metal"]["apparent_k"]["median"]
    assert raw_median_k < T_PLATE_K - 15.0  # the raw image is ~21 K too cold: the correction matters
    fitted = {m["label"]: m for m in info["materials"]}
    assert fitted["metal"]["normal_emissivity"] < 0.2 < 0.8 < fitted["dielectric"]["normal_emissivity"]
    assert (np.load(out / "poses.npy")[:, 2, 3] > 0).all()

    # the seed's per-pixel fit on the same registered stack: bare metal is not recovered
    baseline_k = read_image(out / "baseline_k.tiff").image
    fitted_metal = metal & np.isfinite(baseline_k)
    assert fitted_metal.sum() > 1000
    assert np.mean(np.abs(baseline_k[fitted_metal] - T_PLATE_K) <= 2.0) < 0.2
    assert info["baseline"]["metal"]["pixels"] >= fitted_metal.sum()

    assert main(args) == 2  # the folder exists now


@pytest.mark.slow
def test_without_contact_the_metal_is_said_to_be_undetermined(
    recording: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str], caplog: pytest.LogCaptureFixture
) -> None:
    """`--no-contact` on the same recording: radiometry alone leaves the bare metal's temperature to a few
    kelvin; the printed summary, the log (stderr) and summary.yml say so and name what would determine it."""
    out = tmp_path / "out"
    args = ["emissivity", str(recording / "emissivity.bag"), "--target", str(recording / "target.yml")]
    args += ["--calibration", str(recording / "true_calibration.yml"), "--out", str(out), "--no-contact"]
    assert main(args) == 0
    printed = capsys.readouterr().out
    assert "warning: the metal's corrected temperature is poorly determined" in printed
    logged = [r.getMessage() for r in caplog.records if r.levelname == "WARNING"]
    assert any("metal's corrected temperature is poorly determined" in m for m in logged), logged
    info = yaml.safe_load((out / "summary.yml").read_text())
    assert info["constraints"]["contact_sigma_k"] is None
    metal = info["determination"]["metal"]
    assert not metal["determined"] and metal["median_sigma_k"] > 1.0
    assert any("median sigma" in r for r in metal["reasons"])
    fixes = " ".join(metal["would_determine_it"])
    assert "thermal contact" in fixes and "--ambient-k" in fixes and "oblique" in fixes
    assert info["determination"]["dielectric"]["determined"]


@pytest.fixture(scope="module")
def oxidised(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from thermomap.sim.recording import write_recording
    from thermomap.sim.scenarios import OxidisedPlateOptions, simulate_oxidised_plate

    out = tmp_path_factory.mktemp("emis_ox") / "rec"
    write_recording(simulate_oxidised_plate(OxidisedPlateOptions(frames=8), seed=3), out)
    return out


@pytest.mark.slow
def test_emissivity_defaults_on_the_oxidised_plate(oxidised: Path, tmp_path: Path) -> None:
    """The second, different recording (oxidised aluminium n 3.0, k 10.8, elliptic tags, other tape
    layout, 283 K room, the orbit the other way round): the same numbers with the defaults."""
    from thermomap.sim.scenarios import OxidisedPlateOptions
    from thermomap.targets import load_target

    assert load_target(oxidised / "target.yml").marker.kind == "ellipse"
    out = tmp_path / "out"
    args = ["-q", "emissivity", str(oxidised / "emissivity.bag"), "--target", str(oxidised / "target.yml")]
    args += ["--calibration", str(oxidised / "true_calibration.yml"), "--out", str(out)]
    assert main(args) == 0
    opts = OxidisedPlateOptions()
    info, _ = _score(oxidised, out, opts.plate_temperature_k, opts.tape_temperature_k)
    assert info["frames"]["used"] == 8
    fitted = {m["label"]: m for m in info["materials"]}
    assert abs(fitted["metal"]["normal_emissivity"] - 0.0905) < 0.01  # 4n / ((n + 1)² + k²)


@pytest.mark.slow
def test_viewing_angles_from_the_lidar(recording: Path, tmp_path: Path) -> None:
    """`--angles-from lidar`: the plate plane found in every scan, moved into the camera frame by the
    calibration and interpolated to the image stamps, gives the same viewing angles as the markers."""
    out = tmp_path / "out"
    args = ["-q", "emissivity", str(recording / "emissivity.bag"), "--target", str(recording / "target.yml")]
    args += ["--calibration", str(recording / "true_calibration.yml"), "--out", str(out)]
    assert main([*args, "--angles-from", "lidar"]) == 0
    info = yaml.safe_load((out / "summary.yml").read_text())
    angles = info["viewing_angles"]
    assert angles["source"] == "lidar"
    assert angles["plate_planes"] == angles["clouds"] >= 3
    assert angles["median_abs_difference_to_markers_deg"] < 0.5
    used = info["frames"]["used"]
    assert used + angles["frames_without"] == 12 and used >= 8


def test_angles_from_lidar_need_an_extrinsic(
    recording: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "out"
    args = ["emissivity", str(recording / "emissivity.bag"), "--target", str(recording / "target.yml")]
    args += [
        "--calibration",
        str(recording / "true_intrinsics.yml"),
        "--out",
        str(out),
        "--angles-from",
        "lidar",
    ]
    assert main(args) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "extrinsic" in err[0] and "true_intrinsics.yml" in err[0]
    assert not out.exists()


def test_frames_at_absolute_zero_are_refused(
    recording: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    import dataclasses

    from thermomap.io import BagReader
    from thermomap.io.bags import BagWriter
    from thermomap.topics import DEFAULT_IMAGE_TOPIC

    bad = tmp_path / "bad.bag"
    with BagReader(recording / "emissivity.bag") as bag, BagWriter(bad) as out:
        for frame in bag.images(DEFAULT_IMAGE_TOPIC):
            out.write_image(DEFAULT_IMAGE_TOPIC, dataclasses.replace(frame, image=np.zeros_like(frame.image)))
    args = ["-q", "emissivity", str(bad), "--target", str(recording / "target.yml")]
    args += ["--calibration", str(recording / "true_calibration.yml"), "--out", str(tmp_path / "o")]
    code = main(args)
    err = capsys.readouterr().err
    assert code == 2 and len(err.strip().splitlines()) == 1, err
    assert "absolute zero" in err and str(bad) in err
    assert not (tmp_path / "o").exists()


def test_the_commands_contact_default_is_the_stages() -> None:
    from thermomap.cli.emissivity import DEFAULT_CONTACT_SIGMA_K
    from thermomap.emissivity import DEFAULT_CONTACT_SIGMA_K as LIBRARY_DEFAULT
    from thermomap.pipeline.emissivity import EmissivityRunOptions

    assert DEFAULT_CONTACT_SIGMA_K == LIBRARY_DEFAULT == EmissivityRunOptions().contact_sigma_k
