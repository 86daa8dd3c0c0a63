"""The verification report: one self-contained ``verify.html`` (no network, no external files).

Per pair it holds the thermal frame with the detected pattern drawn (a PNG data URI, 8-bit for display
only), the checks (flagged rows highlighted) and the LiDAR points of the segmented planes as a small 3D
view (our own 2D-canvas viewer, ``report/static/verify.js``; points embedded as JSON, at most
``max_points`` per pair). The same page, served by ``thermomap verify --serve``, shows accept/reject buttons.
"""

from __future__ import annotations

import base64
import html
import json
import logging
import math
import os
from collections.abc import Sequence
from importlib import resources
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import numpy.typing as npt

from thermomap.acquisition.dataset import Dataset
from thermomap.io.atomic import atomic_write_text
from thermomap.verification.checks import PairCheck, VerifyResult

__all__ = ["REPORT_NAME", "cloud_view", "pattern_picture", "render_verify_html", "write_verify_html"]

logger = logging.getLogger(__name__)

REPORT_NAME = "verify.html"
MAX_POINTS_PER_PAIR = 3000


def _static(name: str) -> str:
    return resources.files("thermomap.report").joinpath("static").joinpath(name).read_text(encoding="utf-8")


def stretch_to_u8(
    image: npt.ArrayLike, low_pct: float = 1.0, high_pct: float = 99.0
) -> npt.NDArray[np.uint8]:
    """Robust contrast stretch of a 16-bit or float frame to 8 bits, for display only.

    Parameters
    ----------
    image
        (H, W) counts or kelvin (a colour image is converted to grey).
    low_pct, high_pct
        Percentiles of the finite pixels mapped to 0 and 255.
    """
    img = np.asarray(image)
    if img.ndim == 3:
        img = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
    if img.ndim != 2:
        raise ValueError(f"image must have shape (H, W) or (H, W, 3), got {img.shape}")
    values = img.astype(np.float64)
    finite = np.isfinite(values)
    if not finite.any():
        return np.zeros(img.shape, np.uint8)
    lo, hi = np.percentile(values[finite], [low_pct, high_pct])
    scale = 255.0 / (hi - lo) if hi > lo else 0.0
    out = np.clip((np.where(finite, values, lo) - lo) * scale, 0, 255)
    result: npt.NDArray[np.uint8] = np.rint(out).astype(np.uint8)
    return result


def pattern_picture(image: npt.ArrayLike, image_points_px: npt.ArrayLike | None) -> str:
    """The frame, stretched, with the detected pattern points drawn, as a ``data:image/png`` URI.

    Parameters
    ----------
    image
        (H, W) raw frame (16-bit counts, kelvin, or 8-bit).
    image_points_px
        (N, 2) detected ``(u, v)`` in detection order, or None.
    """
    bgr = cv2.cvtColor(stretch_to_u8(image), cv2.COLOR_GRAY2BGR)
    if image_points_px is not None:
        uv = np.asarray(image_points_px, dtype=np.float64).reshape(-1, 2)
        shift = 4  # sub-pixel drawing: coordinates in 1/16 px
        pts = np.rint(uv * (1 << shift)).astype(np.int32)
        if len(pts) > 1:
            cv2.polylines(bgr, [pts.reshape(-1, 1, 2)], False, (0, 200, 255), 1, cv2.LINE_AA, shift)
        for k, p in enumerate(pts):
            colour = (0, 0, 255) if k == 0 else (0, 255, 0)
            cv2.circle(bgr, (int(p[0]), int(p[1])), 3 << shift, colour, 1, cv2.LINE_AA, shift)
    ok, png = cv2.imencode(".png", bgr)
    if not ok:
        raise ValueError("could not encode the picture as PNG")
    return "data:image/png;base64," + base64.b64encode(png.tobytes()).decode("ascii")


def cloud_view(
    points_lidar: Sequence[npt.ArrayLike], max_points: int = MAX_POINTS_PER_PAIR
) -> dict[str, Any]:
    """The planes' points for the viewer: centred, evenly subsampled to at most ``max_points``.

    Parameters
    ----------
    points_lidar
        One (K, 3) array per plane, LiDAR frame, metres.
    max_points
        Largest number of points kept over all planes (every plane keeps its share).

    Returns
    -------
    ``{"points": [[x, y, z], ...] (mm-rounded metres, centred), "plane": [j, ...], "radius_m", "centre_m"}``
    """
    if max_points < 1:
        raise ValueError(f"max_points must be >= 1, got {max_points}")
    arrays = [np.asarray(p, dtype=np.float64).reshape(-1, 3) for p in points_lidar]
    total = sum(len(a) for a in arrays)
    if total == 0:
        return {"points": [], "plane": [], "radius_m": 1.0, "centre_m": [0.0, 0.0, 0.0]}
    keep = min(1.0, max_points / total)
    picked, labels = [], []
    for j, a in enumerate(arrays):
        n = min(len(a), math.floor(len(a) * keep))
        idx = np.linspace(0, len(a) - 1, n).round().astype(np.intp) if n else np.zeros(0, np.intp)
        picked.append(a[idx])
        labels.append(np.full(n, j, np.int64))
    P = np.concatenate(picked)
    centre = P.mean(axis=0) if len(P) else np.zeros(3)
    Q = np.round(P - centre, 3)
    radius = float(np.linalg.norm(Q, axis=1).max()) if len(Q) else 1.0
    return {
        "points": Q.tolist(),
        "plane": np.concatenate(labels).tolist(),
        "radius_m": radius,
        "centre_m": np.round(centre, 3).tolist(),
    }


def _fmt(value: float | None, scale: float = 1.0, digits: int = 2) -> str:
    if value is None or not math.isfinite(value):
        return "–"
    return f"{value * scale:.{digits}f}"


def _check_rows(c: PairCheck) -> list[tuple[str, str, bool]]:
    th_bad = set(c.flags)
    rows = [
        ("plane fit RMS (mm)", ", ".join(_fmt(v, 1000, 1) for v in c.plane_rms_m), "plane_rms" in th_bad),
        ("points per plane", ", ".join(str(v) for v in c.points), "few_points" in th_bad),
        ("rings per plane", ", ".join(str(v) for v in c.rings), "few_rings" in th_bad),
        ("pattern reprojection RMS (px)", _fmt(c.reprojection_rms_px, 1, 3), "reprojection" in th_bad),
        ("point-to-plane RMS, provisional (mm)", _fmt(c.calib_rms_m, 1000, 1), False),
        ("normal angle, provisional (°)", _fmt(c.calib_angle_deg, 1, 2), False),
        ("point-to-plane RMS, held out (mm)", _fmt(c.heldout_rms_m, 1000, 1), "outlier" in th_bad),
        ("normal angle, held out (°)", _fmt(c.heldout_angle_deg, 1, 2), "outlier" in th_bad),
        ("robust z-score", _fmt(c.z_score, 1, 1), "outlier" in th_bad),
        (
            "influence: rotation (°) / translation (mm)",
            f"{_fmt(c.loo_rotation_deg, 1, 3)} / {_fmt(c.loo_translation_m, 1000, 1)}",
            False,
        ),
        ("duplicate of", c.duplicate_of or "–", "duplicate" in th_bad),
    ]
    return rows


def _pair_section(c: PairCheck, picture: str | None) -> str:
    e = html.escape
    pid = e(c.pair_id, quote=True)
    classes = ["pair"] + (["flagged"] if c.flags else []) + (["rejected"] if c.status == "rejected" else [])
    rows = "\n".join(
        f'<tr class="{"bad" if bad else ""}"><th>{e(name)}</th><td>{e(value)}</td></tr>'
        for name, value, bad in _check_rows(c)
    )
    img = f'<img alt="thermal frame of {pid}" src="{picture}">' if picture else "<p>(no image)</p>"
    flags = e(", ".join(c.flags)) if c.flags else "none"
    return f"""<section class="{" ".join(classes)}" id="pair-{pid}" data-pair="{pid}">
<h2>{e(c.pair_id)} <small>status: <span class="status">{e(c.status)}</span></small>
 — flags: <span class="{"flags" if c.flags else "noflags"}">{flags}</span></h2>
<div class="views">
{img}
<canvas class="cloud" id="cloud-{pid}" title="drag to rotate, wheel to zoom"></canvas>
<table class="checks">{rows}</table>
</div>
<div class="review">
<input type="text" id="note-{pid}" placeholder="note" size="40">
<button type="button" data-pair="{pid}" data-decision="accept">accept</button>
<button type="button" data-pair="{pid}" data-decision="reject">reject</button>
<span class="state" id="state-{pid}"></span>
</div>
</section>"""


SERVE_TOKEN_SLOT = "THERMOMAP-SESSION-TOKEN-SLOT"
"""Where a served page carries the server's session token (the server puts it in)."""


def render_verify_html(
    dataset: Dataset,
    patterns: Sequence[dict[str, Any] | None],
    result: VerifyResult,
    *,
    serve: bool = False,
    max_points: int = MAX_POINTS_PER_PAIR,
) -> str:
    """The report page as a string.

    Parameters
    ----------
    dataset
        The dataset (images and plane points are read from it).
    patterns
        Per pair, its ``pattern_points`` mapping (or None).
    result
        The checks, in the dataset's pair order.
    serve
        Show the accept/reject controls (the page is served by ``thermomap verify --serve``).
    max_points
        Most plane points embedded per pair.
    """
    if len(result.checks) != len(dataset.pairs) or len(patterns) != len(dataset.pairs):
        raise ValueError(
            f"expected one check and one pattern per pair ({len(dataset.pairs)}), "
            f"got {len(result.checks)} and {len(patterns)}"
        )
    e = html.escape
    sections, pair_data = [], []
    for pair, pat, check in zip(dataset.pairs, patterns, result.checks, strict=True):
        picture = None
        image = cv2.imread(str(pair.raw_image), cv2.IMREAD_UNCHANGED)
        if image is None:
            logger.warning("pair %s: cannot read %s", pair.pair_id, pair.raw_image)
        else:
            picture = pattern_picture(image, (pat or {}).get("image_points_px"))
        sections.append(_pair_section(check, picture))
        pair_data.append({"pair_id": pair.pair_id, "cloud": cloud_view(pair.planes.points_lidar, max_points)})
    overview = "\n".join(
        f'<tr class="{"bad" if c.flags else ""}"><td><a href="#pair-{e(c.pair_id, quote=True)}">{e(c.pair_id)}</a>'
        f'</td><td data-status-of="{e(c.pair_id, quote=True)}">{e(c.status)}</td>'
        f"<td>{e(', '.join(c.flags) or '-')}</td></tr>"
        for c in result.checks
    )
    payload = {"serve": serve, "pairs": pair_data, **({"token": SERVE_TOKEN_SLOT} if serve else {})}
    payload_text = json.dumps(payload, separators=(",", ":")).replace("</", "<\\/")
    th = result.thresholds
    return f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8">
<title>thermomap verify: {e(dataset.root.name)}</title>
<style>{_static("verify.css")}</style>
</head><body>
<h1>thermomap verify: {e(str(dataset.root))}</h1>
<p class="summary">{e(result.summary())}</p>
<p>Thresholds: plane RMS &le; {th.max_plane_rms_m * 1000:.0f} mm, &ge; {th.min_points} points and
{th.min_rings} rings per plane, reprojection &le; {th.max_reprojection_px:g} px, outlier: robust z &gt;
{th.outlier_z:g} and held-out RMS &gt; {th.min_outlier_rms_m * 1000:.0f} mm or angle &gt;
{th.min_outlier_angle_deg:g}°, duplicate: planes within {th.duplicate_angle_deg:g}° and
{th.duplicate_distance_m * 1000:.0f} mm.</p>
<table class="overview"><tr><th>pair</th><th>status</th><th>flags</th></tr>
{overview}
</table>
<p id="decision-log" data-last=""></p>
{"".join(sections)}
<script type="application/json" id="verify-data">{payload_text}</script>
<script>{_static("verify.js")}</script>
</body></html>
"""


def write_verify_html(
    dataset: Dataset,
    patterns: Sequence[dict[str, Any] | None],
    result: VerifyResult,
    path: str | os.PathLike[str] | None = None,
) -> Path:
    """Write the static report (default ``<dataset>/verify.html``) atomically; return its path."""
    out = Path(path) if path is not None else dataset.root / REPORT_NAME
    atomic_write_text(out, render_verify_html(dataset, patterns, result))
    logger.info("wrote %s", out)
    return out
