"""The depth test that keeps the camera from colouring points it cannot see.

The LiDAR and the camera look from viewpoints ~10 cm apart, so the LiDAR measures points that a nearer
surface hides from the camera (parallax). Such a point must get no temperature, not the occluder's.
The occluders are in the cloud itself: the cloud is turned into surfaces, those are drawn into a
z-buffer in the camera image, and a point whose camera depth lies behind the z-buffer at its pixel by
more than a tolerance is hidden.

Surfaces. A VLP-16 cloud is sparse (rings 2° apart: ~28 px in an 800 px-focal image), so single-pixel
z-buffer entries would let the occluder's gaps through. With a ``ring`` field the scan is triangulated
in its own range image (:class:`thermomap.mapping.mesh.RangeImage`): neighbouring samples whose
ranges are continuous are joined and the triangles cover the surface between the rings, while the
silhouettes of objects stay open. Without a ring field each point becomes a square splat whose
half-size is the image distance to its ``splat_neighbours``-th nearest neighbour in 3D (a fallback for
dense or unstructured clouds; on a ring cloud it over-covers along rings and under-covers between them).

Silhouettes between rings. The mesh ends at the last ring on an object, but the object goes on for up
to 2° (the ring gap) towards the next ring, where the LiDAR saw past it. With a camera 10 cm from the
LiDAR, the band the object hides from the camera is about as wide (3° for an object at 1.3 m in front
of a wall at 4 m), so the mesh alone misses about half of the hidden points at horizontal edges. Each
silhouette pair (near sample ``A`` on the last ring, far sample ``B`` on the next) is therefore
extended by a strip at ``A``'s range from ``A``'s ray towards ``B``'s ray, over a fraction ``f`` of the
gap chosen by ``silhouette``:

- ``"image"`` (default): the edge is where the thermal image says it is. The image is sampled along the
  projection of the arc ``A → B`` (at ``A``'s range); ``f`` is where it first departs from its value at
  ``A`` by half of its largest departure. With less than ``edge_contrast_k`` of contrast along the arc
  the object is taken to cover the whole gap (``f = 1``: the largest occluder the LiDAR data allow).
- ``"midpoint"``: ``f = 1/2``, the edge's expected position without an image.
- ``"none"``: no extension.

Tolerance. A point is occluded when ``z_point > z_buffer + tol`` at any of the four pixels its
temperature would be interpolated from, with
``tol = noise_sigmas · √2 · range_noise_m + relative_tolerance · z_point``: the first term absorbs the
range noise of the point and of the surface's vertices, the second the depth change across a pixel on
surfaces seen obliquely and the linear interpolation of curved surfaces. A surface therefore never
occludes its own points (their own triangles pass through them), while an occluder has to be a few
percent nearer; parallax needs a much larger depth gap than that to hide anything (a 3 % gap at 4 m
with a 10 cm baseline shifts the two surfaces by less than a pixel).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np
import numpy.typing as npt
from scipy.spatial import cKDTree

from thermomap.camera import CameraModel
from thermomap.geometry import Transform
from thermomap.mapping.mesh import MeshOptions
from thermomap.mapping.raster import rasterize_splats
from thermomap.mapping.sampling import sample_bilinear
from thermomap.mapping.silhouettes import Silhouettes

__all__ = [
    "SILHOUETTE_MODES",
    "OcclusionConfig",
    "SilhouetteMode",
    "extend_silhouettes",
    "occluded_points",
    "silhouette_fractions",
    "splat_depth_image",
]

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.intp]
BoolArray = npt.NDArray[np.bool_]
SilhouetteMode = Literal["image", "midpoint", "none"]
SILHOUETTE_MODES: tuple[SilhouetteMode, ...] = ("image", "midpoint", "none")
_SPLAT_GUARD = 4  # splats are kept off the deeper ones among this many times k nearest neighbours


@dataclass(frozen=True)
class OcclusionConfig:
    """Parameters of the depth test (see the module notes).

    Attributes
    ----------
    range_noise_m
        Standard deviation of the LiDAR range noise, metres (VLP-16: 1.5 cm).
    noise_sigmas
        The noise part of the tolerance is ``noise_sigmas · √2 · range_noise_m``.
    relative_tolerance
        The part of the tolerance that grows with depth, as a fraction of the point's depth.
    max_incidence_deg
        Ring mesh: neighbours are joined while a surface seen at up to this incidence could explain
        their ranges (:class:`~thermomap.mapping.mesh.MeshOptions`).
    max_gap_steps
        Ring mesh: neighbours more than this many azimuth steps apart are not joined.
    silhouette
        How far a surface reaches past its last ring: ``"image"``, ``"midpoint"`` or ``"none"``.
    footprint
        The z-buffer pixels a point is tested against: ``"bilinear"`` (the four its temperature is
        interpolated from, so that no reading mixes in a nearer surface) or ``"nearest"``.
    edge_contrast_k
        ``"image"``: least contrast along a silhouette arc that locates an edge, kelvin.
    silhouette_samples
        ``"image"``: samples along each silhouette arc (33 over a 28 px arc: one per pixel).
    splat_neighbours
        Splat fallback: a splat reaches the image position of its k-th nearest neighbour in 3D.
    max_splat_radius_px
        Splat fallback: upper bound of the splat half-size, pixels.
    """

    range_noise_m: float = 0.015
    noise_sigmas: float = 3.0
    relative_tolerance: float = 0.03
    max_incidence_deg: float = 80.0
    max_gap_steps: float = 2.5
    silhouette: SilhouetteMode = "image"
    footprint: Literal["bilinear", "nearest"] = "bilinear"
    edge_contrast_k: float = 0.5
    silhouette_samples: int = 33
    splat_neighbours: int = 8
    max_splat_radius_px: float = 24.0

    def __post_init__(self) -> None:
        if not (self.range_noise_m >= 0.0 and self.noise_sigmas >= 0.0 and self.relative_tolerance >= 0.0):
            raise ValueError(
                "range_noise_m, noise_sigmas and relative_tolerance must be >= 0, got "
                f"{self.range_noise_m}, {self.noise_sigmas}, {self.relative_tolerance}"
            )
        if self.silhouette not in SILHOUETTE_MODES:
            raise ValueError(f"silhouette must be one of {SILHOUETTE_MODES}, got {self.silhouette!r}")
        if self.footprint not in ("bilinear", "nearest"):
            raise ValueError(f"footprint must be 'bilinear' or 'nearest', got {self.footprint!r}")
        if not (self.edge_contrast_k > 0.0 and self.silhouette_samples >= 2):
            raise ValueError(
                f"need edge_contrast_k > 0 and silhouette_samples >= 2, got "
                f"{self.edge_contrast_k}, {self.silhouette_samples}"
            )
        if self.splat_neighbours < 1 or not self.max_splat_radius_px >= 0.0:
            raise ValueError(
                f"need splat_neighbours >= 1 and max_splat_radius_px >= 0, got "
                f"{self.splat_neighbours}, {self.max_splat_radius_px}"
            )
        self.mesh_options  # noqa: B018 - validates the mesh parameters now rather than at first use

    @property
    def mesh_options(self) -> MeshOptions:
        """The ring-mesh continuity thresholds these parameters imply."""
        return MeshOptions(self.max_incidence_deg, self.range_noise_m, self.noise_sigmas, self.max_gap_steps)

    def tolerance_m(self, depth_m: npt.ArrayLike) -> FloatArray:
        """Depth margin (metres) by which a surface must be nearer than a point to hide it."""
        noise = self.noise_sigmas * math.sqrt(2.0) * self.range_noise_m
        out: FloatArray = noise + self.relative_tolerance * np.asarray(depth_m, dtype=np.float64)
        return out


def _arc(points_lidar: FloatArray, silhouettes: Silhouettes, fraction: npt.ArrayLike) -> FloatArray:
    """Points at the near sample's range on the rays ``fraction`` of the way from near to far, (S, K, 3).

    ``fraction`` is (S, K) (or broadcastable); directions are interpolated linearly and renormalised.
    """
    a = points_lidar[silhouettes.near]
    r_a = np.linalg.norm(a, axis=1)
    u_a = a / r_a[:, None]
    f = np.asarray(fraction, dtype=np.float64)[..., None]
    d = (1.0 - f) * u_a[:, None, :] + f * silhouettes.far_unit[:, None, :]
    out: FloatArray = d * (r_a[:, None] / np.linalg.norm(d, axis=2))[..., None]
    return out


def silhouette_fractions(
    points_lidar: FloatArray,
    silhouettes: Silhouettes,
    camera: CameraModel,
    T_cam_lidar: Transform,
    image_k: FloatArray,
    config: OcclusionConfig | None = None,
) -> FloatArray:
    """How far each silhouette's surface reaches towards its far sample, from the thermal image.

    Parameters
    ----------
    points_lidar
        (N, 3) the scan, LiDAR frame, metres.
    silhouettes
        Silhouette pairs of the scan.
    camera, T_cam_lidar
        The camera and the LiDAR → camera transform.
    image_k
        (H, W) the frame in kelvin.
    config
        ``silhouette`` mode, ``edge_contrast_k`` and ``silhouette_samples``.

    Returns
    -------
    (S,) fractions in ``[0, 1]`` of the angle from the near to the far ray (module notes); 1/2 where the
    near sample does not project into the image.
    """
    cfg = config or OcclusionConfig()
    s = len(silhouettes)
    if cfg.silhouette == "none":
        return np.zeros(s)
    if cfg.silhouette == "midpoint" or s == 0:
        return np.full(s, 0.5)
    out: FloatArray = np.full(s, 0.5)
    # Only silhouettes whose near sample (the arc's start) projects into the image can locate an edge;
    # the others keep 1/2. A pixel of slack keeps the selection exact whatever the rounding.
    near_uv, near_ok = camera.project(_apply(T_cam_lidar, points_lidar[silhouettes.near]))
    todo = np.flatnonzero(near_ok & camera.in_image(near_uv, margin_px=-1.0))
    if todo.size == 0:
        return out
    t = np.linspace(0.0, 1.0, cfg.silhouette_samples)
    arc = _arc(points_lidar, silhouettes.subset(todo), np.broadcast_to(t, (todo.size, t.size)))
    uv, ok = camera.project(_apply(T_cam_lidar, arc.reshape(-1, 3)))
    inside = ok & camera.in_image(uv)
    uv[~inside] = np.nan
    values = sample_bilinear(image_k, uv).reshape(todo.size, t.size)
    start = values[:, 0]
    with np.errstate(invalid="ignore"):
        departure = np.abs(values - start[:, None])
    largest = np.max(np.where(np.isfinite(departure), departure, 0.0), axis=1)
    first = np.argmax(departure > 0.5 * largest[:, None], axis=1)
    located = np.where(largest >= cfg.edge_contrast_k, t[first], 1.0)
    out[todo] = np.where(np.isfinite(start), located, 0.5)
    return out


def _apply(T: Transform, points: FloatArray) -> FloatArray:
    """``T.apply(points)`` with a C-contiguous rotation: (N, 3) @ (3, 3)ᵀ with the transposed view
    makes a multi-threaded OpenBLAS spin its threads (~20× the CPU time on a loaded 2-core machine)."""
    out: FloatArray = points @ np.ascontiguousarray(T.R.T) + T.t
    return out


def extend_silhouettes(
    points_lidar: FloatArray, silhouettes: Silhouettes, fraction: FloatArray
) -> tuple[FloatArray, IntArray]:
    """Strips that carry each silhouette's surface part of the way to the next ring.

    Parameters
    ----------
    points_lidar
        (N, 3) the scan, LiDAR frame, metres.
    silhouettes
        Silhouette pairs and strips.
    fraction
        (S,) how far each near surface reaches towards its far ray (:func:`silhouette_fractions`).

    Returns
    -------
    edge_points
        (S, 3) the surfaces' estimated edge points (LiDAR frame), one per silhouette pair.
    triangles
        (2 Q, 3) triangles over the strips; indices below N refer to ``points_lidar``, index ``N + i``
        to ``edge_points[i]``.
    """
    n = points_lidar.shape[0]
    edge = _arc(points_lidar, silhouettes, np.asarray(fraction, dtype=np.float64)[:, None])[:, 0, :]
    i, j = silhouettes.strips[:, 0], silhouettes.strips[:, 1]
    a_i, a_j = silhouettes.near[i], silhouettes.near[j]
    tri = np.concatenate([np.column_stack([a_i, a_j, n + j]), np.column_stack([a_i, n + j, n + i])])
    return edge, tri.astype(np.intp)


def splat_depth_image(
    points: FloatArray,
    z_cam: FloatArray,
    uv: FloatArray,
    usable: BoolArray,
    width: int,
    height: int,
    config: OcclusionConfig | None = None,
) -> FloatArray:
    """Inverse-depth z-buffer of square splats, one per usable point (the fallback without rings).

    Parameters
    ----------
    points
        (N, 3) the points in any rigid frame (for their nearest neighbours), metres.
    z_cam
        (N,) their camera depths, metres.
    uv
        (N, 2) their projections, pixels.
    usable
        (N,) points that take part (projected validly, near enough to the image).
    width, height
        Image size, pixels.
    config
        Splat sizes.

    Returns
    -------
    (height, width) largest ``1 / z`` per pixel, 1/metres; 0 where no splat is drawn.
    """
    cfg = config or OcclusionConfig()
    idx = np.flatnonzero(usable & (z_cam > 0.0))
    radius = _splat_radius_px(points[idx], z_cam[idx], uv[idx], cfg)
    return rasterize_splats(uv[idx], 1.0 / z_cam[idx], radius, width, height)


def _splat_radius_px(points: FloatArray, z: FloatArray, uv: FloatArray, cfg: OcclusionConfig) -> FloatArray:
    """Splat half-sizes, pixels: the image reach of the k nearest 3D neighbours, capped.

    A splat stops a pixel short of any of its 4 k nearest neighbours that lies deeper than the tolerance
    (the same surface seen obliquely), which it would otherwise hide.
    """
    n = points.shape[0]
    k = min(cfg.splat_neighbours, n - 1)
    if k < 1:
        return np.zeros(n)
    k_guard = min(_SPLAT_GUARD * k, n - 1)
    _, nearest = cKDTree(points).query(points, k=k_guard + 1)
    neighbours = nearest[:, 1:]
    distance = np.abs(uv[neighbours] - uv[:, None, :]).max(axis=2)  # Chebyshev, (n, k_guard)
    deeper = z[neighbours] - z[:, None] > cfg.tolerance_m(z[neighbours])
    limit = np.where(deeper, np.maximum(distance - 1.0, 0.0), np.inf).min(axis=1)
    reach = distance[:, :k].max(axis=1)
    out: FloatArray = np.minimum(np.minimum(reach, limit), cfg.max_splat_radius_px)
    return out


def occluded_points(
    z_cam: FloatArray,
    uv: FloatArray,
    in_image: BoolArray,
    inv_depth: FloatArray,
    config: OcclusionConfig | None = None,
) -> BoolArray:
    """Points hidden behind a nearer surface of the z-buffer.

    Parameters
    ----------
    z_cam
        (N,) camera depths of the points, metres.
    uv
        (N, 2) projections, pixels.
    in_image
        (N,) points to test (projected inside the image); the others are reported not occluded.
    inv_depth
        (H, W) inverse-depth z-buffer (0 where empty).
    config
        The tolerance and the footprint.

    Returns
    -------
    (N,) bool: ``z > z_buffer + tolerance`` at any of the four pixels the point's temperature would be
    interpolated from (``footprint="bilinear"``: a reading that would mix in a nearer surface is not
    taken), or at its nearest pixel (``"nearest"``).
    """
    cfg = config or OcclusionConfig()
    height, width = inv_depth.shape
    idx = np.flatnonzero(in_image)
    if cfg.footprint == "nearest":
        col = np.clip(np.rint(uv[idx, 0]).astype(np.intp), 0, width - 1)
        row = np.clip(np.rint(uv[idx, 1]).astype(np.intp), 0, height - 1)
        w = inv_depth[row, col]
    else:  # the four pixels the temperature is interpolated from (as in sample_bilinear)
        col = np.clip(np.floor(uv[idx, 0]), 0, width - 2).astype(np.intp)
        row = np.clip(np.floor(uv[idx, 1]), 0, height - 2).astype(np.intp)
        w = np.maximum(
            np.maximum(inv_depth[row, col], inv_depth[row, col + 1]),
            np.maximum(inv_depth[row + 1, col], inv_depth[row + 1, col + 1]),
        )
    z = z_cam[idx]
    # z > 1/w + tol  <=>  w (z - tol) > 1 for w > 0; empty pixels (w = 0) hide nothing.
    hidden = w * (z - cfg.tolerance_m(z)) > 1.0
    out = np.zeros(z_cam.shape[0], dtype=bool)
    out[idx[hidden]] = True
    return out
