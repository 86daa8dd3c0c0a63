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
from thermomap.emissivity.result import EmissivityResult

__all__ = ["MATERIAL_COLOURS_BGR", "material_image", "output_arrays", "render_before_after", "summary"]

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


def summary(result: EmissivityResult) -> dict[str, Any]:
    """A YAML-ready summary (plain Python types): shared parameters, materials and per-class statistics."""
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
    }
