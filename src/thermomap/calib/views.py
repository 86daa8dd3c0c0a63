"""Views for intrinsic calibration from a long image sequence: still runs, detection, selection.

A calibration sequence is mostly a board held still at many poses and carried between them. Two
steps turn it into views:

1. :func:`collect_views` streams the frames once. A cheap motion test on thumbnails splits the
   sequence into *runs* of still frames (a frame joins the current run while it differs from the
   run's first frame in fewer than ``changed_fraction`` of the thumbnail pixels by more than
   ``motion_threshold`` of the image's range). Runs shorter than ``min_run_frames`` are
   ``moving``; a long run is cut every ``max_run_frames`` frames. Each still run is detected once,
   on the mean of up to ``average_frames`` frames from its middle (the mean lowers the NETD noise
   by their square root and leaves out the run's edges, where the board still moves). Only the
   current run is kept in memory, so sequences of any length stream through.
2. :func:`select_views` rejects the views that cannot help (no board, squares too small, blurred,
   duplicates of a better view) and, when more than ``max_views`` remain, keeps the ones that add
   the most image coverage and pose diversity (greedily). Fewer than ``min_views`` usable views is
   an :class:`~thermomap.errors.InputError` that counts the frames rejected for each reason.
"""

from __future__ import annotations

import logging
from collections import Counter
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field, replace
from typing import Any

import cv2
import numpy as np
import numpy.typing as npt

from thermomap.detect.checkerboard import CheckerboardDetection, detect_checkerboard
from thermomap.detect.preprocess import PolarityChoice, as_gray, robust_range
from thermomap.errors import InputError
from thermomap.types import ThermalFrame

__all__ = [
    "REASONS",
    "CollectOptions",
    "SelectOptions",
    "ViewCandidate",
    "ViewSelection",
    "collect_views",
    "select_views",
    "view_descriptor",
]

logger = logging.getLogger(__name__)

FloatArray = npt.NDArray[np.float64]
Progress = Callable[[int, int], None]

REASONS = {
    "moving": "board moving",
    "no board": "no complete board found",
    "bad grid": "grid found but failed the checks (outside the image, not convex, irregular)",
    "too small": "board squares too small",
    "blurred": "board blurred",
    "duplicate": "near-duplicate of a better view",
    "redundant": "not needed for coverage (max_views reached)",
    "outlier": "reprojection error too large",
}


@dataclass(frozen=True)
class CollectOptions:
    """How :func:`collect_views` splits a sequence into still runs (see the module docstring).

    Attributes
    ----------
    motion_threshold
        Change of a thumbnail pixel, as a fraction of the image's robust range, that counts.
    changed_fraction
        Fraction of changed thumbnail pixels beyond which a frame is not still.
    min_run_frames
        Shortest still run that is a view; shorter runs are ``moving``.
    max_run_frames
        Longest run kept in memory; a longer still run is cut into several views.
    average_frames
        Frames from the middle of a run averaged for detection (1: the middle frame alone).
    thumbnail_width_px
        Width of the motion-test thumbnails.
    """

    motion_threshold: float = 0.08
    changed_fraction: float = 0.002
    min_run_frames: int = 3
    max_run_frames: int = 50
    average_frames: int = 8
    thumbnail_width_px: int = 160

    def __post_init__(self) -> None:
        if not 0 < self.motion_threshold < 1:
            raise ValueError(f"motion_threshold must be in (0, 1), got {self.motion_threshold}")
        if not 0 <= self.changed_fraction < 1:
            raise ValueError(f"changed_fraction must be in [0, 1), got {self.changed_fraction}")
        if not 1 <= self.min_run_frames <= self.max_run_frames:
            raise ValueError(
                f"need 1 <= min_run_frames <= max_run_frames, got {self.min_run_frames}, {self.max_run_frames}"
            )
        if self.average_frames < 1 or self.thumbnail_width_px < 8:
            raise ValueError("average_frames must be >= 1 and thumbnail_width_px >= 8")


@dataclass(frozen=True, eq=False)
class ViewCandidate:
    """A still run of frames and what was found in it.

    Attributes
    ----------
    first_frame, last_frame
        Indices (in input order, from 0) of the run's first and last frame.
    stamp_ns
        Stamp of the run's middle frame, integer nanoseconds (0 for bare arrays).
    detection
        The board found on the run's mean frame, or ``None``.
    reason
        Why the view is not used (a key of :data:`REASONS`), ``None`` while it is usable.
    """

    first_frame: int
    last_frame: int
    stamp_ns: int
    detection: CheckerboardDetection | None
    reason: str | None = None

    @property
    def n_frames(self) -> int:
        return self.last_frame - self.first_frame + 1

    @property
    def middle_frame(self) -> int:
        return (self.first_frame + self.last_frame) // 2


class _Run:
    """The still run being collected: its frames (bounded), reference thumbnail and range."""

    def __init__(self, index: int, gray: npt.NDArray[np.float32], thumb: npt.NDArray[np.float32], stamp: int):
        self.first = index
        self.grays = [gray]
        self.stamps = [stamp]
        self.reference = thumb
        low, high = robust_range(gray)
        self.range = high - low
        # Noise of one thumbnail pixel from the median difference of neighbours (robust to edges):
        # a frame of a blank scene, whose range is the noise, must not count as moving.
        self.noise = float(np.median(np.abs(np.diff(thumb, axis=1)))) / (0.6745 * np.sqrt(2.0))

    def changed(self, thumb: npt.NDArray[np.float32], threshold: float) -> float:
        limit = max(threshold * self.range, 6.0 * np.sqrt(2.0) * self.noise)
        return float(np.mean(np.abs(thumb - self.reference) > limit))

    def mean_image(self, count: int) -> npt.NDArray[np.float32]:
        n = len(self.grays)
        start = max(0, (n - count) // 2)
        chosen = self.grays[start : start + count]
        mean: npt.NDArray[np.float32] = np.mean(np.stack(chosen), axis=0, dtype=np.float32)
        return mean


def _thumbnail(gray: npt.NDArray[np.float32], width_px: int) -> npt.NDArray[np.float32]:
    height, width = gray.shape
    if width <= width_px:
        return gray
    size = (width_px, max(2, round(height * width_px / width)))
    return np.asarray(cv2.resize(gray, size, interpolation=cv2.INTER_AREA), dtype=np.float32)


def collect_views(
    frames: Iterable[ThermalFrame | npt.NDArray[Any]],
    inner_corners: tuple[int, int],
    *,
    polarity: PolarityChoice = "auto",
    options: CollectOptions | None = None,
    clahe: bool = False,
    progress: Progress | None = None,
    total: int = 0,
) -> list[ViewCandidate]:
    """Split a sequence into still runs and detect the board once in each (module docstring).

    Parameters
    ----------
    frames
        Frames in time order: :class:`~thermomap.types.ThermalFrame` or (H, W) arrays, all of one size.
    inner_corners
        ``(cols, rows)`` of the board.
    polarity
        Passed to :func:`~thermomap.detect.checkerboard.detect_checkerboard`.
    options
        Motion test and averaging (defaults: :class:`CollectOptions`).
    clahe
        Equalise the detector's 8-bit picture.
    progress
        Called as ``progress(frames_done, total)`` after every frame.
    total
        Number of frames, if known (for ``progress`` only).

    Returns
    -------
    list of ViewCandidate
        In time order, covering every frame exactly once; ``moving`` runs carry no detection.

    Raises
    ------
    InputError
        Frames of different sizes.
    """
    opts = options or CollectOptions()
    candidates: list[ViewCandidate] = []
    run: _Run | None = None
    size: tuple[int, ...] | None = None

    def close(current: _Run, last: int) -> None:
        n = last - current.first + 1
        stamp = current.stamps[min(len(current.stamps) - 1, (n - 1) // 2)]
        if n < opts.min_run_frames:
            candidates.append(ViewCandidate(current.first, last, stamp, None, "moving"))
            return
        image = current.mean_image(opts.average_frames)
        problems: list[str] = []
        detection = detect_checkerboard(
            image, inner_corners, polarity=polarity, clahe=clahe, on_reject=problems.append
        )
        reason = None if detection is not None else ("bad grid" if problems else "no board")
        candidates.append(ViewCandidate(current.first, last, stamp, detection, reason))
        logger.debug("frames %d-%d: %s", current.first, last, "board" if detection else "no board")

    index = -1
    for index, frame in enumerate(frames):
        gray = as_gray(frame)
        if size is None:
            size = gray.shape
        elif gray.shape != size:
            raise InputError(
                f"frame {index} has shape {gray.shape}, the first frame {size}: mixed image sizes"
            )
        stamp = frame.stamp_ns if isinstance(frame, ThermalFrame) else 0
        thumb = _thumbnail(gray, opts.thumbnail_width_px)
        if run is not None and (
            len(run.grays) >= opts.max_run_frames
            or run.changed(thumb, opts.motion_threshold) > opts.changed_fraction
        ):
            close(run, index - 1)
            run = None
        if run is None:
            run = _Run(index, gray, thumb, stamp)
        else:
            run.grays.append(gray)
            run.stamps.append(stamp)
        if progress is not None:
            progress(index + 1, max(total, index + 1))
    if run is not None:
        close(run, index)
    return _merge_moving(candidates)


def _merge_moving(candidates: list[ViewCandidate]) -> list[ViewCandidate]:
    """Join consecutive ``moving`` runs into one candidate (a move is one event, not five)."""
    merged: list[ViewCandidate] = []
    for candidate in candidates:
        previous = merged[-1] if merged else None
        if (
            previous is not None
            and previous.reason == "moving"
            and candidate.reason == "moving"
            and previous.last_frame + 1 == candidate.first_frame
        ):
            merged[-1] = replace(previous, last_frame=candidate.last_frame)
        else:
            merged.append(candidate)
    return merged


# ----------------------------------------------------------------------------------------- selection
@dataclass(frozen=True)
class SelectOptions:
    """What :func:`select_views` keeps.

    Attributes
    ----------
    min_views
        Fewest usable views to calibrate with; fewer is an :class:`~thermomap.errors.InputError`.
    max_views
        Most views kept; beyond it, views adding the least coverage and diversity are dropped.
    min_square_px
        Smallest median distance between neighbouring corners, pixels (smaller boards are
        ``too small``: their corners are poorly localised and their pose poorly constrained).
    max_blur_ratio, max_blur_excess_px
        A view is ``blurred`` when its fitted edge blur exceeds both ``max_blur_ratio`` times and
        ``max_blur_excess_px`` more than the median blur of all views.
    duplicate_fraction
        Views whose corners lie within this fraction of the image diagonal of a better view's
        (median distance) are ``duplicate``.
    coverage_cells
        ``(columns, rows)`` of the image grid whose coverage the greedy selection rewards.
    """

    min_views: int = 8
    max_views: int = 40
    min_square_px: float = 8.0
    max_blur_ratio: float = 1.5
    max_blur_excess_px: float = 0.4
    duplicate_fraction: float = 0.015
    coverage_cells: tuple[int, int] = (8, 6)

    def __post_init__(self) -> None:
        if not 1 <= self.min_views <= self.max_views:
            raise ValueError(f"need 1 <= min_views <= max_views, got {self.min_views}, {self.max_views}")
        if self.min_square_px < 0 or self.max_blur_ratio < 1 or self.duplicate_fraction < 0:
            raise ValueError("min_square_px and duplicate_fraction must be >= 0, max_blur_ratio >= 1")


@dataclass(frozen=True, eq=False)
class ViewSelection:
    """Result of :func:`select_views`.

    Attributes
    ----------
    selected
        The views to calibrate with, in time order (each with a detection, ``reason`` None).
    rejected
        Every other candidate, with its ``reason`` set.
    """

    selected: list[ViewCandidate]
    rejected: list[ViewCandidate] = field(default_factory=list)

    def frame_counts(self) -> dict[str, int]:
        """Frames per rejection reason (``used`` for the selected views' frames)."""
        counts: Counter[str] = Counter()
        for view in self.selected:
            counts["used"] += view.n_frames
        for view in self.rejected:
            counts[view.reason or "unknown"] += view.n_frames
        return dict(counts)

    def view_counts(self) -> dict[str, int]:
        """Rejected views (runs) per reason."""
        return dict(Counter(view.reason or "unknown" for view in self.rejected))

    def with_rejected(self, indices: Iterable[int], reason: str) -> ViewSelection:
        """A copy where the selected views at ``indices`` are rejected for ``reason``."""
        drop = set(indices)
        kept = [v for i, v in enumerate(self.selected) if i not in drop]
        moved = [replace(v, reason=reason) for i, v in enumerate(self.selected) if i in drop]
        return ViewSelection(kept, sorted([*self.rejected, *moved], key=lambda v: v.first_frame))


def view_descriptor(detection: CheckerboardDetection) -> FloatArray:
    """(5,) pose summary of a view: centre ``u/W``, ``v/H``, size, horizontal and vertical tilt.

    Size is the square root of the board's area over the image's; the tilts are the logarithms of
    the ratios of the board's opposite sides (left/right, top/bottom), 0 for a fronto-parallel board.
    """
    width, height = detection.image_size
    grid = detection.grid()
    corners = np.array([grid[0, 0], grid[0, -1], grid[-1, -1], grid[-1, 0]])
    x, y = corners[:, 0], corners[:, 1]
    area = 0.5 * abs(float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1))))
    left = max(float(np.linalg.norm(grid[-1, 0] - grid[0, 0])), 1e-9)
    right = max(float(np.linalg.norm(grid[-1, -1] - grid[0, -1])), 1e-9)
    top = max(float(np.linalg.norm(grid[0, -1] - grid[0, 0])), 1e-9)
    bottom = max(float(np.linalg.norm(grid[-1, -1] - grid[-1, 0])), 1e-9)
    centre = detection.corners_uv.mean(axis=0)
    return np.array(
        [
            centre[0] / width,
            centre[1] / height,
            np.sqrt(area / (width * height)),
            np.log(left / right),
            np.log(top / bottom),
        ]
    )


def _cells(detection: CheckerboardDetection, cells: tuple[int, int]) -> set[int]:
    width, height = detection.image_size
    cols, rows = cells
    uv = detection.corners_uv
    cu = np.clip((uv[:, 0] + 0.5) * cols / width, 0, cols - 1).astype(int)
    cv = np.clip((uv[:, 1] + 0.5) * rows / height, 0, rows - 1).astype(int)
    return set((cv * cols + cu).tolist())


def _median_distance(a: CheckerboardDetection, b: CheckerboardDetection) -> float:
    return float(np.median(np.linalg.norm(a.corners_uv - b.corners_uv, axis=1)))


def select_views(candidates: Iterable[ViewCandidate], options: SelectOptions | None = None) -> ViewSelection:
    """Reject unusable views and keep a diverse set (see the module docstring).

    Parameters
    ----------
    candidates
        Output of :func:`collect_views` (or any views with detections).
    options
        Thresholds (defaults: :class:`SelectOptions`).

    Returns
    -------
    ViewSelection

    Raises
    ------
    InputError
        Fewer than ``options.min_views`` usable views; the message counts the frames and views
        rejected for each reason.
    """
    opts = options or SelectOptions()
    views = list(candidates)
    rejected: list[ViewCandidate] = [v for v in views if v.reason is not None or v.detection is None]
    rejected = [v if v.reason is not None else replace(v, reason="no board") for v in rejected]
    usable = [v for v in views if v.reason is None and v.detection is not None]

    def reject(view: ViewCandidate, reason: str) -> None:
        rejected.append(replace(view, reason=reason))

    kept: list[ViewCandidate] = []
    for view in usable:
        assert view.detection is not None
        if view.detection.square_px < opts.min_square_px:
            reject(view, "too small")
        else:
            kept.append(view)
    blurs = np.array([v.detection.blur_sigma_px for v in kept if v.detection is not None])
    if blurs.size and np.isfinite(blurs).any():
        median = float(np.nanmedian(blurs))
        limit = max(opts.max_blur_ratio * median, median + opts.max_blur_excess_px)
        sharp = []
        for view in kept:
            assert view.detection is not None
            blur = view.detection.blur_sigma_px
            if np.isfinite(blur) and blur > limit:
                reject(view, "blurred")
            else:
                sharp.append(view)
        kept = sharp
    kept = _drop_duplicates(kept, opts, reject)
    if len(kept) > opts.max_views:
        chosen = _greedy(kept, opts)
        for i, view in enumerate(kept):
            if i not in chosen:
                reject(view, "redundant")
        kept = [kept[i] for i in sorted(chosen)]
    selection = ViewSelection(kept, sorted(rejected, key=lambda v: v.first_frame))
    if len(kept) < opts.min_views:
        raise InputError(too_few_views_message(selection, opts.min_views))
    return selection


# What would change the count, for the reason that lost the most frames.
HINTS = {
    "moving": "--frames snapshots reads every image as a view",
    "no board": "the whole board must be in view and uncovered; check inner_corners in target.yml; "
    "--polarity auto and --clahe help faint boards",
    "bad grid": "check inner_corners in target.yml against the printed board",
    "too small": "hold the board closer to the camera",
    "blurred": "hold the board still for longer",
    "duplicate": "move the board between views, or lower --min-views",
    "outlier": "check inner_corners in target.yml, or lower --min-views",
}


def too_few_views_message(selection: ViewSelection, min_views: int) -> str:
    """One line: how many usable views there are, how many are needed, why frames were dropped, what helps."""
    frames = selection.frame_counts()
    frames.pop("used", None)
    ranked = sorted(frames.items(), key=lambda kv: -kv[1])
    reasons = ", ".join(f"{n} frames {REASONS.get(k, k)}" for k, n in ranked)
    helps = [HINTS[ranked[0][0]]] if ranked and ranked[0][0] in HINTS else []
    if len(selection.selected) >= 3:
        helps.append(f"--min-views {len(selection.selected)} accepts fewer")
    message = f"only {len(selection.selected)} usable view(s) of the board, need at least {min_views}"
    if reasons:
        message += f" ({reasons})"
    return message + (f": {'; '.join(helps)}" if helps else "")


def _drop_duplicates(
    views: list[ViewCandidate], opts: SelectOptions, reject: Callable[[ViewCandidate, str], None]
) -> list[ViewCandidate]:
    if not views:
        return views
    width, height = views[0].detection.image_size if views[0].detection else (1, 1)
    limit = opts.duplicate_fraction * float(np.hypot(width, height))
    # Better views first: more frames averaged, then sharper.
    ranked = sorted(
        range(len(views)),
        key=lambda i: (-views[i].n_frames, _blur(views[i])),
    )
    accepted: list[int] = []
    for i in ranked:
        detection = views[i].detection
        assert detection is not None
        if any(_median_distance(detection, _det(views[j])) < limit for j in accepted):
            reject(views[i], "duplicate")
        else:
            accepted.append(i)
    return [views[i] for i in sorted(accepted)]


def _det(view: ViewCandidate) -> CheckerboardDetection:
    assert view.detection is not None
    return view.detection


def _blur(view: ViewCandidate) -> float:
    blur = _det(view).blur_sigma_px
    return blur if np.isfinite(blur) else np.inf


def _greedy(views: list[ViewCandidate], opts: SelectOptions) -> set[int]:
    """Indices of ``opts.max_views`` views chosen for coverage, then for pose diversity."""
    cells = [_cells(_det(v), opts.coverage_cells) for v in views]
    descriptors = np.array([view_descriptor(_det(v)) for v in views])
    spread = descriptors.std(axis=0)
    descriptors = descriptors / np.where(spread > 0, spread, 1.0)
    n_cells = opts.coverage_cells[0] * opts.coverage_cells[1]
    first = max(range(len(views)), key=lambda i: (len(cells[i]), descriptors[i, 2]))
    chosen = {first}
    covered = set(cells[first])
    nearest = np.linalg.norm(descriptors - descriptors[first], axis=1)
    while len(chosen) < opts.max_views:
        gain = np.array([len(cells[i] - covered) / n_cells for i in range(len(views))])
        score = gain + nearest / max(float(nearest.max()), 1e-12)
        score[list(chosen)] = -np.inf
        best = int(np.argmax(score))
        chosen.add(best)
        covered |= cells[best]
        nearest = np.minimum(nearest, np.linalg.norm(descriptors - descriptors[best], axis=1))
    return chosen
