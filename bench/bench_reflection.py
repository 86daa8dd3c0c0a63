"""Frames per second of reflection removal on 640×480 frames, registration included.

Run: ``python -m bench.bench_reflection`` (pins numpy/OpenCV to one thread). Frames are a
marked plate rendered through a slowly moving homography with a sliding warm reflection.
"""

from __future__ import annotations

import os
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")

import cv2
import numpy as np

from thermomap.reflection import ReflectionPipeline, make_remover
from thermomap.sim.scenarios.surfaces import marked_plate


def _frames(n: int, rng: np.random.Generator) -> list[np.ndarray]:
    target = marked_plate()
    s = 0.001
    w, h = target.plate_size_m
    gx, gy = np.meshgrid(np.arange(0, w, s) + s / 2, np.arange(0, h, s) + s / 2)
    painted = target.painted_mask(np.column_stack([gx.ravel(), gy.ravel()])).reshape(gx.shape)
    base = np.where(painted, 315.0, 296.0).astype(np.float32)
    frames = []
    for k in range(n):
        blob = 30 * np.exp(-((gx - 0.1 - 0.3 * k / n) ** 2 + (gy - 0.42) ** 2) / (2 * 0.03**2))
        raster = base + np.where(painted, 0.04, 1.0) * blob.astype(np.float32)
        H = np.array([[400.0, 10.0, 200.0 + 0.5 * k], [5.0, 390.0, 100.0], [0.0, 0.0, 1.0]])
        H = H @ np.array([[s, 0, s / 2], [0, s, s / 2], [0, 0, 1]])
        img = cv2.warpPerspective(raster, H, (640, 480), flags=cv2.INTER_LINEAR, borderValue=295.0)
        frames.append((img + rng.normal(0, 0.03, img.shape)).astype(np.float32))
    return frames


def main() -> None:
    cv2.setNumThreads(1)
    frames = _frames(60, np.random.default_rng(0))
    for method in ("envelope", "paper"):
        pipe = ReflectionPipeline(marked_plate(), make_remover(method))
        pipe.process(frames[0])  # full marker search once
        t0, c0 = time.perf_counter(), time.process_time()
        for f in frames[1:]:
            pipe.process(f)
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
        n = len(frames) - 1
        print(f"{method}: {n / cpu:.0f} fps CPU ({n / wall:.0f} fps wall), {pipe.rejected} rejected")


if __name__ == "__main__":
    main()
