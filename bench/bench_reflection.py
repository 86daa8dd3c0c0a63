"""Frames per second of reflection removal on 640×480 frames, one core, CPU time.

Run: ``python -m bench.bench_reflection`` (pins numpy/OpenCV/numba to one thread). Frames are a
marked plate rendered through a slowly moving homography with a sliding warm reflection. For each
method (``envelope``, ``paper``) it reports CPU time per frame (``time.process_time``) of

- ``markers``: the whole pipeline (marker tracking, warp to the reference view, removal, back-warp);
- ``given H``: the same with the homography given (registration by a 3D model: no marker search);
- ``remover``: the removal alone on already registered reference frames;
- ``markers+lens``: the whole pipeline with a distorting lens model (warps through the distortion).

Every configuration runs the sequence once untimed (numba and OpenCV warm-up), then timed.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "NUMBA_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import time  # noqa: E402
from collections.abc import Callable  # noqa: E402

import cv2  # noqa: E402
import numpy as np  # noqa: E402
import numpy.typing as npt  # noqa: E402

from thermomap.camera import CameraModel, camera_from_intrinsics  # noqa: E402
from thermomap.camera.intrinsics import Intrinsics  # noqa: E402
from thermomap.reflection import Method, ReflectionPipeline, make_remover  # noqa: E402
from thermomap.sim.scenarios.surfaces import marked_plate  # noqa: E402
from thermomap.targets import MarkedPlateTarget  # noqa: E402

ImageF = npt.NDArray[np.float32]
FRAMES = 120


def _homography(k: int) -> npt.NDArray[np.float64]:
    return np.array([[400.0, 10.0, 200.0 + 0.5 * k], [5.0, 390.0, 100.0], [0.0, 0.0, 1.0]])


def _frames(n: int, rng: np.random.Generator) -> list[ImageF]:
    target = marked_plate()
    s = 0.001
    w, h = target.plate_size_m
    gx, gy = np.meshgrid(np.arange(0, w, s) + s / 2, np.arange(0, h, s) + s / 2)
    painted = target.painted_mask(np.column_stack([gx.ravel(), gy.ravel()])).reshape(gx.shape)
    base = np.where(painted, 315.0, 296.0).astype(np.float32)
    frames = []
    for k in range(n):
        x = 0.1 + 0.36 * (k % 60) / 60
        blob = 30 * np.exp(-((gx - x) ** 2 + (gy - 0.42) ** 2) / (2 * 0.03**2))
        raster = base + np.where(painted, 0.04, 1.0) * blob.astype(np.float32)
        H = _homography(k) @ np.array([[s, 0, s / 2], [0, s, s / 2], [0, 0, 1]])
        img = cv2.warpPerspective(raster, H, (640, 480), flags=cv2.INTER_LINEAR, borderValue=295.0)
        frames.append((img + rng.normal(0, 0.03, img.shape)).astype(np.float32))
    return frames


Step = Callable[[int], object]


def _cpu_ms(setup: Callable[[], Step], n: int) -> float:
    """CPU ms per frame of ``step(k)`` for k = 1 … n − 1 (frame 0 and a first full pass untimed)."""
    ms = 0.0
    for _pass in range(2):  # the first pass warms up compiled kernels and caches
        step = setup()
        step(0)
        c0 = time.process_time()
        for k in range(1, n):
            step(k)
        ms = (time.process_time() - c0) / (n - 1) * 1e3
    return ms


def _with_markers(
    target: MarkedPlateTarget,
    method: Method,
    frames: list[ImageF],
    m_per_px: float,
    camera: CameraModel | None,
) -> Callable[[], Step]:
    def setup() -> Step:
        pipe = ReflectionPipeline(target, make_remover(method), camera=camera, m_per_px=m_per_px)
        return lambda k: pipe.process(frames[k])

    return setup


def _given_h(
    target: MarkedPlateTarget, method: Method, frames: list[ImageF], m_per_px: float
) -> Callable[[], Step]:
    def setup() -> Step:
        pipe = ReflectionPipeline(target, make_remover(method), m_per_px=m_per_px)
        return lambda k: pipe.process(frames[k], _homography(k))

    return setup


def _remover_only(method: Method, refs: list[ImageF]) -> Callable[[], Step]:
    def setup() -> Step:
        rem = make_remover(method)
        return lambda k: rem.update(refs[k])

    return setup


def main() -> None:
    cv2.setNumThreads(1)
    frames = _frames(FRAMES, np.random.default_rng(0))
    target = marked_plate()
    # A lens model for the markers+lens case: the frames are rendered without distortion, so only the
    # cost is meaningful there (the registration goes through initUndistortRectifyMap and remap).
    K = np.array([[400.0, 0, 320], [0, 400.0, 240], [0, 0, 1]])
    lens = camera_from_intrinsics(Intrinsics("pinhole", K, np.array([-0.05, 0.01, 0, 0, 0]), 640, 480))
    m_per_px = 1 / 395.0
    print(
        f"{len(frames)} frames 640×480, reference view {0.56 / m_per_px:.0f}×{0.70 / m_per_px:.0f} px, one thread"
    )
    methods: tuple[Method, ...] = ("envelope", "paper")
    for method in methods:
        pipe = ReflectionPipeline(target, make_remover(method), m_per_px=m_per_px)
        pipe.process(frames[0])
        assert pipe.registration is not None
        refs = [pipe.registration.to_reference(f, _homography(k))[0] for k, f in enumerate(frames)]
        cases = (
            ("markers", _with_markers(target, method, frames, m_per_px, None)),
            ("given H", _given_h(target, method, frames, m_per_px)),
            ("remover", _remover_only(method, refs)),
            ("markers+lens", _with_markers(target, method, frames, m_per_px, lens)),
        )
        for name, setup in cases:
            ms = _cpu_ms(setup, len(frames))
            print(f"{method:9s} {name:13s} {ms:6.3f} ms CPU/frame  {1e3 / ms:6.0f} fps")

    check = ReflectionPipeline(target, make_remover("envelope"), m_per_px=m_per_px)
    for f in frames:
        check.process(f)
    print(f"marker tracking: {check.tracker.full_searches} full search(es), {check.rejected} rejected")


if __name__ == "__main__":
    main()
