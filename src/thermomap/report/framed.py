"""A picture framed to be read on its own: a title above, a colour bar or a legend beside it.

The picture itself is drawn pixel for pixel (never resampled); matplotlib (Agg, no display needed)
draws the frame around it. The result is an (H', W', 3) uint8 RGB array of a size known in advance
(:func:`framed_size`), for :func:`thermomap.io.images.write_png8`.
"""

from __future__ import annotations

import io
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

__all__ = ["ColourBar", "framed_picture", "framed_size"]

U8Image = npt.NDArray[np.uint8]

_DPI = 100
_TITLE_PX = 34
_MARGIN_PX = 8
_SIDE_PX = {"bar": 96, "legend": 230, "none": 0}


@dataclass(frozen=True)
class ColourBar:
    """A colour scale: the matplotlib map ``colormap`` from ``low`` to ``high`` (in ``label``'s unit)."""

    colormap: str
    low: float
    high: float
    label: str


def _side(colour_bar: ColourBar | None, legend: list[tuple[tuple[int, int, int], str]] | None) -> str:
    if colour_bar is not None:
        return "bar"
    return "legend" if legend else "none"


def framed_size(
    height: int,
    width: int,
    *,
    colour_bar: ColourBar | None = None,
    legend: list[tuple[tuple[int, int, int], str]] | None = None,
) -> tuple[int, int]:
    """``(H', W')`` of :func:`framed_picture` for an (``height``, ``width``) picture."""
    side = _SIDE_PX[_side(colour_bar, legend)]
    return height + _TITLE_PX + _MARGIN_PX, width + 2 * _MARGIN_PX + side


def framed_picture(
    picture: npt.ArrayLike,
    title: str,
    *,
    colour_bar: ColourBar | None = None,
    legend: list[tuple[tuple[int, int, int], str]] | None = None,
) -> U8Image:
    """Frame an (H, W) grey or (H, W, 3) RGB uint8 picture with a title and a colour bar or a legend.

    Parameters
    ----------
    picture
        The picture, drawn unscaled.
    title
        One line above it.
    colour_bar
        A colour scale drawn at the right (with its unit in the label).
    legend
        ``[(rgb, name), ...]`` classes drawn at the right (when there is no colour bar).

    Returns
    -------
    numpy.ndarray
        (H', W', 3) uint8 RGB, ``(H', W') == framed_size(H, W, ...)``.

    Raises
    ------
    ValueError
        On a picture that is not (H, W) or (H, W, 3) uint8.
    """
    from matplotlib.cm import ScalarMappable
    from matplotlib.colors import Normalize
    from matplotlib.figure import Figure
    from matplotlib.patches import Patch

    image = np.asarray(picture)
    if image.dtype != np.uint8 or not (image.ndim == 2 or (image.ndim == 3 and image.shape[2] == 3)):
        raise ValueError(f"picture must be (H, W) or (H, W, 3) uint8, got {image.shape} {image.dtype}")
    if image.ndim == 2:
        image = np.repeat(image[:, :, None], 3, axis=2)
    h, w = image.shape[:2]
    total_h, total_w = framed_size(h, w, colour_bar=colour_bar, legend=legend)
    fig = Figure(figsize=(total_w / _DPI, total_h / _DPI), dpi=_DPI, facecolor="white")
    ax = fig.add_axes((_MARGIN_PX / total_w, _MARGIN_PX / total_h, w / total_w, h / total_h), frameon=False)
    ax.imshow(image, interpolation="nearest", aspect="auto")
    ax.set_axis_off()
    fig.text(
        _MARGIN_PX / total_w,
        1.0 - 0.5 * _TITLE_PX / total_h,
        title,
        ha="left",
        va="center",
        fontsize=11,
    )
    left = (2 * _MARGIN_PX + w) / total_w
    if colour_bar is not None:
        cax = fig.add_axes((left, (_MARGIN_PX + 0.05 * h) / total_h, 16 / total_w, 0.9 * h / total_h))
        low, high = colour_bar.low, colour_bar.high
        if not (np.isfinite(low) and np.isfinite(high) and high > low):
            low, high = (0.0, 1.0) if not np.isfinite(low) else (low - 0.5, low + 0.5)
        scale = ScalarMappable(Normalize(low, high), colour_bar.colormap)
        bar = fig.colorbar(scale, cax=cax)
        bar.set_label(colour_bar.label, fontsize=9)
        bar.ax.tick_params(labelsize=8)
    elif legend:
        handles = [
            Patch(facecolor=np.asarray(rgb) / 255.0, edgecolor="black", label=name) for rgb, name in legend
        ]
        fig.legend(
            handles=handles,
            loc="upper left",
            bbox_to_anchor=(left, 1.0 - _TITLE_PX / total_h),
            fontsize=9,
            frameon=False,
        )
    buffer = io.BytesIO()
    fig.savefig(buffer, format="rgba", dpi=_DPI, facecolor="white")
    raw = np.frombuffer(buffer.getvalue(), dtype=np.uint8)
    rows = raw.size // (4 * total_w)
    rgba = raw[: rows * total_w * 4].reshape(rows, total_w, 4)
    out = np.full((total_h, total_w, 3), 255, dtype=np.uint8)
    out[: min(rows, total_h)] = rgba[:total_h, :, :3]
    return out
