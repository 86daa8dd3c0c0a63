"""Intrinsic calibration: exact synthetic views (recovery, outliers, covariance) and simulated sequences.

The sequences come from the simulator (``simulate_intrinsics``): ``--lens mild`` (milder
distortion), ``--board small`` (another board) and ``--lens fisheye`` (the fisheye model) are the
configurations besides the default scenario, which ``tests/cli/test_cli_intrinsics.py`` checks
through the command line.
"""

from __future__ import annotations

from typing import Any

import cv2
import numpy as np
import numpy.typing as npt
import pytest

from thermomap.calib.intrinsic import (
    IntrinsicResult,
    SequenceCalibration,
    calibrate_intrinsics,
    calibrate_sequence,
    reprojection_residuals,
)
from thermomap.camera import Intrinsics
from thermomap.errors import CalibrationError
from thermomap.geometry import so3_exp
from thermomap.targets import CheckerboardPattern, PlateTarget

WIDTH, HEIGHT = 640, 480
K_TRUE = np.array([[800.0, 0.0, 330.0], [0.0, 798.0, 235.0], [0.0, 0.0, 1.0]])
DIST_TRUE = np.array([-0.25, 0.12, 0.001, -0.0008, -0.03])
FISHEYE_K = np.array([[330.0, 0.0, 321.0], [0.0, 329.0, 242.0], [0.0, 0.0, 1.0]])
FISHEYE_DIST = np.array([-0.02, 0.004, -0.001, 0.0002])
OBJECT = CheckerboardPattern((7, 9), 0.06, (0.1, 0.08)).object_points()


RNG_SEED = 1234  # seeds the rng fixture of tests/conftest.py


def synthetic_views(
    rng: np.random.Generator, n_views: int, noise_px: float, *, fisheye: bool = False
) -> tuple[list[npt.NDArray[np.float64]], list[npt.NDArray[np.float64]]]:
    """Views of the 7x9 board spread over the image, tilted up to 40 deg, projected exactly plus noise."""
    K, dist = (FISHEYE_K, FISHEYE_DIST) if fisheye else (K_TRUE, DIST_TRUE)
    views, poses = [], []
    centre = OBJECT.mean(axis=0)
    while len(views) < n_views:
        R = so3_exp(np.radians(rng.uniform(-40, 40, 3) * [1.0, 1.0, 0.5]))
        direction = np.array([rng.uniform(-0.35, 0.35), rng.uniform(-0.25, 0.25), 1.0])
        t = direction * rng.uniform(0.7, 1.4) * (0.6 if fisheye else 1.0) - R @ centre
        rvec = cv2.Rodrigues(R)[0]
        if fisheye:
            uv, _ = cv2.fisheye.projectPoints(OBJECT.reshape(-1, 1, 3), rvec, t, K, dist)
        else:
            uv, _ = cv2.projectPoints(OBJECT, rvec, t, K, dist)
        uv = uv.reshape(-1, 2)
        points_cam = OBJECT @ R.T + t
        inside = (uv[:, 0] > 5) & (uv[:, 0] < WIDTH - 5) & (uv[:, 1] > 5) & (uv[:, 1] < HEIGHT - 5)
        if inside.all() and (points_cam[:, 2] > 0.2).all():
            views.append(uv + rng.normal(0.0, noise_px, uv.shape))
            T = np.eye(4)
            T[:3, :3], T[:3, 3] = R, t
            poses.append(T)
    return views, poses


def test_pinhole_recovers_the_camera(rng: np.random.Generator) -> None:
    views, poses = synthetic_views(rng, 20, 0.05)
    result = calibrate_intrinsics(views, OBJECT, (WIDTH, HEIGHT))
    intr = result.intrinsics
    assert intr.model == "pinhole" and intr.size == (WIDTH, HEIGHT)
    truth = np.concatenate([[800.0, 798.0, 330.0, 235.0], DIST_TRUE])
    assert np.all(np.abs(result.parameters - truth) < 5.0 * result.std), (
        result.parameters - truth
    ) / result.std
    assert result.rms_px == pytest.approx(0.05 * np.sqrt(2.0), rel=0.15)  # 2D RMS of iid 0.05 px per axis
    assert result.rejected.size == 0 and result.used.tolist() == list(range(20))
    np.testing.assert_allclose(result.T_cam_target[:, :3, 3], np.array(poses)[:, :3, 3], atol=5e-3)
    residual = reprojection_residuals(intr, result.T_cam_target[3], OBJECT, views[3])
    np.testing.assert_allclose(residual, result.residuals_px[3], atol=1e-6)


def test_standard_deviations_match_opencv(rng: np.random.Generator) -> None:
    views, _ = synthetic_views(rng, 12, 0.1)
    result = calibrate_intrinsics(views, OBJECT, (WIDTH, HEIGHT))
    out = cv2.calibrateCameraExtended(
        [OBJECT.astype(np.float32)] * len(views),
        [v.astype(np.float32) for v in views],
        (WIDTH, HEIGHT),
        None,
        None,
    )
    np.testing.assert_allclose(result.std, out[5].ravel()[:9], rtol=1e-3)
    assert result.rms_px == pytest.approx(out[0], rel=1e-6)
    assert result.std_of("cx") == result.std[2]


def test_standard_deviations_predict_the_spread(rng: np.random.Generator) -> None:
    """Over repeated noise draws on the same poses, errors / reported σ have unit RMS (within sampling)."""
    views, _ = synthetic_views(rng, 10, 0.0)
    truth = np.concatenate([[800.0, 798.0, 330.0, 235.0], DIST_TRUE])
    ratios = []
    for _ in range(12):
        noisy = [v + rng.normal(0.0, 0.1, v.shape) for v in views]
        result = calibrate_intrinsics(noisy, OBJECT, (WIDTH, HEIGHT))
        ratios.append((result.parameters - truth)[:4] / result.std[:4])
    spread = float(np.sqrt(np.mean(np.square(ratios))))
    assert 0.7 < spread < 1.35, spread


def test_outlier_view_is_rejected(rng: np.random.Generator) -> None:
    views, _ = synthetic_views(rng, 15, 0.05)
    views[6] = views[6] + rng.normal(0.0, 0.8, views[6].shape)  # a badly detected view
    result = calibrate_intrinsics(views, OBJECT, (WIDTH, HEIGHT))
    assert result.rejected.tolist() == [6] and 6 not in result.used.tolist()
    assert result.rejected_rms_px[0] > 5 * np.median(result.per_view_rms_px)
    assert abs(result.intrinsics.fx - 800.0) < 5 * result.std[0]
    kept = calibrate_intrinsics(views, OBJECT, (WIDTH, HEIGHT), max_rejected_fraction=0.0)
    assert kept.rejected.size == 0 and kept.rms_px > 2 * result.rms_px


def test_initial_guess_and_per_view_object_points(rng: np.random.Generator) -> None:
    views, _ = synthetic_views(rng, 10, 0.05)
    initial = Intrinsics("pinhole", [[780.0, 0, 320], [0, 780.0, 240], [0, 0, 1]], np.zeros(5), WIDTH, HEIGHT)
    result = calibrate_intrinsics(views, [OBJECT] * len(views), (WIDTH, HEIGHT), initial=initial)
    assert abs(result.intrinsics.fx - 800.0) < 5 * result.std[0]


def test_fisheye_recovers_the_camera(rng: np.random.Generator) -> None:
    views, _ = synthetic_views(rng, 15, 0.05, fisheye=True)
    result = calibrate_intrinsics(views, OBJECT, (WIDTH, HEIGHT), model="fisheye")
    assert result.intrinsics.model == "fisheye" and result.parameter_names[-1] == "k4"
    truth = np.concatenate([np.array([330.0, 329.0, 321.0, 242.0]), FISHEYE_DIST])
    assert np.all(np.abs(result.parameters - truth) < 5.0 * result.std), (
        result.parameters - truth
    ) / result.std
    assert result.rms_px < 0.1


@pytest.mark.parametrize(
    ("kwargs", "error", "fragment"),
    [
        ({"views": 5}, CalibrationError, "too few"),
        ({"shape": (63, 3)}, ValueError, "image_points[0] must have shape (N, 2)"),
        ({"model": "kannala"}, ValueError, "model must be"),
        ({"initial": "fisheye"}, ValueError, "initial intrinsics are fisheye"),
        ({"size": (0, 480)}, ValueError, "image_size"),
    ],
)
def test_bad_input(
    rng: np.random.Generator, kwargs: dict[str, Any], error: type[Exception], fragment: str
) -> None:
    views, _ = synthetic_views(rng, kwargs.get("views", 8), 0.05)
    if "shape" in kwargs:
        views[0] = np.zeros(kwargs["shape"])
    initial = None
    if kwargs.get("initial") == "fisheye":
        initial = Intrinsics("fisheye", FISHEYE_K, FISHEYE_DIST, WIDTH, HEIGHT)
    with pytest.raises(error) as info:
        calibrate_intrinsics(
            views,
            OBJECT,
            kwargs.get("size", (WIDTH, HEIGHT)),
            model=kwargs.get("model", "pinhole"),
            initial=initial,
        )
    assert fragment in str(info.value)


# ------------------------------------------------------------------------------ simulated sequences
def simulated(lens: str, board: str, poses: int) -> dict[str, Any]:
    """A simulated intrinsics recording (seed 0, frames in memory) and its truth.

    Holds of 0.2 s and moves of 0.04 s (5 still frames per pose, one smeared frame between poses)
    keep the rendering short; the poses are those of the default timing (they are drawn first).
    """
    from thermomap.sim.scenarios import IntrinsicsOptions, simulate_intrinsics

    options = IntrinsicsOptions(lens=lens, board=board, poses=poses, hold_s=0.2, move_s=0.04)  # type: ignore[arg-type]
    rec = simulate_intrinsics(options, 0)
    return {
        "frames": rec.images,
        "target": rec.target,
        "truth": rec.rig.intrinsics,
        "kind": rec.arrays["image_kind"],
    }


def check_done_criteria(
    calibration: SequenceCalibration, truth: Intrinsics, kind: npt.NDArray[np.str_]
) -> None:
    result: IntrinsicResult = calibration.result
    intr = result.intrinsics
    assert abs(intr.fx / truth.fx - 1) < 0.002 and abs(intr.fy / truth.fy - 1) < 0.002, (intr.fx, intr.fy)
    assert abs(intr.cx - truth.cx) < 1.0 and abs(intr.cy - truth.cy) < 1.0, (intr.cx, intr.cy)
    assert result.rms_px <= 0.15
    # every used view is a still run of a full board; cut, small, absent and moving frames are not
    for view in calibration.selection.selected:
        assert set(kind[view.first_frame : view.last_frame + 1].tolist()) == {"full"}
    rejected_kinds = {
        k for v in calibration.selection.rejected for k in kind[v.first_frame : v.last_frame + 1]
    }
    assert {"moving", "cut", "small", "absent"} <= rejected_kinds


def test_sequence_mild_lens() -> None:
    """``--lens mild``: a longer lens with mild distortion (default board)."""
    sim = simulated("mild", "default", 25)
    calibration = calibrate_sequence(sim["frames"], sim["target"])
    check_done_criteria(calibration, sim["truth"], sim["kind"])
    assert calibration.n_frames == len(sim["frames"])


def test_sequence_small_board() -> None:
    """``--board small``: 5 x 6 inner corners of 45 mm, whose half turn the colours decide.

    With 30 corners a view, the principal point needs more views than the 7 x 9 board (σ ≈ 0.6 px
    from 21 views on the simulator's frames): 40 poses give σ ≈ 0.45 px.
    """
    sim = simulated("smokebot", "small", 40)
    target = sim["target"]
    assert isinstance(target, PlateTarget) and target.pattern.inner_corners == (5, 6)
    calibration = calibrate_sequence(sim["frames"], target)
    check_done_criteria(calibration, sim["truth"], sim["kind"])
    rules = {v.detection.orientation_rule for v in calibration.selection.selected if v.detection is not None}
    assert rules == {"colour"}


@pytest.mark.slow
def test_sequence_fisheye() -> None:
    """``--lens fisheye`` calibrated with the fisheye model (no initial guess)."""
    sim = simulated("fisheye", "default", 16)
    calibration = calibrate_sequence(sim["frames"], sim["target"], model="fisheye")
    assert calibration.result.intrinsics.model == "fisheye"
    check_done_criteria(calibration, sim["truth"], sim["kind"])
