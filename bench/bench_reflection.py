"""Frames per second of reflection removal on 640×480 frames, one core, CPU time.

Run: ``python -m bench.bench_reflection`` (pins numpy/OpenCV/numba to one thread). Frames are a
marked plate rendered through a slowly moving homography with a sliding warm reflection. For each
method (``envelope``, ``paper``) it reports CPU time per frame (``time.process_time``) of

- ``markers``: the whole pipeline (marker tracking, warp to the reference view, removal, back-warp);
- ``given H``: the same with the homography given (registration by a 3D model: no marker search);
- ``remover``: the removal alone on already registered reference frames;
- ``markers+lens``: the whole pipeline with a distorting lens model (warps through the distortion).

Every configuration runs the sequence once untimed (numba and OpenCV warm-up), then timed.

``python -m bench.bench_reflection --quality REC`` scores a ``thermomap simulate reflection``
recording instead (``REC`` holds ``reflection.bag``, ``target.yml``, ``true_calibration.yml`` and
``ground_truth.npz``): ``thermomap reflections`` with each method and registration (markers, LiDAR),
RMS error inside the true reflection mask on the plate from the warm-up on, its reduction against the
raw frames, and the RMS change outside the mask; then a reflection that does not move: one frame of
the recording held still (``--static-frames`` copies with fresh NETD noise) through the library.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "NUMBA_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from collections.abc import Callable  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Any  # noqa: E402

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


def _speed() -> None:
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


def _score(
    corrected_k: npt.NDArray[np.float64],
    rec: dict[str, npt.NDArray[np.generic]],
    raw_k: npt.NDArray[np.float64],
    start: int,
) -> str:
    from thermomap.reflection import score_removal

    plate = np.isin(rec["material_id_images"], [1, 4])  # duct tape, bare aluminium
    late = slice(start, None)
    kernel = np.ones((5, 5), np.uint8)
    far = [  # largest change beyond the true mask dilated by 2 px, per scored frame (NaN: rejected)
        np.nanmax(np.abs(c - r)[cv2.dilate(m.astype(np.uint8), kernel) == 0], initial=0.0)
        for c, r, m in zip(corrected_k[late], raw_k[late], rec["reflection_mask_images"][late], strict=True)
    ]
    score = score_removal(
        corrected_k[late],
        raw_k[late],
        rec["clean_k_images"][late],
        rec["reflection_mask_images"][late],
        plate[late],
    )
    return (
        f"inside {score.raw_inside_k:6.2f} K raw -> {score.corrected_inside_k:6.3f} K "
        f"({100 * score.reduction:5.1f} % less), added outside {score.added_outside_k:.3f} K "
        f"({score.pixels_inside} px inside); beyond mask + 2 px > 0.5 K in {sum(f > 0.5 for f in far)} of "
        f"{len(far)} frames (max {max(far):.2f} K)"
    )


def _quality(rec_dir: Path, start: int, static_frames: int, polarity: str) -> None:
    from thermomap.io import BagReader, read_image
    from thermomap.pipeline.reflections import remove_reflections
    from thermomap.reflection import EnvelopeRemover, ReflectionPipeline
    from thermomap.targets import load_target

    rec = dict(np.load(rec_dir / "ground_truth.npz"))
    bag_path = next(rec_dir.glob("*.bag"))  # reflection.bag or reflection-fine.bag
    with BagReader(bag_path) as bag:
        raw = np.stack([f.temperature_k() for f in bag.images("/camnode/image_raw")]).astype(np.float64)
    print(f"{rec_dir}: {len(raw)} frames; scores from frame {start} on, plate pixels")
    runs: list[tuple[str, dict[str, Any]]] = [
        ("envelope, markers", {}),
        ("envelope, lidar + ECC", {"registration": "lidar"}),
        ("envelope, lidar only", {"registration": "lidar", "refine": "none"}),
        ("paper, markers", {"method": "paper"}),
        ("paper w_fast 0.05, markers", {"method": "paper", "w_fast": 0.05}),
    ]
    with tempfile.TemporaryDirectory() as tmp:
        for name, extra in runs:
            out = Path(tmp) / name.replace(" ", "_").replace(",", "")
            c0 = time.process_time()
            if extra.get("method", "envelope") == "envelope":
                extra = {**extra, "polarity": polarity}
            run = remove_reflections(
                bag_path,
                rec_dir / "target.yml",
                out,
                calibration=rec_dir / "true_calibration.yml",
                **extra,
            )
            if not run.written:
                print(f"{name:28s} failed")
                continue
            cpu = time.process_time() - c0
            files = sorted((out / "corrected").glob("*.png"), key=lambda p: int(p.stem))
            index = np.searchsorted(rec["image_stamps_ns"], [int(p.stem) for p in files])
            corrected = np.full(raw.shape, np.nan)  # rejected frames (no output) are not scored
            corrected[index] = np.stack([read_image(p).temperature_k() for p in files])
            note = f"; {len(raw) - len(files)} frame(s) rejected, not scored" if len(files) < len(raw) else ""
            print(f"{name:28s} {_score(corrected, rec, raw, start)}; {cpu:.1f} s CPU{note}")

    _registration_error(rec_dir, rec)

    # A reflection that does not move: the middle frame held still, fresh noise per copy.
    k = len(raw) // 2
    rng = np.random.default_rng(0)
    held = raw[k] + rng.normal(0.0, 0.03, (static_frames, *raw[k].shape))
    still = {
        key: np.repeat(rec[key][k : k + 1], static_frames, axis=0) for key in rec if key.endswith("_images")
    }
    pipe = ReflectionPipeline(load_target(rec_dir / "target.yml"), EnvelopeRemover())  # type: ignore[arg-type]
    out_k = []
    for f in held:
        res = pipe.process(f)
        out_k.append(res.corrected_k if res is not None else np.full(f.shape, np.nan))
    corrected = np.stack(out_k).astype(np.float64)
    print(f"static, envelope, markers     {_score(corrected, still, held, min(24, static_frames - 1))}")


def _registration_error(rec_dir: Path, rec: dict[str, npt.NDArray[np.generic]]) -> None:
    """Registration error against the true plate poses, LiDAR only and LiDAR + ECC, and the ECC's cost.

    ``absolute``: image distance between where the used and the true homography put plate points (a
    grid of 8×10 over the plate); ``relative``: the same against the true image of what the first
    frame put at that reference point (the error that matters to the removal, which only needs all
    frames to agree with each other).
    """
    from thermomap.io import BagReader
    from thermomap.pipeline.calibration import Calibration
    from thermomap.pipeline.reflections import lidar_plate_track
    from thermomap.reflection import TextureAligner, homography_from_pose
    from thermomap.targets import load_target

    cv2.setNumThreads(1)
    calibration = Calibration.load(rec_dir / "true_calibration.yml")
    camera = calibration.camera()
    target = load_target(rec_dir / "target.yml")
    assert isinstance(target, MarkedPlateTarget)
    with BagReader(next(rec_dir.glob("*.bag"))) as bag:
        frames = [(f.stamp_ns, f.temperature_k()) for f in bag.images("/camnode/image_raw")]
        track, m_per_px = lidar_plate_track(bag.clouds("/velodyne_points"), target, calibration)
    w, h = target.plate_size_m
    gx, gy = np.meshgrid(np.linspace(0, w, 8), np.linspace(0, h, 10))
    grid = np.column_stack([gx.ravel(), gy.ravel(), np.ones(gx.size)])

    def pixels(H: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
        p = grid @ H.T
        return camera.project(np.column_stack([p[:, :2] / p[:, 2:3], np.ones(len(p))]))[0]

    true_H = [homography_from_pose(T) for T in rec["T_cam_plate_images"]]
    for name, aligner in (("lidar only", None), ("lidar + ECC", TextureAligner())):
        pipe = ReflectionPipeline(target, make_remover(), camera=camera, m_per_px=m_per_px, aligner=aligner)
        absolute, relative, cpu_s = [], [], []
        first: tuple[int, npt.NDArray[np.float64]] | None = None
        for k, (stamp_ns, image) in enumerate(frames):
            pose = track.at(stamp_ns)
            if pose is None:
                continue
            c0 = time.process_time()
            res = pipe.process(image, homography_from_pose(pose.matrix))
            cpu_s.append(time.process_time() - c0)
            assert res is not None
            first = (k, res.H_img_plate) if first is None else first
            seen = true_H[k] @ np.linalg.inv(true_H[first[0]]) @ first[1]
            absolute.append(np.linalg.norm(pixels(res.H_img_plate) - pixels(true_H[k]), axis=1).max())
            relative.append(np.linalg.norm(pixels(res.H_img_plate) - pixels(seen), axis=1).max())
        a, r = np.array(absolute), np.array(relative[1:])
        failed = "" if aligner is None else f", {aligner.failures} not refined"
        print(
            f"registration {name:12s} absolute {np.median(a):.2f} px median, {a.max():.2f} px max; "
            f"relative to frame {first[0] if first else 0}: {np.median(r):.2f} px median, {r.max():.2f} px max; "
            f"pipeline {1e3 * np.mean(cpu_s[1:]):.1f} ms CPU/frame{failed}"
        )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0] if __doc__ else None)
    parser.add_argument("--quality", type=Path, default=None, help="score a simulate-reflection recording")
    parser.add_argument("--start", type=int, default=16, help="--quality: first scored frame")
    parser.add_argument(
        "--static-frames", type=int, default=30, help="--quality: frames of the still reflection"
    )
    parser.add_argument(
        "--polarity", default="warm", choices=("warm", "cold", "both"), help="--quality: envelope polarity"
    )
    args = parser.parse_args()
    if args.quality is None:
        _speed()
    else:
        _quality(args.quality, args.start, args.static_frames, args.polarity)


if __name__ == "__main__":
    main()
