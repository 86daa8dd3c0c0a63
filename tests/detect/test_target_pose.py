"""Target poses from thermal frames: simulated recordings (trihedron, plate) and synthetic detections.

The simulated trihedron reflects its own circles: each face shows the mirror images of the other faces'
grids next to its own, some as contrasted as the real ones. The truth is the simulator's per-frame
``T_cam_target``. The trihedron looks the same after a 120° turn about its diagonal, so a pose is right
when it equals the truth up to that relabelling (and the labelling follows the documented up rule).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import numpy.typing as npt
import pytest

from thermomap.camera import CameraModel, Intrinsics, camera_from_intrinsics
from thermomap.detect.checkerboard import detect_checkerboard
from thermomap.detect.circles import CircleGridDetection, detect_circle_grids
from thermomap.detect.cloud_trihedron import segment_trihedron
from thermomap.detect.faces import match_faces
from thermomap.detect.target_pose import PoseRejection, TargetPose, plate_pose
from thermomap.detect.trihedron_grids import trihedron_pose
from thermomap.errors import CalibrationError
from thermomap.geometry import Plane, Transform, so3_exp
from thermomap.io.bags import BagReader
from thermomap.io.calibration_file import read_calibration, read_intrinsics
from thermomap.sim.recording import Recording, write_recording
from thermomap.sim.scenarios import CalibrationOptions, simulate_calibration
from thermomap.targets import (
    CheckerboardPattern,
    CircleGridPattern,
    PlateTarget,
    Target,
    TrihedronTarget,
    load_target,
)
from thermomap.types import PointCloud

FloatArray = npt.NDArray[np.float64]
OPTIONS = CalibrationOptions(poses=4, hold_s=0.3, move_s=0.05)
FRAMES_PER_POSE = 2


@dataclass
class Scenario:
    """A simulated recording, with its truth, as a test needs it."""

    images: list[npt.NDArray[np.generic]]
    image_pose_index: npt.NDArray[np.int64]
    T_cam_target_images: FloatArray
    clouds: list[PointCloud]
    cloud_pose_index: npt.NDArray[np.int64]
    intrinsics: Intrinsics
    target: Target
    T_cam_lidar: Transform
    results: dict[int, tuple[list[CircleGridDetection], TargetPose | PoseRejection]] = field(
        default_factory=dict
    )

    @property
    def camera(self) -> CameraModel:
        return camera_from_intrinsics(self.intrinsics)

    def static_frames(self, per_pose: int = FRAMES_PER_POSE) -> list[int]:
        """The first ``per_pose`` static images of every pose."""
        out: list[int] = []
        for pose in range(int(self.image_pose_index.max()) + 1):
            out.extend(np.flatnonzero(self.image_pose_index == pose)[:per_pose].tolist())
        return out


def _from_recording(rec: Recording) -> Scenario:
    assert rec.target is not None
    return Scenario(
        images=[frame.image for frame in rec.images],
        image_pose_index=rec.arrays["image_pose_index"],
        T_cam_target_images=rec.arrays["T_cam_target_images"],
        clouds=rec.clouds,
        cloud_pose_index=rec.arrays["cloud_pose_index"],
        intrinsics=rec.rig.intrinsics,
        target=rec.target,
        T_cam_lidar=rec.rig.T_cam_lidar,
    )


def _from_folder(folder: Path, scenario: str) -> Scenario:
    """Read a written recording back the way a user would: bag, target.yml, intrinsics, truth."""
    truth = np.load(folder / "ground_truth.npz")
    with BagReader(folder / f"{scenario}.bag") as bag:
        images = [frame.image for frame in bag.images()]
        clouds = list(bag.clouds())
    calib = read_calibration(folder / "true_calibration.yml")
    assert calib.T_cam_lidar is not None
    return Scenario(
        images=images,
        image_pose_index=truth["image_pose_index"],
        T_cam_target_images=truth["T_cam_target_images"],
        clouds=clouds,
        cloud_pose_index=truth["cloud_pose_index"],
        intrinsics=read_intrinsics(folder / "true_intrinsics.yml"),
        target=load_target(folder / "target.yml"),
        T_cam_lidar=Transform.from_matrix(calib.T_cam_lidar),
    )


@pytest.fixture(scope="session")
def trihedron_scenarios(tmp_path_factory: pytest.TempPathFactory) -> list[Scenario]:
    """Two seeds: one written to disk and read back through the bag, one kept in memory."""
    folder = write_recording(
        simulate_calibration("trihedron", OPTIONS, 21), tmp_path_factory.mktemp("sim") / "tri"
    )
    scenarios = [
        _from_folder(folder, "trihedron"),
        _from_recording(simulate_calibration("trihedron", OPTIONS, 22)),
    ]
    for sc, per_pose in zip(scenarios, (FRAMES_PER_POSE, 1), strict=True):
        assert isinstance(sc.target, TrihedronTarget)
        for k in sc.static_frames(per_pose):
            grids = detect_circle_grids(sc.images[k], sc.target.pattern, n_grids=None)
            sc.results[k] = (grids, trihedron_pose(grids, sc.target, sc.camera))
    return scenarios


@pytest.fixture(scope="session")
def plate_scenario() -> Scenario:
    return _from_recording(simulate_calibration("plate", OPTIONS, 23))


def _symmetric_truth(
    T_pose: Transform, T_truth: Transform, target: TrihedronTarget
) -> tuple[int, float, float]:
    """(shift, rotation error rad, translation error m) against the closest of the three relabellings."""
    errors = []
    for shift in range(3):
        T = T_truth @ Transform.from_matrix(target.face_transform(shift))
        errors.append((T_pose.rotation_angle_to(T), T_pose.translation_distance_to(T), shift))
    rot, trans, shift = min(errors)
    return shift, rot, trans


def _accepted(scenarios: list[Scenario]) -> list[tuple[Scenario, int, TargetPose]]:
    return [
        (sc, k, pose)
        for sc in scenarios
        for k, (_, pose) in sc.results.items()
        if isinstance(pose, TargetPose)
    ]


def test_trihedron_poses_match_the_truth(trihedron_scenarios: list[Scenario]) -> None:
    total = sum(len(sc.results) for sc in trihedron_scenarios)
    accepted = _accepted(trihedron_scenarios)
    assert len(accepted) >= 0.9 * total
    for sc, k, pose in accepted:
        assert isinstance(sc.target, TrihedronTarget)
        T_truth = Transform.from_matrix(sc.T_cam_target_images[k])
        distance = float(np.linalg.norm(T_truth.t))
        assert 1.4 < distance < 3.6
        _, rot, trans = _symmetric_truth(pose.T_cam_target, T_truth, sc.target)
        assert math.degrees(rot) < 0.2, (k, math.degrees(rot))
        assert trans < 0.005, (k, trans)
        assert pose.reprojection_rms_px < 1.0 and pose.margin > 2.0
        assert pose.faces_seen == (0, 1, 2) and not pose.partial


def test_trihedron_faces_are_labelled_by_the_up_rule(trihedron_scenarios: list[Scenario]) -> None:
    """Each estimated face plane is the true face plane of the relabelling, and face 0 is the most upward."""
    for sc, k, pose in _accepted(trihedron_scenarios):
        assert isinstance(sc.target, TrihedronTarget)
        T_truth = Transform.from_matrix(sc.T_cam_target_images[k])
        shift, _, _ = _symmetric_truth(pose.T_cam_target, T_truth, sc.target)
        T = T_truth @ Transform.from_matrix(sc.target.face_transform(shift))
        up = np.array([0.0, -1.0, 0.0])
        heights = [float(T.R @ sc.target.face_plane(f)[0] @ up) for f in range(3)]
        assert int(np.argmax(heights)) == 0
        assert pose.order_margin == pytest.approx(heights[0] - max(heights[1:]), abs=1e-2)
        for f in range(3):
            n_t, d_t = sc.target.face_plane(f)
            true_plane = Plane(T.R @ n_t, d_t + float(T.R @ n_t @ T.t))
            assert pose.planes_cam[f].angle_to(true_plane) < math.radians(0.2)
            assert abs(pose.planes_cam[f].distance - true_plane.distance) < 0.005


def test_trihedron_plane_uncertainty_is_consistent(trihedron_scenarios: list[Scenario]) -> None:
    """Normalised plane errors (offset at the face centre, tilt per axis) have a mean square of order 1."""
    offsets, tilts = [], []
    for sc, k, pose in _accepted(trihedron_scenarios):
        assert isinstance(sc.target, TrihedronTarget)
        T_truth = Transform.from_matrix(sc.T_cam_target_images[k])
        shift, _, _ = _symmetric_truth(pose.T_cam_target, T_truth, sc.target)
        T = T_truth @ Transform.from_matrix(sc.target.face_transform(shift))
        for f in range(3):
            n_t, d_t = sc.target.face_plane(f)
            centre = T.apply(sc.target.face_transform(f)[:3, :3] @ np.array([0.3, 0.3, 0.0]))
            plane = pose.planes_cam[f]
            offsets.append(float(plane.normal @ centre - plane.distance) / pose.sigma_cam_m[f])
            tilts.append(
                plane.angle_to(Plane(T.R @ n_t, d_t + float(T.R @ n_t @ T.t))) / pose.sigma_cam_rad[f]
            )
    offset_ms = float(np.mean(np.square(offsets)))
    tilt_ms = float(np.mean(np.square(tilts))) / 2  # two tilt axes
    assert 0.1 < offset_ms < 6.0, offset_ms
    assert 0.1 < tilt_ms < 6.0, tilt_ms


def _grid_faces(grids: list[CircleGridDetection], sc: Scenario, k: int) -> dict[int, int]:
    """Grid index -> true face (of the simulator's labelling) for the grids lying on a face."""
    assert isinstance(sc.target, TrihedronTarget)
    T = Transform.from_matrix(sc.T_cam_target_images[k])
    out = {}
    for face in range(3):
        truth, _ = sc.camera.project(T.apply(sc.target.face_object_points(face)))
        for g, grid in enumerate(grids):
            err = min(
                np.nanmean(np.linalg.norm(grid.ordered(o) - truth, axis=1))
                for o in range(len(grid.orderings))
            )
            if err < 1.0:
                out[g] = face
    return out


def test_two_faces_give_the_pose_and_say_so(trihedron_scenarios: list[Scenario]) -> None:
    sc = trihedron_scenarios[0]
    assert isinstance(sc.target, TrihedronTarget)
    checked = 0
    for k, (grids, _) in list(sc.results.items())[::2]:
        faces = _grid_faces(grids, sc, k)
        if len(set(faces.values())) < 3:
            continue
        dropped = next(g for g, f in faces.items() if f == 1)
        pose = trihedron_pose([g for i, g in enumerate(grids) if i != dropped], sc.target, sc.camera)
        assert isinstance(pose, TargetPose), pose
        assert pose.partial and len(pose.faces_seen) == 2
        _, rot, trans = _symmetric_truth(
            pose.T_cam_target, Transform.from_matrix(sc.T_cam_target_images[k]), sc.target
        )
        assert math.degrees(rot) < 0.5 and trans < 0.01
        checked += 1
    assert checked >= 2


def test_one_face_is_rejected_with_a_reason(trihedron_scenarios: list[Scenario]) -> None:
    sc = trihedron_scenarios[1]
    assert isinstance(sc.target, TrihedronTarget)
    k, (grids, _) = next(iter(sc.results.items()))
    faces = _grid_faces(grids, sc, k)
    one = [grids[next(g for g, f in faces.items() if f == 0)]]
    result = trihedron_pose(one, sc.target, sc.camera)
    assert isinstance(result, PoseRejection) and not result
    assert "one face" in result.reason


def test_frames_without_a_trihedron(trihedron_scenarios: list[Scenario], plate_scenario: Scenario) -> None:
    sc = trihedron_scenarios[0]
    assert isinstance(sc.target, TrihedronTarget)
    rng = np.random.default_rng(31)
    room = np.round(29300 + rng.normal(0.0, 3.0, sc.images[0].shape)).astype(np.uint16)
    assert detect_circle_grids(room, sc.target.pattern, n_grids=None) == []
    result = trihedron_pose([], sc.target, sc.camera)
    assert isinstance(result, PoseRejection) and "no circle grid" in result.reason
    # a checkerboard plate is no circle grid either
    plate_frame = plate_scenario.images[int(np.flatnonzero(plate_scenario.image_pose_index == 0)[0])]
    grids = detect_circle_grids(plate_frame, sc.target.pattern, n_grids=None)
    assert isinstance(trihedron_pose(grids, sc.target, sc.camera), PoseRejection)


def test_camera_and_lidar_faces_are_matched(trihedron_scenarios: list[Scenario]) -> None:
    """End to end: segment_trihedron in the static scans, trihedron_pose in the images, match_faces."""
    rng = np.random.default_rng(32)
    matched = 0
    for sc in trihedron_scenarios:
        assert isinstance(sc.target, TrihedronTarget)
        done: set[int] = set()
        for c in np.flatnonzero(sc.cloud_pose_index >= 0):
            pose_index = int(sc.cloud_pose_index[c])
            frames = [k for k in sc.results if sc.image_pose_index[k] == pose_index]
            pose = sc.results[frames[0]][1] if frames else None
            if pose_index in done or not isinstance(pose, TargetPose):
                continue
            segment = segment_trihedron(sc.clouds[c], sc.target.face_size_m, rng=rng)
            if segment is None:
                continue
            perm, margin = match_faces(list(pose.planes_cam), list(segment.planes))
            assert margin > math.radians(60.0)
            for f in range(3):
                lidar_in_cam = segment.planes[perm[f]].transformed(sc.T_cam_lidar)
                assert lidar_in_cam.angle_to(pose.planes_cam[f]) < math.radians(3.0)
            matched += 1
            done.add(pose_index)  # one scan per pose
    assert matched >= 6


# -- plate ------------------------------------------------------------------------------------------------


def test_plate_poses_match_the_truth(plate_scenario: Scenario) -> None:
    sc = plate_scenario
    assert isinstance(sc.target, PlateTarget)
    offsets = []
    for k in sc.static_frames(1)[::2]:  # poses 0 and 2
        T_truth = Transform.from_matrix(sc.T_cam_target_images[k])
        truth, _ = sc.camera.project(T_truth.apply(sc.target.object_points()))
        board = detect_checkerboard(sc.images[k], sc.target.pattern.inner_corners)
        assert board is not None
        assert float(np.max(np.linalg.norm(board.corners_uv - truth, axis=1))) < 0.5  # the seam's order
        pose = plate_pose(board.corners_uv, sc.target, sc.camera)
        assert math.degrees(pose.T_cam_target.rotation_angle_to(T_truth)) < 0.2
        assert pose.T_cam_target.translation_distance_to(T_truth) < 0.005
        plane = pose.planes_cam[0]
        true_plane = Plane(*sc.target.plane()).transformed(T_truth)
        assert plane.angle_to(true_plane) < math.radians(0.2)
        offsets.append(
            float(plane.normal @ T_truth.apply(sc.target.centre_point()) - plane.distance)
            / pose.sigma_cam_m[0]
        )
        assert pose.faces_seen == (0,) and pose.n_points == sc.target.pattern.n_points
    assert float(np.mean(np.square(offsets))) < 10.0


def test_plate_covariance_matches_monte_carlo() -> None:
    """Reported plane sigmas against the spread of 60 noisy solves (corner noise 0.2 px)."""
    rng = np.random.default_rng(33)
    target = PlateTarget((0.56, 0.70), CheckerboardPattern((7, 9), 0.06, (0.10, 0.08)))
    camera = camera_from_intrinsics(
        Intrinsics(
            "pinhole",
            np.array([[800.0, 0, 320], [0, 800.0, 240], [0, 0, 1]]),
            np.array([-0.1, 0.05, 0, 0, 0]),
            640,
            480,
        )
    )
    R = so3_exp([0.25, -0.35, 0.1])
    T = Transform(R, np.array([0.1, -0.05, 2.5]) - R @ target.centre_point())
    truth, _ = camera.project(T.apply(target.object_points()))
    true_plane = Plane(*target.plane()).transformed(T)
    centre = T.apply(target.centre_point())
    offsets, tilts, sig_m, sig_rad = [], [], [], []
    for _ in range(60):
        pose = plate_pose(truth + rng.normal(0.0, 0.2, truth.shape), target, camera)
        plane = pose.planes_cam[0]
        offsets.append(float(plane.normal @ centre - plane.distance))
        tilts.append(plane.angle_to(true_plane))
        sig_m.append(pose.sigma_cam_m[0])
        sig_rad.append(pose.sigma_cam_rad[0])
    assert float(np.std(offsets)) == pytest.approx(float(np.median(sig_m)), rel=0.3)
    assert float(np.sqrt(np.mean(np.square(tilts)) / 2)) == pytest.approx(float(np.median(sig_rad)), rel=0.3)


def test_plate_pose_bad_input(plate_scenario: Scenario) -> None:
    target = plate_scenario.target
    assert isinstance(target, PlateTarget)
    with pytest.raises(ValueError, match=r"\(63, 2\)"):
        plate_pose(np.zeros((10, 2)), target, plate_scenario.intrinsics)
    with pytest.raises(CalibrationError, match="fewer than 4"):
        plate_pose(np.full((63, 2), np.nan), target, plate_scenario.intrinsics)
    with pytest.raises(ValueError, match="TrihedronTarget"):
        trihedron_pose([], target, plate_scenario.intrinsics)  # type: ignore[arg-type]


# -- synthetic detections -----------------------------------------------------------------------------------

TRIHEDRON = TrihedronTarget(0.6, CircleGridPattern("circles_symmetric", (4, 4), 0.08, 0.04, (0.14, 0.14)))
CAMERA = camera_from_intrinsics(
    Intrinsics(
        "pinhole",
        np.array([[798.0, 0, 390.6], [0, 798.0, 283.5], [0, 0, 1]]),
        np.array([-0.11, 0.2, 0.001, 0.0, 0.0]),
        640,
        480,
    )
)


def _random_pose(rng: np.random.Generator) -> Transform:
    """The corner 1.5-3.5 m away, the diagonal towards the camera within 25°, any roll."""
    diagonal = np.ones(3) / math.sqrt(3.0)
    for _ in range(1000):
        corner = np.array([rng.uniform(-0.4, 0.4), rng.uniform(-0.3, 0.3), 1.0]) * rng.uniform(1.5, 3.5)
        towards = -corner / np.linalg.norm(corner)
        axis = np.cross(diagonal, towards)
        R0 = so3_exp(axis / np.linalg.norm(axis) * math.acos(float(diagonal @ towards)))
        R = so3_exp(towards * rng.uniform(-math.pi, math.pi)) @ so3_exp(rng.normal(0.0, 0.2, 3)) @ R0
        T = Transform(R, corner)
        if all(
            CAMERA.in_image(CAMERA.project(T.apply(TRIHEDRON.face_corner_points(f)))[0], 5.0).all()
            for f in range(3)
        ):
            return T
    raise AssertionError("no pose in view")


def _detection(
    points_cam: FloatArray, rng: np.random.Generator, noise_px: float = 0.1
) -> CircleGridDetection | None:
    uv, valid = CAMERA.project(points_cam)
    if not (valid.all() and CAMERA.in_image(uv, 3.0).all()):
        return None
    return CircleGridDetection.from_centres(uv + rng.normal(0.0, noise_px, uv.shape), TRIHEDRON.pattern)


def _mirror(points_cam: FloatArray, plane: Plane) -> FloatArray:
    return np.asarray(points_cam - 2.0 * np.outer(plane.signed_distance(points_cam), plane.normal))


def _scene(
    rng: np.random.Generator, ghosts: bool
) -> tuple[Transform, list[CircleGridDetection], list[Plane]]:
    T = _random_pose(rng)
    faces = [T.apply(TRIHEDRON.face_object_points(f)) for f in range(3)]
    planes = [Plane(*TRIHEDRON.face_plane(f)).transformed(T) for f in range(3)]
    points = list(faces)
    if ghosts:  # each face mirrors the other two faces' circles
        points += [_mirror(faces[b], planes[a]) for a in range(3) for b in range(3) if a != b]
    dets = [d for d in (_detection(p, rng) for p in points) if d is not None]
    order = rng.permutation(len(dets))
    return T, [dets[i] for i in order], planes


@pytest.mark.parametrize("ghosts", [False, True])
def test_synthetic_face_assignment_is_always_right(ghosts: bool) -> None:
    """Random poses, grids in random order (and with all six mirror images): right pose every time."""
    rng = np.random.default_rng(34 + ghosts)
    for _ in range(10 if ghosts else 20):
        T, dets, _ = _scene(rng, ghosts)
        pose = trihedron_pose(dets, TRIHEDRON, CAMERA)
        assert isinstance(pose, TargetPose), pose
        _, rot, trans = _symmetric_truth(pose.T_cam_target, T, TRIHEDRON)
        assert math.degrees(rot) < 0.2 and trans < 0.005
        assert pose.faces_seen == (0, 1, 2)


def test_a_mirrored_trihedron_is_not_a_trihedron() -> None:
    """One real face with the mirror images of the other two in it is a rigid but mirrored trihedron."""
    rng = np.random.default_rng(36)
    T = _random_pose(rng)
    faces = [T.apply(TRIHEDRON.face_object_points(f)) for f in range(3)]
    planes = [Plane(*TRIHEDRON.face_plane(f)).transformed(T) for f in range(3)]
    virtual = [faces[0], _mirror(faces[1], planes[0]), _mirror(faces[2], planes[0])]
    dets = [d for d in (_detection(p, rng) for p in virtual) if d is not None]
    assert len(dets) == 3
    result = trihedron_pose(dets, TRIHEDRON, CAMERA)
    assert isinstance(result, PoseRejection)


def test_two_grids_explaining_one_face_equally_are_ambiguous() -> None:
    """A face's grid found twice (1 px apart): which one is the face is luck, so the pose is refused."""
    rng = np.random.default_rng(37)
    T = _random_pose(rng)
    dets = [d for d in (_detection(T.apply(TRIHEDRON.face_object_points(f)), rng) for f in range(3)) if d]
    twin = _detection(T.apply(TRIHEDRON.face_object_points(0)), rng)
    assert len(dets) == 3 and twin is not None
    result = trihedron_pose([*dets, twin], TRIHEDRON, CAMERA)
    assert isinstance(result, PoseRejection)
    assert "ambiguous" in result.reason and result.second_rms_px < 2.0 * result.best_rms_px
