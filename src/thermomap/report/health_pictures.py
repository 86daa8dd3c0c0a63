"""Pictures of the calibration health check: the cloud's depth edges over the image's edges."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import numpy.typing as npt

from thermomap.calib.health import EdgeFrame, HealthResult
from thermomap.camera import CameraModel
from thermomap.geometry import Transform
from thermomap.io.atomic import atomic_path

__all__ = ["alignment_picture", "sigma_picture"]


def alignment_picture(
    path: Path,
    frame: EdgeFrame,
    camera: CameraModel,
    T_given: Transform,
    T_best: Transform,
    health: HealthResult,
) -> Path:
    """Two panels: the image's edge map with the depth-edge points projected by the given extrinsic and by
    the best one nearby (the most likely correction)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(13, 5.2), constrained_layout=True)
    verdict = "consistent" if health.consistent else "drifted"
    for ax, T, title in (
        (axes[0], T_given, f"calibration as given ({verdict}, m² = {health.mahalanobis_sq:.1f})"),
        (axes[1], T_best, f"best nearby: {health.drift_deg:.2f}°, {health.drift_mm:.1f} mm away"),
    ):
        im = ax.imshow(frame.edge_map, cmap="gray", vmin=0.0, vmax=1.0)
        uv, valid = camera.project(T.apply(frame.points))
        ax.scatter(uv[valid, 0], uv[valid, 1], s=6, c="red", label="depth-edge points of the cloud")
        ax.set_xlim(0, frame.edge_map.shape[1])
        ax.set_ylim(frame.edge_map.shape[0], 0)
        ax.set_title(title)
        ax.set_xlabel("u (pixels)")
        ax.set_ylabel("v (pixels)")
        ax.legend(loc="lower right", fontsize=8)
    fig.colorbar(im, ax=axes, label="image edge strength (0-1)", shrink=0.8)
    fig.suptitle("Calibration health check: depth edges over image edges")
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=90, format="png")
    plt.close(fig)
    return path


def sigma_picture(
    path: Path,
    kelvin: npt.NDArray[np.float64],
    uv: npt.NDArray[np.float64],
    sigma_k: npt.NDArray[np.float64],
    flagged: npt.NDArray[np.bool_],
) -> Path:
    """The thermal image in grey with every mapped point coloured by its temperature σ (log scale)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.colors import LogNorm

    fig, ax = plt.subplots(figsize=(9, 6.5), constrained_layout=True)
    shown = ax.imshow(kelvin, cmap="gray")
    ok = np.isfinite(sigma_k) & np.isfinite(uv).all(axis=1)
    lo = max(float(np.nanmin(sigma_k[ok])) if ok.any() else 0.01, 1e-3)
    hi = max(float(np.nanmax(sigma_k[ok])) if ok.any() else 1.0, lo * 10)
    points = ax.scatter(
        uv[ok, 0], uv[ok, 1], c=sigma_k[ok], s=7, cmap="viridis", norm=LogNorm(lo, hi), label="mapped points"
    )
    f = ok & flagged
    ax.scatter(
        uv[f, 0],
        uv[f, 1],
        s=30,
        facecolors="none",
        edgecolors="red",
        linewidths=0.6,
        label="flagged uncertain",
    )
    fig.colorbar(points, ax=ax, label="temperature σ (K)", shrink=0.8)
    fig.colorbar(shown, ax=ax, label="image temperature (K)", shrink=0.8)
    ax.set_title("Per-point temperature uncertainty over the thermal image")
    ax.set_xlabel("u (pixels)")
    ax.set_ylabel("v (pixels)")
    ax.legend(loc="lower right", fontsize=8)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=90, format="png")
    plt.close(fig)
    return path
