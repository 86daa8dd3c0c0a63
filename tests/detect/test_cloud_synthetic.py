"""Plate and trihedron segmentation on simulated VLP-16 scans of a furnished room, with exact ground truth.

The scans come from a small ray caster written here: 16 rings from −15° to +15° every 2°, 0.2° azimuth
steps, 1.5 cm Gaussian range noise; the room has a floor, a ceiling, four walls, a table, a box, a
cabinet and a plate on a pole.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt
import pytest

from thermomap.detect.cloud_planes import AmbiguousTargetError, PlateSegment, segment_plate
from thermomap.detect.cloud_surface import along_rays
from thermomap.detect.cloud_trihedron import segment_trihedron
from thermomap.geometry import Plane, rotation_angle, rotation_from_rpy, so3_exp
from thermomap.types import PointCloud

FloatArray = npt.NDArray[np.float64]

RANGE_NOISE_M = 0.015
PLATE_SIZE_M = (0.61, 0.85)
FACE_SIZE_M = 0.6
SENSOR_HEIGHT_M = 1.0


@dataclass(frozen=True)
class Rect:
    """A rectangle ``centre + s·u + t·v``, ``|s| <= half_u``, ``|t| <= half_v`` (u, v orthonormal)."""

    centre: FloatArray
    u: FloatArray
    v: FloatArray
    half_u: float
    half_v: float

    @property
    def normal(self) -> FloatArray:
        n = np.cross(self.u, self.v)
        return np.asarray(n / np.linalg.norm(n), dtype=np.float64)

    def hit(self, d: FloatArray) -> FloatArray:
        """Ray parameter of the hit for rays from the origin along unit directions d (R, 3); inf if none."""
        n = self.normal
        denom = d @ n
        with np.errstate(divide="ignore", invalid="ignore"):
            t = (self.centre @ n) / denom
        p = d * t[:, None] - self.centre
        inside = (np.abs(p @ self.u) <= self.half_u) & (np.abs(p @ self.v) <= self.half_v)
        return np.where(inside & (t > 0.0) & np.isfinite(t), t, np.inf)

    def contains(self, points: FloatArray, tol_m: float) -> npt.NDArray[np.bool_]:
        """Points within ``tol_m`` of the rectangle (off-plane and beyond its edges)."""
        p = points - self.centre
        return (
            (np.abs(p @ self.normal) <= tol_m)
            & (np.abs(p @ self.u) <= self.half_u + tol_m)
            & (np.abs(p @ self.v) <= self.half_v + tol_m)
        )

    def depth(self, points: FloatArray) -> FloatArray:
        """In-plane distance of points from the rectangle's nearest edge (positive inside)."""
        p = points - self.centre
        return np.minimum(self.half_u - np.abs(p @ self.u), self.half_v - np.abs(p @ self.v))

    def plane(self) -> Plane:
        return Plane(self.normal, float(self.normal @ self.centre))


def box(centre: FloatArray, size: FloatArray, R: FloatArray | None = None) -> list[Rect]:
    """The six faces of a box of ``size`` (3,) centred at ``centre``, axes the columns of R."""
    R = np.eye(3) if R is None else R
    faces = []
    for k in range(3):
        i, j = [a for a in range(3) if a != k]
        for sign in (-1.0, 1.0):
            c = centre + sign * size[k] / 2.0 * R[:, k]
            faces.append(Rect(c, R[:, i], R[:, j], size[i] / 2.0, size[j] / 2.0))
    return faces


@dataclass
class Room:
    """A box room (sensor at the origin, floor at ``-SENSOR_HEIGHT_M``) with rectangles inside."""

    lo: FloatArray = field(default_factory=lambda: np.array([-4.0, -3.5, -SENSOR_HEIGHT_M]))
    hi: FloatArray = field(default_factory=lambda: np.array([5.0, 4.0, 1.6]))
    rects: list[Rect] = field(default_factory=list)

    def furnish(self) -> Room:
        # A table (1.2 x 0.8 top) with legs, a box on the floor, a tall cabinet against a wall.
        top = np.array([-1.8, 1.6, -SENSOR_HEIGHT_M + 0.75])
        self.rects += box(top, np.array([1.2, 0.8, 0.03]))
        for dx in (-0.55, 0.55):
            for dy in (-0.35, 0.35):
                self.rects += box(top + np.array([dx, dy, -0.375]), np.array([0.05, 0.05, 0.72]))
        self.rects += box(np.array([1.0, -2.6, -SENSOR_HEIGHT_M + 0.2]), np.array([0.5, 0.4, 0.4]))
        self.rects += box(np.array([-3.7, -1.0, -SENSOR_HEIGHT_M + 0.9]), np.array([0.5, 0.9, 1.8]))
        return self

    def scan(self, rng: np.random.Generator) -> PointCloud:
        """One VLP-16 revolution: 16 rings x 1800 azimuths, with range noise."""
        elevation = np.deg2rad(np.arange(-15.0, 16.0, 2.0))
        azimuth = np.deg2rad(np.arange(0.0, 360.0, 0.2)) + rng.uniform(0.0, np.deg2rad(0.2))
        el, az = np.meshgrid(elevation, azimuth, indexing="ij")
        d = np.stack((np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)), axis=-1).reshape(-1, 3)
        ring = np.repeat(np.arange(16, dtype=np.uint16), azimuth.size)
        with np.errstate(divide="ignore"):
            bound = np.where(d > 0.0, self.hi, self.lo)
            t_room = np.where(d != 0.0, bound / d, np.inf).min(axis=1)
        t = t_room
        for rect in self.rects:
            t = np.minimum(t, rect.hit(d))
        t = t + rng.normal(0.0, RANGE_NOISE_M, t.size)
        points = d * t[:, None]
        return PointCloud(points, {"ring": ring, "intensity": np.full(ring.size, 10.0, np.float32)})


def random_plate(rng: np.random.Generator, size_m: tuple[float, float] = PLATE_SIZE_M) -> list[Rect]:
    """A plate 1.5–3.5 m away, roughly facing the sensor (any in-plane rotation), on a pole."""
    distance = rng.uniform(1.5, 3.5)
    azimuth = rng.uniform(-np.pi / 3, np.pi / 3)
    centre = np.array([distance * np.cos(azimuth), distance * np.sin(azimuth), rng.uniform(-0.25, 0.25)])
    # Plate frame: z towards the sensor, then a random yaw/pitch of the normal and an in-plane roll.
    toward = -centre / np.linalg.norm(centre)
    yaw, pitch, roll = rng.uniform(-0.6, 0.6), rng.uniform(-0.35, 0.35), rng.uniform(-np.pi, np.pi)
    base = _frame_facing(toward)
    R = base @ rotation_from_rpy(pitch, yaw, 0.0) @ rotation_from_rpy(0.0, 0.0, roll)
    plate = Rect(centre, R[:, 0], R[:, 1], size_m[0] / 2.0, size_m[1] / 2.0)
    behind = centre - 0.08 * plate.normal * np.sign(plate.normal @ toward)
    pole_height = behind[2] + SENSOR_HEIGHT_M
    pole = box(
        np.array([behind[0], behind[1], -SENSOR_HEIGHT_M + pole_height / 2.0]),
        np.array([0.04, 0.04, pole_height]),
    )
    return [plate, *pole]


def _frame_facing(toward: FloatArray) -> FloatArray:
    """Rotation whose z column is ``toward`` and whose x column is horizontal."""
    z = toward / np.linalg.norm(toward)
    x = np.cross(np.array([0.0, 0.0, 1.0]), z)
    x /= np.linalg.norm(x)
    return np.stack((x, np.cross(z, x), z), axis=1)


def _angle_deg(a: Plane, b: Plane) -> float:
    return float(np.rad2deg(a.angle_to(b, sign_agnostic=True)))


@pytest.mark.parametrize("seed", range(8))
def test_plate_found_in_furnished_room(seed: int) -> None:
    rng = np.random.default_rng(seed)
    plate, *pole = random_plate(rng)
    room = Room().furnish()
    room.rects += [plate, *pole]
    cloud = room.scan(rng)

    found = segment_plate(cloud, PLATE_SIZE_M, rng=rng)

    assert found is not None
    truth = plate.plane()
    assert _angle_deg(found.plane, truth) < 1.0
    assert abs(float(found.plane.signed_distance(plate.centre[None])[0])) < 0.01
    # Every point taken lies on the plate: no floor, wall, pole or clutter point.
    assert np.all(plate.contains(found.inlier_points, tol_m=4 * RANGE_NOISE_M))
    np.testing.assert_array_equal(cloud.points[found.indices], found.inlier_points)
    # The plate's points are (nearly) all found, and inner points lie away from the true edges.
    on_plate = plate.contains(cloud.points, tol_m=3 * RANGE_NOISE_M) & (plate.depth(cloud.points) > 0.03)
    assert np.isin(np.flatnonzero(on_plate), found.indices).mean() > 0.95
    assert found.inner_points.shape[0] > 0
    assert np.all(plate.depth(along_rays(found.inner_points, plate.plane())) > 0.05 - 2 * RANGE_NOISE_M)
    assert found.ring_count >= 3
    assert found.extent_m[1] <= max(PLATE_SIZE_M) + 0.1


def test_room_without_plate_yields_none() -> None:
    rng = np.random.default_rng(42)
    cloud = Room().furnish().scan(rng)

    assert segment_plate(cloud, PLATE_SIZE_M, rng=rng) is None


def test_two_plates_alike_are_reported_as_ambiguous() -> None:
    rng = np.random.default_rng(3)
    room = Room().furnish()
    for azimuth in (-0.5, 0.5):
        centre = np.array([2.5 * np.cos(azimuth), 2.5 * np.sin(azimuth), 0.0])
        R = _frame_facing(-centre)
        room.rects.append(Rect(centre, R[:, 0], R[:, 1], PLATE_SIZE_M[0] / 2.0, PLATE_SIZE_M[1] / 2.0))
    cloud = room.scan(rng)

    with pytest.raises(AmbiguousTargetError) as err:
        segment_plate(cloud, PLATE_SIZE_M, rng=rng)
    centres = np.array([c.centre_m for c in err.value.candidates if isinstance(c, PlateSegment)])
    assert centres.shape == (2, 3)
    assert {int(np.sign(y)) for y in centres[:, 1]} == {-1, 1}


def test_plate_of_another_size_is_not_taken() -> None:
    rng = np.random.default_rng(5)
    plate, *pole = random_plate(rng, size_m=(1.2, 1.2))
    room = Room().furnish()
    room.rects += [plate, *pole]

    assert segment_plate(room.scan(rng), PLATE_SIZE_M, rng=rng) is None


# --- Trihedron ---------------------------------------------------------------------------------


def trihedron_faces(corner: FloatArray, R: FloatArray, size_m: float = FACE_SIZE_M) -> list[Rect]:
    """Faces 0 (X, Y), 1 (Y, Z), 2 (Z, X) of a trihedron with axes the columns of R (thermomap.targets)."""
    half = size_m / 2.0
    X, Y, Z = R[:, 0], R[:, 1], R[:, 2]
    return [
        Rect(corner + half * (X + Y), X, Y, half, half),
        Rect(corner + half * (Y + Z), Y, Z, half, half),
        Rect(corner + half * (Z + X), Z, X, half, half),
    ]


def _rotation_between(a: FloatArray, b: FloatArray) -> FloatArray:
    """The smallest rotation taking unit vector a to unit vector b."""
    axis = np.cross(a, b)
    angle = np.arctan2(np.linalg.norm(axis), a @ b)
    return so3_exp(axis / max(float(np.linalg.norm(axis)), 1e-12) * angle)


def random_trihedron(
    rng: np.random.Generator, spin_rad: float | None = None
) -> tuple[FloatArray, FloatArray]:
    """Corner (3,) and axes R (3, 3) of a trihedron 2–3 m away, its concave corner towards the sensor.

    The octant diagonal points at the sensor up to a random tilt of at most 15°, spun about itself by
    ``spin_rad`` (random when None); every face is seen less than ~65° from its normal.
    """
    diagonal = np.ones(3) / np.sqrt(3.0)
    while True:
        distance, azimuth = rng.uniform(2.0, 3.0), rng.uniform(-0.8, 0.8)
        corner = np.array([distance * np.cos(azimuth), distance * np.sin(azimuth), rng.uniform(-0.3, 0.0)])
        toward = -corner / np.linalg.norm(corner)
        spin = rng.uniform(0.0, 2.0 * np.pi) if spin_rad is None else spin_rad
        tilt = so3_exp(rng.normal(size=3) * np.deg2rad(6.0)) if spin_rad is None else np.eye(3)
        R = tilt @ _rotation_between(diagonal, toward) @ so3_exp(diagonal * spin)
        if np.min(R.T @ toward) > 0.42:
            return corner, R


def expected_order(R: FloatArray) -> tuple[list[int], float]:
    """The documented face order (up = +z) applied to the true faces: (true face per position, margin)."""
    inward = np.stack((R[:, 2], R[:, 0], R[:, 1]))  # faces 0, 1, 2 of the truth
    height = inward[:, 2]
    first = int(np.argmax(height))
    a, b = (k for k in range(3) if k != first)
    if np.cross(inward[a], inward[b]) @ inward[first] < 0.0:
        a, b = b, a
    return [first, a, b], float(height[first] - max(height[a], height[b]))


def _room_with_trihedron(
    rng: np.random.Generator, corner: FloatArray, R: FloatArray
) -> tuple[Room, list[Rect]]:
    faces = trihedron_faces(corner, R)
    room = Room().furnish()
    room.rects += faces
    # A pole under the trihedron, behind its corner.
    foot = corner - 0.15 * (R[:, 0] + R[:, 1] + R[:, 2]) / np.sqrt(3.0)
    height = foot[2] + SENSOR_HEIGHT_M
    room.rects += box(
        np.array([foot[0], foot[1], -SENSOR_HEIGHT_M + height / 2.0]), np.array([0.04, 0.04, height])
    )
    return room, faces


@pytest.mark.parametrize("seed", range(6))
def test_trihedron_found_with_faces_in_rule_order(seed: int) -> None:
    rng = np.random.default_rng(100 + seed)
    corner, R = random_trihedron(rng)
    room, faces = _room_with_trihedron(rng, corner, R)
    cloud = room.scan(rng)

    found = segment_trihedron(cloud, FACE_SIZE_M, rng=rng)

    assert found is not None
    order, margin = expected_order(R)
    for position, true_face in enumerate(order):
        truth = faces[true_face]
        assert np.rad2deg(found.planes[position].angle_to(truth.plane(), sign_agnostic=True)) < 1.5
        assert found.face_points[position].shape[0] >= 20
        assert np.all(truth.contains(found.face_points[position], tol_m=4 * RANGE_NOISE_M))
        # Inner by where the rays meet the face (range noise moves a point along its ray, not across).
        on_face = along_rays(found.face_points[position], truth.plane())
        assert np.all(truth.depth(on_face) > 0.05 - 2 * RANGE_NOISE_M)
        np.testing.assert_array_equal(cloud.points[found.face_indices[position]], found.face_points[position])
    assert np.linalg.norm(found.corner_m - corner) < 0.03
    assert found.orthogonality_error_rad < np.deg2rad(3.0)
    # The trihedron frame: X = m1, Y = m2, Z = m0, right-handed, matching the truth relabelled by the rule.
    true_inward = np.stack((R[:, 2], R[:, 0], R[:, 1]))
    R_expected = np.stack((true_inward[order[1]], true_inward[order[2]], true_inward[order[0]]), axis=1)
    assert np.linalg.det(found.axes) > 0.0
    assert np.rad2deg(rotation_angle(found.axes, R_expected)) < 1.5
    assert found.order_margin == pytest.approx(margin, abs=0.03)
    if margin > 0.2:
        assert not any("order" in note for note in found.ambiguities)


def test_room_without_trihedron_yields_none() -> None:
    rng = np.random.default_rng(7)
    cloud = Room().furnish().scan(rng)

    assert segment_trihedron(cloud, FACE_SIZE_M, rng=rng) is None


def test_convex_cube_corner_is_not_a_trihedron() -> None:
    rng = np.random.default_rng(8)
    room = Room().furnish()
    # A 0.6 m cube turned so that one of its (convex) corners points at the sensor.
    centre = np.array([2.5, 0.3, -0.1])
    R = _rotation_between(np.ones(3) / np.sqrt(3.0), -centre / np.linalg.norm(centre))
    room.rects += box(centre, np.full(3, FACE_SIZE_M), R)

    assert segment_trihedron(room.scan(rng), FACE_SIZE_M, rng=rng) is None


def test_tied_face_heights_are_flagged() -> None:
    rng = np.random.default_rng(9)
    # Spin the trihedron about its diagonal until its two most upward faces are level.
    corner, _ = random_trihedron(rng)
    toward = -corner / np.linalg.norm(corner)
    diagonal = np.ones(3) / np.sqrt(3.0)
    spins = np.linspace(0.0, 2.0 * np.pi, 721)
    margins = [
        expected_order(_rotation_between(diagonal, toward) @ so3_exp(diagonal * spin))[1] for spin in spins
    ]
    R = _rotation_between(diagonal, toward) @ so3_exp(diagonal * spins[int(np.argmin(margins))])
    room, _ = _room_with_trihedron(rng, corner, R)

    found = segment_trihedron(room.scan(rng), FACE_SIZE_M, rng=rng)

    assert found is not None
    assert found.order_margin < 0.05
    assert any("face order uncertain" in note for note in found.ambiguities)


def test_two_trihedra_alike_are_reported_as_ambiguous() -> None:
    rng = np.random.default_rng(11)
    room = Room().furnish()
    diagonal = np.ones(3) / np.sqrt(3.0)
    for azimuth in (-0.45, 0.45):
        corner = np.array([2.4 * np.cos(azimuth), 2.4 * np.sin(azimuth), -0.15])
        R = _rotation_between(diagonal, -corner / np.linalg.norm(corner)) @ so3_exp(diagonal * 0.4)
        room.rects += trihedron_faces(corner, R)

    with pytest.raises(AmbiguousTargetError) as err:
        segment_trihedron(room.scan(rng), FACE_SIZE_M, rng=rng)
    assert len(err.value.candidates) == 2


def test_parallel_panel_next_to_a_face_is_flagged() -> None:
    rng = np.random.default_rng(12)
    corner, R = random_trihedron(rng)
    room, _ = _room_with_trihedron(rng, corner, R)
    # A 0.5 m panel parallel to face 1 (the Y, Z face), beside it and 15 cm in front of its plane.
    X, Y, Z = R[:, 0], R[:, 1], R[:, 2]
    room.rects.append(Rect(corner + 1.05 * Y + 0.3 * Z + 0.15 * X, Y, Z, 0.25, 0.25))

    found = segment_trihedron(room.scan(rng), FACE_SIZE_M, rng=rng)

    assert found is not None
    order, _ = expected_order(R)
    position = order.index(1)
    assert any(f"face {position} has a nearly parallel plane" in note for note in found.ambiguities)
