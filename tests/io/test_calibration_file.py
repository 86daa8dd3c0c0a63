"""calibration_file.yml / thermal_intrinsics.yml: the seed's examples, round trips, repairs, bad files."""

from __future__ import annotations

import logging
import time
from pathlib import Path

import cv2
import numpy as np
import pytest

from thermomap.camera.intrinsics import Intrinsics
from thermomap.errors import InputError
from thermomap.io.calibration_file import (
    CalibrationFile,
    read_calibration,
    read_intrinsics,
    write_calibration,
    write_intrinsics,
)
from thermomap.io.opencv_yaml import read_opencv_yaml, write_opencv_yaml

SEED_INTRINSICS = """\
%YAML:1.0
calibrationDate: "Mon Jun 13 15:12:33 2016\\n"
cameraMatrix: !!opencv-matrix
   rows: 3
   cols: 3
   dt: d
   data: [ 7.9779318641666737e+02, 0., 3.9059562691094516e+02,
           0., 7.9779318641666737e+02, 2.8346012164769610e+02,
           0., 0., 1. ]
distCoeffs: !!opencv-matrix
   rows: 5
   cols: 1
   dt: d
   data: [ -1.1367139173063034e-01, -6.8754577114807203e-01,
            9.9828733379039186e-04, 6.7004617733327334e-03,
            1.8637294421462314e+00 ]
"""

SEED_EXTRINSICS = """\
extrinsicRotTrans: !!opencv-matrix
   rows: 3
   cols: 4
   dt: f
   data: [ -2.02291012e-02, -1.30996799e+00, -3.50462832e-03,
            8.42574081e+01, -4.25581560e-02, 5.14101516e-03,
           -9.01831210e-01, -6.02842426e+00, 9.46532905e-01,
           -3.29444781e-02, -4.46327366e-02, 1.28000809e+02 ]
"""

SEED_CALIBRATION = SEED_INTRINSICS.replace("15:12:33", "17:40:09") + SEED_EXTRINSICS


def _random_rotation(rng: np.random.Generator) -> np.ndarray:
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    q = q * np.sign(np.diag(r))
    return q if np.linalg.det(q) > 0 else -q


def _random_spd(rng: np.random.Generator, n: int, scale: float) -> np.ndarray:
    a = rng.normal(size=(n, n))
    return np.asarray(scale * (a @ a.T + n * np.eye(n)))


def _write(tmp_path: Path, text: str, name: str = "calibration_file.yml") -> Path:
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path


def _entries(block: np.ndarray, **extra: object) -> dict[str, object]:
    return {
        "cameraMatrix": np.diag([500.0, 500.0, 1.0]),
        "distCoeffs": np.zeros((5, 1)),
        "extrinsicRotTrans": block,
        **extra,
    }


def _pinhole(rng: np.random.Generator) -> Intrinsics:
    K = np.array(
        [[rng.uniform(300, 900), 0.0, rng.uniform(300, 340)], [0.0, 0.0, rng.uniform(240, 270)], [0, 0, 1]]
    )
    K[1, 1] = K[0, 0] * rng.uniform(0.98, 1.02)
    return Intrinsics("pinhole", K, rng.normal(scale=0.1, size=5), 640, 512)


def test_seed_calibration_loads_with_warnings(tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    path = _write(tmp_path, SEED_CALIBRATION)
    with caplog.at_level(logging.WARNING, logger="thermomap.io.calibration_file"):
        calib = read_calibration(path)
    messages = [r.getMessage() for r in caplog.records if r.levelno == logging.WARNING]
    assert len(messages) == 2
    assert any("millimetres" in m for m in messages)
    assert any("nearest rotation" in m and "Frobenius deviation" in m and "°" in m for m in messages)
    assert calib.warnings == tuple(messages)
    assert calib.date == "Mon Jun 13 17:40:09 2016"
    assert calib.intrinsics.model == "pinhole" and calib.intrinsics.fx == pytest.approx(797.79318641666737)
    assert calib.intrinsics.dist[4] == pytest.approx(1.8637294421462314)

    T = calib.T_cam_lidar
    assert T is not None
    R = T[:3, :3]
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(R) == pytest.approx(1.0, abs=1e-12)
    np.testing.assert_allclose(T[:3, 3], [0.0843, -0.0060, 0.1280], atol=5e-5)
    np.testing.assert_array_equal(T[3], [0, 0, 0, 1])
    # The repair is the polar factor of the stored block: the rotation nearest to it.
    stored = np.array(read_opencv_yaml(path)["extrinsicRotTrans"], dtype=np.float64)[:, :3]
    U, _, Vt = np.linalg.svd(stored)
    np.testing.assert_allclose(R, U @ Vt, atol=1e-12)


def test_seed_intrinsics_load(tmp_path: Path) -> None:
    path = _write(tmp_path, SEED_INTRINSICS, "thermal_intrinsics.yml")
    intrinsics = read_intrinsics(path)
    assert intrinsics.model == "pinhole" and intrinsics.size == (0, 0)
    assert intrinsics.cx == pytest.approx(390.59562691094516) and intrinsics.cy == pytest.approx(
        283.46012164769610
    )
    calib = read_calibration(path)
    assert calib.T_cam_lidar is None and calib.warnings == () and calib.covariance is None


@pytest.mark.parametrize("model", ["pinhole", "fisheye"])
def test_calibration_round_trip_is_exact(tmp_path: Path, model: str) -> None:
    rng = np.random.default_rng(5 if model == "pinhole" else 6)
    base = _pinhole(rng)
    dist = rng.normal(scale=0.05, size=4 if model == "fisheye" else 5)
    intrinsics = Intrinsics(model, base.K, dist, 1920, 1208)  # type: ignore[arg-type]
    T = np.eye(4)
    T[:3, :3] = _random_rotation(rng)
    T[:3, 3] = rng.normal(scale=0.2, size=3)
    covariance = _random_spd(rng, 6, 1e-6)
    calib = CalibrationFile(
        intrinsics, T, "Tue Feb  3 04:05:06 2026", 0.4321, covariance, {"operator": "h2", "poses": 12}
    )
    path = tmp_path / "calibration_file.yml"
    write_calibration(path, calib)
    back = read_calibration(path)
    assert back.warnings == ()
    assert back.intrinsics.model == model and back.intrinsics.size == (1920, 1208)
    np.testing.assert_array_equal(back.intrinsics.K, intrinsics.K)
    np.testing.assert_array_equal(back.intrinsics.dist, intrinsics.dist)
    assert back.T_cam_lidar is not None and back.covariance is not None
    np.testing.assert_array_equal(back.T_cam_lidar, T)
    np.testing.assert_array_equal(back.covariance, covariance)
    assert back.rms == 0.4321 and back.date == calib.date and back.extra == calib.extra

    storage = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    try:
        np.testing.assert_array_equal(storage.getNode("extrinsicRotTrans").mat(), T[:3, :4])
        np.testing.assert_array_equal(storage.getNode("cameraMatrix").mat(), intrinsics.K)
        assert storage.getNode("distortionModel").string() == model
        assert storage.getNode("translationUnit").string() == "m"
        assert storage.getNode("calibrationDate").string() == calib.date  # no stray newline
    finally:
        storage.release()


def test_intrinsics_round_trip_and_default_date(tmp_path: Path) -> None:
    rng = np.random.default_rng(8)
    intrinsics = _pinhole(rng)
    path = tmp_path / "thermal_intrinsics.yml"
    write_intrinsics(path, intrinsics, rms=0.21, extra={"views": 17})
    back = read_intrinsics(path)
    np.testing.assert_array_equal(back.K, intrinsics.K)
    np.testing.assert_array_equal(back.dist, intrinsics.dist)
    assert back.size == intrinsics.size
    calib = read_calibration(path)
    assert calib.rms == 0.21 and calib.extra == {"views": 17} and calib.T_cam_lidar is None
    time.strptime(calib.date, "%a %b %d %H:%M:%S %Y")  # asctime format
    entries = read_opencv_yaml(path)
    assert "extrinsicRotTrans" not in entries and entries["calibrationDate"] == calib.date


def test_polar_decomposition_recovers_the_rotation(tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    rng = np.random.default_rng(9)
    R_true = _random_rotation(rng)
    stretch = np.eye(3) + 0.05 * (lambda a: (a + a.T) / 2)(rng.normal(size=(3, 3)))
    block = np.hstack([R_true @ stretch, [[0.1], [0.2], [-0.3]]])
    path = tmp_path / "calibration_file.yml"
    write_opencv_yaml(path, _entries(block, translationUnit="m"))
    with caplog.at_level(logging.WARNING):
        calib = read_calibration(path)
    assert calib.T_cam_lidar is not None
    np.testing.assert_allclose(calib.T_cam_lidar[:3, :3], R_true, atol=1e-12)
    np.testing.assert_array_equal(calib.T_cam_lidar[:3, 3], [0.1, 0.2, -0.3])
    assert len(calib.warnings) == 1 and "nearest rotation" in calib.warnings[0]
    assert [r.getMessage() for r in caplog.records] == list(calib.warnings)


def test_float32_storage_noise_is_repaired_silently(tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    rng = np.random.default_rng(10)
    block = np.hstack([_random_rotation(rng), [[0.05], [-0.02], [0.1]]]).astype(np.float32)
    path = tmp_path / "calibration_file.yml"
    write_opencv_yaml(path, _entries(block))
    with caplog.at_level(logging.WARNING):
        calib = read_calibration(path)
    assert calib.warnings == () and not caplog.records
    assert calib.T_cam_lidar is not None
    R = calib.T_cam_lidar[:3, :3]
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
    np.testing.assert_allclose(R, block[:, :3], atol=1e-6)


def test_explicit_millimetres_convert_translation_and_covariance(tmp_path: Path) -> None:
    rng = np.random.default_rng(12)
    R = _random_rotation(rng)
    covariance = _random_spd(rng, 6, 1.0)
    path = tmp_path / "calibration_file.yml"
    block = np.hstack([R, [[1.0], [2.0], [3.0]]])
    write_opencv_yaml(path, _entries(block, translationUnit="mm", extrinsicCovariance=covariance))
    calib = read_calibration(path)
    assert calib.warnings == ()  # a unit that is stated is not guessed
    assert calib.T_cam_lidar is not None and calib.covariance is not None
    np.testing.assert_allclose(calib.T_cam_lidar[:3, 3], [1e-3, 2e-3, 3e-3])
    np.testing.assert_allclose(calib.covariance[:3, :3], covariance[:3, :3])
    np.testing.assert_allclose(calib.covariance[3:, 3:], covariance[3:, 3:] * 1e-6)
    np.testing.assert_allclose(calib.covariance[:3, 3:], covariance[:3, 3:] * 1e-3)


def test_small_translation_without_unit_is_metres(tmp_path: Path) -> None:
    path = tmp_path / "calibration_file.yml"
    block = np.hstack([np.eye(3), [[0.5], [-1.0], [2.0]]])
    write_opencv_yaml(path, _entries(block))
    calib = read_calibration(path)
    assert calib.warnings == () and calib.T_cam_lidar is not None
    np.testing.assert_array_equal(calib.T_cam_lidar[:3, 3], [0.5, -1.0, 2.0])


def test_initial_intrinsics_without_dist(tmp_path: Path) -> None:
    path = tmp_path / "initial_intrinsics.yml"
    write_opencv_yaml(path, {"cameraMatrix": np.array([[400.0, 0, 320], [0, 400, 256], [0, 0, 1]])})
    with pytest.raises(InputError, match="distCoeffs"):
        read_intrinsics(path)
    intrinsics = read_intrinsics(path, allow_missing_dist=True)
    np.testing.assert_array_equal(intrinsics.dist, np.zeros(5))
    assert intrinsics.fx == 400.0


K_TEXT = "cameraMatrix: !!opencv-matrix\n   rows: 3\n   cols: 3\n   dt: d\n   data: [ {k} ]\n"
GOOD_K = "5e2, 0., 320., 0., 5e2, 256., 0., 0., 1."
D_TEXT = "distCoeffs: !!opencv-matrix\n   rows: {n}\n   cols: 1\n   dt: d\n   data: [ {d} ]\n"
GOOD_D = D_TEXT.format(n=5, d="0., 0., 0., 0., 0.")
RT_TEXT = "extrinsicRotTrans: !!opencv-matrix\n   rows: 3\n   cols: {c}\n   dt: d\n   data: [ {d} ]\n"
IDENTITY_RT = "1., 0., 0., 0.1, 0., 1., 0., 0.2, 0., 0., 1., 0.3"


def _with_k_and_d(extra: str) -> str:
    return K_TEXT.format(k=GOOD_K) + GOOD_D + extra


def _with_rt(data: str, cols: int = 4) -> str:
    return _with_k_and_d(RT_TEXT.format(c=cols, d=data))


SMALL_K = K_TEXT.format(k="1., 0., 0., 0.").replace("rows: 3", "rows: 2").replace("cols: 3", "cols: 2")


@pytest.mark.parametrize(
    ("text", "needle"),
    [
        (GOOD_D, "cameraMatrix"),
        (K_TEXT.format(k=GOOD_K), "distCoeffs"),
        (SMALL_K + GOOD_D, "cameraMatrix must be 3x3"),
        (K_TEXT.format(k=GOOD_K.replace("320.", ".Nan")) + GOOD_D, "cameraMatrix holds non-finite"),
        (K_TEXT.format(k=GOOD_K.replace("5e2", "-5e2", 1)) + GOOD_D, "focal"),
        (K_TEXT.format(k=GOOD_K) + D_TEXT.format(n=8, d=", ".join(["0."] * 8)), "distCoeffs must be"),
        (_with_k_and_d("distortionModel: fisheye\n"), "distCoeffs must be 4x1"),
        (_with_k_and_d("distortionModel: kannala\n"), "distortionModel"),
        (_with_k_and_d("imageSize: [ 640 ]\n"), "imageSize"),
        (_with_k_and_d("calibrationDate: 5\n"), "calibrationDate"),
        (_with_k_and_d("rms: -1.\n"), "rms"),
        (_with_rt(", ".join(["1."] * 9), cols=3), "extrinsicRotTrans must be 3x4"),
        (_with_rt(IDENTITY_RT.replace("0.2", ".Inf")), "non-finite"),
        (_with_rt(IDENTITY_RT.replace("1.", "-1.", 1)), "far from a rotation"),
        (_with_rt(IDENTITY_RT.replace("1.", "3.", 1)), "far from a rotation"),
        (_with_rt(IDENTITY_RT) + "translationUnit: inch\n", "translationUnit"),
        (_with_k_and_d("translationUnit: m\n"), "without extrinsicRotTrans"),
        (_with_k_and_d('extrinsicRotTrans: "identity"\n'), "extrinsicRotTrans must be an"),
    ],
)
def test_bad_calibration_files_raise_input_error(tmp_path: Path, text: str, needle: str) -> None:
    path = _write(tmp_path, "%YAML:1.0\n" + text)
    with pytest.raises(InputError) as info:
        read_calibration(path)
    assert str(path) in str(info.value) and needle in str(info.value)


def test_asymmetric_covariance_is_rejected(tmp_path: Path) -> None:
    covariance = np.eye(6)
    covariance[0, 5] = 0.5
    path = tmp_path / "calibration_file.yml"
    block = np.hstack([np.eye(3), np.zeros((3, 1))])
    write_opencv_yaml(path, _entries(block, extrinsicCovariance=covariance))
    with pytest.raises(InputError, match="extrinsicCovariance is not symmetric"):
        read_calibration(path)


def test_calibration_file_validates_its_fields() -> None:
    intrinsics = Intrinsics("pinhole", np.diag([500.0, 500.0, 1.0]), np.zeros(5))
    bad_T = np.eye(4)
    bad_T[3, 0] = 1.0
    with pytest.raises(ValueError, match="last row"):
        CalibrationFile(intrinsics, bad_T)
    with pytest.raises(ValueError, match=r"shape \(4, 4\)"):
        CalibrationFile(intrinsics, np.eye(3))
    with pytest.raises(ValueError, match=r"shape \(6, 6\)"):
        CalibrationFile(intrinsics, covariance=np.eye(5))
    with pytest.raises(ValueError, match="extra"):
        CalibrationFile(intrinsics, extra={"rms": 1.0})
    with pytest.raises(ValueError, match="rms"):
        CalibrationFile(intrinsics, rms=float("nan"))
