"""FLIR's full conversion: against an independent implementation (flyr) on the two real sample frames and on
simulated frames, the constants read against ExifTool's, and the model's own properties."""

from __future__ import annotations

import io
import itertools
import os
import re
import struct
from pathlib import Path

import numpy as np
import pytest

from thermomap.errors import InputError
from thermomap.io.flir import flir_frame_from_kelvin, flir_kelvin, read_flir, write_flir_jpeg
from thermomap.radiometry.flir import (
    Atmosphere,
    CameraConstants,
    FlirModel,
    ObjectParameters,
    atmospheric_transmission,
    flir_model_from_dict,
    flir_model_to_dict,
    load_flir_model,
    raw_from_temperature,
    temperature_from_raw,
)
from thermomap.radiometry.planck import temperature_from_signal

ROOT = Path(__file__).resolve().parents[2]
DATA = Path(os.environ.get("THERMOMAP_DATA", ROOT.parent / "shared" / "data")) / "flir-fff"
FRAMES = ["frame_000000.fff", "frame_000000_le.fff"]

SECOND = FlirModel(
    CameraConstants(R1=16125.788, R2=0.010903412, B=1420.1, F=1.3, O=-5588.0),
    Atmosphere(alpha1=0.0066, alpha2=0.0126, beta1=-0.0023, beta2=-0.0067, x=1.9),
    ObjectParameters(
        emissivity=0.7,
        distance_m=120.0,
        reflected_k=275.0,
        atmosphere_k=303.0,
        relative_humidity=0.8,
        window_k=310.0,
        window_transmission=0.85,
    ),
)


def _flyr_kelvin(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """flyr's raw values and kelvin for an FFF file (flyr reads both records; its conversion)."""
    thermal = pytest.importorskip("flyr.thermal")
    thermogram = pytest.importorskip("flyr.thermogram")
    data = path.read_bytes()
    bo = ">" if struct.unpack_from(">I", data, 20)[0] == 100 else "<"
    offset, n = struct.unpack_from(bo + "II", data, 24)
    records = {}
    for i in range(n):
        kind, _, _, _, off, length = struct.unpack_from(bo + "HHIIII", data, offset + 32 * i)
        records[kind] = (0, 0, off, length)
    stream = io.BytesIO(data)
    _, _, raw = thermal.parse_raw_data(stream, records[1])
    info = thermal.parse_camera_info(stream, records[32])
    return np.asarray(raw), np.asarray(thermogram.FlyrThermogram(raw, info).kelvin, dtype=np.float64)


def _exiftool(path: Path) -> dict[str, str]:
    text = path.with_suffix(".exiftool.txt").read_text(encoding="utf-8")
    return {
        k.strip(): v.strip() for k, v in (line.split(":", 1) for line in text.splitlines() if ":" in line)
    }


def _number(value: str) -> float:
    match = re.match(r"-?[\d.]+", value)
    assert match, value
    return float(match.group(0))


@pytest.mark.parametrize("name", FRAMES)
def test_real_frames_agree_with_flyr_within_0_01_k(name: str) -> None:
    path = DATA / name
    if not path.is_file():
        pytest.skip(f"real data not found at {path} (set THERMOMAP_DATA)")
    raw_ref, kelvin_ref = _flyr_kelvin(path)
    frame = read_flir(path)
    np.testing.assert_array_equal(frame.raw, raw_ref)
    kelvin = flir_kelvin(frame, path)
    assert np.max(np.abs(kelvin - kelvin_ref)) < 0.01
    if frame.model.object.distance_m > 0:  # the atmosphere matters at 50 m: the plain inversion is off
        plain = temperature_from_signal(frame.raw, frame.model.camera.planck)
        assert np.max(np.abs(plain - kelvin_ref)) > 0.3


@pytest.mark.parametrize("name", FRAMES)
def test_real_frames_constants_equal_exiftool(name: str) -> None:
    path = DATA / name
    if not path.is_file():
        pytest.skip(f"real data not found at {path} (set THERMOMAP_DATA)")
    tags = _exiftool(path)
    m = read_flir(path).model
    c, a, o = m.camera, m.atmosphere, m.object
    ours = {
        "Planck R1": c.R1,
        "Planck R2": c.R2,
        "Planck B": c.B,
        "Planck F": c.F,
        "Planck O": c.O,
        "Atmospheric Trans Alpha 1": a.alpha1,
        "Atmospheric Trans Alpha 2": a.alpha2,
        "Atmospheric Trans Beta 1": a.beta1,
        "Atmospheric Trans Beta 2": a.beta2,
        "Atmospheric Trans X": a.x,
        "Emissivity": o.emissivity,
        "Object Distance": o.distance_m,
        "Reflected Apparent Temperature": o.reflected_k - 273.15,
        "Atmospheric Temperature": o.atmosphere_k - 273.15,
        "IR Window Temperature": o.window_k - 273.15,
        "IR Window Transmission": o.window_transmission,
        "Relative Humidity": 100 * o.relative_humidity,
    }
    for tag, value in ours.items():
        printed = tags[tag]
        decimals = len(printed.split()[0].split(".")[1]) if "." in printed.split()[0] else 0
        assert abs(value - _number(printed)) <= 0.5 * 10**-decimals + 1e-9, (tag, value, printed)
    assert read_flir(path).camera["camera_model"] == tags["Camera Model"]


def test_simulated_jpeg_agrees_with_flyr_on_a_second_configuration(tmp_path: Path) -> None:
    flyr = pytest.importorskip("flyr")
    # A smooth scene, as thermal images are (flyr reads at most 2 bytes a pixel of the raw PNG).
    yy, xx = np.mgrid[0:48, 0:64]
    kelvin = 290.0 + 40.0 * np.exp(-((xx - 30.0) ** 2 + (yy - 20.0) ** 2) / 300.0) + 0.01 * xx
    for model in (SECOND, SECOND.with_object(distance_m=0.0, window_transmission=1.0, emissivity=0.98)):
        frame = flir_frame_from_kelvin(kelvin, model, {"camera_model": "second"})
        path = tmp_path / "second.jpg"
        write_flir_jpeg(path, frame)
        ref = np.asarray(flyr.unpack(str(path)).kelvin, dtype=np.float64)
        ours = flir_kelvin(read_flir(path), path)
        assert np.max(np.abs(ours - ref)) < 0.01
        assert np.max(np.abs(ours - kelvin)) < 0.1  # one raw count is below 0.1 K here


def test_forward_and_inverse_agree_and_reduce_to_planck() -> None:
    t = np.linspace(250.0, 420.0, 50)
    back = temperature_from_raw(raw_from_temperature(t, SECOND), SECOND)
    np.testing.assert_allclose(back, t, atol=1e-8)
    plain = FlirModel(SECOND.camera)
    raw = raw_from_temperature(t, plain)
    np.testing.assert_allclose(
        temperature_from_raw(raw, plain), temperature_from_signal(raw, SECOND.camera.planck)
    )
    # A window and air between camera and a hot object make the plain inversion read it colder.
    assert np.all(
        temperature_from_signal(raw_from_temperature(t[t > 320], SECOND), SECOND.camera.planck) < t[t > 320]
    )


def test_atmospheric_transmission() -> None:
    assert atmospheric_transmission(0.0, 0.5, 293.15) == pytest.approx(1.0)
    taus = [atmospheric_transmission(d, 0.5, 293.15) for d in (1.0, 10.0, 100.0, 1000.0)]
    assert all(1.0 > a > b > 0.0 for a, b in itertools.pairwise(taus))
    assert atmospheric_transmission(100.0, 0.9, 303.15) < atmospheric_transmission(100.0, 0.1, 303.15)


def test_yaml_round_trip_and_partial_changes(tmp_path: Path) -> None:
    import yaml

    path = tmp_path / "radiometry.yml"
    path.write_text(yaml.safe_dump(flir_model_to_dict(SECOND)), encoding="utf-8")
    assert load_flir_model(path) == SECOND
    path.write_text("object: {emissivity: 0.5, distance_m: 3}\n", encoding="utf-8")
    changed = load_flir_model(path, base=SECOND)
    assert changed.object.emissivity == 0.5 and changed.object.distance_m == 3.0
    assert changed.camera == SECOND.camera and changed.object.window_k == SECOND.object.window_k
    for bad in ("object: {emisivity: 0.5}\n", "camera: {B: 1400}\n", "object: {emissivity: 0}\n", "[1, 2]\n"):
        path.write_text(bad, encoding="utf-8")
        with pytest.raises(InputError, match=r"radiometry\.yml"):
            load_flir_model(path)


@pytest.mark.parametrize(
    "constants",
    [dict(R1=0.0), dict(R1=1e4, R2=0.0), dict(R1=1e4, B=-3.0), dict(R1=float("nan"))],
)
def test_constants_that_make_the_inversion_undefined_are_refused(constants: dict[str, float]) -> None:
    with pytest.raises(ValueError, match="Planck"):
        CameraConstants(**constants)


def test_objects_signal_unrecoverable_is_refused() -> None:
    model = flir_model_from_dict({"camera": {"R1": 1e4, "B": 1400.0}, "object": {"emissivity": 1e-4}})
    with pytest.raises(ValueError, match="cannot be recovered"):
        temperature_from_raw(np.array([100.0]), model)
    with pytest.raises(ValueError, match="model does not hold"):  # beyond the atmospheric model's range
        temperature_from_raw(np.array([100.0]), model.with_object(emissivity=1.0, distance_m=1e6))
