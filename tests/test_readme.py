"""The README's library example runs as written, on a simulated plate recording, and calibrates the rig."""

from __future__ import annotations

import re
import shutil
from pathlib import Path

import numpy as np
import pytest

from thermomap import Calibration, simulate, write_cloud, write_image
from thermomap.io.bags import BagReader
from thermomap.pipeline.simulate import save_recording

README = Path(__file__).resolve().parents[1] / "README.md"


def _library_example() -> str:
    text = README.read_text(encoding="utf-8")
    section = text.split("## As a library", 1)[1]
    blocks = re.findall(r"```python\n(.*?)```", section, flags=re.S)
    assert blocks, "the README's 'As a library' section has no python block"
    return str(blocks[0])


@pytest.mark.slow
def test_readme_library_example_calibrates_and_maps(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    recording = save_recording(simulate("plate", seed=3, poses=6), tmp_path / "sim")
    shutil.copy(recording / "plate.bag", tmp_path / "plate.bag")
    shutil.copy(recording / "target.yml", tmp_path / "target.yml")
    shutil.copy(recording / "true_intrinsics.yml", tmp_path / "thermal_intrinsics.yml")
    with BagReader(tmp_path / "plate.bag") as bag:
        frame = next(iter(bag.images()))
        cloud = next(c for c in bag.clouds() if abs(c.stamp_ns - frame.stamp_ns) < 50_000_000)
    write_cloud(tmp_path / "cloud.pcd", cloud)
    write_image(tmp_path / "image.png", frame)
    monkeypatch.chdir(tmp_path)

    namespace: dict[str, object] = {}
    exec(compile(_library_example(), str(README), "exec"), namespace)

    saved = Calibration.load(tmp_path / "calibration_file.yml")
    truth = Calibration.load(recording / "true_calibration.yml")
    assert np.degrees(saved.extrinsic().rotation_angle_to(truth.extrinsic())) < 0.3
    assert saved.extrinsic().translation_distance_to(truth.extrinsic()) < 0.02
    kelvin = np.asarray(namespace["kelvin"])
    assert kelvin.shape == (len(cloud),)
    seen = np.isfinite(kelvin)
    assert seen.sum() > 100  # the plate and the room behind it
    assert np.all((kelvin[seen] > 250.0) & (kelvin[seen] < 400.0))
