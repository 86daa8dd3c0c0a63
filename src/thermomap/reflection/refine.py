"""Refine a registration by the plate's own thermal texture (ECC image alignment, no markers).

Registration by the 3D model (:mod:`thermomap.reflection.lidar`) is a few pixels off and its error
changes from scan to scan, which the envelope takes for reflections at the plate's sharp tape edges.
:class:`TextureAligner` removes that error: the first frame warped into the reference view becomes a
fixed template, and every later frame (warped with its LiDAR homography) is aligned to it by
``cv2.findTransformECCWithMask`` with a homography motion model started from the identity, i.e. from
the LiDAR registration. All frames then agree with the first one (the reference view keeps the first
frame's LiDAR offset, which does not matter for the removal: what matters is that every frame maps
the plate the same way).

A moving warm reflection breaks ECC's brightness constancy and, being the image's strongest edge, would
otherwise pull the alignment along with it. Two guards:

1. **clip**: both images are clipped at the plate texture's upper level (the median of the pixels
   above the template's Otsu threshold, plus 3 MAD and ``clip_margin_k``), so a reflection hotter than
   the tape has no more contrast than a tape edge, and the whole tape pattern outweighs it; and at its
   lower level likewise (the same rule on the negated values), for a cold reflection;
2. **residual mask**: before each pass, pixels that are warmer than everything within ``search_px``
   in the other image (``a > dilate(b) + residual_k``), or colder (``a < erode(b) − residual_k``),
   both ways (the reflection in the frame and the one in the template), are left out, grown by 3 px. The first pass tolerates the LiDAR error
   (``search_px``), the next ones 2 px.

A pass that does not converge or moves a plate corner by more than ``max_shift_px`` leaves the LiDAR
registration as it is (counted in :attr:`TextureAligner.failures`).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import cv2
import numpy as np
import numpy.typing as npt

__all__ = ["Alignment", "TextureAligner"]

logger = logging.getLogger(__name__)

Array = npt.NDArray[np.float64]
ImageF = npt.NDArray[np.float32]
_GROW = np.ones((7, 7), dtype=np.uint8)  # 3 px around masked pixels and the plate's border


@dataclass(frozen=True)
class Alignment:
    """The result of one :meth:`TextureAligner.align`.

    Attributes
    ----------
    W_ref
        (3, 3) homography in reference pixels: the input warped by it (``input(W·x)``) matches the
        template at ``x``; the identity for the template frame or a failed alignment.
    ok
        False when the alignment failed and ``W_ref`` is the identity.
    correlation
        ECC correlation coefficient of the last pass (1 for the template frame, NaN on failure).
    shift_px
        Largest displacement of a reference-view corner by ``W_ref``, reference pixels.
    """

    W_ref: Array
    ok: bool
    correlation: float
    shift_px: float


def check_reference_image(image_ref: npt.ArrayLike, shape: tuple[int, int] | None) -> ImageF:
    """A (rows, cols) float32 reference image (NaN where not seen), of ``shape`` when given."""
    image = np.asarray(image_ref, dtype=np.float32)
    if image.ndim != 2 or min(image.shape) < 16:
        raise ValueError(
            f"image_ref must be a (rows, cols) reference image of at least 16×16, got {image.shape}"
        )
    if shape is not None and image.shape != shape:
        raise ValueError(f"image_ref must have shape {shape} like the template, got {image.shape}")
    return image


def texture_clip_k(values_k: npt.ArrayLike, margin_k: float = 0.5) -> float:
    """Upper level of a two-level texture (kelvin): median + 3 MAD of the pixels above Otsu's threshold.

    Parameters
    ----------
    values_k
        (N,) finite pixel values of the plate, kelvin.
    margin_k
        Added to the level, kelvin.
    """
    v = np.asarray(values_k, dtype=np.float64).ravel()
    if v.size < 2 or not np.isfinite(v).all():
        raise ValueError(f"values_k must be (N,) finite values with N >= 2, got {v.shape}")
    counts, edges = np.histogram(v, bins=256)
    centres = 0.5 * (edges[:-1] + edges[1:])
    w0 = np.cumsum(counts)[:-1].astype(np.float64)
    w1 = v.size - w0
    s0 = np.cumsum(counts * centres)[:-1]
    with np.errstate(divide="ignore", invalid="ignore"):
        between = w0 * w1 * (s0 / w0 - (s0[-1] + counts[-1] * centres[-1] - s0) / w1) ** 2
    threshold = edges[1 + int(np.nanargmax(np.where((w0 > 0) & (w1 > 0), between, np.nan)))]
    upper = v[v >= threshold] if (v >= threshold).any() else v
    median = float(np.median(upper))
    mad = 1.4826 * float(np.median(np.abs(upper - median)))
    return median + 3.0 * mad + float(margin_k)


class TextureAligner:
    """Streaming ECC refinement of frames already roughly registered into the reference view.

    Parameters
    ----------
    search_px
        Registration error the first pass tolerates when it masks reflections, reference pixels
        (the LiDAR's error: 1-8 px on the simulator).
    iterations
        ECC iterations of each pass (one entry per pass; the later passes mask with 2 px).
    residual_k
        Excess over the other image's local maximum that marks a pixel as a reflection, kelvin.
    clip_margin_k
        Margin of the clip level over the texture's upper level, kelvin.
    max_shift_px
        A result moving a reference corner by more than this is taken as a failure.
    min_valid
        Fewest fraction of the template's pixels a frame must share with it to be aligned.
    """

    def __init__(
        self,
        *,
        search_px: int = 10,
        iterations: tuple[int, ...] = (3, 3),
        residual_k: float = 1.0,
        clip_margin_k: float = 0.5,
        max_shift_px: float = 25.0,
        min_valid: float = 0.3,
    ) -> None:
        if search_px < 1:
            raise ValueError(f"search_px must be at least 1, got {search_px}")
        if not iterations or min(iterations) < 1:
            raise ValueError(f"iterations must be one or more positive counts, got {iterations}")
        if not residual_k > 0 or not max_shift_px > 0 or not 0 < min_valid <= 1:
            raise ValueError(
                f"residual_k and max_shift_px must be positive and min_valid in (0, 1], got "
                f"{residual_k}, {max_shift_px}, {min_valid}"
            )
        self.search_px = int(search_px)
        self.iterations = tuple(int(n) for n in iterations)
        self.residual_k = float(residual_k)
        self.clip_margin_k = float(clip_margin_k)
        self.max_shift_px = float(max_shift_px)
        self.min_valid = float(min_valid)
        self.reset()

    def reset(self) -> None:
        """Forget the template: the next frame becomes it."""
        self._template: ImageF | None = None
        self._template_valid: npt.NDArray[np.bool_] | None = None
        self.clip_k = float("nan")
        self.floor_k = float("nan")
        self._offset_k = 0.0
        self.frames = 0
        self.failures = 0

    @property
    def template_k(self) -> ImageF | None:
        """(rows, cols) float32 clipped template, kelvin relative to its median (which also fills its
        invalid pixels), or None."""
        return self._template

    def _prepare(self, image: ImageF) -> tuple[ImageF, npt.NDArray[np.bool_]]:
        valid = np.isfinite(image)
        inner = cv2.erode(valid.astype(np.uint8), _GROW) > 0
        if not inner.any():
            return np.zeros_like(image), inner
        fill = float(np.median(image[inner]))
        if not np.isfinite(self.clip_k):
            self.clip_k = texture_clip_k(image[inner], self.clip_margin_k)
            # and the lower level (a cold reflection is clipped there): the upper one of -image
            self.floor_k = -texture_clip_k(-image[inner], self.clip_margin_k)
            self._offset_k = fill
        # Relative to a fixed offset: ECC's float32 sums on ~300 K values lose the 20 K texture.
        out = np.clip(np.where(valid, image, fill), self.floor_k, self.clip_k) - self._offset_k
        return np.asarray(out, dtype=np.float32), inner

    def _unexplained(self, a: ImageF, b: ImageF, radius_px: int) -> npt.NDArray[np.bool_]:
        """Pixels of ``a`` warmer than everything within ``radius_px`` in ``b``, or colder."""
        kernel = np.ones((2 * radius_px + 1, 2 * radius_px + 1), dtype=np.uint8)
        r = np.float32(self.residual_k)
        return np.asarray((a > cv2.dilate(b, kernel) + r) | (a < cv2.erode(b, kernel) - r), dtype=np.bool_)

    def align(self, image_ref: npt.ArrayLike) -> Alignment:
        """Align the next registered frame to the template (the first frame becomes the template).

        Parameters
        ----------
        image_ref
            (rows, cols) kelvin in the reference view, NaN where the frame does not cover the plate.

        Returns
        -------
        Alignment
            The correcting homography in reference pixels (identity on failure, logged at INFO).
        """
        image = check_reference_image(image_ref, None if self._template is None else self._template.shape)
        self.frames += 1
        if self._template is None or self._template_valid is None:
            self._template, self._template_valid = self._prepare(image)
            return Alignment(np.eye(3), True, 1.0, 0.0)
        inp, inp_valid = self._prepare(image)
        rows, cols = image.shape
        if (inp_valid & self._template_valid).mean() < self.min_valid * self._template_valid.mean():
            return self._failed("the frame shares too little of the plate with the template")
        W = np.eye(3, dtype=np.float32)
        correlation = float("nan")
        inp_mask = inp_valid.astype(np.uint8)
        for k, iters in enumerate(self.iterations):
            radius = self.search_px if k == 0 else 2
            warped = np.asarray(
                cv2.warpPerspective(
                    inp,
                    W,
                    (cols, rows),
                    flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
                    borderMode=cv2.BORDER_REPLICATE,
                ),
                dtype=np.float32,
            )
            template = self._template
            bad = self._unexplained(warped, template, radius) | self._unexplained(template, warped, radius)
            bad = cv2.dilate(bad.astype(np.uint8), _GROW) > 0
            template_mask = (self._template_valid & ~bad).astype(np.uint8)
            criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, iters, 1e-5)
            try:
                correlation, found = cv2.findTransformECCWithMask(
                    template, inp, template_mask, inp_mask, W, cv2.MOTION_HOMOGRAPHY, criteria, 5
                )
            except cv2.error as err:
                return self._failed(f"ECC did not converge ({str(err).strip().splitlines()[-1][:80]})")
            W = np.asarray(found, dtype=np.float32)
        W_ref = np.asarray(W, dtype=np.float64)
        W_ref /= W_ref[2, 2]
        corners = np.array([[0.0, 0.0, 1.0], [cols - 1, 0, 1], [cols - 1, rows - 1, 1], [0, rows - 1, 1]])
        moved = corners @ W_ref.T
        with np.errstate(divide="ignore", invalid="ignore"):
            shift = float(np.max(np.linalg.norm(moved[:, :2] / moved[:, 2:3] - corners[:, :2], axis=1)))
        if not np.isfinite(shift) or shift > self.max_shift_px:
            return self._failed(f"the alignment moves a corner by {shift:.1f} px (> {self.max_shift_px})")
        return Alignment(W_ref, True, float(correlation), shift)

    def _failed(self, why: str) -> Alignment:
        self.failures += 1
        logger.info("frame %d not refined: %s", self.frames - 1, why)
        return Alignment(np.eye(3), False, float("nan"), 0.0)
