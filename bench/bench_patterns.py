"""Circle grids on the simulated trihedron: our detector + pose against OpenCV's plain ``findCirclesGrid``.

``python -m bench.bench_patterns`` from the repository root. One simulated ``trihedron`` recording
(``POSES`` static poses, the default ``seed`` lens); on the first ``FRAMES_PER_POSE`` static frames of
each pose, in the same run:

- **ours**: :func:`~thermomap.detect.circles.detect_circle_grids` (all grids, mirror images included)
  then :func:`~thermomap.detect.trihedron_grids.trihedron_pose`;
- **baseline**: ``cv2.findCirclesGrid`` (symmetric 4 × 4, default blob detector for dark circles) on the
  whole frame stretched to 8 bits (:func:`~thermomap.detect.preprocess.prepare`, 0.5th–99.5th
  percentile, cold circles dark), then ``cv2.solvePnP`` on the grid found (one face; a plain call finds
  one grid).

Printed: time per frame (wall and CPU, the machine may be shared), detection rates (a grid on a real
face, matched to the truth within 1 px; for ours also all three faces and the accepted poses), centre
errors, pose errors against the truth (up to the trihedron's 120° symmetry), and the time ratio.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import cv2
import numpy as np
import numpy.typing as npt

from thermomap.camera import camera_from_intrinsics
from thermomap.detect.circles import detect_circle_grids
from thermomap.detect.preprocess import prepare
from thermomap.detect.target_pose import TargetPose
from thermomap.detect.trihedron_grids import trihedron_pose
from thermomap.geometry import Transform
from thermomap.sim.scenarios import CalibrationOptions, simulate_calibration
from thermomap.targets import TrihedronTarget

POSES = 10
FRAMES_PER_POSE = 3
SEED = 5

FloatArray = npt.NDArray[np.float64]


def _face_errors(truth: list[FloatArray], orderings: list[FloatArray]) -> tuple[int, float]:
    """(face index or −1, mean error px) of the best match of a grid to the true faces."""
    best = (-1, math.inf)
    for f, t in enumerate(truth):
        for c in orderings:
            ok = np.isfinite(c).all(axis=1)
            err = float(np.mean(np.linalg.norm(c[ok] - t[ok], axis=1)))
            if err < best[1]:
                best = (f, err)
    return best if best[1] < 1.0 else (-1, best[1])


def _square_orderings(centres: FloatArray) -> list[FloatArray]:
    grid = centres.reshape(4, 4, 2)
    out = []
    for k in range(4):
        g = np.rot90(grid, k)
        out += [g.reshape(16, 2), np.swapaxes(g, 0, 1).reshape(16, 2)]
    return out


@dataclass
class Tally:
    """Per-method counters over the frames."""

    wall_s: float = 0.0
    cpu_s: float = 0.0
    grid: int = 0  # frames with any grid
    real: int = 0  # frames with a grid on a real face
    all_three: int = 0
    accepted: int = 0
    centre_err_px: list[float] = field(default_factory=list)
    rot_deg: list[float] = field(default_factory=list)
    trans_mm: list[float] = field(default_factory=list)


def main() -> None:
    t0 = time.perf_counter()
    rec = simulate_calibration("trihedron", CalibrationOptions(poses=POSES, hold_s=0.4, move_s=0.1), SEED)
    target = rec.target
    assert isinstance(target, TrihedronTarget)
    camera = camera_from_intrinsics(rec.rig.intrinsics)
    pose_index = rec.arrays["image_pose_index"]
    frames = [int(k) for p in range(POSES) for k in np.flatnonzero(pose_index == p)[:FRAMES_PER_POSE]]
    print(f"simulated {POSES} poses in {time.perf_counter() - t0:.0f} s; {len(frames)} static frames")

    ours, base = Tally(), Tally()
    K, dist = rec.rig.intrinsics.K, rec.rig.intrinsics.dist
    for k in frames:
        image = rec.images[k].image
        T_truth = Transform.from_matrix(rec.arrays["T_cam_target_images"][k])
        truth = [camera.project(T_truth.apply(target.face_object_points(f)))[0] for f in range(3)]

        w, c = time.perf_counter(), time.process_time()
        grids = detect_circle_grids(image, target.pattern, n_grids=None)
        pose = trihedron_pose(grids, target, camera)
        ours.wall_s += time.perf_counter() - w
        ours.cpu_s += time.process_time() - c
        faces = set()
        for g in grids:
            face, err = _face_errors(truth, [g.ordered(o) for o in range(len(g.orderings))])
            if face >= 0:
                faces.add(face)
                ours.centre_err_px.append(err)
        ours.grid += bool(grids)
        ours.real += bool(faces)
        ours.all_three += len(faces) == 3
        if isinstance(pose, TargetPose):
            ours.accepted += 1
            rot, shift = min(
                (
                    pose.T_cam_target.rotation_angle_to(
                        T_truth @ Transform.from_matrix(target.face_transform(s))
                    ),
                    s,
                )
                for s in range(3)
            )
            T_sym = T_truth @ Transform.from_matrix(target.face_transform(shift))
            ours.rot_deg.append(math.degrees(rot))
            ours.trans_mm.append(1000 * pose.T_cam_target.translation_distance_to(T_sym))

        w, c = time.perf_counter(), time.process_time()
        picture = prepare(image).detection_u8("cold")
        found, centres = cv2.findCirclesGrid(picture, target.pattern.grid, flags=cv2.CALIB_CB_SYMMETRIC_GRID)
        uv = np.asarray(centres, dtype=np.float64).reshape(-1, 2) if found else np.zeros((0, 2))
        if found:
            cv2.solvePnP(target.pattern.object_points(), uv, K, dist)
        base.wall_s += time.perf_counter() - w
        base.cpu_s += time.process_time() - c
        if found:
            base.grid += 1
            face, err = _face_errors(truth, _square_orderings(uv))
            if face >= 0:
                base.real += 1
                base.centre_err_px.append(err)

    n = len(frames)
    ours_err = f"{np.median(ours.centre_err_px):.3f} px" if ours.centre_err_px else "n/a"
    print(
        f"ours     {1e3 * ours.wall_s / n:7.1f} ms/frame wall, {1e3 * ours.cpu_s / n:7.1f} ms CPU | a real face "
        f"{ours.real / n:.0%}, all three {ours.all_three / n:.0%}, pose accepted {ours.accepted / n:.0%} | "
        f"centre error median {ours_err}"
    )
    if ours.rot_deg:
        print(
            f"         pose error vs truth: rotation median {np.median(ours.rot_deg):.3f}° max "
            f"{np.max(ours.rot_deg):.3f}°, translation median {np.median(ours.trans_mm):.2f} mm max "
            f"{np.max(ours.trans_mm):.2f} mm"
        )
    base_err = f"{np.median(base.centre_err_px):.3f} px" if base.centre_err_px else "n/a"
    print(
        f"baseline {1e3 * base.wall_s / n:7.1f} ms/frame wall, {1e3 * base.cpu_s / n:7.1f} ms CPU | a grid "
        f"{base.grid / n:.0%}, a real face {base.real / n:.0%} (one grid per call, no trihedron pose) | "
        f"centre error median {base_err}"
    )
    print(
        f"time ratio ours / baseline: {ours.wall_s / max(base.wall_s, 1e-9):.1f} (wall), "
        f"{ours.cpu_s / max(base.cpu_s, 1e-9):.1f} (CPU)"
    )


if __name__ == "__main__":
    main()
