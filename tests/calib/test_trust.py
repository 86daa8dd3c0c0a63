"""Trust checks of an intrinsic calibration: the k-fold held-out error and the refusal reasons.

Exact synthetic views (``synthetic_views`` of ``test_intrinsic``) with known noise: the held-out error of
a well-posed calibration is close to the corner noise; views from one corner of the image, noisy corners
or too few views give the reasons that refuse the calibration.
"""

from __future__ import annotations

import cv2
import numpy as np
import numpy.typing as npt

from thermomap.calib.intrinsic import calibrate_intrinsics
from thermomap.calib.trust import TrustLimits, coverage_fraction, held_out_errors, trust_problems
from thermomap.geometry import so3_exp
from thermomap.targets import CheckerboardPattern

WIDTH, HEIGHT = 640, 480
K_TRUE = np.array([[800.0, 0.0, 330.0], [0.0, 798.0, 235.0], [0.0, 0.0, 1.0]])
DIST_TRUE = np.array([-0.25, 0.12, 0.001, -0.0008, -0.03])
OBJECT = CheckerboardPattern((7, 9), 0.06, (0.1, 0.08)).object_points()

RNG_SEED = 77


def synthetic_views(
    rng: np.random.Generator, n_views: int, noise_px: float
) -> tuple[list[npt.NDArray[np.float64]], None]:
    """Views of the 7x9 board over the image, tilted up to 40 deg, projected exactly plus Gaussian noise."""
    views = []
    centre = OBJECT.mean(axis=0)
    while len(views) < n_views:
        R = so3_exp(np.radians(rng.uniform(-40, 40, 3) * [1.0, 1.0, 0.5]))
        t = np.array([rng.uniform(-0.35, 0.35), rng.uniform(-0.25, 0.25), 1.0]) * rng.uniform(0.7, 1.4)
        uv, _ = cv2.projectPoints(OBJECT, cv2.Rodrigues(R)[0], t - R @ centre, K_TRUE, DIST_TRUE)
        uv = uv.reshape(-1, 2)
        if ((uv > 5) & (uv < [WIDTH - 5, HEIGHT - 5])).all():
            views.append(uv + rng.normal(0.0, noise_px, uv.shape))
    return views, None


def test_held_out_error_of_a_good_calibration_is_near_the_corner_noise(rng: np.random.Generator) -> None:
    views, _ = synthetic_views(rng, 15, 0.1)
    result = calibrate_intrinsics(views, OBJECT, (WIDTH, HEIGHT))
    held = held_out_errors(views, OBJECT, result, folds=5)
    assert held.folds == 5 and np.isfinite(held.per_view_rms_px).all()
    # noise 0.1 px per coordinate: fit RMS ~0.14 px; held-out a little larger (the model is not its own)
    assert result.rms_px < held.rms_px < 0.25, (result.rms_px, held.rms_px)
    assert trust_problems(result, views, held) == []


def test_noisy_corners_and_few_views_are_refused(rng: np.random.Generator) -> None:
    views, _ = synthetic_views(rng, 8, 1.5)
    result = calibrate_intrinsics(views, OBJECT, (WIDTH, HEIGHT), min_views=3)
    held = held_out_errors(views, OBJECT, result)
    problems = trust_problems(result, views, held, TrustLimits(min_views=10))
    text = "; ".join(problems)
    assert "fit RMS" in text and "held-out error" in text and "8 views used (< 10)" in text, text


def test_views_in_one_corner_cover_too_little(rng: np.random.Generator) -> None:
    views, _ = synthetic_views(rng, 10, 0.05)
    shrunk = [0.3 * v for v in views]  # every corner squeezed into the top-left of the image
    assert coverage_fraction(shrunk, (WIDTH, HEIGHT)) < 0.3 < coverage_fraction(views, (WIDTH, HEIGHT))
    result = calibrate_intrinsics(views, OBJECT, (WIDTH, HEIGHT))
    assert any("cover" in p for p in trust_problems(result, shrunk, None))
