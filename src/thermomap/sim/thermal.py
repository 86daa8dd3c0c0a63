"""Radiometric rendering of a thermal camera image of a scene.

For every sample ray the signal reaching the camera is (seed, equation 6, with Fresnel emissivity)

.. math::  S = ε(θ)\\,S(T_{surf}) + (1 - ε(θ))\\,S_{refl},

where ``θ`` is the viewing angle at the hit, ``ε(θ)`` the directional emissivity of its material and
``S_refl`` the signal arriving from the specular direction: the mirrored ray is cast into the scene
and the surface it meets contributes ``ε₂·S(T₂) + (1 − ε₂)·S(T_ambient)`` (one bounce, first order);
when it meets nothing it contributes ``S(T_ambient)``. Rays that miss the scene see the ambient.

Pixel signals are averaged over sub-pixel samples in *signal* space (radiance adds, temperature
does not), blurred by a Gaussian optics PSF, converted to kelvin, given white NETD noise in kelvin
and quantised to ``mono16`` counts (0.01 K/count by default).

Anti-aliasing. The ``supersample × supersample`` sub-pixel samples form a stratified "n-rooks"
pattern (every sub-cell holds one sample and no two samples share a row or a column of the
``n² × n²`` fine grid), so an axis-aligned edge is resolved to ``1/n²`` px instead of ``1/n``; for odd
``n`` the pattern contains the pixel centre. With ``adaptive=True`` (default) the centre sample of
every pixel is rendered first and only pixels whose 8-neighbourhood differs from them (another
primitive, face or material, another reflected primitive, face or material, a second difference of
apparent temperature above ``ADAPTIVE_THRESHOLD_K``, or reflected rays spreading faster than twice
the primary rays, as on a curved mirror) get the full pattern. Any straight edge crossing a
pixel's footprint separates its centre from at least one neighbour's centre, so every edge pixel is
found (the outer ring of the image, which lacks neighbours, is always supersampled); what can be
missed is a feature thinner than a pixel that touches no pixel centre. ``adaptive=False``
supersamples every pixel.

The camera rays of every sample are unprojected once per camera object and kept in a weak cache,
since exact inverse distortion costs more than the ray casting of a frame.
"""

from __future__ import annotations

import dataclasses
import math
import weakref
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
import numpy.typing as npt
from scipy.ndimage import gaussian_filter

from thermomap.radiometry import (
    DEFAULT_CONSTANTS,
    PlanckConstants,
    counts_from_kelvin,
    emissivity_from_cos,
    signal_from_temperature,
    temperature_from_signal,
)
from thermomap.sim.poses import PoseLike, check_pose
from thermomap.sim.scene import Hits, Scene, check_rays
from thermomap.types import DEFAULT_KELVIN_PER_COUNT, ThermalFrame

__all__ = [
    "ADAPTIVE_THRESHOLD_K",
    "RayCamera",
    "RenderResult",
    "render_thermal",
    "sample_offsets",
    "shade_rays",
]

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.intp]
BoolArray = npt.NDArray[np.bool_]

ADAPTIVE_THRESHOLD_K = 0.005
_TILE_PX = 16
_REFL_PACKET = 64
_CHUNK_RAYS = 32768
_SURFACE_OFFSET_M = 1e-6  # reflected rays start this far off the surface, on the viewer's side


class RayCamera(Protocol):
    """What the renderer needs from a camera model (``thermomap.camera`` models satisfy it)."""

    @property
    def width(self) -> int: ...

    @property
    def height(self) -> int: ...

    def unproject(self, uv: npt.ArrayLike) -> FloatArray:
        """(N, 3) unit rays in the optical frame (x right, y down, z forward) through pixels ``uv`` (N, 2)."""
        ...


@dataclass(frozen=True)
class RenderResult:
    """A rendered frame and its ground truth; every image is (H, W), indexed ``[row, col]``.

    Attributes
    ----------
    apparent_k
        Noiseless apparent temperature (what a camera set to ε = 1 reports), kelvin.
    noisy_k
        ``apparent_k`` plus white NETD noise, kelvin.
    counts
        ``noisy_k`` quantised to uint16 ``mono16`` counts at ``kelvin_per_count``.
    true_surface_k
        True temperature of the surface seen through the pixel centre; NaN where nothing is hit.
    emissivity
        Directional emissivity at the pixel centre's hit; NaN where nothing is hit.
    reflected_k
        Black-body temperature of the signal reflected into the pixel centre's ray; NaN where
        nothing is hit.
    hit_primitive
        Scene primitive index at the pixel centre; -1 where nothing is hit.
    material_id
        Material index at the pixel centre; -1 where nothing is hit.
    viewing_angle_rad
        Angle between the pixel centre's ray and the surface normal; NaN where nothing is hit.
    range_m
        Distance from the camera centre to the hit along the ray; inf where nothing is hit.
    supersampled
        Pixels rendered with the full sub-pixel pattern.
    kelvin_per_count
        Scale of ``counts``.
    """

    apparent_k: FloatArray
    noisy_k: FloatArray
    counts: npt.NDArray[np.uint16]
    true_surface_k: FloatArray
    emissivity: FloatArray
    reflected_k: FloatArray
    hit_primitive: IntArray
    material_id: IntArray
    viewing_angle_rad: FloatArray
    range_m: FloatArray
    supersampled: npt.NDArray[np.bool_]
    kelvin_per_count: float = DEFAULT_KELVIN_PER_COUNT

    def to_frame(self, stamp_ns: int = 0, frame_id: str = "") -> ThermalFrame:
        """The ``mono16`` frame a camera would publish."""
        return ThermalFrame(self.counts, "mono16", stamp_ns, frame_id, self.kelvin_per_count)


def sample_offsets(supersample: int) -> FloatArray:
    """Sub-pixel sample offsets (n², 2) in pixels, ``(du, dv)``, of the stratified n-rooks pattern.

    Sample ``(i, j)`` lies at ``du = (i·n + j + ½)/n² − ½``, ``dv = (j·n + i + ½)/n² − ½``: one per
    sub-cell ``(i, j)``, all ``du`` distinct and all ``dv`` distinct; the mean offset is zero.
    """
    n = int(supersample)
    if n < 1:
        raise ValueError(f"supersample must be >= 1, got {supersample}")
    i, j = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
    du = (i * n + j + 0.5) / (n * n) - 0.5
    dv = (j * n + i + 0.5) / (n * n) - 0.5
    return np.column_stack([du.ravel(), dv.ravel()])


@dataclass(frozen=True)
class _Shaded:
    """Per-ray radiometry of a batch of camera rays."""

    signal: FloatArray
    hits: Hits
    emissivity: FloatArray
    viewing_angle_rad: FloatArray
    reflected_signal: FloatArray
    reflected_primitive: IntArray
    reflected_face: npt.NDArray[np.int8]
    reflected_material: IntArray
    reflected_direction: FloatArray


def _emissivity_at(
    scene: Scene, hits: Hits, rays: IntArray, directions: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """Directional emissivity and ``cos θ`` at the hits of ``rays`` (M,) with unit ``directions`` (3, M)."""
    normal = np.take(hits.normal.T, rays, axis=1)
    cos_theta = np.clip(-np.einsum("ij,ij->j", directions, normal), 0.0, 1.0)
    mat = np.take(hits.material_id, rays)
    eps = np.empty(rays.size)
    order = np.argsort(mat.astype(np.int16) if len(scene.materials) < 32767 else mat, kind="stable")
    bounds = np.searchsorted(mat, np.arange(len(scene.materials) + 1), sorter=order)
    for m, material in enumerate(scene.materials):
        sel = order[bounds[m] : bounds[m + 1]]
        if sel.size:
            eps[sel] = emissivity_from_cos(np.take(cos_theta, sel), material.n, material.k)
    return eps, cos_theta


def shade_rays(
    scene: Scene,
    origins: npt.ArrayLike,
    directions: npt.ArrayLike,
    constants: PlanckConstants = DEFAULT_CONSTANTS,
    *,
    reflections: bool = True,
    packet_size: int = 256,
) -> tuple[FloatArray, Hits]:
    """Signal arriving along rays (N,) and their hits: the per-sample model of :func:`render_thermal`.

    Parameters
    ----------
    scene
        The scene.
    origins
        (3,) or (N, 3) ray origins in world metres.
    directions
        (N, 3) ray directions (normalised here), pointing away from the camera.
    constants
        Camera signal constants.
    reflections
        Cast the specular ray (one bounce); otherwise every surface reflects the ambient.
    packet_size
        Ray packet size for culling (see :meth:`Scene.cast`).
    """
    o, d = check_rays(origins, directions)
    shaded = _shade(scene, o, d, constants, reflections, packet_size)
    return shaded.signal, shaded.hits


def _shade(
    scene: Scene,
    origins: FloatArray,
    directions: FloatArray,
    constants: PlanckConstants,
    reflections: bool,
    packet_size: int,
) -> _Shaded:
    """Shade coordinate-major rays: ``origins`` (3, 1 or N), unit ``directions`` (3, N)."""
    n = directions.shape[1]
    S_amb = float(signal_from_temperature(scene.ambient_temperature_k, constants))
    hits = scene.cast_columns(origins, directions, packet_size=packet_size)
    idx = np.flatnonzero(hits.hit)
    d_hit = np.take(directions, idx, axis=1)
    eps_hit, cos_hit = _emissivity_at(scene, hits, idx, d_hit)
    S_refl_hit = np.full(idx.size, S_amb)
    refl_prim = np.full(n, -1, dtype=np.intp)
    refl_mat = np.full(n, -1, dtype=np.intp)
    refl_face = np.full(n, -1, dtype=np.int8)
    refl_dir = np.full((3, n), np.nan)
    if reflections and idx.size:
        normal = np.take(hits.normal.T, idx, axis=1)
        mirrored = d_hit + (2.0 * cos_hit) * normal
        start = np.take(hits.point.T, idx, axis=1) + _SURFACE_OFFSET_M * normal
        second = scene.cast_columns(start, mirrored, packet_size=_REFL_PACKET)
        idx2 = np.flatnonzero(second.hit)
        eps2, _ = _emissivity_at(scene, second, idx2, np.take(mirrored, idx2, axis=1))
        S_t2 = signal_from_temperature(np.take(second.temperature_k, idx2), constants)
        S_refl_hit[idx2] = eps2 * S_t2 + (1.0 - eps2) * S_amb
        # Only the specular part of the reflection comes from the mirror direction.
        specularity = np.array([m.specularity for m in scene.materials])[np.take(hits.material_id, idx)]
        S_refl_hit = specularity * S_refl_hit + (1.0 - specularity) * S_amb
        refl_prim[idx] = second.primitive_id
        refl_mat[idx] = second.material_id
        refl_face[idx] = second.face_id
        refl_dir[:, idx] = mirrored
    S_surf = signal_from_temperature(np.take(hits.temperature_k, idx), constants)
    signal = np.full(n, S_amb)
    signal[idx] = eps_hit * S_surf + (1.0 - eps_hit) * S_refl_hit
    eps = np.full(n, np.nan)
    eps[idx] = eps_hit
    theta = np.full(n, np.nan)
    theta[idx] = np.arccos(cos_hit)
    S_refl = np.full(n, np.nan)
    S_refl[idx] = S_refl_hit
    return _Shaded(signal, hits, eps, theta, S_refl, refl_prim, refl_face, refl_mat, refl_dir)


def _shade_chunked(
    shade: Callable[[FloatArray, FloatArray], _Shaded], origins: FloatArray, directions: FloatArray
) -> _Shaded:
    """``shade(origins, directions)`` (:func:`_shade` with its settings) in cache-sized chunks of rays.

    Chunks are much faster than one pass over big arrays; ``origins`` may be (3, 1) for rays sharing
    one origin.
    """
    n = directions.shape[1]
    if n <= _CHUNK_RAYS:
        return shade(origins, directions)
    parts = []
    for a in range(0, n, _CHUNK_RAYS):
        b = min(n, a + _CHUNK_RAYS)
        parts.append(shade(origins if origins.shape[1] == 1 else origins[:, a:b], directions[:, a:b]))
    fields: dict[str, Any] = {}
    for f in dataclasses.fields(_Shaded):
        arrays = [getattr(p, f.name) for p in parts]
        if f.name == "hits":
            fields[f.name] = Hits.concatenate(arrays)
        else:
            fields[f.name] = np.concatenate(arrays, axis=-1)
    return _Shaded(**fields)


def _tile_order(width: int, height: int, tile: int) -> IntArray:
    """Raster indices of all pixels, ordered tile by tile (coherent ray packets)."""
    v, u = np.divmod(np.arange(width * height), width)
    key = (v // tile) * (-(-width // tile)) + u // tile
    return np.asarray(np.argsort(key, kind="stable"), dtype=np.intp)


def _unproject(camera: RayCamera, uv: FloatArray) -> tuple[FloatArray, BoolArray]:
    """Camera-frame unit rays (3, N) through pixels ``uv`` (N, 2) and which ones are valid (+z if not)."""
    rays = np.asarray(camera.unproject(uv), dtype=np.float64)
    if rays.shape != (uv.shape[0], 3):
        raise ValueError(f"camera.unproject must return shape ({uv.shape[0]}, 3), got {rays.shape}")
    valid = np.all(np.isfinite(rays), axis=1)
    rays_cm = np.where(valid, rays.T, np.array([[0.0], [0.0], [1.0]]))
    return rays_cm / np.sqrt(np.einsum("ij,ij->j", rays_cm, rays_cm)), valid


class _CameraRays:
    """The camera-frame sample rays of one camera model and pattern, in tile order (cached: unproject is slow)."""

    def __init__(self, camera: RayCamera, supersample: int) -> None:
        self.camera = camera
        self.width, self.height = int(camera.width), int(camera.height)
        self.order = _tile_order(self.width, self.height, _TILE_PX)
        v, u = np.divmod(self.order, self.width)
        self.uv = np.column_stack([u, v]).astype(np.float64)
        self.centre, self.centre_valid = _unproject(camera, self.uv)
        offsets = sample_offsets(supersample)
        self.centre_in_pattern = supersample % 2 == 1
        self.offsets = offsets[np.any(offsets != 0.0, axis=1)] if self.centre_in_pattern else offsets
        self._sub_rays: FloatArray | None = None
        self._sub_valid = np.zeros((self.order.size, self.offsets.shape[0]), dtype=bool)
        self._have_sub = np.zeros(self.order.size, dtype=bool)

    def sub(self, pixels: BoolArray) -> tuple[FloatArray, BoolArray]:
        """Rays (3, M·k) and validity (M·k,) of the ``k`` sub-samples of the selected pixels (tile order).

        Rays are unprojected the first time a pixel needs them and kept for later frames.
        """
        k = self.offsets.shape[0]
        if self._sub_rays is None:
            self._sub_rays = np.empty((3, self.order.size, k))
        missing = np.flatnonzero(pixels & ~self._have_sub)
        if missing.size:
            uv = (self.uv[missing][:, None, :] + self.offsets[None, :, :]).reshape(-1, 2)
            rays, valid = _unproject(self.camera, uv)
            self._sub_rays[:, missing, :] = rays.reshape(3, -1, k)
            self._sub_valid[missing] = valid.reshape(-1, k)
            self._have_sub[missing] = True
        return self._sub_rays[:, pixels, :].reshape(3, -1), self._sub_valid[pixels].reshape(-1)


_RAY_CACHE: weakref.WeakKeyDictionary[Any, dict[int, _CameraRays]] = weakref.WeakKeyDictionary()


def _camera_rays(camera: RayCamera, supersample: int) -> _CameraRays:
    try:
        per_camera = _RAY_CACHE.setdefault(camera, {})
    except TypeError:  # not weak-referenceable or not hashable: no cache
        return _CameraRays(camera, supersample)
    cached = per_camera.get(supersample)
    if cached is None or (cached.width, cached.height) != (int(camera.width), int(camera.height)):
        cached = per_camera[supersample] = _CameraRays(camera, supersample)
    return cached


def _needs_supersampling(
    keys: list[npt.NDArray[np.generic]],
    apparent_k: FloatArray,
    directions: FloatArray,
    reflected: FloatArray,
) -> BoolArray:
    """(H, W) True where a pixel's centre sample differs from one of its 8 neighbours'.

    Differs means: another key (primitive, face, material of the direct or the reflected hit), a
    second difference of apparent temperature above ``ADAPTIVE_THRESHOLD_K``, or reflected rays that spread more than
    twice as fast as the primary rays (a curved mirror magnifies the scene: what it reflects can
    vary within a pixel even where the neighbouring centres agree). ``directions`` and ``reflected``
    are (H, W, 3) unit vectors, NaN where there is none.
    """
    height, width = apparent_k.shape
    out = np.zeros((height, width), dtype=bool)
    # The outer ring has no neighbour beyond the image edge to reveal an edge in that half-pixel.
    out[0], out[-1], out[:, 0], out[:, -1] = True, True, True, True
    # Each unordered pair of neighbours once: right, down, down-right, down-left.
    for dv, du in ((0, 1), (1, 0), (1, 1), (1, -1)):
        a = (slice(0, height - dv), slice(max(0, -du), width - max(0, du)))
        b = (slice(dv, height), slice(max(0, du), width - max(0, -du)))
        differs = np.zeros(out[a].shape, dtype=bool)
        for img in keys:
            differs |= img[a] != img[b]
        with np.errstate(invalid="ignore"):
            step_d2 = np.sum((directions[a] - directions[b]) ** 2, axis=-1)
            step_r2 = np.sum((reflected[a] - reflected[b]) ** 2, axis=-1)
            differs |= step_r2 > 4.0 * step_d2
        out[a] |= differs
        out[b] |= differs
    # Second differences: a step or a thin feature shows, a smooth gradient (a radiator, the angular
    # fall-off of emissivity) does not, and the box average of a linear field is its centre value.
    padded = np.pad(apparent_k, 1, mode="edge")
    centre = padded[1:-1, 1:-1]
    for dv, du in ((0, 1), (1, 0), (1, 1), (1, -1)):
        before = padded[1 - dv : 1 - dv + height, 1 - du : 1 - du + width]
        after = padded[1 + dv : 1 + dv + height, 1 + du : 1 + du + width]
        with np.errstate(invalid="ignore"):
            out |= ~(np.abs(before - 2.0 * centre + after) <= ADAPTIVE_THRESHOLD_K)
    return out


def render_thermal(
    scene: Scene,
    camera: RayCamera,
    T_world_cam: PoseLike,
    constants: PlanckConstants,
    rng: np.random.Generator,
    *,
    supersample: int = 3,
    blur_sigma_px: float = 0.6,
    netd_k: float = 0.03,
    reflections: bool = True,
    adaptive: bool = True,
    kelvin_per_count: float = DEFAULT_KELVIN_PER_COUNT,
) -> RenderResult:
    """Render what a thermal camera at ``T_world_cam`` sees.

    Parameters
    ----------
    scene
        The scene.
    camera
        Camera model with ``width``, ``height`` and ``unproject`` (optical frame: x right, y down,
        z forward; pixel ``(u, v) = (column, row)`` with the origin at the centre of the top-left pixel).
    T_world_cam
        (4, 4) pose of the camera optical frame in the world: ``p_world = R p_cam + t``.
    constants
        Camera signal constants.
    rng
        Random generator for the NETD noise.
    supersample
        Sub-pixel samples per axis (``n²`` per pixel).
    blur_sigma_px
        Standard deviation of the Gaussian optics PSF in pixels, applied in signal space (0: none).
    netd_k
        Standard deviation of the white temporal noise in kelvin (FLIR A655sc: < 30 mK).
    reflections
        Trace the specular reflection (one bounce); otherwise surfaces reflect the ambient.
    adaptive
        Supersample only pixels whose neighbourhood differs (see the module notes).
    kelvin_per_count
        Scale of the ``mono16`` counts.

    Returns
    -------
    RenderResult
        The images and their ground truth.

    Raises
    ------
    ValueError
        On an unknown image size, a bad pose or a negative blur or noise.
    """
    width, height = int(camera.width), int(camera.height)
    if width <= 0 or height <= 0:
        raise ValueError(f"camera image size must be known, got {width}×{height}")
    if not (math.isfinite(blur_sigma_px) and blur_sigma_px >= 0 and math.isfinite(netd_k) and netd_k >= 0):
        raise ValueError(f"blur_sigma_px and netd_k must be >= 0, got {blur_sigma_px}, {netd_k}")
    T = check_pose(T_world_cam, "T_world_cam")
    R, origin = T[:3, :3], T[:3, 3:4].copy()
    n_sub = sample_offsets(supersample).shape[0]
    rays = _camera_rays(camera, supersample)
    order, valid = rays.order, rays.centre_valid
    packet = _TILE_PX * _TILE_PX

    def shade(origins: FloatArray, directions: FloatArray) -> _Shaded:
        return _shade(scene, origins, directions, constants, reflections, packet)

    d_centre = R @ rays.centre
    centre = _shade_chunked(shade, origin, d_centre)
    S_amb = float(signal_from_temperature(scene.ambient_temperature_k, constants))

    def image(values: npt.NDArray[np.generic], fill: float) -> npt.NDArray[np.generic]:
        out = np.empty(width * height, dtype=values.dtype)
        out[order] = np.where(valid, values, fill)
        return out.reshape(height, width)

    signal_img = np.asarray(image(centre.signal, S_amb), dtype=np.float64)
    prim_img = np.asarray(image(centre.hits.primitive_id, -1), dtype=np.intp)
    mat_img = np.asarray(image(centre.hits.material_id, -1), dtype=np.intp)

    if n_sub == 1:
        need = np.zeros((height, width), dtype=bool)
    elif adaptive:
        keys = [
            prim_img,
            image(centre.hits.face_id, -1),
            mat_img,
            image(centre.reflected_primitive, -1),
            image(centre.reflected_face, -1),
            image(centre.reflected_material, -1),
        ]
        dirs = np.empty((width * height, 3))
        dirs[order] = d_centre.T
        refl = np.full((width * height, 3), np.nan)
        refl[order] = centre.reflected_direction.T
        need = _needs_supersampling(
            keys,
            temperature_from_signal(signal_img, constants),
            dirs.reshape(height, width, 3),
            refl.reshape(height, width, 3),
        )
    else:
        need = np.ones((height, width), dtype=bool)

    pixel_signal = signal_img.copy()
    need_tiled = need.ravel()[order]  # in tile order, so the sub-sample rays stay coherent
    if need_tiled.any():
        sub_rays, valid_sub = rays.sub(need_tiled)
        shaded = _shade_chunked(shade, origin, R @ sub_rays)
        S_sub = np.where(valid_sub, shaded.signal, np.nan).reshape(-1, rays.offsets.shape[0])
        total = np.nansum(S_sub, axis=1)
        count = np.sum(np.isfinite(S_sub), axis=1)
        if rays.centre_in_pattern:
            centre_ok = valid[need_tiled]
            total = total + np.where(centre_ok, signal_img.ravel()[order[need_tiled]], 0.0)
            count = count + centre_ok
        with np.errstate(invalid="ignore", divide="ignore"):
            mean = total / count
        flat = pixel_signal.ravel()
        flat[order[need_tiled]] = mean
        pixel_signal = flat.reshape(height, width)

    pixel_signal = np.where(np.isfinite(pixel_signal), pixel_signal, S_amb)
    if blur_sigma_px > 0:
        pixel_signal = gaussian_filter(pixel_signal, blur_sigma_px, mode="nearest", truncate=4.0)
    apparent = temperature_from_signal(pixel_signal, constants)
    noisy = apparent + rng.normal(0.0, netd_k, size=apparent.shape) if netd_k > 0 else apparent.copy()
    counts = counts_from_kelvin(noisy, kelvin_per_count)

    hits = centre.hits
    return RenderResult(
        apparent_k=apparent,
        noisy_k=noisy,
        counts=counts,
        true_surface_k=np.asarray(image(hits.temperature_k, np.nan), dtype=np.float64),
        emissivity=np.asarray(image(centre.emissivity, np.nan), dtype=np.float64),
        reflected_k=np.asarray(
            image(temperature_from_signal(centre.reflected_signal, constants), np.nan), dtype=np.float64
        ),
        hit_primitive=prim_img,
        material_id=mat_img,
        viewing_angle_rad=np.asarray(image(centre.viewing_angle_rad, np.nan), dtype=np.float64),
        range_m=np.asarray(image(hits.t, np.inf), dtype=np.float64),
        supersampled=need,
        kelvin_per_count=kelvin_per_count,
    )
