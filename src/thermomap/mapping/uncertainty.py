"""Per-point temperature uncertainty: how far to trust the temperature every mapped point got.

A point's temperature is read at its pixel ``uv``. That pixel is uncertain: the extrinsic is known only
to its covariance, the LiDAR's range is noisy (and its ring offsets are estimated), the sensors' clocks
are aligned only so well while the rig moves, and the camera's optics spread every pixel over a
footprint. These are propagated to a (2, 2) pixel covariance per point,

    Σ_uv = J_ext C J_extᵀ + σ_r² j_r j_rᵀ + σ_dt² j_t j_tᵀ + (σ_K² + σ_blur² + 1/12) I,

with ``J_ext = J_proj [−[p_cam]×, I]`` the Jacobian of the projection with respect to the extrinsic's
left perturbation ``(ω, δt)`` (the calibration file's convention: ``R_true = exp(ω) R``, ``t_true = t + δt``),
``j_r = J_proj R d`` that of the range along the LiDAR ray ``d``, ``j_t = J_proj (Ω × p_cam + v)`` that of a
time offset at the rig's angular and linear speed, and the last term the pixel's own footprint (the
optics' blur and the pixel's box). The image's variation over that pixel spread is the temperature's
geometric uncertainty: the variance of the frame under the Gaussian ``N(uv, Σ_uv)``, taken with the
unscented transform (five bilinear samples along the covariance's principal axes, less the share of the
samples' own noise), which follows a temperature edge that the spread straddles instead of a tangent that
underestimates it there. Added to it are the camera's NETD (as the bilinear interpolation carries it)
and, where an emissivity correction was made, its σ:

    σ_T² = Var_{x ~ N(uv, Σ_uv)} T(x) + NETD² Σ wᵢ² + σ_ε².

Points whose σ is large against what the noise alone gives (near a temperature or depth edge, where a
fraction of a pixel decides between two surfaces) are *flagged*: ``σ_T > max(flag_k, flag_ratio ·
σ_noise)``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
from scipy.ndimage import maximum_filter, minimum_filter

from thermomap.camera import CameraModel
from thermomap.geometry import Transform
from thermomap.mapping.sampling import sample_bilinear

__all__ = [
    "DEFAULT_UNCERTAINTY",
    "PointUncertainty",
    "UncertaintyModel",
    "combine_sigmas",
    "temperature_sigma",
]

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]

_UT_SCALE = math.sqrt(3.0)  # unscented transform in 2D with κ = 1: points at ±√3 along each axis
_UT_WEIGHT_SIDE = 1.0 / 6.0
_UT_WEIGHT_CENTRE = 1.0 / 3.0
_UT_NOISE_SHARE = 1.0 - _UT_WEIGHT_CENTRE**2 - 4 * _UT_WEIGHT_SIDE**2


@dataclass(frozen=True)
class UncertaintyModel:
    """The sensors' noise that :func:`temperature_sigma` propagates, besides the calibration's covariance.

    Attributes
    ----------
    netd_k
        The camera's noise-equivalent temperature difference, kelvin (FLIR A655sc: < 30 mK).
    range_sigma_m
        The LiDAR's range noise, metres (Velodyne VLP-16: ±3 cm, taken as 2 σ).
    ring_offset_sigma_m
        The uncertainty of the per-ring range offsets the calibration applied, metres (0 without them).
    blur_px
        The camera optics' blur, a Gaussian's σ in pixels (a sharp thermal lens: ~0.6 px).
    intrinsics_px
        An isotropic pixel σ for the intrinsics' own uncertainty (0: not propagated).
    time_offset_s
        The σ of the time alignment between the sensors, seconds (0: none).
    angular_velocity
        (3,) the rig's angular speed in the camera frame, rad/s, for the time offset's effect.
    linear_velocity
        (3,) the rig's linear speed in the camera frame, m/s.
    emissivity_sigma_k
        The σ an emissivity correction added to every temperature, kelvin (0: none made).
    flag_k
        Points with σ above this many kelvin are flagged (together with ``flag_ratio``).
    flag_ratio
        Points with σ above this multiple of what the noise alone gives are flagged.
    """

    netd_k: float = 0.03
    range_sigma_m: float = 0.015
    ring_offset_sigma_m: float = 0.0
    blur_px: float = 0.6
    intrinsics_px: float = 0.0
    time_offset_s: float = 0.0
    angular_velocity: tuple[float, float, float] = (0.0, 0.0, 0.0)
    linear_velocity: tuple[float, float, float] = (0.0, 0.0, 0.0)
    emissivity_sigma_k: float = 0.0
    ring_spacing_deg: float = 2.0
    depth_step: float = 0.05
    edge_probability: float = 0.1
    flag_k: float = 0.5
    flag_ratio: float = 4.0

    def __post_init__(self) -> None:
        scalars = {
            "netd_k": self.netd_k,
            "range_sigma_m": self.range_sigma_m,
            "ring_offset_sigma_m": self.ring_offset_sigma_m,
            "blur_px": self.blur_px,
            "intrinsics_px": self.intrinsics_px,
            "time_offset_s": self.time_offset_s,
            "emissivity_sigma_k": self.emissivity_sigma_k,
            "ring_spacing_deg": self.ring_spacing_deg,
            "depth_step": self.depth_step,
            "edge_probability": self.edge_probability,
            "flag_k": self.flag_k,
            "flag_ratio": self.flag_ratio,
        }
        bad = [k for k, v in scalars.items() if not (math.isfinite(v) and v >= 0.0)]
        speeds = (*self.angular_velocity, *self.linear_velocity)
        if bad or not all(math.isfinite(s) for s in speeds) or len(speeds) != 6:
            raise ValueError(f"uncertainty settings must be finite and >= 0 (speeds finite 3-vectors): {bad}")


DEFAULT_UNCERTAINTY = UncertaintyModel()
"""The sensors' noise taken when none is given (a thermal camera of 30 mK, a VLP-16)."""


@dataclass(frozen=True)
class PointUncertainty:
    """Per point (N, input order) of :func:`temperature_sigma`.

    Attributes
    ----------
    sigma_k
        (N,) temperature σ, kelvin; NaN where the point has no pixel.
    pixel_sigma_px
        (N,) square root of the larger eigenvalue of the pixel covariance, pixels (footprint included).
    noise_sigma_k
        (N,) the part of ``sigma_k`` that the camera's noise and the emissivity give alone, kelvin.
    flagged
        (N,) the σ is large: the point lies near a temperature or depth edge (module notes).
    """

    sigma_k: FloatArray
    pixel_sigma_px: FloatArray
    noise_sigma_k: FloatArray
    flagged: BoolArray


def pixel_covariance(
    points_lidar: npt.ArrayLike,
    camera: CameraModel,
    T_cam_lidar: Transform,
    covariance: npt.ArrayLike | None,
    model: UncertaintyModel = UncertaintyModel(),
    lidar_origin: npt.ArrayLike | None = None,
) -> FloatArray:
    """(N, 2, 2) pixel covariance of every point (module notes), pixels²; NaN where not projectable.

    ``covariance`` is the extrinsic's (6, 6) covariance of ``(ωx, ωy, ωz, tx, ty, tz)`` (None: 0);
    ``lidar_origin`` where the LiDAR's rays start in its frame (default the origin).
    """
    P = np.asarray(points_lidar, dtype=np.float64).reshape(-1, 3)
    n = P.shape[0]
    p_cam = T_cam_lidar.apply(P)
    _, valid, J = camera.project_with_jacobian(p_cam)
    J = np.where(valid[:, None, None], J, np.nan)
    S = np.zeros((n, 2, 2))
    if covariance is not None:
        C = np.asarray(covariance, dtype=np.float64).reshape(6, 6)
        # d p_cam / d(ω, δt) = [−[p_cam]×, I]; a row a of J times −[p]× is (p × a)ᵀ
        Je = np.concatenate([np.cross(p_cam[:, None, :], J), J], axis=2)
        S += np.einsum("nik,kl,njl->nij", Je, C, Je, optimize=True)
    sigma_r2 = model.range_sigma_m**2 + model.ring_offset_sigma_m**2
    if sigma_r2 > 0.0:
        origin = np.zeros(3) if lidar_origin is None else np.asarray(lidar_origin, dtype=np.float64)
        ray = P - origin
        with np.errstate(invalid="ignore", divide="ignore"):
            d = ray / np.sqrt(np.einsum("ij,ij->i", ray, ray))[:, None]
        jr = np.einsum("nij,nj->ni", J, d @ T_cam_lidar.R.T)
        S += sigma_r2 * jr[:, :, None] * jr[:, None, :]
    if model.time_offset_s > 0.0:
        velocity = np.cross(np.asarray(model.angular_velocity), p_cam) + np.asarray(model.linear_velocity)
        jt = np.einsum("nij,nj->ni", J, velocity)
        S += model.time_offset_s**2 * jt[:, :, None] * jt[:, None, :]
    footprint = model.intrinsics_px**2 + model.blur_px**2 + 1.0 / 12.0
    S[:, 0, 0] += footprint
    S[:, 1, 1] += footprint
    return S


def temperature_sigma(
    points_lidar: npt.ArrayLike,
    uv: npt.ArrayLike,
    frame_kelvin: npt.ArrayLike,
    camera: CameraModel,
    T_cam_lidar: Transform,
    covariance: npt.ArrayLike | None,
    model: UncertaintyModel = UncertaintyModel(),
    *,
    mapped: npt.ArrayLike | None = None,
    range_m: npt.ArrayLike | None = None,
) -> PointUncertainty:
    """The temperature σ of every mapped point (module notes).

    Parameters
    ----------
    points_lidar
        (N, 3) the points as mapped (ring offsets applied), LiDAR frame, metres.
    uv
        (N, 2) their pixels (``MappingResult.uv``); NaN where none.
    frame_kelvin
        (H, W) the frame the temperatures were read from, kelvin.
    camera, T_cam_lidar
        The camera model and extrinsic the points were mapped with.
    covariance
        The extrinsic's (6, 6) covariance of ``(ω, t)`` (``Calibration.covariance``); None: not known.
    model
        The sensors' noise (:class:`UncertaintyModel`).
    mapped
        (N,) the points that got a temperature; the others get NaN (default: every point with a pixel).
    range_m
        (N,) the points' distance from the camera (``MappingResult.range_m``), for the depth edges;
        default: computed.

    Returns
    -------
    PointUncertainty
    """
    P = np.asarray(points_lidar, dtype=np.float64).reshape(-1, 3)
    UV = np.asarray(uv, dtype=np.float64).reshape(-1, 2)
    image = np.asarray(frame_kelvin, dtype=np.float64)
    n = P.shape[0]
    if UV.shape[0] != n:
        raise ValueError(f"uv must be ({n}, 2), got {UV.shape}")
    ok = np.isfinite(UV[:, 0]) & np.isfinite(UV[:, 1])
    if mapped is not None:
        ok &= np.asarray(mapped, dtype=bool).reshape(n)
    idx = np.flatnonzero(ok)
    idx = idx[np.isfinite(P[idx]).all(axis=1)]
    sigma = np.full(n, np.nan)
    pixel = np.full(n, np.nan)
    noise = np.full(n, np.nan)
    flagged = np.zeros(n, dtype=bool)
    if idx.size == 0:
        return PointUncertainty(sigma, pixel, noise, flagged)
    S = pixel_covariance(P[idx], camera, T_cam_lidar, covariance, model)
    footprint = model.blur_px**2 + 1.0 / 12.0
    finite = image
    if not np.isfinite(image).all():
        # pixels without data: the frame's mean stands in (they are no point's temperature)
        finite = np.nan_to_num(image, nan=float(np.nanmean(image)))
    evals, evecs = _eig2(S, footprint)
    centre = UV[idx]
    height, width = image.shape
    steps = [_UT_SCALE * np.sqrt(evals[:, k])[:, None] * evecs[:, :, k] for k in range(2)]
    samples = np.stack([centre, centre + steps[0], centre - steps[0], centre + steps[1], centre - steps[1]])
    V = sample_bilinear(finite, samples.reshape(-1, 2)).reshape(5, -1)
    out_of_frame = (
        (samples[1:, :, 0] < -0.5)
        | (samples[1:, :, 1] < -0.5)
        | (samples[1:, :, 0] > width - 0.5)
        | (samples[1:, :, 1] > height - 0.5)
    )
    outside = _UT_WEIGHT_SIDE * out_of_frame.sum(axis=0)  # the weight of the samples outside the image
    w = np.array([_UT_WEIGHT_CENTRE] + [_UT_WEIGHT_SIDE] * 4)[:, None]
    mean = np.nansum(w * V, axis=0) / np.sum(w * np.isfinite(V), axis=0)
    geometric = np.nansum(w * (V - mean) ** 2, axis=0) / np.sum(w * np.isfinite(V), axis=0)
    # Where the pixel may lie outside the frame, the frame cannot say what is there: anything it shows,
    # a two-valued temperature over its whole range with the outside samples' weight.
    # the range of what the points read: what the frame shows of the scene
    reads = V[0][np.isfinite(V[0])]
    scene_range = float(reads.max() - reads.min()) if reads.size else 0.0
    geometric += outside * (1.0 - outside) * scene_range**2
    # The samples' own noise spreads them too: its expected share, (1 − Σ wᵢ²) NETD² Σ bᵢ² with
    # the samples' weights w and the bilinear weights b, is not the pixel's position.
    read_noise2 = model.netd_k**2 * _bilinear_weight_sq(centre)
    geometric = np.maximum(geometric - _UT_NOISE_SHARE * read_noise2, 0.0)
    noise2 = read_noise2 + model.emissivity_sigma_k**2
    if range_m is None:
        depth = T_cam_lidar.apply(P)[:, 2]
    else:
        depth = np.asarray(range_m, dtype=np.float64).reshape(n)
    depth2 = _depth_edge_variance(depth, UV, idx, V[0], image.shape, camera, model)
    total = np.sqrt(geometric + depth2 + noise2)
    bad = ~np.isfinite(S).all(axis=(1, 2))
    total[bad] = np.nan
    sigma[idx] = total
    pixel[idx] = np.where(bad, np.nan, np.sqrt(evals[:, 1]))
    noise[idx] = np.sqrt(noise2)
    flagged[idx] = total > np.maximum(model.flag_k, model.flag_ratio * np.sqrt(noise2))
    return PointUncertainty(sigma, pixel, noise, flagged)


def _depth_edge_variance(
    z: FloatArray,
    UV: FloatArray,
    idx: npt.NDArray[np.intp],
    own: FloatArray,
    shape: tuple[int, ...],
    camera: CameraModel,
    model: UncertaintyModel,
) -> FloatArray:
    """Variance of the points of ``idx`` on either side of a depth edge within the gap between rings (in
    the image), or next to where the cloud has no points: whether the camera sees them or the other
    surface is a toss-up: a two-valued temperature, the other value taken with probability ``p``
    (``edge_probability``), variance p (1 − p) ΔT², ΔT how far the point's reading is from the extremes
    the points around read (from the frame's range around, where the cloud has no points).

    Worked on a grid of cells half a ring gap wide (the neighbourhood of a point: its cell and the
    8 around it), so that its cost stays a fraction of the mapping's.
    """
    height, width = shape[0], shape[1]
    K = camera.intrinsics.K
    cell = max(2, math.ceil(0.5 * float(K[0, 0]) * math.radians(model.ring_spacing_deg)))
    rows, cols = max(1, height // cell), max(1, width // cell)  # the last cells take the remainder
    u, v = UV[:, 0], UV[:, 1]
    with np.errstate(invalid="ignore"):
        inside = (z > 0) & (u >= -0.5) & (v >= -0.5) & (u < width - 0.5) & (v < height - 0.5)
    cand = np.flatnonzero(inside)  # the points in the image (NaN compares False)
    ci = np.zeros(z.shape[0], dtype=np.intp)
    cj = np.zeros(z.shape[0], dtype=np.intp)
    ci[cand] = np.minimum((v[cand] + 0.5) // cell, rows - 1).astype(np.intp)
    cj[cand] = np.minimum((u[cand] + 0.5) // cell, cols - 1).astype(np.intp)
    flat = ci * cols + cj
    inv_z = np.zeros(z.shape[0])
    inv_z[cand] = 1.0 / z[cand]
    nearest = np.zeros(rows * cols)
    farthest = np.full(rows * cols, np.inf)
    np.maximum.at(nearest, flat[cand], inv_z[cand])
    np.minimum.at(farthest, flat[cand], inv_z[cand])
    nearest = maximum_filter(nearest.reshape(rows, cols), size=3, mode="nearest")
    farthest = minimum_filter(farthest.reshape(rows, cols), size=3, mode="nearest")
    # What the other surface reads: the extremes of what the mapped points around read (``own``).
    readable = inside[idx] & np.isfinite(own)
    hi_read = np.full(rows * cols, -np.inf)
    lo_read = np.full(rows * cols, np.inf)
    np.maximum.at(hi_read, flat[idx[readable]], own[readable])
    np.minimum.at(lo_read, flat[idx[readable]], own[readable])
    hi_read = maximum_filter(hi_read.reshape(rows, cols), size=3, mode="nearest")
    lo_read = minimum_filter(lo_read.reshape(rows, cols), size=3, mode="nearest")
    r, c = ci[idx], cj[idx]
    # the difference pure noise makes (~±3 NETD) is no edge
    spread = np.maximum(np.maximum(hi_read[r, c] - own, own - lo_read[r, c]) - 3.0 * model.netd_k, 0.0)
    spread = np.where(np.isfinite(spread), spread, 0.0)
    tolerance = model.depth_step + 3.0 * model.range_sigma_m * inv_z[idx]
    behind = nearest[r, c] > inv_z[idx] * (1.0 + tolerance)
    # and the near side: a point on a silhouette reads the surface behind it once the pixel slips
    behind |= farthest[r, c] < inv_z[idx] * (1.0 - tolerance)
    # Where the image has no point of the cloud within a cell around (above the top ring, beyond the
    # LiDAR's range), a surface the LiDAR did not scan may stand nearer than any point: points within two
    # cells of such a region count as behind one, over what the points read across two cells.
    occupied = np.zeros(rows * cols, dtype=bool)
    occupied[flat[cand]] = True
    uncovered = ~maximum_filter(occupied.reshape(rows, cols), size=3, mode="nearest")
    open_side = maximum_filter(uncovered, size=5, mode="nearest")[r, c] & ~behind
    hi5 = maximum_filter(hi_read, size=3, mode="nearest")
    lo5 = minimum_filter(lo_read, size=3, mode="nearest")
    wide_spread = np.maximum(np.maximum(hi5[r, c] - own, own - lo5[r, c]) - 3.0 * model.netd_k, 0.0)
    wide_spread = np.where(np.isfinite(wide_spread), wide_spread, 0.0)
    spread_at = np.where(open_side, wide_spread, spread)
    behind |= open_side
    p = model.edge_probability
    out: FloatArray = np.where(behind, p * (1.0 - p) * spread_at**2, 0.0)
    return out


def _eig2(S: FloatArray, fallback: float) -> tuple[FloatArray, FloatArray]:
    """Eigenvalues (ascending, >= 0) and unit eigenvectors (columns) of (N, 2, 2) symmetric matrices, in
    closed form; a non-finite matrix counts as ``fallback`` times the identity."""
    a, b, d = S[:, 0, 0], S[:, 0, 1], S[:, 1, 1]
    bad = ~(np.isfinite(a) & np.isfinite(b) & np.isfinite(d))
    a, b, d = np.where(bad, fallback, a), np.where(bad, 0.0, b), np.where(bad, fallback, d)
    mean = 0.5 * (a + d)
    radius = np.sqrt((0.5 * (a - d)) ** 2 + b**2)
    evals = np.clip(np.stack([mean - radius, mean + radius], axis=1), 0.0, None)
    # the larger eigenvalue's axis is at half the angle of (a − d, 2b)
    angle = 0.5 * np.arctan2(2.0 * b, a - d)
    major = np.stack([np.cos(angle), np.sin(angle)], axis=1)
    minor = np.stack([-major[:, 1], major[:, 0]], axis=1)
    evecs = np.stack([minor, major], axis=2)
    return evals, evecs


def _bilinear_weight_sq(uv: FloatArray) -> FloatArray:
    """Σ wᵢ² of the four bilinear weights at ``uv``: how much of the pixels' white noise a sample keeps."""
    fu = uv[:, 0] - np.floor(uv[:, 0])
    fv = uv[:, 1] - np.floor(uv[:, 1])
    out: FloatArray = (fu**2 + (1 - fu) ** 2) * (fv**2 + (1 - fv) ** 2)
    return out


def combine_sigmas(sigma_k: npt.ArrayLike, weights: npt.ArrayLike | None = None) -> float:
    """The σ of a weighted combination of observations whose errors are not independent.

    A calibration error moves every view of a surface alike, so the views' errors do not average out:
    the combined σ is the weighted root-mean-square of the views' σ (never smaller than the best view's
    would be for independent errors, and a bound on the fused value's error whatever their correlation).
    """
    s = np.asarray(sigma_k, dtype=np.float64).reshape(-1)
    w = np.ones_like(s) if weights is None else np.asarray(weights, dtype=np.float64).reshape(-1)
    ok = np.isfinite(s) & np.isfinite(w) & (w > 0)
    if not ok.any():
        return float("nan")
    return float(np.sqrt(np.sum(w[ok] * s[ok] ** 2) / np.sum(w[ok])))
