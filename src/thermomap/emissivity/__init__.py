"""Emissivity handling: viewing angles, metal/dielectric classification and multi-view temperature correction."""

from __future__ import annotations

from thermomap.emissivity.ambient import estimate_ambient
from thermomap.emissivity.classify import (
    DIELECTRIC,
    METAL,
    UNKNOWN,
    Classification,
    classify_materials,
    classify_paper,
    majority_filter,
)
from thermomap.emissivity.fit import correct_emissivity, fit_constrained
from thermomap.emissivity.lm import BatchedLMResult, batched_least_squares
from thermomap.emissivity.options import DEFAULT_CONTACT_SIGMA_K, FitOptions, MaterialPrior
from thermomap.emissivity.outputs import (
    determination,
    material_image,
    output_arrays,
    render_before_after,
    summary,
)
from thermomap.emissivity.perpixel import PerPixelFit, fit_per_pixel
from thermomap.emissivity.result import EmissivityResult, MaterialFit
from thermomap.emissivity.viewing import (
    border_distance_in_views,
    plate_plane,
    plate_points,
    reference_pixels_in_frames,
    resample_to_reference,
    viewing_angles,
    viewing_angles_from_homographies,
    viewing_angles_from_poses,
)

__all__ = [
    "DEFAULT_CONTACT_SIGMA_K",
    "DIELECTRIC",
    "METAL",
    "UNKNOWN",
    "BatchedLMResult",
    "Classification",
    "EmissivityResult",
    "FitOptions",
    "MaterialFit",
    "MaterialPrior",
    "PerPixelFit",
    "batched_least_squares",
    "border_distance_in_views",
    "classify_materials",
    "classify_paper",
    "correct_emissivity",
    "determination",
    "estimate_ambient",
    "fit_constrained",
    "fit_per_pixel",
    "majority_filter",
    "material_image",
    "output_arrays",
    "plate_plane",
    "plate_points",
    "reference_pixels_in_frames",
    "render_before_after",
    "resample_to_reference",
    "summary",
    "viewing_angles",
    "viewing_angles_from_homographies",
    "viewing_angles_from_poses",
]
