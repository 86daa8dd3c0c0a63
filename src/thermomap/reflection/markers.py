"""Find the markers of a ``marked_plate`` target in a thermal frame.

The markers are high-emissivity discs, ellipses or squares (the target's ``marker_shape``) on a
low-emissivity plate: with ``polarity: hot`` they are warm blobs on a cold-looking plate. Detection (method):

1. threshold half-way between the image's median and its 99.5th percentile (``cold``: the mirror);
2. connected components of the right size and fill, so that the taped outlines (strokes: low fill)
   and specks drop out: discs seen at an angle are ellipses, which fill π/4 of their box; ellipse and
   square markers (any rotation) are told by their solidity, the share of their convex hull they fill,
   and an elongation of at most six times the marker's own;
3. sub-pixel centres: centroid weighted by the temperature above the threshold level, clipped at the
   blob's own plateau so that a warm reflection touching the blob weighs no more than the marker;
4. the M candidates that fit the marker layout: every M-subset, ordered by angle around its centroid
   (a plate seen from the front keeps its handedness, so only the M cyclic shifts are tried); the
   homography from the layout is scored by how well it predicts the blob sizes and by how the taped
   shapes and bare plate it predicts agree with warm and cold pixels (this also picks the right one
   of the symmetric shifts).

Tracking (:class:`MarkerTracker`) searches small windows around the previous centres and falls back
to the full search when a marker is lost.
"""

from __future__ import annotations

import itertools
import logging
import math
from dataclasses import dataclass

import cv2
import numpy as np
import numpy.typing as npt

from thermomap.errors import ThermomapError
from thermomap.reflection._kernels import window_blobs
from thermomap.targets import MarkedPlateTarget, MarkerShape

__all__ = ["MarkerDetection", "MarkerNotFoundError", "MarkerTracker", "check_image_k", "detect_markers"]

logger = logging.getLogger(__name__)

Array = npt.NDArray[np.float64]
ImageF = npt.NDArray[np.float32]

_MAX_CANDIDATES = 12
_MIN_AREA_PX = 6
_THRESHOLD_FRACTIONS = (0.35, 0.2, 0.5)
_MIN_SOLIDITY = 0.8  # filled ellipses and squares; a taped outline fills about half its hull
_PROBE_CACHE: list[tuple[MarkedPlateTarget, _ShapeProbe]] = []


class MarkerNotFoundError(ThermomapError):
    """The plate's markers are not all visible (or not unambiguously) in a frame."""


@dataclass(frozen=True)
class MarkerDetection:
    """Markers found in one frame.

    Attributes
    ----------
    centres_px
        (M, 2) marker centres ``(u, v)`` in pixels, in the order of ``target.markers_m``.
    H_img_plate
        (3, 3) homography from plate coordinates (metres) to pixels fitted to the centres.
    score
        Agreement of the predicted taped/bare plate with the image, in [0, 1] (1: perfect).
    """

    centres_px: Array
    H_img_plate: Array
    score: float


def check_image_k(image_k: npt.ArrayLike, name: str = "image_k") -> ImageF:
    """Return a 2-D temperature image as float32; raise ``ValueError`` naming the received shape."""
    image = np.asarray(image_k)
    if image.ndim != 2 or image.shape[0] < 8 or image.shape[1] < 8:
        raise ValueError(f"{name} must be a (H, W) image with H, W >= 8, got shape {image.shape}")
    if not np.issubdtype(image.dtype, np.number):
        raise ValueError(f"{name} must be numeric, got dtype {image.dtype}")
    return np.ascontiguousarray(image, dtype=np.float32)


def _signed(image: ImageF, target: MarkedPlateTarget) -> ImageF:
    """The image with markers positive (warm for ``hot``, inverted for ``cold``)."""
    return image if target.polarity == "hot" else -image


def _blobs(
    signed: ImageF, threshold: float, offset: tuple[int, int] = (0, 0), marker: MarkerShape | None = None
) -> tuple[Array, Array]:
    """Centres (N, 2) and areas (N,) of the filled, marker-like components above ``threshold``.

    ``marker`` ``None`` or a circle: roundish components (an ellipse's fill of its box); an ellipse or a
    square: solid components (of their convex hull) no more elongated than six times the marker.
    """
    binary = (signed > threshold).astype(np.uint8)
    n, labels, stats, _centroids = cv2.connectedComponentsWithStats(binary, connectivity=8)
    stats = stats[1:]
    if n <= 1:
        return np.empty((0, 2)), np.empty(0)
    area = stats[:, cv2.CC_STAT_AREA].astype(np.float64)
    w = stats[:, cv2.CC_STAT_WIDTH].astype(np.float64)
    h = stats[:, cv2.CC_STAT_HEIGHT].astype(np.float64)
    fill = area / (w * h)
    if marker is None or marker.kind == "circle":
        keep = (
            (area >= _MIN_AREA_PX) & (fill > 0.6) & (fill < 0.95) & (np.maximum(w, h) < 6 * np.minimum(w, h))
        )
    else:
        keep = (area > 12) & (fill > 0.3) & (np.maximum(w, h) < 6 * marker.aspect * np.minimum(w, h))
        for i in np.flatnonzero(keep):  # the few components that may be markers
            keep[i] = _solidity(np.asarray(labels, dtype=np.int32), i + 1, stats[i]) > _MIN_SOLIDITY
    keep |= (area >= _MIN_AREA_PX) & (area <= 12) & (fill > 0.5)  # tiny discs are blocky
    idx = np.flatnonzero(keep)
    centres = np.empty((len(idx), 2))
    for k, i in enumerate(idx):  # a handful of blobs, not pixels
        x0, y0, bw, bh = (int(s) for s in stats[i, :4])
        centres[k] = _weighted_centre(signed, threshold, x0, y0, bw, bh)
    centres += np.asarray(offset, dtype=np.float64)
    return centres, area[idx]


def _solidity(labels: npt.NDArray[np.int32], label: int, stat: npt.NDArray[np.int32]) -> float:
    """Pixels of one component over the area of its convex hull (pixel squares, not centres)."""
    x0, y0, bw, bh = (int(v) for v in stat[:4])
    ys, xs = np.nonzero(labels[y0 : y0 + bh, x0 : x0 + bw] == label)
    corners = np.concatenate([np.column_stack([xs + dx, ys + dy]) for dx in (0, 1) for dy in (0, 1)]).astype(
        np.float32
    )
    hull = cv2.convexHull(corners)
    return float(len(xs)) / max(float(cv2.contourArea(hull)), 1.0)


def _weighted_centre(signed: ImageF, threshold: float, x0: int, y0: int, bw: int, bh: int) -> Array:
    pad = 2
    ya, yb = max(y0 - pad, 0), min(y0 + bh + pad, signed.shape[0])
    xa, xb = max(x0 - pad, 0), min(x0 + bw + pad, signed.shape[1])
    window = signed[ya:yb, xa:xb].astype(np.float64)
    low = float(window.min())
    above = window[window > threshold]
    plateau = float(above.mean()) if above.size else threshold
    weight = np.clip((window - low) / max(plateau - low, 1e-6), 0.0, 1.0)
    by_row, by_col = weight.sum(axis=1), weight.sum(axis=0)
    total = by_row.sum()
    return np.array(
        [
            by_col @ np.arange(xa, xb, dtype=np.float64) / total,
            by_row @ np.arange(ya, yb, dtype=np.float64) / total,
        ]
    )


def _homography(src: Array, dst: Array) -> Array | None:
    H, _ = cv2.findHomography(src, dst, 0)
    if H is None or not np.isfinite(H).all():
        return None
    return np.asarray(H, dtype=np.float64)


def _apply(H: Array, points: Array) -> Array:
    p = points @ H[:, :2].T + H[:, 2]
    return np.asarray(p[:, :2] / p[:, 2:3], dtype=np.float64)


def _area_scale(H: Array, points: Array) -> Array:
    """|det| of the Jacobian of ``H`` at plate points (N, 2): pixels² per m²."""
    p = points @ H[:, :2].T + H[:, 2]
    w = p[:, 2]
    det_h = np.linalg.det(H)
    return np.asarray(np.abs(det_h / w**3), dtype=np.float64)


class _ShapeProbe:
    """Plate sample points on the taped shapes and on the bare metal, away from their edges."""

    def __init__(self, target: MarkedPlateTarget, step_m: float = 0.01) -> None:
        w, h = target.plate_size_m
        gx, gy = np.meshgrid(np.arange(step_m / 2, w, step_m), np.arange(step_m / 2, h, step_m))
        pts = np.column_stack([gx.ravel(), gy.ravel()])
        painted = target.painted_mask(pts)
        # Keep points whose neighbours a quarter stroke away share their class.
        d = 0.008
        same = np.ones(len(pts), dtype=bool)
        for dx, dy in ((d, 0), (-d, 0), (0, d), (0, -d)):
            same &= target.painted_mask(pts + np.array([dx, dy])) == painted
        self.points_m = pts[same]
        self.painted = painted[same]


def _probe(target: MarkedPlateTarget) -> _ShapeProbe:
    if not _PROBE_CACHE or _PROBE_CACHE[0][0] is not target:
        _PROBE_CACHE[:] = [(target, _ShapeProbe(target))]
    return _PROBE_CACHE[0][1]


def _layout_score(signed: ImageF, threshold: float, H: Array, probe: _ShapeProbe) -> float:
    uv = _apply(H, probe.points_m)
    hgt, wid = signed.shape
    inside = (uv[:, 0] >= 0) & (uv[:, 0] <= wid - 1) & (uv[:, 1] >= 0) & (uv[:, 1] <= hgt - 1)
    if inside.mean() < 0.8:
        return 0.0
    ij = np.rint(uv[inside]).astype(np.intp)
    warm = signed[ij[:, 1], ij[:, 0]] > threshold
    painted = probe.painted[inside]
    hit_painted = warm[painted].mean() if painted.any() else 1.0
    hit_bare = (~warm[~painted]).mean() if (~painted).any() else 1.0
    return float(hit_painted * hit_bare)


def _ordered_cyclic(points: Array) -> npt.NDArray[np.intp]:
    c = points.mean(axis=0)
    return np.argsort(np.arctan2(points[:, 1] - c[1], points[:, 0] - c[0]))


def _search(signed: ImageF, threshold: float, target: MarkedPlateTarget) -> tuple[float, Array, Array] | None:
    """Best (score, centres, homography) at one threshold, or None."""
    centres, areas = _blobs(signed, threshold, marker=target.marker)
    m = len(target.markers_m)
    if len(centres) < m:
        return None
    if len(centres) > _MAX_CANDIDATES:
        order = np.argsort(-areas)[:_MAX_CANDIDATES]
        centres, areas = centres[order], areas[order]
    layout = np.asarray(target.markers_m, dtype=np.float64)
    layout_order = _ordered_cyclic(layout)
    marker_m2 = target.marker.area_m2
    probe = _probe(target)
    best: tuple[float, Array, Array] | None = None
    for subset in itertools.combinations(range(len(centres)), m):
        pts = centres[list(subset)]
        img_order = _ordered_cyclic(pts)
        sub_areas = areas[list(subset)]
        for shift in range(m):
            perm = np.empty(m, dtype=np.intp)
            perm[layout_order] = img_order[(np.arange(m) + shift) % m]
            dst = pts[perm]
            H = _homography(layout, dst)
            if H is None:
                continue
            predicted = _area_scale(H, layout) * marker_m2
            ratio = sub_areas[perm] / np.maximum(predicted, 1e-9)
            if not np.all((ratio > 0.5) & (ratio < 2.0)):
                continue
            score = _layout_score(signed, threshold, H, probe)
            if best is None or score > best[0]:
                best = (score, dst, H)
    return best


def detect_markers(
    image_k: npt.ArrayLike, target: MarkedPlateTarget, *, min_score: float = 0.6
) -> MarkerDetection:
    """Find all markers of ``target`` in a temperature image (full search).

    Parameters
    ----------
    image_k
        (H, W) apparent temperature, kelvin (any linear radiometric scale works).
    target
        The marked plate: marker layout (M ≥ 4), diameter, polarity and taped shapes.
    min_score
        Least agreement of the predicted taped/bare plate with warm/cold pixels.

    Returns
    -------
    MarkerDetection
        Centres in the order of ``target.markers_m``, the homography and its score.

    Raises
    ------
    MarkerNotFoundError
        Fewer than M marker-like blobs, or no subset fits the layout with ``min_score``.
    """
    signed = _signed(check_image_k(image_k), target)
    lo, hi = float(np.median(signed[::2, ::2])), float(signed.max())
    best: tuple[float, Array, Array] | None = None
    for fraction in _THRESHOLD_FRACTIONS:  # a warm reflection may set the maximum: try a few levels
        found = _search(signed, lo + fraction * (hi - lo), target)
        if found is not None and (best is None or found[0] > best[0]):
            best = found
        if best is not None and best[0] >= min_score:
            break
    m = len(target.markers_m)
    if best is None or best[0] < min_score:
        got = 0.0 if best is None else best[0]
        raise MarkerNotFoundError(f"no {m} blobs fit the marker layout (best score {got:.2f} < {min_score})")
    score, dst, H = best
    return MarkerDetection(dst, H / H[2, 2], score)


class MarkerTracker:
    """Find the markers frame after frame: windows around the last centres, full search when lost.

    Parameters
    ----------
    target
        The marked plate.
    search_radius_px
        Half size of the search window around each previous centre, pixels (at least 1.5 marker
        diameters as last seen).
    max_area_ratio
        A tracked blob whose area differs from its last one by more than this factor is lost.
    """

    def __init__(
        self, target: MarkedPlateTarget, search_radius_px: float = 24.0, max_area_ratio: float = 1.6
    ) -> None:
        if search_radius_px <= 0:
            raise ValueError(f"search_radius_px must be positive, got {search_radius_px}")
        self.target = target
        self.search_radius_px = float(search_radius_px)
        self.max_area_ratio = float(max_area_ratio)
        self._centres: Array | None = None
        self._areas: Array | None = None
        self.full_searches = 0

    def reset(self) -> None:
        """Forget the last centres (the next frame is searched in full)."""
        self._centres = None
        self._areas = None

    def find(self, image_k: npt.ArrayLike) -> MarkerDetection:
        """Markers in the next frame; raises :class:`MarkerNotFoundError` when not all are found."""
        image = check_image_k(image_k)
        if self._centres is not None:
            tracked = self._track(image)
            if tracked is not None:
                return tracked
            logger.debug("markers lost by the tracker; searching the whole frame")
        self.full_searches += 1
        found = detect_markers(image, self.target)
        self._remember(image, found.centres_px, found.H_img_plate)
        return found

    def _remember(self, image: ImageF, centres: Array, H: Array) -> None:
        signed = _signed(image, self.target)
        areas = np.empty(len(centres))
        layout = np.asarray(self.target.markers_m, dtype=np.float64)
        radius = self._radius(centres, float(np.max(_area_scale(H, layout))) * self.target.marker.area_m2)
        for k, c in enumerate(centres):
            got = self._window_blob(signed, c, radius)
            areas[k] = got[1] if got is not None else np.nan
        self._centres, self._areas = centres, areas

    def _radius(self, centres: Array, marker_area_px: float) -> float:
        """Window half size: ``search_radius_px``, widened for ellipse and square markers to one enclosing
        diameter as seen (so that an elongated marker that moved is not clipped), within 0.45 of the
        closest pair of markers."""
        gaps = np.linalg.norm(centres[:, None] - centres[None], axis=2)
        np.fill_diagonal(gaps, np.inf)
        radius = self.search_radius_px
        marker = self.target.marker
        if marker.kind != "circle" and np.isfinite(marker_area_px):
            radius = max(radius, math.sqrt(marker_area_px / marker.area_m2) * marker.enclosing_diameter_m)
        return float(min(radius, 0.45 * gaps.min()))

    def _window_blob(self, signed: ImageF, centre: Array, radius: float) -> tuple[Array, float] | None:
        hgt, wid = signed.shape
        r = int(np.ceil(radius))
        u, v = round(centre[0]), round(centre[1])
        x0, y0 = max(u - r, 0), max(v - r, 0)
        x1, y1 = min(u + r + 1, wid), min(v + r + 1, hgt)
        if x1 - x0 < 4 or y1 - y0 < 4:
            return None
        window = signed[y0:y1, x0:x1]
        lo, hi = float(window.min()), float(window.max())
        if self.target.marker.kind == "circle":
            centres, areas = window_blobs(window, (lo + hi) / 2, _MIN_AREA_PX)
        else:
            centres, areas = _blobs(window, (lo + hi) / 2, marker=self.target.marker)
        if len(centres) == 0:
            return None
        centres = centres + np.array([x0, y0], dtype=np.float64)
        k = int(np.argmin(np.linalg.norm(centres - centre, axis=1)))
        return centres[k], float(areas[k])

    def _track(self, image: ImageF) -> MarkerDetection | None:
        assert self._centres is not None and self._areas is not None
        signed = _signed(image, self.target)
        radius = self._radius(self._centres, float(np.nanmax(self._areas)))
        new = np.empty_like(self._centres)
        areas = np.empty(len(new))
        for k, c in enumerate(self._centres):  # M markers
            got = self._window_blob(signed, c, radius)
            if got is None:
                return None
            new[k], areas[k] = got
        ratio = areas / self._areas
        if not np.all((ratio < self.max_area_ratio) & (ratio > 1 / self.max_area_ratio)):
            return None
        layout = np.asarray(self.target.markers_m, dtype=np.float64)
        H = _homography(layout, new)
        if H is None:
            return None
        if len(layout) > 4 and np.abs(_apply(H, layout) - new).max() > 1.0:
            return None
        self._centres, self._areas = new, areas
        return MarkerDetection(new, H / H[2, 2], 1.0)
