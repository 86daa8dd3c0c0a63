"""What the emissivity stage hands to its writer: arrays, pictures and a summary, never files.

The command line writes them (it owns file formats and atomic writes): the material map as a PNG
(:func:`material_image`) and as ``.npy`` labels, the corrected temperatures and their uncertainties
as float32 TIFFs in kelvin, the before/after picture (:func:`render_before_after`) and the summary
(:func:`summary`) as YAML. Radiometric arrays stay float kelvin; only pictures are 8-bit.
"""

from __future__ import annotations

import math
from typing import Any

import cv2
import numpy as np
import numpy.typing as npt

from thermomap.emissivity.classify import DIELECTRIC, LABEL_NAMES, METAL, UNKNOWN
from thermomap.emissivity.options import (
    TENSION_SIGMAS,
    WELL_DETERMINED_NOISE_RATIO,
    WELL_DETERMINED_SIGMA_K,
    FitOptions,
)
from thermomap.emissivity.result import EmissivityResult

__all__ = [
    "MATERIAL_COLOURS_BGR",
    "determination",
    "material_image",
    "output_arrays",
    "render_before_after",
    "summary",
]

# The seed's Fig. 7(b): white = metal, black = dielectric, grey = not specified.
MATERIAL_COLOURS_BGR = {METAL: (255, 255, 255), DIELECTRIC: (0, 0, 0), UNKNOWN: (128, 128, 128)}
_BAR_PX = 24
_TITLE_PX = 22
_FONT = cv2.FONT_HERSHEY_SIMPLEX


def material_image(labels: npt.ArrayLike) -> npt.NDArray[np.uint8]:
    """(H, W, 3) BGR picture of a label image (white metal, black dielectric, grey unknown).

    Raises
    ------
    ValueError
        If ``labels`` is not 2-D.
    """
    lab = np.asarray(labels)
    if lab.ndim != 2:
        raise ValueError(f"labels must have shape (H, W), got {lab.shape}")
    out = np.empty((*lab.shape, 3), dtype=np.uint8)
    out[...] = MATERIAL_COLOURS_BGR[UNKNOWN]
    for value in (METAL, DIELECTRIC):
        out[lab == value] = MATERIAL_COLOURS_BGR[value]
    return out


def _false_colour(
    image_k: npt.NDArray[np.float64], lo: float, hi: float, colormap: int
) -> npt.NDArray[np.uint8]:
    scaled = np.clip((image_k - lo) / (hi - lo), 0.0, 1.0)
    grey = np.nan_to_num(scaled * 255.0, nan=0.0).round().astype(np.uint8)
    rgb = cv2.applyColorMap(grey, colormap)
    rgb[~np.isfinite(image_k)] = (64, 64, 64)
    return np.asarray(rgb, dtype=np.uint8)


def render_before_after(
    before_k: npt.ArrayLike,
    after_k: npt.ArrayLike,
    *,
    range_k: tuple[float, float] | None = None,
    scale: int = 1,
    colormap: int = cv2.COLORMAP_INFERNO,
) -> npt.NDArray[np.uint8]:
    """Side-by-side false-colour picture of two temperature images on one colour scale.

    Parameters
    ----------
    before_k, after_k
        (H, W) temperatures in kelvin (e.g. the apparent and the corrected map); NaN is drawn dark grey.
    range_k
        Colour scale ``(low, high)`` in kelvin; default: the 1st to 99th percentile of both images.
    scale
        Integer enlargement (nearest neighbour) of the panels.
    colormap
        An OpenCV colour map.

    Returns
    -------
    numpy.ndarray
        (H', W', 3) uint8 BGR picture: titles, the two panels, and a colour bar labelled in kelvin.

    Raises
    ------
    ValueError
        If the images differ in shape, are not 2-D, have no finite value, or the range is empty.
    """
    a = np.asarray(before_k, dtype=np.float64)
    b = np.asarray(after_k, dtype=np.float64)
    if a.ndim != 2 or a.shape != b.shape:
        raise ValueError(
            f"before_k and after_k must be (H, W) images of one shape, got {a.shape} and {b.shape}"
        )
    if scale < 1:
        raise ValueError(f"scale must be >= 1, got {scale}")
    values = np.concatenate([a[np.isfinite(a)], b[np.isfinite(b)]])
    if range_k is None:
        if values.size == 0:
            raise ValueError("before_k and after_k have no finite value")
        lo, hi = (float(v) for v in np.percentile(values, [1.0, 99.0]))
        if hi <= lo:
            lo, hi = lo - 0.5, hi + 0.5
    else:
        lo, hi = (float(v) for v in range_k)
    if not (math.isfinite(lo) and math.isfinite(hi) and hi > lo):
        raise ValueError(f"range_k must be an increasing pair of finite temperatures, got {(lo, hi)}")
    panels = [_false_colour(x, lo, hi, colormap) for x in (a, b)]
    panels = [np.repeat(np.repeat(p, scale, axis=0), scale, axis=1) for p in panels]
    h, w = panels[0].shape[:2]
    gap = 4
    width = 2 * w + gap
    canvas = np.full((_TITLE_PX + h + gap + _BAR_PX + _TITLE_PX, width, 3), 255, dtype=np.uint8)
    canvas[_TITLE_PX : _TITLE_PX + h, :w] = panels[0]
    canvas[_TITLE_PX : _TITLE_PX + h, w + gap :] = panels[1]
    for x0, title in ((0, "before (apparent)"), (w + gap, "after (corrected)")):
        cv2.putText(canvas, title, (x0 + 2, _TITLE_PX - 6), _FONT, 0.45, (0, 0, 0), 1, cv2.LINE_AA)
    ramp = np.linspace(lo, hi, width)[None, :].repeat(_BAR_PX, axis=0)
    y_bar = _TITLE_PX + h + gap
    canvas[y_bar : y_bar + _BAR_PX] = _false_colour(ramp, lo, hi, colormap)
    for frac, align in ((0.0, 0), (0.5, 1), (1.0, 2)):
        label = f"{lo + frac * (hi - lo):.1f} K"
        (tw, _), _ = cv2.getTextSize(label, _FONT, 0.4, 1)
        x = int(frac * (width - 1)) - (tw * align) // 2
        cv2.putText(canvas, label, (max(x, 0), y_bar + _BAR_PX + 14), _FONT, 0.4, (0, 0, 0), 1, cv2.LINE_AA)
    return canvas


def output_arrays(result: EmissivityResult, *, scale: int = 1) -> dict[str, npt.NDArray[Any]]:
    """The arrays to write, by suggested file stem.

    Returns
    -------
    dict
        ``materials`` (H, W) uint8 labels (``.npy``), ``materials_png`` (H, W, 3) BGR picture,
        ``corrected_k`` and ``sigma_k`` (H, W) float32 kelvin (float TIFF), ``before_after`` BGR picture.

    Raises
    ------
    ValueError
        If the result is not an (H, W) image.
    """
    if result.labels.ndim != 2:
        raise ValueError(f"output images need an (H, W) result, got pixel shape {result.labels.shape}")
    return {
        "materials": result.labels.astype(np.uint8),
        "materials_png": material_image(result.labels),
        "corrected_k": result.corrected_k.astype(np.float32),
        "sigma_k": result.sigma_k.astype(np.float32),
        "before_after": render_before_after(result.apparent_k, result.corrected_k, scale=scale),
    }


def _stats(values: npt.NDArray[np.float64]) -> dict[str, float]:
    v = values[np.isfinite(values)]
    if v.size == 0:
        return {}
    p5, p50, p95 = (float(x) for x in np.percentile(v, [5.0, 50.0, 95.0]))
    return {"median": p50, "p5": p5, "p95": p95}


def determination(result: EmissivityResult, options: FitOptions | None = None) -> dict[str, Any]:
    """Whether each material's corrected temperature is determined, why not, and what would determine it.

    A material is poorly determined when the median σ of its corrected temperatures, to 0.1 K, exceeds
    :data:`~thermomap.emissivity.options.WELL_DETERMINED_SIGMA_K`, when the fit of the shared
    parameters did not converge, when its residual noise exceeds
    :data:`~thermomap.emissivity.options.WELL_DETERMINED_NOISE_RATIO` times the NETD, or when fewer
    than half its pixels could be corrected, or when the fit had to break a prior it was given (the
    regions' temperatures more than :data:`~thermomap.emissivity.options.TENSION_SIGMAS` contact σ
    apart, the ambient as far from a known ambient): then the views contradict the constraint.

    Parameters
    ----------
    result
        The fit.
    options
        The settings it ran with (which constraints were used); ``None``: the defaults of :class:`FitOptions`.

    Returns
    -------
    dict
        Per material name: ``determined`` (bool), ``median_sigma_k`` and, when not determined,
        ``reasons`` and ``would_determine_it`` (the constraints not used, then more oblique views).
    """
    opts = options or FitOptions()
    fixes = []
    if opts.contact_sigma_k is None:
        fixes.append("thermal contact between tape and plate (the default, turned off by --no-contact)")
    if opts.ambient_k is None or not math.isfinite(opts.ambient_sigma_k):
        fixes.append("a known ambient (reflected) temperature (--ambient-k with --ambient-sigma-k)")
    fixes.append("more oblique views (viewing angles up to 70-80 degrees)")
    tension = _constraint_tension(result, opts)
    out: dict[str, Any] = {}
    for m in result.materials:
        region = result.labels == m.label
        sigma = result.sigma_k[region]
        finite = np.isfinite(sigma)
        median = float(np.median(sigma[finite])) if finite.any() else math.inf
        reasons = []
        if round(median, 1) > WELL_DETERMINED_SIGMA_K:  # σ is itself known to ~0.1 K
            reasons.append(f"median sigma {median:.2g} K > {WELL_DETERMINED_SIGMA_K:g} K")
        if not result.converged:
            reasons.append("the fit of the shared parameters did not converge")
        if result.noise_k > WELL_DETERMINED_NOISE_RATIO * opts.netd_k:
            reasons.append(
                f"residual noise {result.noise_k:.3f} K > {WELL_DETERMINED_NOISE_RATIO:g} x NETD "
                f"{opts.netd_k:g} K (the model does not fit the views)"
            )
        if region.any() and finite.mean() < 0.5:
            reasons.append(f"only {100 * finite.mean():.0f} % of its pixels could be corrected")
        reasons.extend(tension)
        entry: dict[str, Any] = {"determined": not reasons, "median_sigma_k": median}
        if reasons:
            entry["reasons"] = reasons
            entry["would_determine_it"] = list(fixes)
        out[m.name] = entry
    return out


def _constraint_tension(result: EmissivityResult, opts: FitOptions) -> list[str]:
    """The priors the fit had to break: the regions' temperatures against thermal contact, the
    reflected temperature against a known ambient (more than 3 σ of the prior apart)."""
    out = []
    if opts.contact_sigma_k is not None:
        medians = [
            float(np.nanmedian(result.corrected_k[result.labels == m.label]))
            for m in result.materials
            if np.isfinite(result.corrected_k[result.labels == m.label]).any()
        ]
        if len(medians) > 1 and max(medians) - min(medians) > TENSION_SIGMAS * opts.contact_sigma_k:
            out.append(
                f"the regions' corrected temperatures differ by {max(medians) - min(medians):.1f} K "
                f"against the thermal-contact prior of {opts.contact_sigma_k:g} K"
            )
    if opts.ambient_k is not None and math.isfinite(opts.ambient_sigma_k):
        gap = abs(result.ambient_k - opts.ambient_k)
        if gap > TENSION_SIGMAS * opts.ambient_sigma_k:
            out.append(
                f"the fitted ambient is {gap:.3f} K from the known {opts.ambient_k:g} ± {opts.ambient_sigma_k:g} K"
            )
    return out


def summary(result: EmissivityResult, options: FitOptions | None = None) -> dict[str, Any]:
    """A YAML-ready summary (plain Python types): shared parameters, the constraints used, materials,
    per-class statistics and :func:`determination` (``options``: the settings the fit ran with)."""
    opts = options or FitOptions()
    classes: dict[str, Any] = {}
    for value, name in LABEL_NAMES.items():
        sel = result.labels == value
        entry: dict[str, Any] = {"pixels": int(sel.sum())}
        if value != UNKNOWN and sel.any():
            entry["apparent_k"] = _stats(result.apparent_k[sel])
            entry["corrected_k"] = _stats(result.corrected_k[sel])
            entry["sigma_k"] = _stats(result.sigma_k[sel])
        classes[name] = entry
    return {
        "ambient_k": float(result.ambient_k),
        "sigma_ambient_k": float(result.sigma_ambient_k),
        "noise_k": float(result.noise_k),
        "converged": bool(result.converged),
        "iterations": int(result.iterations),
        "constraints": {
            "contact_sigma_k": opts.contact_sigma_k,
            "ambient_k": opts.ambient_k,
            "ambient_sigma_k": opts.ambient_sigma_k if math.isfinite(opts.ambient_sigma_k) else None,
        },
        "materials": [
            {
                "label": m.name,
                "n": float(m.n),
                "k": float(m.k),
                "normal_emissivity": float(m.normal_emissivity),
                "sigma_normal_emissivity": float(m.sigma_normal_emissivity),
                "sample_pixels": int(m.n_sample_pixels),
                "pixels": int(m.n_pixels),
            }
            for m in result.materials
        ],
        "classes": classes,
        "determination": determination(result, opts),
    }
