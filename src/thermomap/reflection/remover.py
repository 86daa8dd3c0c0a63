"""Streaming reflection removers working on registered frames (the plate's reference view).

Both removers are small stateful objects: :meth:`update` takes one registered frame (kelvin, NaN where
the frame does not cover the plate) and returns the corrected frame and the reflection mask, so a ROS
node can call them per message.

:class:`AverageRemover` is the paper's method (Appendix B Section 4.2, equation 10)::

    I_avg1(t) = w_fast·I(t) + (1 − w_fast)·I_avg1(t − 1)            fast average, includes I(t)
    mask(t)   = |I(t) − I_avg1(t)| > threshold_k                      reflection mask
    I_avg2(t) = w_slow·I(t) + (1 − w_slow)·I_avg2(t − 1)  where not mask(t)
              = I_avg2(t − 1)                                        where mask(t)   (keeps the background)
    I_res(t)  = I_avg2(t) where mask(t), else I(t)

:class:`EnvelopeRemover` uses the physics instead: on a reflector a warm reflection only ever adds
signal, so the background of a pixel is the lower envelope of its values over the last ``window``
frames (corrected for the bias of a minimum of noisy samples); a pixel is reflective where it exceeds
that envelope by more than ``threshold_k`` (a multiple of the camera's NETD).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import cv2
import numpy as np
import numpy.typing as npt

from thermomap.reflection._kernels import average_update, envelope_decide, envelope_finish, envelope_stats

__all__ = [
    "POLARITIES",
    "AverageRemover",
    "EnvelopeRemover",
    "ReflectionPolarity",
    "RemovalStep",
    "edge_threshold",
    "expected_min_normal",
]

ImageF = npt.NDArray[np.float32]
ReflectionPolarity = Literal["warm", "cold", "both"]
POLARITIES: tuple[ReflectionPolarity, ...] = ("warm", "cold", "both")
Mask = npt.NDArray[np.bool_]


@dataclass(frozen=True)
class RemovalStep:
    """One corrected frame in the reference view.

    Attributes
    ----------
    corrected_k
        (rows, cols) float32 kelvin: the background where the mask is set, the input elsewhere.
    mask
        (rows, cols) bool reflection mask.
    background_k
        (rows, cols) float32 kelvin: the remover's background estimate (``I_avg2`` or the envelope).
    """

    corrected_k: ImageF
    mask: Mask
    background_k: ImageF


def _check_frame(image_k: npt.ArrayLike, shape: tuple[int, int] | None) -> ImageF:
    image = np.ascontiguousarray(image_k, dtype=np.float32)
    if image.ndim != 2:
        raise ValueError(f"image_k must be a (rows, cols) reference image, got shape {image.shape}")
    if shape is not None and image.shape != shape:
        raise ValueError(f"image_k must have shape {shape} like the first frame, got {image.shape}")
    return image


def edge_threshold(background_k: ImageF, threshold_k: float, edge_px: float) -> ImageF:
    """Per-pixel mask threshold: ``threshold_k + edge_px · (|∂I/∂u| + |∂I/∂v|)`` of the background.

    Registration and resampling move a sharp edge by a fraction of a pixel from frame to frame, which
    changes the value there by the gradient times that shift; ``edge_px`` is that tolerance (reference
    pixels), so edges of the surface's own pattern are not taken for reflections.
    """
    if edge_px <= 0:
        return np.full(background_k.shape, threshold_k, dtype=np.float32)
    filled = np.nan_to_num(
        background_k, nan=float(np.nanmedian(background_k)) if np.isfinite(background_k).any() else 0.0
    )
    gu = cv2.Sobel(filled, cv2.CV_32F, 1, 0, ksize=3, scale=0.125)
    gv = cv2.Sobel(filled, cv2.CV_32F, 0, 1, ksize=3, scale=0.125)
    return np.asarray(threshold_k + edge_px * (np.abs(gu) + np.abs(gv)), dtype=np.float32)


def _check_weight(value: float, name: str) -> float:
    if not (0.0 < value <= 1.0):
        raise ValueError(f"{name} must be in (0, 1], got {value}")
    return float(value)


class AverageRemover:
    """The paper's two weighted moving averages.

    Parameters
    ----------
    w_fast
        Weight of the newest frame in ``I_avg1``. Larger: the mask follows the reflection closely but
        a reflection that lingers on a pixel for about ``1/w_fast`` frames is absorbed into ``I_avg1``
        and drops out of the mask (its middle reappears); smaller: a longer wake of masked pixels
        behind a moving reflection (which is harmless: they show ``I_avg2``).
    w_slow
        Weight of the newest frame in ``I_avg2``. Smaller: a smoother fill with less noise but more
        latency; the fill needs about ``1/w_slow`` reflection-free frames to settle (warm-up) and
        blurs anything that moves in the reference view (registration error) over as many frames.
    threshold_k
        Mask threshold on ``|I − I_avg1|``, kelvin. Lower: catches the faint edges of a reflection
        (which otherwise leak into ``I_avg2``) but flags noise; keep it above ~4 NETD.
    edge_px
        Registration tolerance, reference pixels: the threshold grows by ``edge_px`` times the local
        gradient of ``I_avg2`` (:func:`edge_threshold`). Not in the paper (``0`` gives its exact rule);
        without it the surface's own sharp edges are masked and blurred.
    """

    def __init__(
        self, w_fast: float = 0.3, w_slow: float = 0.1, threshold_k: float = 0.15, edge_px: float = 0.5
    ) -> None:
        self.w_fast = _check_weight(w_fast, "w_fast")
        self.w_slow = _check_weight(w_slow, "w_slow")
        if not threshold_k > 0:
            raise ValueError(f"threshold_k must be positive, got {threshold_k}")
        self.threshold_k = float(threshold_k)
        self.edge_px = float(edge_px)
        self.reset()

    def reset(self) -> None:
        self._avg1: ImageF | None = None
        self._avg2: ImageF | None = None
        self._threshold: ImageF | None = None
        self.frames = 0

    @property
    def warmup_frames(self) -> int:
        """Frames until ``I_avg2`` holds 90 % weight of frames after the first (≈ ln 0.1 / ln(1 − w_slow))."""
        return 1 if self.w_slow >= 1 else math.ceil(math.log(0.1) / math.log(1 - self.w_slow))

    def update(self, image_k: npt.ArrayLike) -> RemovalStep:
        """Take the next registered frame (kelvin, NaN where not seen); return the corrected frame.

        The returned arrays are new (the remover keeps its own state buffers).
        """
        image = _check_frame(image_k, None if self._avg1 is None else self._avg1.shape)
        if self._avg1 is None or self._avg2 is None or self._threshold is None:
            self._avg1 = image.copy()
            self._avg2 = image.copy()
            self._threshold = np.empty_like(image)
            self.frames = 1
            return RemovalStep(image.copy(), np.zeros(image.shape, dtype=bool), self._avg2.copy())
        corrected = np.empty_like(image)
        mask = np.empty(image.shape, dtype=bool)
        average_update(
            image,
            self._avg1,
            self._avg2,
            self.w_fast,
            self.w_slow,
            self.threshold_k,
            self.edge_px,
            self._threshold,
            corrected,
            mask,
        )
        self.frames += 1
        return RemovalStep(corrected, mask, self._avg2.copy())


def expected_min_normal(n: int) -> float:
    """E[min of n standard normal samples] (Blom's approximation; exact for n = 1, 2)."""
    if n < 1:
        raise ValueError(f"n must be at least 1, got {n}")
    if n == 1:
        return 0.0
    if n == 2:
        return -1.0 / math.sqrt(math.pi)
    from scipy.stats import norm

    return float(norm.ppf((1 - 0.375) / (n + 0.25)))


class EnvelopeRemover:
    """Temporal envelope per registered pixel, with a noise-calibrated, registration-tolerant mask.

    Over the last ``window`` frames each pixel has a lower envelope ``L`` (its minimum) and an upper
    one ``U`` (its maximum), both corrected for the bias of an extreme of ``window`` noisy samples. A
    warm reflection only adds signal on a reflector, so its background is ``L`` and the pixel is
    reflective where it is above it (``polarity="warm"``, the default). A cold one (a cold window or
    sky mirrored in the metal) only takes signal away: background ``U``, reflective where below
    (``polarity="cold"``). With ``polarity="both"`` the background of a pixel is whichever envelope it
    spent most of the window near (``U`` where its exponential mean ``M`` over about ``window`` frames
    has ``U − M < M − L``): then every reflection, warm or cold, must cover a pixel for less than
    half the window (warm alone: less than the whole window).

    The mask is registration-tolerant: a pixel is masked where it passes its envelope by the
    threshold *and* lies within ``tolerance_px + 1`` pixels of one that passes the envelope's extreme
    over the square of radius ``tolerance_px`` around it (the largest ``L`` nearby for warm, the
    smallest ``U`` for cold). A texture edge that registration moves from frame to frame stays within
    what its own neighbourhood showed, while a reflection, an additive blob, passes the background all
    around; its faint rim is then taken back by the first test. On top, the threshold grows with the
    envelope's gradient (``edge_px``).

    Parameters
    ----------
    window
        Frames the envelopes span. It must exceed the number of frames a reflection lingers on one
        pixel (its width over its speed on the plate); longer: more robust, a little larger bias
        and slower to follow a real temperature change of the surface (latency ``window`` frames).
    netd_k
        Noise (NETD) of one frame, kelvin: the envelopes are moved inwards by the expected extreme of
        ``window`` noisy samples so that they are unbiased.
    threshold_k
        Excess over the envelope that marks a pixel as reflective, kelvin (default 5 NETD).
    edge_px
        Registration tolerance, reference pixels: the threshold grows by ``edge_px`` times the local
        gradient of the envelope (:func:`edge_threshold`).
    tolerance_px
        Radius (reference pixels, integer 0 … 20) of the square over which the envelope's extreme
        is taken: the registration error from frame to frame tolerated on the surface's texture.
    polarity
        ``warm``, ``cold`` or ``both``: which reflections to remove.
    """

    def __init__(
        self,
        window: int = 24,
        netd_k: float = 0.03,
        threshold_k: float | None = None,
        edge_px: float = 0.5,
        tolerance_px: int = 2,
        polarity: ReflectionPolarity = "warm",
        grow_px: int | None = None,
    ) -> None:
        if window < 2:
            raise ValueError(f"window must be at least 2 frames, got {window}")
        if not netd_k >= 0:
            raise ValueError(f"netd_k must be non-negative, got {netd_k}")
        if not (isinstance(tolerance_px, int) and 0 <= tolerance_px <= 20):
            raise ValueError(f"tolerance_px must be an integer 0 … 20, got {tolerance_px!r}")
        if polarity not in POLARITIES:
            raise ValueError(f"polarity must be one of {', '.join(POLARITIES)}, got {polarity!r}")
        self.window = int(window)
        self.netd_k = float(netd_k)
        self.threshold_k = 5 * self.netd_k if threshold_k is None else float(threshold_k)
        if not self.threshold_k > 0:
            raise ValueError(f"threshold_k must be positive, got {self.threshold_k}")
        self.edge_px = float(edge_px)
        self.tolerance_px = int(tolerance_px)
        self.polarity: ReflectionPolarity = polarity
        self.grow_px = self.tolerance_px if grow_px is None else int(grow_px)
        self._bias = np.array([expected_min_normal(n) for n in range(1, self.window + 1)]) * self.netd_k
        self.reset()

    def reset(self) -> None:
        self._low: ImageF | None = None
        self._high: ImageF | None = None
        self._low_prefix: ImageF | None = None
        self._high_prefix: ImageF | None = None
        self._mean: ImageF | None = None
        self._scratch: ImageF | None = None
        self.frames = 0

    @property
    def warmup_frames(self) -> int:
        """Frames until the envelope spans its full window."""
        return self.window

    def update(self, image_k: npt.ArrayLike) -> RemovalStep:
        """Take the next registered frame (kelvin, NaN where not seen); return the corrected frame.

        The returned arrays are new (the remover keeps its own state buffers).
        """
        image = _check_frame(image_k, None if self._low is None else self._low.shape[1:])
        if (
            self._low is None
            or self._high is None
            or self._low_prefix is None
            or self._high_prefix is None
            or self._mean is None
            or self._scratch is None
        ):
            self._low = np.full((self.window, *image.shape), np.nan, dtype=np.float32)
            self._high = np.full((self.window, *image.shape), np.nan, dtype=np.float32)
            self._low_prefix = np.empty(image.shape, dtype=np.float32)
            self._high_prefix = np.empty(image.shape, dtype=np.float32)
            self._mean = np.full(image.shape, np.nan, dtype=np.float32)
            self._scratch = np.zeros(
                (6, *image.shape), dtype=np.float32
            )  # unused planes stay 0 (not denormal)
        n = min(self.frames + 1, self.window)
        background = np.empty_like(image)
        corrected = np.empty_like(image)
        mask = np.empty(image.shape, dtype=bool)
        scratch = self._scratch
        envelope_stats(
            image,
            self._low,
            self._low_prefix,
            self._high,
            self._high_prefix,
            self.frames % self.window,
            self._mean,
            2.0 / (self.window + 1),
            float(self._bias[n - 1]),
            self.threshold_k,
            self.edge_px,
            POLARITIES.index(self.polarity),
            scratch,
        )
        r = self.tolerance_px
        if r > 0:  # the envelopes' extremes over the tolerance square (OpenCV: SIMD, in place)
            square = np.ones((2 * r + 1, 2 * r + 1), np.uint8)
            if self.polarity != "cold":
                cv2.dilate(scratch[4], square, dst=scratch[4], borderType=cv2.BORDER_REPLICATE)
            if self.polarity != "warm":
                cv2.erode(scratch[5], square, dst=scratch[5], borderType=cv2.BORDER_REPLICATE)
        sure = np.empty(image.shape, dtype=np.uint8)
        envelope_decide(
            image,
            scratch[0],
            scratch[1],
            scratch[2],
            scratch[3],
            scratch[4],
            scratch[5],
            self._mean,
            POLARITIES.index(self.polarity),
            1.0,
            background,
            mask,
            sure,
        )
        g = self.grow_px
        near = sure if g <= 0 else cv2.dilate(sure, np.ones((2 * g + 1, 2 * g + 1), np.uint8))
        envelope_finish(image, background, near, mask, corrected)
        self.frames += 1
        return RemovalStep(corrected, mask, background)
