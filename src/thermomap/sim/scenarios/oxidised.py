"""Scenario ``emissivity-oxidised``: a second, deliberately different emissivity recording.

Beside ``emissivity`` (bare rolled aluminium, round corner markers, a taped triangle, square and
ring, a 295 K room, a 1.5 m orbit), this one has:

- an oxidised aluminium plate: effective index n = 3.0, k = 10.8 (ε_n ≈ 0.09, twice the bare sheet's),
  0.50 × 0.60 m, at 317 K;
- elliptic high-emissivity tags as markers (70 × 35 mm, long axis turned 20° from the plate's x),
  placed off the corners' symmetry;
- a different tape layout: a filled diamond (a square turned 45°), a square outline, a filled disc
  and a bar, 0.5 K cooler than the plate;
- a colder room (283 K walls and floor);
- the camera orbiting at 1.3 m the other way round, 12 cm above the centre, from 0° to 70°.

Its truth is the ``emissivity`` scenario's (see :mod:`thermomap.sim.scenarios.surfaces`); the metal is
material id 4 and the tape id 1, as there.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from thermomap.sim.materials import BARE_ALUMINIUM, DEFAULT_MATERIALS, Material
from thermomap.sim.recording import Recording
from thermomap.sim.rig import Lens
from thermomap.sim.scenarios.surfaces import Orbit, SurfaceOptions, simulate_surfaces
from thermomap.targets import CircleShape, MarkedPlateTarget, MarkerShape, PolygonShape

__all__ = ["OXIDISED_ALUMINIUM", "OxidisedPlateOptions", "oxidised_plate", "simulate_oxidised_plate"]

# Anodised/oxidised aluminium sheet in the 8-14 µm band: an effective index with ε_n ≈ 0.09.
OXIDISED_ALUMINIUM = Material("oxidised_aluminium", n=3.0, k=10.8, lidar_reflectivity=0.55, specularity=0.85)


@dataclass(frozen=True)
class OxidisedPlateOptions:
    lens: Lens = "smokebot"
    frames: int = 60
    plate_temperature_k: float = 317.0
    tape_temperature_k: float = 316.5
    ambient_k: float = 283.0
    max_angle_deg: float = 70.0
    orbit_radius_m: float = 1.3
    orbit_height_m: float = 0.12


def oxidised_plate() -> MarkedPlateTarget:
    """0.50 × 0.60 m plate, four elliptic tags, a taped diamond, square outline, disc and bar."""
    markers = np.array([[0.06, 0.06], [0.44, 0.07], [0.45, 0.54], [0.07, 0.53]])
    tag = MarkerShape("ellipse", (0.07, 0.035), 20.0)
    shapes = (
        PolygonShape(np.array([[0.15, 0.15], [0.22, 0.22], [0.15, 0.29], [0.08, 0.22]]), name="diamond"),
        PolygonShape(
            np.array([[0.29, 0.15], [0.41, 0.15], [0.41, 0.27], [0.29, 0.27]]), stroke_m=0.03, name="square"
        ),
        CircleShape((0.33, 0.41), 0.10, name="disc"),
        PolygonShape(np.array([[0.10, 0.38], [0.22, 0.38], [0.22, 0.45], [0.10, 0.45]]), name="bar"),
    )
    return MarkedPlateTarget((0.50, 0.60), markers, tag.enclosing_diameter_m, "hot", shapes, tag)


def simulate_oxidised_plate(
    options: OxidisedPlateOptions = OxidisedPlateOptions(), seed: int = 0, progress: object = None
) -> Recording:
    """Simulate ``emissivity-oxidised`` (the ``emissivity`` path and outputs, another plate and room)."""
    materials = tuple(OXIDISED_ALUMINIUM if m is BARE_ALUMINIUM else m for m in DEFAULT_MATERIALS)
    surface = SurfaceOptions(
        lens=options.lens,
        frames=options.frames,
        plate_temperature_k=options.plate_temperature_k,
        tape_temperature_k=options.tape_temperature_k,
        ambient_k=options.ambient_k,
        max_angle_deg=options.max_angle_deg,
    )
    rec = simulate_surfaces(
        "emissivity",
        surface,
        seed,
        progress,
        target=oxidised_plate(),
        materials=materials,
        orbit=Orbit(options.orbit_radius_m, options.orbit_height_m, side=-1.0),
    )
    rec.truth["scenario_variant"] = "emissivity-oxidised"
    return rec
