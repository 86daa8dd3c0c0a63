"""Circle-grid detection on synthetic thermal frames with exact ground truth.

The frames are rendered here: a pinhole camera with mild radial distortion looks at a heated square
carrying the pattern; each pixel averages 3 × 3 rays (area coverage), then a 0.6 px Gaussian blur and
3-count noise (0.03 K at 0.01 K/count) are applied, and the frame is stored as mono16 counts.
"""

from __future__ import annotations

import functools

import cv2
import numpy as np
import numpy.typing as npt
import pytest

from thermomap.camera import Intrinsics, PinholeCamera
from thermomap.detect.circle_blobs import CircleGridOptions, find_blobs
from thermomap.detect.circle_layout import pattern_symmetries
from thermomap.detect.circle_refine import refine_circles
from thermomap.detect.circles import CircleGridDetection, detect_circle_grids
from thermomap.geometry import Transform, rotation_from_rpy
from thermomap.targets import CircleGridPattern

FloatArray = npt.NDArray[np.float64]

SYMMETRIC = CircleGridPattern("circles_symmetric", (4, 4), 0.08, 0.04, (0.14, 0.14))
FACE_M = 0.6
CAMERA = PinholeCamera(
    Intrinsics(
        "pinhole",
        np.array([[420.0, 0.0, 161.3], [0.0, 421.0, 118.7], [0.0, 0.0, 1.0]]),
        np.array([-0.12, 0.08, 0.0004, -0.0003, 0.0]),
        320,
        240,
    )
)


SUPERSAMPLE = 3


@functools.cache
def _rays() -> FloatArray:
    """(H·W·S², 3) rays through S × S sub-pixel points of every pixel, row-major, computed once."""
    width, height, ss = CAMERA.width, CAMERA.height, SUPERSAMPLE
    sub = (np.arange(ss) + 0.5) / ss - 0.5
    v, u = np.mgrid[0:height, 0:width].astype(np.float64)
    shape = (height, width, ss, ss)
    uu = np.broadcast_to(u[..., None, None] + sub[None, None, None, :], shape).ravel()
    vv = np.broadcast_to(v[..., None, None] + sub[None, None, :, None], shape).ravel()
    return CAMERA.unproject(np.column_stack([uu, vv]))


def _pose(
    rpy_deg: tuple[float, float, float], centre_cam: tuple[float, float, float], size_m: float
) -> Transform:
    R = rotation_from_rpy(*np.deg2rad(rpy_deg))
    centre = np.array([size_m / 2, size_m / 2, 0.0])
    return Transform(R, np.asarray(centre_cam) - R @ centre)


def render(
    pattern: CircleGridPattern,
    T_cam_plane: Transform,
    rng: np.random.Generator,
    *,
    size_m: float = FACE_M,
    contrast_k: float = 1.5,
    missing: tuple[int, ...] = (),
    uneven: bool = False,
    hot: bool = False,
    extra: tuple[tuple[CircleGridPattern, Transform], ...] = (),
) -> tuple[npt.NDArray[np.uint16], FloatArray]:
    """(mono16 frame, (N, 2) true centre pixels) of a plane carrying ``pattern``.

    ``uneven``: each circle's half with ``x > centre`` is only a fifth as cold (a mirror-like circle
    reflecting two different things). ``extra``: more (pattern, pose) planes drawn first.
    """
    width, height, ss = CAMERA.width, CAMERA.height, SUPERSAMPLE
    rays = _rays()
    background_k, face_k = 293.0, 318.0
    value = np.full(rays.shape[0], background_k)
    planes = [*extra, (pattern, T_cam_plane)]
    for k, (pat, T) in enumerate(planes):
        n = T.R[:, 2]
        denom = rays @ n
        with np.errstate(divide="ignore", invalid="ignore"):
            s = (n @ T.t) / denom
        hit = np.flatnonzero(np.isfinite(s) & (s > 0))
        local = (rays[hit] * s[hit, None] - T.t) @ T.R  # plane coordinates of the hit points
        inside_face = (
            (local[:, 0] >= 0) & (local[:, 0] <= size_m) & (local[:, 1] >= 0) & (local[:, 1] <= size_m)
        )
        on = hit[inside_face]
        local = local[inside_face]
        xy = local[:, :2]
        centres = pat.object_points()[:, :2]
        if k == len(planes) - 1 and missing:
            centres = np.delete(centres, list(missing), axis=0)
        d2 = np.sum((xy[:, None, :] - centres[None]) ** 2, axis=2)
        inside = d2.min(axis=1) <= (pat.diameter_m / 2) ** 2
        nearest = centres[np.argmin(d2, axis=1)]
        cold = np.full(xy.shape[0], contrast_k)
        if uneven:
            cold = np.where(xy[:, 0] > nearest[:, 0], contrast_k / 5, contrast_k)
        sign = 1.0 if hot else -1.0
        value[on] = np.where(inside, face_k + sign * cold, face_k)
    image = value.reshape(height, width, ss * ss).mean(axis=2)
    image = cv2.GaussianBlur(image, (0, 0), 0.6)
    counts = np.round(image / 0.01 + rng.normal(0.0, 3.0, image.shape))
    truth, _ = CAMERA.project(T_cam_plane.apply(pattern.object_points()))
    return np.clip(counts, 0, 65535).astype(np.uint16), truth


def _best_ordering(det: CircleGridDetection, truth: FloatArray) -> tuple[int, FloatArray]:
    errors = []
    for k in range(det.orderings.shape[0]):
        e = np.linalg.norm(det.ordered(k) - truth, axis=1)
        errors.append(np.nanmean(e))
    k = int(np.argmin(errors))
    return k, np.linalg.norm(det.ordered(k) - truth, axis=1)


@pytest.mark.parametrize(
    ("rpy_deg", "centre_cam"),
    [((180.0, 0.0, 10.0), (0.0, 0.0, 1.3)), ((180.0 + 35.0, 25.0, -40.0), (0.1, -0.05, 1.6))],
)
def test_grid_centres_are_subpixel_and_ordered(
    rpy_deg: tuple[float, float, float], centre_cam: tuple[float, float, float]
) -> None:
    rng = np.random.default_rng(1)
    T = _pose(rpy_deg, centre_cam, FACE_M)
    image, truth = render(SYMMETRIC, T, rng)
    grids = detect_circle_grids(image, SYMMETRIC)
    assert len(grids) == 1
    det = grids[0]
    assert det.n_found == 16 and det.polarity == "cold"
    k, err = _best_ordering(det, truth)
    assert float(np.sqrt(np.mean(err**2))) < 0.1
    assert float(err.max()) < 0.25
    # the orderings are the 8 symmetries of a square grid; only one of them matches the truth
    assert det.orderings.shape == (8, 16)
    others = [np.nanmean(np.linalg.norm(det.ordered(j) - truth, axis=1)) for j in range(8) if j != k]
    assert min(others) > 0.5 * det.step_px
    # winding of the true ordering: the sign of the true plane → image map's determinant
    pts = SYMMETRIC.object_points()[[0, 1, 4]]
    uv, _ = CAMERA.project(T.apply(pts))
    a, b = uv[1] - uv[0], uv[2] - uv[0]
    expected = np.sign(a[0] * b[1] - a[1] * b[0])
    assert det.windings[k] == expected
    assert sorted(det.windings.tolist()) == [-1] * 4 + [1] * 4


def test_hot_circles_need_the_hot_polarity() -> None:
    rng = np.random.default_rng(2)
    T = _pose((180.0 + 20.0, -15.0, 5.0), (0.02, 0.0, 1.4), FACE_M)
    image, truth = render(SYMMETRIC, T, rng, hot=True)
    assert detect_circle_grids(image, SYMMETRIC, polarity="cold") == []
    for polarity in ("hot", "auto"):
        grids = detect_circle_grids(image, SYMMETRIC, polarity=polarity)
        assert len(grids) == 1 and grids[0].polarity == "hot"
        _, err = _best_ordering(grids[0], truth)
        assert float(err.max()) < 0.25


def test_uneven_circles_keep_their_centres() -> None:
    """Half of each circle barely colder than the face: the centroid is biased, the outline fit is not."""
    rng = np.random.default_rng(3)
    T = _pose((180.0 + 10.0, 10.0, 0.0), (0.0, 0.0, 1.2), FACE_M)
    image, truth = render(SYMMETRIC, T, rng, uneven=True)
    grids = detect_circle_grids(image, SYMMETRIC)
    assert len(grids) == 1 and grids[0].n_found == 16
    _, err = _best_ordering(grids[0], truth)
    assert float(np.sqrt(np.mean(err**2))) < 0.12
    # the thresholded blobs' centroids sit on the colder halves
    blobs = find_blobs(image, "cold")
    d = np.linalg.norm(blobs.centres_uv[:, None, :] - truth[None], axis=2)
    centroid_err = d.min(axis=0)
    assert float(np.median(centroid_err)) > 0.5


def test_missing_circle_is_nan_at_its_index() -> None:
    rng = np.random.default_rng(4)
    T = _pose((180.0 - 15.0, 20.0, 30.0), (-0.05, 0.03, 1.5), FACE_M)
    image, truth = render(SYMMETRIC, T, rng, missing=(6,))
    det = detect_circle_grids(image, SYMMETRIC)[0]
    assert det.n_found == 15
    k, err = _best_ordering(det, truth)
    missing = np.flatnonzero(~np.isfinite(det.ordered(k)).all(axis=1))
    assert missing.tolist() == [6]
    assert float(np.nanmax(err)) < 0.25


def test_two_grids_are_both_found() -> None:
    rng = np.random.default_rng(5)
    left = _pose((180.0 + 10.0, 30.0, 0.0), (-0.33, 0.0, 1.7), 0.5)
    right = _pose((180.0 + 10.0, -30.0, 0.0), (0.33, 0.0, 1.7), 0.5)
    pattern = CircleGridPattern("circles_symmetric", (4, 4), 0.08, 0.04, (0.13, 0.13))
    image, truth_right = render(pattern, right, rng, size_m=0.5, extra=((pattern, left),))
    truth_left, _ = CAMERA.project(left.apply(pattern.object_points()))
    grids = detect_circle_grids(image, pattern, n_grids=None)
    assert len(grids) == 2
    for truth in (truth_left, truth_right):
        errs = [np.nanmax(_best_ordering(g, truth)[1]) for g in grids]
        assert min(errs) < 0.25
    assert len(detect_circle_grids(image, pattern, n_grids=1)) == 1


def test_asymmetric_grid() -> None:
    pattern = CircleGridPattern("circles_asymmetric", (4, 7), 0.04, 0.035, (0.12, 0.12))
    rng = np.random.default_rng(6)
    T = _pose((180.0 + 20.0, 15.0, 10.0), (0.0, 0.0, 1.1), 0.6)
    image, truth = render(pattern, T, rng)
    grids = detect_circle_grids(image, pattern)
    assert len(grids) == 1 and grids[0].n_found == pattern.n_points
    _, err = _best_ordering(grids[0], truth)
    assert float(err.max()) < 0.25


@pytest.mark.parametrize(
    "pattern",
    [
        SYMMETRIC,
        CircleGridPattern("circles_symmetric", (4, 5), 0.08, 0.04),
        CircleGridPattern("circles_asymmetric", (4, 7), 0.04, 0.035),
        CircleGridPattern("circles_asymmetric", (4, 11), 0.02, 0.015),
    ],
)
def test_pattern_symmetries_are_the_rigid_maps_onto_itself(pattern: CircleGridPattern) -> None:
    """Compared with a brute-force search over the 8 orthogonal maps of the plane about the centroid."""
    xy = pattern.object_points()[:, :2]
    centred = xy - xy.mean(axis=0)
    expected = 0
    for a, b in ((1, 0), (0, 1), (-1, 0), (0, -1)):
        for mirror in (1, -1):
            M = np.array([[a, -b * mirror], [b, a * mirror]], dtype=np.float64)
            moved = centred @ M.T
            d = np.linalg.norm(moved[:, None, :] - centred[None], axis=2)
            expected += int(np.all(d.min(axis=1) < 1e-9))
    perms = pattern_symmetries(pattern)
    assert perms.shape == (expected, pattern.n_points)
    assert np.array_equal(perms[0], np.arange(pattern.n_points))
    for perm in perms:
        assert sorted(perm.tolist()) == list(range(pattern.n_points))
        # a rigid map takes every point a to point perm[a]: pairwise distances are kept
        dist = np.linalg.norm(xy[:, None] - xy[None], axis=2)
        assert np.allclose(dist, dist[np.ix_(perm, perm)])


def test_outline_fit_recovers_a_shifted_ellipse() -> None:
    """refine_circles from a guess 1 px off, on an anti-aliased ellipse with a touching neighbour."""
    rng = np.random.default_rng(7)
    ss = 8
    h = w = 64
    v, u = np.mgrid[0 : h * ss, 0 : w * ss].astype(np.float64)
    u, v = (u + 0.5) / ss - 0.5, (v + 0.5) / ss - 0.5
    centre = np.array([30.37, 31.81])
    A = np.array([[7.0, 2.0], [-1.5, 5.0]])  # unit circle -> ellipse
    q = np.linalg.solve(A, np.stack([u - centre[0], v - centre[1]]).reshape(2, -1)).reshape(2, *u.shape)
    inside = np.sum(q**2, axis=0) <= 1.0
    neighbour = (u - (centre[0] + 11.5)) ** 2 / 16 + (v - centre[1]) ** 2 / 25 <= 1.0
    response = (100.0 * (inside | neighbour)).reshape(h, ss, w, ss).mean(axis=(1, 3))
    response = cv2.GaussianBlur(response, (0, 0), 0.6) + rng.normal(0.0, 2.0, response.shape)
    found, rms = refine_circles(
        response.astype(np.float32), (centre + np.array([1.0, -0.8]))[None], A[None], 2.0, max_edge_rms_px=0.8
    )
    # bilinear sampling of a pixelised edge locks edge points to the pixel grid by up to ~0.1 px
    assert np.linalg.norm(found[0] - centre) < 0.15
    assert rms[0] < 0.4


def test_no_target_gives_no_grid() -> None:
    rng = np.random.default_rng(8)
    noise = np.round(29300 + rng.normal(0.0, 3.0, (240, 320))).astype(np.uint16)
    assert detect_circle_grids(noise, SYMMETRIC) == []
    # random cold blobs: circles, but no lattice
    image = noise.astype(np.float64)
    v, u = np.mgrid[0:240, 0:320]
    for cu, cv_ in rng.uniform([20, 20], [300, 220], (25, 2)):
        image -= 150.0 * (((u - cu) / 4.0) ** 2 + ((v - cv_) / 3.0) ** 2 <= 1.0)
    assert detect_circle_grids(image.astype(np.uint16), SYMMETRIC) == []


def test_bad_input() -> None:
    image = np.zeros((40, 40), dtype=np.uint16)
    with pytest.raises(ValueError, match=r"shape \(H, W\)"):
        detect_circle_grids(np.zeros((40, 40, 3)), SYMMETRIC)
    with pytest.raises(ValueError, match="finite"):
        detect_circle_grids(np.full((40, 40), np.nan), SYMMETRIC)
    with pytest.raises(ValueError, match="polarity"):
        detect_circle_grids(image, SYMMETRIC, polarity="warm")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="n_grids"):
        detect_circle_grids(image, SYMMETRIC, n_grids=0)
    with pytest.raises(ValueError, match="min_diameter_px"):
        CircleGridOptions(min_diameter_px=10.0, max_diameter_px=5.0)
    with pytest.raises(ValueError, match="winding"):
        CircleGridDetection(
            np.zeros((1, 2)),
            np.zeros((1, 1), np.intp),
            np.ones(1, np.int8),
            "cold",
            np.zeros(1),
            np.zeros(1),
            0.0,
            1.0,
        ).orderings_with_winding(0)
