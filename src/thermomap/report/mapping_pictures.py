"""Pictures of a mapping run: projected points over the thermal image, and views of the coloured cloud."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import numpy.typing as npt

from thermomap.io.atomic import atomic_path
from thermomap.io.images import write_png8
from thermomap.mapping import MappingResult
from thermomap.mapping.colormap import colorize, unpack_rgb
from thermomap.report.framed import ColourBar, framed_picture
from thermomap.types import PointCloud

__all__ = ["OVERLAY_COLORMAP", "cloud_view_picture", "gray_display", "overlay_picture"]

OVERLAY_COLORMAP = "inferno"
"""The colour map of the points in the overlay (the same as the coloured clouds' default)."""


def gray_display(kelvin: npt.NDArray[np.float64]) -> npt.NDArray[np.uint8]:
    """A robustly stretched 8-bit display of a kelvin image (display only, never for measurement)."""
    finite = kelvin[np.isfinite(kelvin)]
    lo, hi = np.percentile(finite, [1, 99]) if finite.size else (0.0, 1.0)
    scaled = (kelvin - lo) / max(hi - lo, 1e-6) * 255.0
    return np.clip(np.nan_to_num(scaled), 0, 255).astype(np.uint8)


def overlay_picture(
    path: Path, kelvin: npt.NDArray[np.float64], mapped: MappingResult, range_k: tuple[float, float] | None
) -> Path:
    """The thermal image in grey with every mapped point drawn in its false colour; hidden points as x.

    Framed to be read on its own: a title saying what is drawn (and how many points) above, a colour
    bar in kelvin of the points' colour scale beside it.
    """
    canvas = cv2.cvtColor(gray_display(kelvin), cv2.COLOR_GRAY2RGB)
    canvas = cv2.resize(canvas, None, fx=2, fy=2, interpolation=cv2.INTER_NEAREST)
    rgb, (lo, hi) = colorize(mapped.temperature_k, range_k, cmap=OVERLAY_COLORMAP)
    colours = unpack_rgb(rgb)
    has_t = np.isfinite(mapped.temperature_k)
    for (u, v), c in zip(mapped.uv[has_t], colours[has_t], strict=True):
        cv2.circle(canvas, (round(2 * u + 0.5), round(2 * v + 0.5)), 2, (int(c[0]), int(c[1]), int(c[2])), -1)
    hidden = mapped.occluded & mapped.in_image
    for u, v in mapped.uv[hidden]:
        x, y = round(2 * u + 0.5), round(2 * v + 0.5)
        cv2.line(canvas, (x - 2, y - 2), (x + 2, y + 2), (0, 255, 255), 1)
        cv2.line(canvas, (x - 2, y + 2), (x + 2, y - 2), (0, 255, 255), 1)
    title = (
        f"LiDAR points over the thermal image (grey), coloured by their temperature: "
        f"{int(has_t.sum())} mapped, {int(hidden.sum())} hidden behind nearer surfaces (cyan x)"
    )
    bar = ColourBar(OVERLAY_COLORMAP, lo, hi, "point temperature (K)")
    write_png8(path, framed_picture(canvas, title, colour_bar=bar))
    return path


def cloud_view_picture(path: Path, cloud: PointCloud, range_k: tuple[float, float] | None) -> Path:
    """A top view and a front view of a false-coloured cloud (points without temperature in grey)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.cm import ScalarMappable
    from matplotlib.colors import Normalize

    colours = unpack_rgb(np.asarray(cloud.fields["rgb"])) / 255.0
    p = cloud.points
    near = np.linalg.norm(p, axis=1) < 12.0
    fig, axes = plt.subplots(1, 2, figsize=(12, 5), layout="constrained")
    axes[0].scatter(-p[near, 1], p[near, 0], c=colours[near], s=1)
    axes[0].set(xlabel="right (m)", ylabel="forward (m)", title="top view", aspect="equal")
    front = near & (p[:, 0] > 0)
    axes[1].scatter(-p[front, 1], p[front, 2], c=colours[front], s=2)
    axes[1].set(xlabel="right (m)", ylabel="up (m)", title="front view (points ahead)", aspect="equal")
    lo, hi = range_k if range_k else (float("nan"), float("nan"))
    if np.isfinite(lo) and np.isfinite(hi) and hi > lo:
        bar = fig.colorbar(ScalarMappable(Normalize(lo, hi), "inferno"), ax=list(axes), shrink=0.85)
        bar.set_label("temperature (K)")
    fig.suptitle(f"LiDAR cloud coloured by temperature, {lo:.1f}-{hi:.1f} K (grey: no temperature)")
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=90)
    plt.close(fig)
    return path
