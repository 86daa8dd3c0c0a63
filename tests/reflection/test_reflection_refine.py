"""TextureAligner: ECC refinement of a rough registration by the plate's own texture."""

from __future__ import annotations

import numpy as np
import numpy.typing as npt
import pytest

from thermomap.reflection import ReflectionPipeline, TextureAligner, make_remover
from thermomap.reflection.refine import texture_clip_k
from thermomap.testing.reflection_frames import plate_homography, render, target

Array = npt.NDArray[np.float64]
M_PER_PX = 1 / 400.0


def _grid_px(H: Array) -> Array:
    w, h = target().plate_size_m
    gx, gy = np.meshgrid(np.linspace(0, w, 6), np.linspace(0, h, 7))
    p = np.column_stack([gx.ravel(), gy.ravel(), np.ones(gx.size)]) @ H.T
    return p[:, :2] / p[:, 2:3]


def _offset(dx_m: float, dy_m: float, angle_rad: float) -> Array:
    """A rigid error of the plate pose within its plane (plate metres)."""
    c, s = np.cos(angle_rad), np.sin(angle_rad)
    return np.array([[c, -s, dx_m], [s, c, dy_m], [0.0, 0.0, 1.0]])


def _run(
    rng: np.random.Generator, n: int, aligner: TextureAligner | None
) -> tuple[list[Array], list[Array], list[Array]]:
    """Frames of a drifting plate with a 48 K reflection sliding slowly over the metal, registered by
    homographies with a different known error per frame (1-6 px, like the LiDAR's)."""
    pipe = ReflectionPipeline(target(), make_remover(window=4), m_per_px=M_PER_PX, aligner=aligner)
    true_H, given_H, used_H = [], [], []
    for k in range(n):
        H = plate_homography(shift_px=4.0 * k, tilt=1e-4 * k)
        error = _offset(*rng.uniform(-0.015, 0.015, 2), rng.uniform(-0.01, 0.01))
        image = render(target(), H, rng, blob_xy_m=(0.12 + 0.012 * k, 0.42), blob_k=48.0)
        res = pipe.process(image, H @ error)
        assert res is not None
        true_H.append(H), given_H.append(H @ error), used_H.append(res.H_img_plate)
    return true_H, given_H, used_H


def _relative_px(true_H: list[Array], used_H: list[Array]) -> Array:
    """Per frame, the largest image distance between where a reference point is put and where the
    plate point the first frame put there truly is."""
    seen = [H @ np.linalg.inv(true_H[0]) @ used_H[0] for H in true_H]
    return np.array(
        [np.linalg.norm(_grid_px(u) - _grid_px(s), axis=1).max() for u, s in zip(used_H, seen, strict=True)]
    )


def test_refinement_makes_every_frame_agree_with_the_first() -> None:
    rng = np.random.default_rng(11)
    aligner = TextureAligner()
    true_H, given_H, used_H = _run(rng, 7, aligner)
    before = _relative_px(true_H, given_H)
    after = _relative_px(true_H, used_H)
    assert before[1:].min() > 1.0  # the given registration disagrees from frame to frame
    assert after.max() < 0.2, after  # the reflection (hotter than the tape) did not pull the alignment
    assert aligner.failures == 0 and aligner.frames == 7


def test_markers_path_does_not_use_the_aligner() -> None:
    rng = np.random.default_rng(12)
    aligner = TextureAligner()
    pipe = ReflectionPipeline(target(), make_remover(window=4), aligner=aligner)
    res = pipe.process(render(target(), plate_homography(), rng))
    assert res is not None and pipe.alignment is None and aligner.frames == 0


def test_a_textureless_frame_keeps_the_given_registration() -> None:
    rng = np.random.default_rng(13)
    aligner = TextureAligner()
    plate = np.full((120, 100), 296.0, dtype=np.float32)
    plate[30:60, 20:50] = 315.0
    assert aligner.align(plate + rng.normal(0, 0.03, plate.shape).astype(np.float32)).ok
    flat = np.full((120, 100), 296.0, dtype=np.float32)
    flat[:, 60:] = np.nan
    result = aligner.align(flat + rng.normal(0, 0.03, flat.shape).astype(np.float32))
    assert not result.ok and np.array_equal(result.W_ref, np.eye(3)) and aligner.failures == 1
    with pytest.raises(ValueError, match=r"shape \(120, 100\)"):
        aligner.align(plate[:, :90])
    with pytest.raises(ValueError, match="iterations"):
        TextureAligner(iterations=())


def test_clip_level_is_the_texture_top_not_the_reflection() -> None:
    rng = np.random.default_rng(14)
    n = 20_000
    levels = rng.choice([296.0, 315.0, 344.0], size=n, p=[0.7, 0.25, 0.05])
    clip = texture_clip_k(levels + rng.normal(0, 0.03, n), margin_k=0.5)
    assert 315.5 < clip < 316.0
    with pytest.raises(ValueError, match="finite"):
        texture_clip_k(np.array([1.0, np.nan]))
