"""Poses over time: samples of a rigid transform at time stamps, read at any stamp by SE(3) interpolation.

One :class:`PoseTrack` serves every stage that needs a pose between its samples: the sensor's trajectory
from ``/tf`` or a TUM file (mapping's fused map), and the plate's pose in the camera frame from successive
LiDAR scans, read at the image stamps (reflection removal). :func:`bracket` finds the samples around a
stamp, for tracks of other things (planes).

>>> import numpy as np
>>> track = PoseTrack.from_samples([0, 100], [Transform.identity(), Transform(np.eye(3), [1.0, 0, 0])])
>>> track.at(25).t.round(3).tolist(), track.at(200) is None
([0.25, 0.0, 0.0], True)
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from thermomap.geometry.so3 import hat, so3_exp
from thermomap.geometry.transform import Transform

__all__ = ["PoseTrack", "bracket"]


def bracket(stamps_ns: npt.NDArray[np.int64], stamp_ns: int) -> int:
    """Index ``k`` of the first sample at or after ``stamp_ns`` in increasing ``stamps_ns``.

    The samples around a stamp strictly between two samples are ``k - 1`` and ``k``; ``k`` is 0 before the
    first sample and ``len(stamps_ns)`` after the last.
    """
    return int(np.searchsorted(stamps_ns, stamp_ns))


@dataclass(frozen=True, eq=False)
class PoseTrack:
    """Poses sampled at increasing time stamps, interpolated on SE(3) between them.

    Attributes
    ----------
    stamps_ns
        (K,) strictly increasing sample stamps, nanoseconds.
    poses
        K transforms (e.g. ``T_world_sensor`` or ``T_cam_plate``).
    frame_id
        The frame the poses map into (``map`` for a trajectory).
    max_gap_ns
        None: a stamp between two samples gets their interpolation, a stamp outside the samples no pose.
        A gap: a stamp between two samples at most ``2 * max_gap_ns`` apart gets their interpolation;
        otherwise the nearest sample within ``max_gap_ns`` (also just outside the samples), else no pose.
    """

    stamps_ns: npt.NDArray[np.int64]
    poses: tuple[Transform, ...]
    frame_id: str = "map"
    max_gap_ns: int | None = None

    def __post_init__(self) -> None:
        stamps = np.asarray(self.stamps_ns, dtype=np.int64)
        if stamps.shape != (len(self.poses),):
            raise ValueError(f"stamps_ns must have shape ({len(self.poses)},), got {stamps.shape}")
        if stamps.size > 1 and np.any(np.diff(stamps) <= 0):
            raise ValueError("stamps_ns must be strictly increasing")
        if self.max_gap_ns is not None and self.max_gap_ns <= 0:
            raise ValueError(f"max_gap_ns must be positive, got {self.max_gap_ns}")
        stamps.setflags(write=False)
        object.__setattr__(self, "stamps_ns", stamps)
        object.__setattr__(self, "poses", tuple(self.poses))

    @classmethod
    def from_samples(
        cls,
        stamps_ns: npt.ArrayLike,
        poses: Sequence[Transform],
        *,
        frame_id: str = "map",
        max_gap_ns: int | None = None,
    ) -> PoseTrack:
        """A track from samples in any order (sorted by stamp; for equal stamps the last one is kept)."""
        stamps = np.asarray(stamps_ns, dtype=np.int64).reshape(-1)
        if stamps.shape != (len(poses),):
            raise ValueError(f"need one stamp per pose, got {stamps.shape[0]} stamps for {len(poses)} poses")
        latest = {int(s): k for k, s in enumerate(stamps)}
        order = sorted(latest)
        return cls(
            np.array(order, dtype=np.int64), tuple(poses[latest[s]] for s in order), frame_id, max_gap_ns
        )

    def __len__(self) -> int:
        return len(self.poses)

    def at(self, stamp_ns: int) -> Transform | None:
        """The pose at ``stamp_ns`` (see :attr:`max_gap_ns`), or None."""
        n = len(self.poses)
        if n == 0:
            return None
        k = bracket(self.stamps_ns, stamp_ns)
        if k < n and self.stamps_ns[k] == stamp_ns:
            return self.poses[k]
        gap = self.max_gap_ns
        if 0 < k < n:
            t0, t1 = int(self.stamps_ns[k - 1]), int(self.stamps_ns[k])
            if gap is None or t1 - t0 <= 2 * gap:
                return self.poses[k - 1].interpolate(self.poses[k], (stamp_ns - t0) / (t1 - t0))
        if gap is None:
            return None
        near = min(range(max(k - 1, 0), min(k + 1, n)), key=lambda i: abs(int(self.stamps_ns[i]) - stamp_ns))
        return self.poses[near] if abs(int(self.stamps_ns[near]) - stamp_ns) <= gap else None

    def matrices_at(self, stamps_ns: npt.ArrayLike) -> npt.NDArray[np.float64]:
        """(M, 4, 4) poses at many stamps at once, as :meth:`at` gives them; NaN where it gives none.

        The same geodesic interpolation, vectorised over the stamps (one logarithm per pair of samples).
        """
        t = np.asarray(stamps_ns, dtype=np.int64).reshape(-1)
        out = np.full((t.size, 4, 4), np.nan)
        n = len(self.poses)
        if n == 0 or t.size == 0:
            return out
        if self.max_gap_ns is not None:
            for i, s in enumerate(t):
                T = self.at(int(s))
                if T is not None:
                    out[i] = T.matrix
            return out
        k = np.searchsorted(self.stamps_ns, t)
        exact = (k < n) & (self.stamps_ns[np.minimum(k, n - 1)] == t)
        for e in np.flatnonzero(exact):
            out[e] = self.poses[int(k[e])].matrix
        inside = ~exact & (k > 0) & (k < n)
        for jj in np.unique(k[inside]):
            j = int(jj)
            idx = np.flatnonzero(inside & (k == j))
            t0, t1 = int(self.stamps_ns[j - 1]), int(self.stamps_ns[j])
            alpha = (t[idx] - t0).astype(np.float64) / (t1 - t0)
            start = self.poses[j - 1]
            xi = (start.inverse() @ self.poses[j]).log()
            rho, phi = alpha[:, None] * xi[:3], alpha[:, None] * xi[3:]
            out[idx] = start.matrix @ _se3_exp_batch(rho, phi)
        return out


def _se3_exp_batch(rho: npt.NDArray[np.float64], phi: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
    """(M, 4, 4) ``exp`` of M twists ``(rho, phi)``, as :meth:`Transform.exp` one at a time."""
    theta = np.linalg.norm(phi, axis=1)
    small = theta < 1e-8
    th = np.where(small, 1.0, theta)
    b = np.where(small, 0.5 - theta**2 / 24.0, (1.0 - np.cos(th)) / th**2)
    c = np.where(small, 1.0 / 6.0 - theta**2 / 120.0, (th - np.sin(th)) / th**3)
    K = hat(phi)
    J = np.eye(3) + b[:, None, None] * K + c[:, None, None] * (K @ K)
    T = np.zeros((phi.shape[0], 4, 4))
    T[:, :3, :3] = so3_exp(phi)
    T[:, :3, 3] = np.einsum("nij,nj->ni", J, rho)
    T[:, 3, 3] = 1.0
    return T
