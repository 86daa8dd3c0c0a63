"""A 3D temperature map: many frames' point temperatures fused per voxel, robustly.

Observations (a point in the world frame, its temperature, a weight) fall into cubic voxels of side
``voxel_m``. Each voxel keeps a weighted histogram of its temperatures at ``resolution_k`` (0.01 K, the
resolution of FLIR's TLinear counts): histograms merge exactly, so memory is bounded by the number of
occupied (voxel, temperature bin) pairs, not by the number of observations, and frames can be added one
at a time. :meth:`VoxelMap.finalize` reduces every voxel to

- ``"median"``: the weighted median (the smallest bin whose cumulative weight reaches half), or
- ``"trimmed_mean"``: the weighted mean of the observations within ``trim_mads`` robust standard
  deviations of that median (outliers, such as a hand passing in front of the wall in one frame, are
  dropped instead of averaged in),

plus the number of observations and their spread: the weighted median absolute deviation scaled by
1.4826, a robust standard deviation (kelvin); and, when the observations carry a temperature σ
(:mod:`thermomap.mapping.uncertainty`), the voxel's σ: the weighted root-mean-square of its observations'
σ (a calibration error moves every view alike, so the views' errors do not average out).

Weights. :func:`observation_weights` gives ``cos θ / (1 + (r / range_ref_m)²)``: the inverse of the
pixel's footprint area on the surface (∝ r² / cos θ, regularised below ``range_ref_m``), which is how
strongly a pixel mixes in neighbouring surfaces and how far a calibration error of a fraction of a
degree moves it on the surface. Views beyond ``max_incidence_deg`` get no weight: emissivity falls off
there and the footprint smears.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Literal

import numpy as np
import numpy.typing as npt

from thermomap.geometry.checks import check_array, check_points

__all__ = ["FUSION_METHODS", "FusedMap", "FusionMethod", "VoxelMap", "observation_weights"]

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]
FusionMethod = Literal["median", "trimmed_mean"]
FUSION_METHODS: tuple[FusionMethod, ...] = ("median", "trimmed_mean")

_AXIS_BITS = 21  # voxel index bits per axis in the packed key: ±2²⁰ voxels
_AXIS_OFFSET = 1 << (_AXIS_BITS - 1)
_MAD_TO_SIGMA = 1.4826


@dataclass(frozen=True)
class FusedMap:
    """The fused voxels (M of them, sorted by voxel key); unpacks as ``centres, temperature_k, count, spread_k``.

    Attributes
    ----------
    centres
        (M, 3) voxel centres in the world frame, metres.
    temperature_k
        (M,) fused temperature, kelvin.
    count
        (M,) number of observations (frames × points) in the voxel.
    spread_k
        (M,) robust standard deviation of the observations (1.4826 × weighted MAD), kelvin.
    sigma_k
        (M,) the fused temperature's σ (module notes), kelvin; NaN where no observation carried one.
    """

    centres: FloatArray
    temperature_k: FloatArray
    count: npt.NDArray[np.int64]
    spread_k: FloatArray
    sigma_k: FloatArray

    def __iter__(self) -> Iterator[npt.NDArray[np.generic]]:
        return iter((self.centres, self.temperature_k, self.count, self.spread_k))

    def __len__(self) -> int:
        return int(self.temperature_k.shape[0])


def observation_weights(
    range_m: npt.ArrayLike,
    cos_incidence: npt.ArrayLike,
    *,
    range_ref_m: float = 5.0,
    max_incidence_deg: float = 75.0,
    missing_cos: float = 0.5,
) -> FloatArray:
    """Weights of point temperatures by range and viewing angle (module notes).

    Parameters
    ----------
    range_m
        (N,) distance from the camera, metres.
    cos_incidence
        (N,) cosine of the angle between the camera ray and the surface normal; NaN where the normal is
        unknown, which counts as ``missing_cos``.
    range_ref_m
        Range below which the weight stops growing, metres.
    max_incidence_deg
        Views more oblique than this get weight 0.
    missing_cos
        Stand-in for an unknown ``cos_incidence`` (an isolated point, often on an edge: a low weight).

    Returns
    -------
    (N,) weights >= 0; 0 where the range is not finite.
    """
    r = np.asarray(range_m, dtype=np.float64).reshape(-1)
    c = np.asarray(cos_incidence, dtype=np.float64).reshape(-1)
    if c.shape != r.shape:
        raise ValueError(f"cos_incidence must have shape {r.shape}, got {c.shape}")
    if not (range_ref_m > 0.0 and 0.0 < max_incidence_deg <= 90.0 and 0.0 <= missing_cos <= 1.0):
        raise ValueError(
            f"need range_ref_m > 0, 0 < max_incidence_deg <= 90, 0 <= missing_cos <= 1, got "
            f"{range_ref_m}, {max_incidence_deg}, {missing_cos}"
        )
    c = np.where(np.isfinite(c), np.clip(c, 0.0, 1.0), missing_cos)
    c = np.where(c >= math.cos(math.radians(max_incidence_deg)), c, 0.0)
    with np.errstate(invalid="ignore"):
        w = c / (1.0 + (r / range_ref_m) ** 2)
    out: FloatArray = np.where(np.isfinite(w), w, 0.0)
    return out


class VoxelMap:
    """Accumulates temperature observations into voxels and fuses them robustly (module notes).

    Parameters
    ----------
    voxel_m
        Voxel side, metres.
    method
        ``"median"`` or ``"trimmed_mean"``.
    resolution_k
        Temperature bin of the per-voxel histograms, kelvin.
    trim_mads
        ``"trimmed_mean"``: observations farther than this many robust standard deviations (at least
        one bin) from the median are left out.
    compact_every
        Pending observations are merged into the histograms once this many have been added.

    Examples
    --------
    >>> vmap = VoxelMap(voxel_m=1.0)
    >>> vmap.add([[0.2, 0.2, 0.2], [0.4, 0.3, 0.1], [0.5, 0.5, 0.5]], [300.0, 301.0, 350.0])
    >>> fused = vmap.finalize()
    >>> fused.temperature_k.tolist(), fused.count.tolist()
    ([301.0], [3])
    """

    def __init__(
        self,
        voxel_m: float = 0.05,
        *,
        method: FusionMethod = "median",
        resolution_k: float = 0.01,
        trim_mads: float = 3.0,
        compact_every: int = 4_000_000,
    ) -> None:
        if not (math.isfinite(voxel_m) and voxel_m > 0.0):
            raise ValueError(f"voxel_m must be a positive length in metres, got {voxel_m!r}")
        if method not in FUSION_METHODS:
            raise ValueError(f"method must be one of {FUSION_METHODS}, got {method!r}")
        if not (
            math.isfinite(resolution_k) and resolution_k > 0.0 and trim_mads > 0.0 and compact_every >= 1
        ):
            raise ValueError(
                f"need resolution_k > 0, trim_mads > 0 and compact_every >= 1, got "
                f"{resolution_k}, {trim_mads}, {compact_every}"
            )
        self.voxel_m = float(voxel_m)
        self.method: FusionMethod = method
        self.resolution_k = float(resolution_k)
        self.trim_mads = float(trim_mads)
        self.compact_every = int(compact_every)
        # merged histograms, sorted by (key, bin), one row per occupied (voxel, bin)
        self._key = np.zeros(0, np.int64)
        self._bin = np.zeros(0, np.int64)
        self._weight = np.zeros(0)
        self._count = np.zeros(0, np.int64)
        self._pending: list[tuple[IntArray, IntArray, FloatArray]] = []
        # per observation with a σ: voxel key, weight, weight × σ² (reduced per voxel in finalize)
        self._sigma_parts: list[tuple[IntArray, FloatArray, FloatArray]] = []
        self._n_pending = 0
        self._n_observations = 0

    @property
    def n_observations(self) -> int:
        """Observations added so far (those with a finite point, temperature and positive weight)."""
        return self._n_observations

    @property
    def n_bins(self) -> int:
        """Occupied (voxel, temperature bin) pairs held after the last merge: the memory in use."""
        return int(self._key.size)

    def _keys(self, points: FloatArray) -> IntArray:
        ijk = np.floor(points / self.voxel_m)
        if ijk.size and (ijk.min() < -_AXIS_OFFSET or ijk.max() >= _AXIS_OFFSET):
            raise ValueError(
                f"points span more than ±{_AXIS_OFFSET} voxels of {self.voxel_m} m from the origin; "
                "use larger voxels or a nearer origin"
            )
        shifted = ijk.astype(np.int64) + _AXIS_OFFSET
        key: IntArray = (shifted[:, 0] << (2 * _AXIS_BITS)) | (shifted[:, 1] << _AXIS_BITS) | shifted[:, 2]
        return key

    def _centres(self, key: IntArray) -> FloatArray:
        mask = (1 << _AXIS_BITS) - 1
        ijk = np.column_stack([(key >> (2 * _AXIS_BITS)) & mask, (key >> _AXIS_BITS) & mask, key & mask])
        out: FloatArray = (ijk - _AXIS_OFFSET + 0.5) * self.voxel_m
        return out

    def add(
        self,
        points_world: npt.ArrayLike,
        temperature_k: npt.ArrayLike,
        weights: npt.ArrayLike | None = None,
        sigma_k: npt.ArrayLike | None = None,
    ) -> None:
        """Add observations.

        Parameters
        ----------
        points_world
            (N, 3) observed points in the world frame, metres.
        temperature_k
            (N,) their temperatures, kelvin; NaN entries (no temperature) are skipped.
        weights
            (N,) non-negative weights (:func:`observation_weights`), default 1; zero weights are skipped.
        sigma_k
            (N,) the temperatures' σ, kelvin (NaN: unknown), combined per voxel (module notes).

        Raises
        ------
        ValueError
            On shapes that do not match, negative weights, or points too far from the origin.
        """
        P = check_points(points_world, "points_world", finite=False)
        n = P.shape[0]
        t = check_array(temperature_k, (n,), "temperature_k", finite=False)
        w = np.ones(n) if weights is None else check_array(weights, (n,), "weights", finite=False)
        if np.any(w < 0.0):
            raise ValueError("weights must be >= 0")
        ok = np.isfinite(P).all(axis=1) & np.isfinite(t) & np.isfinite(w) & (w > 0.0)
        if not ok.any():
            return
        key = self._keys(P[ok])
        bins = np.rint(t[ok] / self.resolution_k).astype(np.int64)
        self._pending.append((key, bins, w[ok]))
        if sigma_k is not None:
            s = check_array(sigma_k, (n,), "sigma_k", finite=False)[ok]
            known = np.isfinite(s)
            wk = w[ok][known]
            self._sigma_parts.append((key[known], wk, wk * s[known] ** 2))
        self._n_pending += key.size
        self._n_observations += key.size
        if self._n_pending >= self.compact_every:
            self._merge()

    def _merge_sigmas(self) -> None:
        """The σ parts reduced to one row per voxel (memory bounded by the voxels, as the histograms)."""
        if len(self._sigma_parts) < 2:
            return
        k = np.concatenate([p[0] for p in self._sigma_parts])
        w = np.concatenate([p[1] for p in self._sigma_parts])
        ws2 = np.concatenate([p[2] for p in self._sigma_parts])
        keys, which = np.unique(k, return_inverse=True)
        merged: tuple[IntArray, FloatArray, FloatArray] = (
            keys.astype(np.int64),
            np.bincount(which, w, keys.size).astype(np.float64),
            np.bincount(which, ws2, keys.size).astype(np.float64),
        )
        self._sigma_parts = [merged]

    def _merge(self) -> None:
        self._merge_sigmas()
        if not self._pending:
            return
        key = np.concatenate([self._key, *(p[0] for p in self._pending)])
        bins = np.concatenate([self._bin, *(p[1] for p in self._pending)])
        weight = np.concatenate([self._weight, *(p[2] for p in self._pending)])
        count = np.concatenate([self._count, *(np.ones(p[0].size, np.int64) for p in self._pending)])
        self._pending, self._n_pending = [], 0
        order = np.lexsort((bins, key))
        key, bins, weight, count = key[order], bins[order], weight[order], count[order]
        first = np.flatnonzero(np.r_[True, (key[1:] != key[:-1]) | (bins[1:] != bins[:-1])])
        self._key, self._bin = key[first], bins[first]
        self._weight = np.add.reduceat(weight, first)
        self._count = np.add.reduceat(count, first)

    def finalize(self) -> FusedMap:
        """Fuse every voxel (module notes); the map can still be added to afterwards.

        Returns
        -------
        FusedMap
            Voxel centres, fused temperatures, counts and spreads (empty arrays when nothing was added).
        """
        self._merge()
        key, weight = self._key, self._weight
        value = np.asarray(self._bin * self.resolution_k, dtype=np.float64)
        if key.size == 0:
            return FusedMap(np.zeros((0, 3)), np.zeros(0), np.zeros(0, np.int64), np.zeros(0), np.zeros(0))
        start = np.flatnonzero(np.r_[True, key[1:] != key[:-1]])
        group = np.repeat(np.arange(start.size), np.diff(np.r_[start, key.size]))
        median = _weighted_median(value, weight, group, start)
        deviation = np.abs(value - median[group])
        order = np.lexsort((deviation, group))
        mad = _weighted_median(deviation[order], weight[order], group[order], start)
        spread = _MAD_TO_SIGMA * mad
        if self.method == "median":
            fused = median
        else:
            limit = self.trim_mads * np.maximum(spread, self.resolution_k)
            kept = np.where(deviation <= limit[group], weight, 0.0)
            fused = np.bincount(group, kept * value, start.size) / np.bincount(group, kept, start.size)
        count = np.add.reduceat(self._count, start)
        return FusedMap(self._centres(key[start]), fused, count, spread, self._sigmas(key[start]))

    def _sigmas(self, keys: IntArray) -> FloatArray:
        """Per voxel of ``keys`` (sorted): the weighted RMS of its observations' σ; NaN where none."""
        out = np.full(keys.size, np.nan)
        if not self._sigma_parts:
            return out
        self._merge_sigmas()
        k, w, ws2 = self._sigma_parts[0]
        pos = np.clip(np.searchsorted(keys, k), 0, max(keys.size - 1, 0))
        found = keys[pos] == k
        total_w = np.bincount(pos[found], w[found], keys.size)
        total_ws2 = np.bincount(pos[found], ws2[found], keys.size)
        with np.errstate(invalid="ignore", divide="ignore"):
            out = np.where(total_w > 0, np.sqrt(total_ws2 / total_w), np.nan)
        return out


def _weighted_median(value: FloatArray, weight: FloatArray, group: IntArray, start: IntArray) -> FloatArray:
    """Per-group weighted lower median of entries sorted by (group, value); ``start``: first entry of each group.

    The median of a group is its first entry whose cumulative weight reaches half of the group's total.
    """
    n_groups = start.size
    cum = np.cumsum(weight)
    total = np.bincount(group, weight, n_groups)
    before = (cum[start] - weight[start])[group]  # cumulative weight of the previous groups
    reached = cum - before >= 0.5 * total[group] * (1.0 - 1e-9)
    # cumulative weights increase within a group: the first entry that reaches half follows the others
    not_reached = np.bincount(group, ~reached, n_groups).astype(np.intp)
    out: FloatArray = value[start + not_reached]
    return out
