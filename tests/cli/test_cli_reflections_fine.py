"""``thermomap reflections`` on the second reflection recording, ``simulate reflection-fine``.

Another plate (five larger markers, tape stripes and letters of 2-3 px), a hot can and a cold bottle
mirrored in the metal, reflections changing size, removed with ``--polarity both``. One short
recording (module fixture, 8 frames: the reflections jump over the plate, a 4-frame window). Measured
here with markers: 80 % removed inside the true mask, 0.011 K RMS changed outside, at most 0.55 K
beyond the mask + 2 px; the 48-frame numbers are in docs/reflection.md. Registration by LiDAR + ECC
is not tested here: on this recording the texture alignment is thrown off (63 % removed, 3.6 K outside).
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from thermomap.cli.main import main

FRAMES, WINDOW, WARM = 8, 4, 3


@pytest.fixture(scope="module")
def recording(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from thermomap.sim.recording import write_recording
    from thermomap.sim.scenarios import SurfaceOptions, simulate_surfaces

    out = tmp_path_factory.mktemp("refl_fine") / "rec"
    write_recording(simulate_surfaces("reflection-fine", SurfaceOptions(frames=FRAMES), 5), out)
    return out


def _scores(recording: Path, out: Path, *extra: str) -> tuple[float, float, float, np.ndarray]:
    """(raw RMS inside, corrected RMS inside, RMS change outside on the plate, far change per frame)."""
    from thermomap.io import BagReader, read_image

    bag = recording / "reflection-fine.bag"
    args = ["-q", "reflections", str(bag), "--target", str(recording / "target.yml")]
    args += [
        "--calibration",
        str(recording / "true_calibration.yml"),
        "--out",
        str(out),
        "--window",
        str(WINDOW),
    ]
    assert main([*args, *extra]) == 0
    files = sorted((out / "corrected").glob("*.png"), key=lambda p: int(p.stem))
    truth = np.load(recording / "ground_truth.npz")
    index = np.searchsorted(truth["image_stamps_ns"], [int(p.stem) for p in files])
    frames = np.stack([read_image(p).temperature_k() for p in files])
    with BagReader(bag) as reader:
        raw = np.stack([f.temperature_k() for f in reader.images("/camnode/image_raw")])[index]
    clean, mask = truth["clean_k_images"][index], truth["reflection_mask_images"][index]
    plate = np.isin(truth["material_id_images"][index], [1, 4])
    late = slice(WARM, None)
    inside, outside = (mask & plate)[late], (~mask & plate)[late]
    assert inside.sum() > 500 and (raw - clean)[late][inside].min() < -10  # a cold reflection too
    kernel = np.ones((5, 5), np.uint8)
    far = np.array(
        [
            np.abs(f - r)[cv2.dilate(m.astype(np.uint8), kernel) == 0].max()
            for f, r, m in zip(frames, raw, mask, strict=True)
        ]
    )
    return (
        float(np.sqrt(np.mean((raw - clean)[late][inside] ** 2))),
        float(np.sqrt(np.mean((frames - clean)[late][inside] ** 2))),
        float(np.sqrt(np.mean((frames - raw)[late][outside] ** 2))),
        far[late],
    )


@pytest.mark.slow  # ~15 s of simulation
def test_warm_and_cold_reflections_removed_with_markers(recording: Path, tmp_path: Path) -> None:
    raw_rms, corrected_rms, added_rms, far = _scores(recording, tmp_path / "out", "--polarity", "both")
    assert raw_rms > 15.0
    assert corrected_rms < 0.25 * raw_rms  # measured 0.20 (the default, warm only: 0.5)
    assert added_rms <= 0.1  # done when: at most 0.1 K RMS added on the plate outside the true mask
    assert far.max() <= 1.0  # measured 0.55 K in 1 of 5 frames


@pytest.mark.slow  # shares the module's simulation
def test_the_default_leaves_a_cold_reflection(recording: Path, tmp_path: Path) -> None:
    raw_rms, corrected_rms, _added, _far = _scores(recording, tmp_path / "warm")
    assert corrected_rms > 0.4 * raw_rms
