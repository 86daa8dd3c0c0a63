"""A folder of FLIR radiometric JPEGs and point clouds, made from simulated frames.

Each thermal frame (kelvin) is turned into the raw signal a FLIR camera with the given constants
and object parameters would record (rounded to 16-bit counts), and written as a radiometric JPEG in FLIR's
layout beside the cloud paired with it. The files of one folder may come from different cameras: each
file carries its own constants, as real FLIR files do.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import numpy.typing as npt

from thermomap.io.clouds import write_cloud
from thermomap.io.flir import flir_frame_from_kelvin, write_flir_jpeg
from thermomap.radiometry.flir import Atmosphere, CameraConstants, FlirModel, ObjectParameters
from thermomap.sim.recording import Recording
from thermomap.types import PointCloud

__all__ = ["DUO_LIKE", "T420_LIKE", "FlirPair", "recording_frames", "write_flir_folder"]

#: Constants of the two real sample cameras, with object parameters of two different set-ups.
DUO_LIKE = FlirModel(
    CameraConstants(R1=364058.0, R2=1.0, B=1428.0, F=1.0, O=-228.0),
    Atmosphere(),
    ObjectParameters(
        emissivity=0.94, distance_m=50.0, reflected_k=293.15, atmosphere_k=293.15, relative_humidity=0.3
    ),
)
T420_LIKE = FlirModel(
    CameraConstants(R1=16125.788, R2=0.010903412, B=1420.1, F=1.0, O=-5588.0),
    Atmosphere(),
    ObjectParameters(
        emissivity=0.9,
        distance_m=8.0,
        reflected_k=288.0,
        atmosphere_k=283.0,
        relative_humidity=0.7,
        window_k=290.0,
        window_transmission=0.9,
    ),
)


@dataclass(frozen=True)
class FlirPair:
    """One written pair: the file stem, the model its JPEG carries and the frame's true kelvin."""

    stem: str
    model: FlirModel
    kelvin: npt.NDArray[np.float64]


def write_flir_folder(
    frames: Sequence[tuple[npt.NDArray[np.float64], PointCloud]], out: Path, models: Sequence[FlirModel]
) -> list[FlirPair]:
    """Write each (kelvin image, cloud) as ``pairNN.jpg`` and ``pairNN.pcd``; file ``k`` uses ``models[k % len]``."""
    out.mkdir(parents=True, exist_ok=True)
    pairs: list[FlirPair] = []
    for k, (kelvin, cloud) in enumerate(frames):
        model = models[k % len(models)]
        stem = f"pair{k:02d}"
        flir = flir_frame_from_kelvin(kelvin, model, {"camera_model": f"simulated camera {k % len(models)}"})
        write_flir_jpeg(out / f"{stem}.jpg", flir)
        write_cloud(out / f"{stem}.pcd", cloud)
        pairs.append(FlirPair(stem, model, np.asarray(kelvin, dtype=np.float64)))
    return pairs


def recording_frames(rec: Recording, n_pairs: int) -> list[tuple[npt.NDArray[np.float64], PointCloud]]:
    """The first ``n_pairs`` clouds of a simulated recording, each with the thermal frame nearest in time."""
    stamps = np.array([f.stamp_ns for f in rec.images], dtype=np.int64)
    return [
        (rec.images[int(np.argmin(np.abs(stamps - cloud.stamp_ns)))].temperature_k(), cloud)
        for cloud in rec.clouds[:n_pairs]
    ]
