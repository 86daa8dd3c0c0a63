"""Intrinsic calibration: detection time per frame, calibration time and accuracy, against OpenCV's plain 8-bit path.

``python -m bench intrinsics`` from the repository root. The input is the default simulated scenario
(``thermomap simulate intrinsics``: smokebot lens, 7 x 9 board, 25 poses, 356 frames), made in memory;
``THERMOMAP_BENCH_SEED`` picks another seed. Three pipelines run on the same frames in the same run:

1. **thermomap**: :func:`~thermomap.calib.intrinsic.calibrate_sequence` (still runs, one detection
   per run on the run's mean frame, model-fit corners, view selection, outlier rejection).
2. **OpenCV plain 8-bit**: what a user of OpenCV alone does: every frame min-max normalised to
   8 bits, ``findChessboardCorners`` (adaptive threshold, normalise, fast check) and
   ``cornerSubPix`` (11 x 11 window), ``calibrateCamera`` on every frame with a detection.
3. **8-bit clip** (ROS ``camera_calibration``'s ``mkgray`` on 16-bit frames): values clipped to 0..255
   before detection; reported for its detection count only.

Reported: CPU and wall time per frame of detection, calibration time, corners' RMS error against
the truth on the still frames, and the calibration errors (fx, fy in %, cx, cy in px). The machine
is shared, so CPU time is the number to compare.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable
from typing import Any

import cv2
import numpy as np
import numpy.typing as npt

from thermomap.calib.intrinsic import calibrate_intrinsics, calibrate_sequence
from thermomap.camera import Intrinsics, camera_from_intrinsics
from thermomap.detect.checkerboard import detect_checkerboard
from thermomap.sim.scenarios import IntrinsicsOptions, simulate_intrinsics
from thermomap.targets import PlateTarget
from thermomap.types import ThermalFrame

FloatArray = npt.NDArray[np.float64]
_SUBPIX = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 30, 1e-3)


def timed(fn: Callable[[], Any]) -> tuple[float, float, Any]:
    """(cpu s, wall s, result) of one call."""
    cpu, wall = time.process_time(), time.perf_counter()
    out = fn()
    return time.process_time() - cpu, time.perf_counter() - wall, out


def errors(K: FloatArray, truth: Intrinsics) -> str:
    return (
        f"fx {100 * (K[0, 0] / truth.fx - 1):+.3f} %  fy {100 * (K[1, 1] / truth.fy - 1):+.3f} %  "
        f"cx {K[0, 2] - truth.cx:+.2f} px  cy {K[1, 2] - truth.cy:+.2f} px"
    )


def truth_corners(T_cam_target: FloatArray, target: PlateTarget, truth: Intrinsics) -> FloatArray:
    camera = camera_from_intrinsics(truth)
    uv, _ = camera.project(target.object_points() @ T_cam_target[:3, :3].T + T_cam_target[:3, 3])
    return uv


def corner_rms(found: FloatArray, truth: FloatArray) -> float:
    """RMS corner error, taking the board's reversed order if it fits better (OpenCV's order is ambiguous)."""
    direct = np.sum((found - truth) ** 2, axis=1)
    flipped = np.sum((found[::-1] - truth) ** 2, axis=1)
    return float(np.sqrt(min(direct.mean(), flipped.mean())))


def plain_opencv(frame: ThermalFrame, pattern: tuple[int, int], clip: bool) -> FloatArray | None:
    image = np.asarray(frame.image)
    if clip:
        gray = np.clip(image, 0, 255).astype(np.uint8)
    else:
        gray = cv2.normalize(image.astype(np.float32), None, 0, 255, cv2.NORM_MINMAX).astype(np.uint8)
    flags = cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE | cv2.CALIB_CB_FAST_CHECK
    found, corners = cv2.findChessboardCorners(gray, pattern, flags=flags)
    if not found:
        return None
    refined = cv2.cornerSubPix(gray, corners, (5, 5), (-1, -1), _SUBPIX)
    return np.asarray(refined, dtype=np.float64).reshape(-1, 2)


def main() -> None:
    seed = int(os.environ.get("THERMOMAP_BENCH_SEED", "0"))
    cpu, wall, rec = timed(lambda: simulate_intrinsics(IntrinsicsOptions(), seed))
    frames: list[ThermalFrame] = rec.images
    target = rec.target
    assert isinstance(target, PlateTarget)
    truth: Intrinsics = rec.rig.intrinsics
    kind = rec.arrays["image_kind"]
    poses = rec.arrays["T_cam_target_images"]
    pattern = target.pattern.inner_corners
    n = len(frames)
    print(
        f"scenario: seed {seed}, {n} frames ({int((kind == 'full').sum())} still full-board), simulated in {wall:.0f} s"
    )

    # 1. thermomap, whole pipeline
    cpu, wall, calibration = timed(lambda: calibrate_sequence(frames, target))
    result = calibration.result
    cpu_cal, _, _ = timed(
        lambda: calibrate_intrinsics(
            [v.detection.corners_uv for v in calibration.selection.selected if v.detection is not None],
            target.object_points(),
            (truth.width, truth.height),
        )
    )
    selected = calibration.selection.selected
    rms_truth = [
        corner_rms(v.detection.corners_uv, truth_corners(poses[v.middle_frame], target, truth))
        for v in selected
        if v.detection is not None
    ]
    print("thermomap (still runs, model-fit corners, selection):")
    print(
        f"  whole pipeline {cpu:.1f} s CPU ({1e3 * cpu / n:.1f} ms/frame), {wall:.1f} s wall; calibration {cpu_cal:.2f} s CPU"
    )
    print(
        f"  {len(result.used)} views, RMS {result.rms_px:.3f} px, corners vs truth RMS {np.sqrt(np.mean(np.square(rms_truth))):.4f} px"
    )
    print(f"  {errors(result.intrinsics.K, truth)}")

    # one detection per still frame, for the per-detection cost
    still = np.flatnonzero(kind == "full")[::5]
    cpu, wall, found = timed(
        lambda: [detect_checkerboard(frames[k], pattern, polarity="cold") for k in still]
    )
    per_frame = [
        corner_rms(d.corners_uv, truth_corners(poses[k], target, truth))
        for k, d in zip(still, found, strict=True)
        if d is not None
    ]
    print(
        f"  detect_checkerboard on single still frames: {1e3 * cpu / len(still):.1f} ms CPU/frame, "
        f"{len(per_frame)}/{len(still)} found, corners vs truth RMS {np.sqrt(np.mean(np.square(per_frame))):.4f} px"
    )

    # 2. OpenCV's plain 8-bit path on every frame
    cpu, wall, plain = timed(lambda: [plain_opencv(f, pattern, clip=False) for f in frames])
    detected = [k for k, c in enumerate(plain) if c is not None]
    still_rms = [
        corner_rms(plain[k], truth_corners(poses[k], target, truth)) for k in detected if kind[k] == "full"
    ]
    print("OpenCV plain 8-bit (min-max to 8 bits, findChessboardCorners + cornerSubPix 11x11, every frame):")
    print(
        f"  detection {1e3 * cpu / n:.1f} ms CPU/frame ({wall:.1f} s wall), found in {len(detected)}/{n} frames "
        f"({sum(kind[k] != 'full' for k in detected)} of them moving/cut/small)"
    )
    if still_rms:
        print(f"  corners vs truth RMS {np.sqrt(np.mean(np.square(still_rms))):.4f} px on the still frames")
    if len(detected) >= 3:
        obj = [target.object_points().astype(np.float32)] * len(detected)
        img = [plain[k].astype(np.float32) for k in detected]
        cpu, wall, out = timed(lambda: cv2.calibrateCamera(obj, img, (truth.width, truth.height), None, None))
        print(f"  calibrateCamera on {len(detected)} frames: {cpu:.2f} s CPU, RMS {out[0]:.3f} px")
        print(f"  {errors(np.asarray(out[1]), truth)}")

    # 3. the 8-bit clip of 16-bit frames
    cpu, _, clipped = timed(lambda: [plain_opencv(f, pattern, clip=True) for f in frames[::10]])
    print(
        f"8-bit clip (mkgray on mono16): {sum(c is not None for c in clipped)}/{len(clipped)} frames detected "
        f"({1e3 * cpu / len(clipped):.1f} ms CPU/frame)"
    )


if __name__ == "__main__":
    main()
