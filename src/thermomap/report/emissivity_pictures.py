"""Pictures of the emissivity stage, readable on their own."""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from thermomap.emissivity import DIELECTRIC, METAL, UNKNOWN, material_image
from thermomap.emissivity.outputs import MATERIAL_COLOURS_BGR
from thermomap.report.framed import framed_picture

__all__ = ["materials_picture"]


def materials_picture(labels: npt.NDArray[np.integer]) -> npt.NDArray[np.uint8]:
    """The emissivity stage's material map, titled, with a legend of its classes (RGB)."""
    names = {METAL: "metal", DIELECTRIC: "dielectric", UNKNOWN: "unknown / off the plate"}
    legend = [(MATERIAL_COLOURS_BGR[k][::-1], names[k]) for k in (METAL, DIELECTRIC, UNKNOWN)]
    rgb = np.ascontiguousarray(material_image(labels)[:, :, ::-1])
    return framed_picture(rgb, "materials found on the plate", legend=legend)
