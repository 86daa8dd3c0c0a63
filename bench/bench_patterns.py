"""Circle grids on the simulated trihedron: our detector + pose against OpenCV's plain ``findCirclesGrid``.

``python -m bench.bench_patterns`` from the repository root. One simulated ``trihedron`` recording
(``POSES`` static poses, the default ``seed`` lens); on the first ``FRAMES_PER_POSE`` static frames of
each pose, in the same run:

- **ours**: :func:`~thermomap.detect.circles.detect_circle_grids` (all grids, mirror images included)
  then :func:`~thermomap.detect.target_pose.trihedron_pose`;
- **baseline**: ``cv2.findCirclesGrid`` (symmetric 4 × 4, default blob detector for dark circles) on the
  whole frame stretched to 8 bits (1st–99.5th percentile), then ``cv2.solvePnP`` on the grid found (one
  face; a plain call finds one grid).

Printed: time per frame (wall and CPU, the machine may be shared), detection rates (a grid on a real
face, matched to the truth within 1 px; for ours also all three faces and the accepted poses), centre
errors, pose errors against the truth (up to the trihedron's 120° symmetry), and the time ratio.
"""

from __future__ import annotations

import math
import time

import cv2
import numpy as np
import numpy.typing as npt

from thermomap.camera import camera_from_intrinsics
from thermomap.detect.circles import detect_circle_grids
from thermomap.detect.target_pose import TargetPose, trihedron_pose
from thermomap.geometry import Transform
from thermomap.sim.scenarios import CalibrationOptions, simulate_calibration
from thermomap.targets import TrihedronTarget

POSES = 10
FRAMES_PER_POSE = 3
SEED = 5

FloatArray = npt.NDArray[np.float64]


def _stretch(image: npt.NDArray[np.generic]) -> npt.NDArray[np.uint8]:
    img = np.asarray(image, dtype=np.float64)
    lo, hi = np.percentile(img, [1.0, 99.5])
    return np.clip((img - lo) / max(hi - lo, 1e-9) * 255.0, 0, 255).astype(np.uint8)


def _face_errors(
    centres: FloatArray, truth: list[FloatArray], orderings: list[FloatArray]
) -> tuple[int, float]:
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


def main() -> None:
    t0 = time.perf_counter()
    rec = simulate_calibration("trihedron", CalibrationOptions(poses=POSES, hold_s=0.4, move_s=0.1), SEED)
    target = rec.target
    assert isinstance(target, TrihedronTarget)
    camera = camera_from_intrinsics(rec.rig.intrinsics)
    pose_index = rec.arrays["image_pose_index"]
    frames = [k for p in range(POSES) for k in np.flatnonzero(pose_index == p)[:FRAMES_PER_POSE]]
    print(f"simulated {POSES} poses in {time.perf_counter() - t0:.0f} s; {len(frames)} static frames")

    ours = {"wall": 0.0, "cpu": 0.0, "real": 0, "all3": 0, "accepted": 0, "err": [], "rot": [], "trans": []}
    base = {"wall": 0.0, "cpu": 0.0, "found": 0, "real": 0, "err": []}
    K, dist = rec.rig.intrinsics.K, rec.rig.intrinsics.dist
    for k in frames:
        image = rec.images[k].image
        T_truth = Transform.from_matrix(rec.arrays["T_cam_target_images"][k])
        truth = [camera.project(T_truth.apply(target.face_object_points(f)))[0] for f in range(3)]

        w, c = time.perf_counter(), time.process_time()
        grids = detect_circle_grids(image, target.pattern, n_grids=None)
        pose = trihedron_pose(grids, target, camera)
        ours["wall"] += time.perf_counter() - w
        ours["cpu"] += time.process_time() - c
        faces = set()
        for g in grids:
            face, err = _face_errors(g.centres_uv, truth, [g.ordered(o) for o in range(len(g.orderings))])
            if face >= 0:
                faces.add(face)
                ours["err"].append(err)
        ours["real"] += bool(faces)
        ours["all3"] += len(faces) == 3
        if isinstance(pose, TargetPose):
            ours["accepted"] += 1
            best = min(
                (
                    pose.T_cam_target.rotation_angle_to(
                        T_truth @ Transform.from_matrix(target.face_transform(s))
                    ),
                    s,
                )
                for s in range(3)
            )
            T_sym = T_truth @ Transform.from_matrix(target.face_transform(best[1]))
            ours["rot"].append(math.degrees(best[0]))
            ours["trans"].append(1000 * pose.T_cam_target.translation_distance_to(T_sym))

        w, c = time.perf_counter(), time.process_time()
        found, centres = cv2.findCirclesGrid(
            _stretch(image), target.pattern.grid, flags=cv2.CALIB_CB_SYMMETRIC_GRID
        )
        if found:
            uv = np.asarray(centres, dtype=np.float64).reshape(-1, 2)
            cv2.solvePnP(target.pattern.object_points(), uv, K, dist)
        base["wall"] += time.perf_counter() - w
        base["cpu"] += time.process_time() - c
        if found:
            base["found"] += 1
            face, err = _face_errors(uv, truth, _square_orderings(uv))
            if face >= 0:
                base["real"] += 1
                base["err"].append(err)

    n = len(frames)
    print(
        f"ours     {1e3 * ours['wall'] / n:7.1f} ms/frame wall, {1e3 * ours['cpu'] / n:7.1f} ms CPU | "
        f"a real face {ours['real'] / n:.0%}, all three {ours['all3'] / n:.0%}, pose accepted {ours['accepted'] / n:.0%} | "
        f"centre error median {np.median(ours['err']):.3f} px"
    )
    if ours["rot"]:
        print(
            f"         pose error vs truth: rotation median {np.median(ours['rot']):.3f}° max {np.max(ours['rot']):.3f}°, "
            f"translation median {np.median(ours['trans']):.2f} mm max {np.max(ours['trans']):.2f} mm"
        )
    base_err = f"{np.median(base['err']):.3f} px" if base["err"] else "n/a"
    print(
        f"baseline {1e3 * base['wall'] / n:7.1f} ms/frame wall, {1e3 * base['cpu'] / n:7.1f} ms CPU | "
        f"a grid {base['found'] / n:.0%}, a real face {base['real'] / n:.0%} (one grid per call, no trihedron pose) | "
        f"centre error median {base_err}"
    )
    print(
        f"time ratio ours / baseline: {ours['wall'] / max(base['wall'], 1e-9):.1f} (wall), {ours['cpu'] / max(base['cpu'], 1e-9):.1f} (CPU)"
    )


if __name__ == "__main__":
    main()
