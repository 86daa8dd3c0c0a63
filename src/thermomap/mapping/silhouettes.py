"""Where surfaces end in a multi-ring scan: between rings, between azimuth steps, beyond the outermost rings.

Where a point ``A`` and its neighbour ``B`` in the range image (on the adjacent ring, or the next
azimuth step) are not joined, ``B`` is farther, and ``B`` does not continue ``A``'s surface, the near
surface ends somewhere between the two rays: up to 2° of unknown extent between rings, ~28 px in an
800 px-focal image. Beyond the lowest and the highest ring every point gets a virtual neighbour one ring
spacing further out, since the LiDAR does not see how far a surface goes on there.
:func:`find_silhouettes` returns those pairs and the strips joining neighbouring pairs of one kind, so
that the depth test can extend the near surface towards ``B`` (:mod:`thermomap.mapping.occlusion`).

A far neighbour continues the near point's surface (no silhouette) when it lies on the near point's
tangent plane (normal from :meth:`RangeImage.normals`), or, for a point without a normal, on the line
through it and its neighbour on the other side (the surface's profile): a floor far away is seen at
grazing angles, its rings are not joined, but it does not end there.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from thermomap.geometry.checks import check_array
from thermomap.mapping.mesh import RangeImage

__all__ = ["Silhouettes", "find_silhouettes"]

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.intp]
BoolArray = npt.NDArray[np.bool_]

# A far neighbour lies off the near point's tangent plane when farther from it than the noise slack plus
# this fraction of their distance (surfaces bend by up to ~3° between two rings).
_TANGENT_SLOPE = 0.05


@dataclass(frozen=True)
class Silhouettes:
    """Where a near surface ends between two rings or azimuth steps, or at the outermost rings.

    Attributes
    ----------
    near
        (S,) index (into the input points) of the last sample on the ending surface.
    far
        (S,) index of the neighbour beyond the edge (behind the near sample, on the adjacent ring or
        azimuth step), or -1 for a virtual neighbour one ring spacing beyond the outermost ring.
    far_unit
        (S, 3) unit direction of the far neighbour's ray, LiDAR frame.
    strips
        (Q, 2) pairs of indices into the silhouette arrays: neighbouring pairs of the same kind whose near
        samples are joined, between which the near surface's edge runs.
    """

    near: IntArray
    far: IntArray
    far_unit: FloatArray
    strips: IntArray

    def __len__(self) -> int:
        return int(self.near.shape[0])

    @classmethod
    def empty(cls) -> Silhouettes:
        """No silhouettes."""
        return _empty_silhouettes()

    def subset(self, which: IntArray) -> Silhouettes:
        """The pairs ``which`` (indices into these silhouettes), without strips."""
        return Silhouettes(self.near[which], self.far[which], self.far_unit[which], np.zeros((0, 2), np.intp))

    def reindexed(self, index: IntArray) -> Silhouettes:
        """The same silhouettes with point indices mapped through ``index`` (virtual neighbours stay -1)."""
        far = np.where(self.far >= 0, index[np.maximum(self.far, 0)], -1)
        return Silhouettes(index[self.near], far, self.far_unit, self.strips)


def _empty_silhouettes() -> Silhouettes:
    return Silhouettes(
        np.zeros(0, np.intp), np.zeros(0, np.intp), np.zeros((0, 3)), np.zeros((0, 2), np.intp)
    )


def _continues(
    image: RangeImage, points: FloatArray, normal: FloatArray, a: IntArray, b: IntArray, kind: int
) -> BoolArray:
    """Whether the far samples ``b`` lie on the surface of ``a`` continued (one surface seen grazing).

    ``b`` must lie on ``a``'s tangent plane (normal from the mesh), or, where ``a`` has no normal,
    on the line through ``a`` and its neighbour on the other side (the surface's profile).
    """
    offset = points[b] - points[a]
    slack = image.options.noise_slack_m + _TANGENT_SLOPE * np.linalg.norm(offset, axis=1)
    with np.errstate(invalid="ignore"):
        on_plane: BoolArray = np.abs(np.einsum("ij,ij->i", normal[a], offset)) <= slack
    unknown = np.flatnonzero(~np.isfinite(normal[a]).all(axis=1))
    if unknown.size:
        back_from, back_to = image.neighbours(kind ^ 1)
        behind = np.full(len(image), -1, dtype=np.intp)
        behind[back_from] = back_to
        c = behind[a[unknown]]
        has = c >= 0
        idx = unknown[has]
        on_line = _off_line_m(points[a[idx]], points[b[idx]], points[c[has]]) <= slack[idx]
        on_plane[idx] = on_line
    return on_plane


def find_silhouettes(image: RangeImage, normals_lidar: npt.ArrayLike) -> Silhouettes:
    """Silhouette pairs in all four directions, at the outermost rings, and the strips joining them.

    A pair across rings (the near surface ends between two rings) is joined into a strip with the
    pair of the next point along the same ring; a pair along a ring (the surface ends between two
    azimuth steps) with the pair of the nearest point on the ring above. Every point of the lowest
    and of the highest ring also gets a virtual pair towards the ray one ring spacing beyond it
    (the LiDAR does not see how far a surface goes on there), joined along the ring.

    Parameters
    ----------
    normals_lidar
        (M, 3) unit normals of the points this range image was built from, LiDAR frame
        (:func:`vertex_normals`), NaN where unknown; a point without a normal is taken to end its
        surface.
    """
    normals = check_array(normals_lidar, (None, 3), "normals_lidar", finite=False)
    n_in = int(image.index.max()) + 1 if len(image) else 0
    if normals.shape[0] < n_in:
        raise ValueError(f"normals_lidar must have at least {n_in} rows, got {normals.shape[0]}")
    if len(image) < 2 or image.step_rad <= 0.0:
        return _empty_silhouettes()
    m = len(image)
    points = image.unit * image.range_m[:, None]
    normal = normals[image.index]
    along, above = image.joined_neighbours(3), image.joined_neighbours(1)
    near_parts, far_parts, unit_parts, strip_parts = [], [], [], []
    count = 0
    for kind in range(6):
        if kind < 4:
            a, b, joined = image.joined_neighbours(kind)
            keep = (image.range_m[b] > image.range_m[a]) & ~joined
            keep[keep] = ~_continues(image, points, normal, a[keep], b[keep], kind)
            a, b = a[keep], b[keep]
            far, far_unit = image.index[b], image.unit[b]
        else:
            outermost = 0 if kind == 4 else int(image.rank[-1])
            a = (
                np.flatnonzero(image.rank == outermost)
                if image.ring_spacing_rad > 0.0
                else np.zeros(0, np.intp)
            )
            far = np.full(a.size, -1, dtype=np.intp)
            far_unit = _tilted(image.unit[a], (2 * kind - 9) * image.ring_spacing_rad)
        pair_of = np.full(m, -1, dtype=np.intp)  # pair index (within this kind) of each near point
        pair_of[a] = np.arange(a.size)
        p_from, p_to, linked = above if kind in (2, 3) else along  # where the edge of this kind runs on
        s0, s1 = pair_of[p_from[linked]], pair_of[p_to[linked]]
        both = (s0 >= 0) & (s1 >= 0)
        near_parts.append(image.index[a])
        far_parts.append(far)
        unit_parts.append(far_unit)
        strip_parts.append(np.column_stack([s0[both], s1[both]]) + count)
        count += a.size
    return Silhouettes(
        np.concatenate(near_parts),
        np.concatenate(far_parts),
        np.concatenate(unit_parts),
        np.concatenate(strip_parts).astype(np.intp),
    )


def _off_line_m(a: FloatArray, b: FloatArray, c: FloatArray) -> FloatArray:
    """Distance (metres) of points ``b`` from the lines through ``c`` and ``a`` (all (K, 3))."""
    d = a - c
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    out: FloatArray = np.linalg.norm(np.cross(b - a, d), axis=1)
    return out


def _tilted(unit: FloatArray, delta_elevation_rad: float) -> FloatArray:
    """Unit rays (N, 3) with their elevation changed by ``delta_elevation_rad`` at the same azimuth."""
    elevation = np.arcsin(np.clip(unit[:, 2], -1.0, 1.0)) + delta_elevation_rad
    azimuth = np.arctan2(unit[:, 1], unit[:, 0])
    c = np.cos(elevation)
    return np.column_stack([c * np.cos(azimuth), c * np.sin(azimuth), np.sin(elevation)])
