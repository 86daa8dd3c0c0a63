"""Surface materials of the simulator: an LWIR complex refractive index and a LiDAR reflectivity.

The thermal behaviour of every material is the Fresnel directional emissivity of its index
``n + ik`` (:func:`thermomap.radiometry.directional_emissivity`), so the viewing-angle dependence
that the emissivity stage exploits is present in the simulated data, with the right shape for
dielectrics and metals. The indices are *effective* band-averaged values for 7.5-14 µm, chosen so
that the normal emissivity matches what is measured on such surfaces; only bare aluminium is
close to a tabulated optical constant.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from thermomap.radiometry import directional_emissivity, normal_emissivity

__all__ = [
    "ALUMINIUM_PAINT",
    "BARE_ALUMINIUM",
    "DEFAULT_MATERIALS",
    "DUCT_TAPE",
    "FABRIC",
    "PVC",
    "SKIN",
    "WALL_PAINT",
    "Material",
    "material_index",
]


@dataclass(frozen=True)
class Material:
    """A surface material.

    Attributes
    ----------
    name
        Human-readable name, unique within a scene.
    n, k
        Effective complex refractive index ``n + ik`` over the camera band (n > 0, k >= 0).
    lidar_reflectivity
        Diffuse (Lambertian) reflectance at the LiDAR wavelength (905 nm), in [0, 1].
    specularity
        Fraction of the thermal reflection that is mirror-like, in [0, 1]; the rest is diffuse and
        is approximated by the scene's ambient (the average over the hemisphere of a room whose
        walls are at ambient). Polished metal is near 1, paints and fabrics are mostly diffuse.
    """

    name: str
    n: float
    k: float
    lidar_reflectivity: float
    specularity: float = 1.0

    def __post_init__(self) -> None:
        if not 0.0 <= self.specularity <= 1.0:
            raise ValueError(
                f"material {self.name!r}: specularity must lie in [0, 1], got {self.specularity}"
            )
        if not (math.isfinite(self.n) and self.n > 0 and math.isfinite(self.k) and self.k >= 0):
            raise ValueError(f"material {self.name!r} needs n > 0 and k >= 0, got n={self.n}, k={self.k}")
        if not 0.0 <= self.lidar_reflectivity <= 1.0:
            raise ValueError(
                f"material {self.name!r}: lidar_reflectivity must lie in [0, 1], "
                f"got {self.lidar_reflectivity}"
            )

    @property
    def normal_emissivity(self) -> float:
        """Emissivity along the surface normal, ``4n / ((n + 1)² + k²)``."""
        return float(normal_emissivity(self.n, self.k))

    def emissivity(self, theta_rad: npt.ArrayLike) -> npt.NDArray[np.float64]:
        """Directional emissivity at viewing angles ``theta_rad`` (radians from the normal, [0, π/2])."""
        return directional_emissivity(theta_rad, self.n, self.k)


# Dielectrics: LWIR emissivity 0.94-0.97 along the normal, falling off beyond ~60°.
PVC = Material("pvc", n=1.55, k=0.05, lidar_reflectivity=0.45, specularity=0.5)  # ε_n ≈ 0.953
DUCT_TAPE = Material("duct_tape", n=1.50, k=0.10, lidar_reflectivity=0.15, specularity=0.3)  # ε_n ≈ 0.958
WALL_PAINT = Material("wall_paint", n=1.60, k=0.10, lidar_reflectivity=0.80, specularity=0.15)  # ε_n ≈ 0.945
SKIN = Material("skin", n=1.40, k=0.10, lidar_reflectivity=0.50, specularity=0.1)  # ε_n ≈ 0.971
FABRIC = Material("fabric", n=1.40, k=0.10, lidar_reflectivity=0.35, specularity=0.05)  # ε_n ≈ 0.971
# Aluminium-pigment spray paint: metal flakes in a binder. An effective (not tabulated) index with
# metal-like angular behaviour and ε_n ≈ 0.35, as measured on such paints.
ALUMINIUM_PAINT = Material(
    "aluminium_paint", n=4.0, k=4.5, lidar_reflectivity=0.60, specularity=0.35
)  # ε_n ≈ 0.354
# Clean aluminium at 10 µm is n ≈ 25, k ≈ 90 (ε_n ≈ 0.011); rolled, lightly oxidised sheet measures
# ε_n ≈ 0.03-0.05, which the effective index below reproduces with the metal's angular shape.
BARE_ALUMINIUM = Material(
    "bare_aluminium", n=30.0, k=45.0, lidar_reflectivity=0.70, specularity=0.95
)  # ε_n ≈ 0.040

DEFAULT_MATERIALS: tuple[Material, ...] = (
    PVC,
    DUCT_TAPE,
    WALL_PAINT,
    ALUMINIUM_PAINT,
    BARE_ALUMINIUM,
    SKIN,
    FABRIC,
)


def material_index(materials: Sequence[Material], name: str) -> int:
    """Return the index of the material called ``name`` (what textures return).

    Raises
    ------
    KeyError
        If no material has that name.
    """
    for i, material in enumerate(materials):
        if material.name == name:
            return i
    raise KeyError(f"no material named {name!r}; have {[m.name for m in materials]}")
