"""The picture of an intrinsic calibration: coverage of the image by the views, and per-view errors.

Left: the image frame with every used view's board outline and corners (one colour per view),
outlier views in red; the title gives the share of the image's 8 × 6 cells that corners reach.
Right: each used view's RMS reprojection error (bars, in time order), the outliers' errors at
rejection (red), and the overall RMS; the text box holds the parameters with their 1σ.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import numpy.typing as npt

from thermomap.calib.intrinsic import SequenceCalibration
from thermomap.calib.views import ViewCandidate
from thermomap.detect.checkerboard import CheckerboardDetection
from thermomap.io.atomic import atomic_path

__all__ = ["coverage_fraction", "report_path_for", "write_intrinsics_report"]

_CELLS = (8, 6)


def report_path_for(output: str | os.PathLike[str]) -> Path:
    """``<out stem>_report.png`` beside the calibration file ``output``."""
    out = Path(output)
    return out.with_name(f"{out.stem}_report.png")


def coverage_fraction(detections: list[CheckerboardDetection], cells: tuple[int, int] = _CELLS) -> float:
    """Fraction of the image's ``cells`` (columns, rows) grid holding at least one corner."""
    if not detections:
        return 0.0
    width, height = detections[0].image_size
    uv = np.concatenate([d.corners_uv for d in detections])
    cu = np.clip(((uv[:, 0] + 0.5) * cells[0] / width).astype(int), 0, cells[0] - 1)
    cv = np.clip(((uv[:, 1] + 0.5) * cells[1] / height).astype(int), 0, cells[1] - 1)
    return len(set((cv * cells[0] + cu).tolist())) / (cells[0] * cells[1])


def _outline(detection: CheckerboardDetection) -> npt.NDArray[np.float64]:
    grid = detection.grid()
    ring = np.concatenate([grid[0, :], grid[1:, -1], grid[-1, -2::-1], grid[-2:0:-1, 0]])
    return np.vstack([ring, ring[:1]])


def write_intrinsics_report(calibration: SequenceCalibration, path: str | os.PathLike[str]) -> Path:
    """Draw the report picture (module docstring) and write it as PNG, atomically.

    Parameters
    ----------
    calibration
        Output of :func:`~thermomap.calib.intrinsic.calibrate_sequence`.
    path
        PNG file to write (replaced only once complete).

    Returns
    -------
    pathlib.Path
        ``path``.
    """
    from matplotlib import colormaps
    from matplotlib.figure import Figure
    from matplotlib.ticker import MaxNLocator

    result = calibration.result
    selection = calibration.selection
    used: list[ViewCandidate] = selection.selected
    outliers = [v for v in selection.rejected if v.reason == "outlier"]
    detections = [v.detection for v in used if v.detection is not None]
    intr = result.intrinsics
    width, height = intr.width, intr.height

    fig = Figure(figsize=(13.0, 5.2), dpi=90)
    cover, errors = fig.subplots(1, 2, gridspec_kw={"width_ratios": [1.25, 1.0]})
    palette = colormaps["viridis"]
    for k, detection in enumerate(detections):
        colour = palette(k / max(len(detections) - 1, 1))
        outline = _outline(detection)
        cover.fill(outline[:, 0], outline[:, 1], color=colour, alpha=0.12, linewidth=0)
        cover.plot(outline[:, 0], outline[:, 1], color=colour, linewidth=0.8)
        cover.plot(detection.corners_uv[:, 0], detection.corners_uv[:, 1], ".", color=colour, markersize=2)
    for view in outliers:
        if view.detection is not None:
            outline = _outline(view.detection)
            cover.plot(outline[:, 0], outline[:, 1], color="red", linewidth=1.2, linestyle="--")
    cover.set_xlim(-0.5, width - 0.5)
    cover.set_ylim(height - 0.5, -0.5)
    cover.set_aspect("equal")
    cover.set_xlabel("u (px)")
    cover.set_ylabel("v (px)")
    cover.set_title(
        f"{len(detections)} views, corners in {100 * coverage_fraction(detections):.0f} % of the "
        f"{_CELLS[0]}x{_CELLS[1]} cells" + (f"; {len(outliers)} outliers (red)" if outliers else "")
    )

    positions = np.arange(len(used))
    errors.bar(positions, result.per_view_rms_px, color="tab:blue", label="used views")
    if outliers:
        # outliers drawn after the used views, at their RMS when they were dropped
        spots = len(used) + np.arange(len(outliers))
        errors.bar(spots, result.rejected_rms_px, color="tab:red", label="outliers (at rejection)")
    errors.axhline(
        result.rms_px, color="black", linewidth=1, linestyle=":", label=f"RMS {result.rms_px:.3f} px"
    )
    highest = max(float(np.max(result.per_view_rms_px)), float(np.max(result.rejected_rms_px, initial=0.0)))
    errors.set_ylim(0.0, 2.4 * highest)  # room for the parameter box above the bars
    errors.xaxis.set_major_locator(MaxNLocator(integer=True))
    errors.set_xlabel("view (time order)")
    errors.set_ylabel("RMS reprojection error (px)")
    errors.set_title("per-view reprojection error")
    errors.legend(loc="upper right", fontsize=8)
    lines = [f"{intr.model}, {width}x{height}"] + [
        f"{name} = {value:.4g} ± {sigma:.2g}"
        for name, value, sigma in zip(result.parameter_names, result.parameters, result.std, strict=True)
    ]
    errors.text(
        0.02,
        0.98,
        "\n".join(lines),
        transform=errors.transAxes,
        va="top",
        ha="left",
        fontsize=8,
        family="monospace",
        bbox={"facecolor": "white", "alpha": 0.8, "edgecolor": "0.7"},
    )
    fig.tight_layout()
    target = Path(path)
    with atomic_path(target, suffix=".png") as tmp:
        fig.savefig(tmp, format="png")
    return target
