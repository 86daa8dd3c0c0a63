"""Reflection removal frame by frame: find the markers, register, remove, warp back.

:class:`ReflectionPipeline` is the streaming object a ROS node or the CLI feeds one temperature
image at a time. Each frame is registered into the plate's reference view (by its markers, or by a
homography the caller gives, e.g. from the plate's pose in a 3D model, see :func:`homography_from_pose`),
the remover corrects it there, and the correction is warped back into the frame: pixels the mask
does not touch keep their exact input values, so outside the reflections nothing is resampled.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import Literal, Protocol

import cv2
import numpy as np
import numpy.typing as npt

from thermomap.camera import CameraModel
from thermomap.limits import check_count, check_number
from thermomap.reflection._kernels import back_warp, mask_tiles
from thermomap.reflection.markers import MarkerNotFoundError, MarkerTracker, check_image_k
from thermomap.reflection.refine import Alignment, TextureAligner
from thermomap.reflection.registration import FrameRegistration, PlateView, check_homography
from thermomap.reflection.remover import (
    POLARITIES,
    AverageRemover,
    EnvelopeRemover,
    ReflectionPolarity,
    RemovalStep,
)
from thermomap.targets import MarkedPlateTarget

__all__ = [
    "CorrectedFrame",
    "Method",
    "ReflectionPipeline",
    "Remover",
    "homography_from_pose",
    "make_remover",
]

logger = logging.getLogger(__name__)

Array = npt.NDArray[np.float64]
ImageF = npt.NDArray[np.float32]
Method = Literal["paper", "envelope"]
_TILE_PX = 4  # reference-view tiles that tell the back-warp which frame blocks to visit


class Remover(Protocol):
    """A streaming remover on registered frames (see :mod:`thermomap.reflection.remover`)."""

    @property
    def warmup_frames(self) -> int: ...

    def update(self, image_k: npt.ArrayLike) -> RemovalStep: ...

    def reset(self) -> None: ...


MAX_THRESHOLD_K = 100.0  # a reflection mask threshold beyond 100 K would find nothing
MAX_WINDOW_FRAMES = 10_000
MAX_EDGE_PX = 100.0
MAX_TOLERANCE_PX = 20


def make_remover(
    method: Method = "envelope",
    *,
    w_fast: float | None = None,
    w_slow: float | None = None,
    threshold_k: float | None = None,
    window: int | None = None,
    netd_k: float = 0.03,
    edge_px: float | None = None,
    tolerance_px: int | None = None,
    polarity: ReflectionPolarity = "warm",
) -> Remover:
    """A remover by name with its defaults; unset parameters keep the defaults.

    ``edge_px`` is the registration tolerance at edges (reference pixels, default 0.5) and
    ``tolerance_px`` the envelope's spatial tolerance (default 2 reference pixels; raise it to the
    frame-to-frame registration error when that is worse). ``polarity`` (envelope only): ``warm``,
    ``cold`` or ``both`` reflections (:class:`~thermomap.reflection.remover.EnvelopeRemover`).

    Raises
    ------
    ValueError
        A setting outside its range (weights in (0, 1], ``threshold_k`` in (0, 100] K, ``window`` 2…10000
        frames, ``edge_px`` in [0, 100] px, ``tolerance_px`` 0 … 20 px; NaN and infinity refused), an
        unknown method or polarity.
    """
    edge = (
        0.5
        if edge_px is None
        else check_number("edge_px", edge_px, 0.0, MAX_EDGE_PX, lo_open=False, unit="px")
    )
    for name, weight in (("w_fast", w_fast), ("w_slow", w_slow)):
        if weight is not None:
            check_number(name, weight, 0.0, 1.0)
    if threshold_k is not None:
        check_number("threshold_k", threshold_k, 0.0, MAX_THRESHOLD_K, unit="K")
    if window is not None:
        check_count("window", window, 2, MAX_WINDOW_FRAMES)
    if tolerance_px is not None:
        check_count("tolerance_px", tolerance_px, 0, MAX_TOLERANCE_PX)
    if polarity not in POLARITIES:
        raise ValueError(f"polarity must be one of {', '.join(POLARITIES)}, got {polarity!r}")
    if method == "paper":
        kw: dict[str, float] = {"edge_px": edge}
        if w_fast is not None:
            kw["w_fast"] = w_fast
        if w_slow is not None:
            kw["w_slow"] = w_slow
        if threshold_k is not None:
            kw["threshold_k"] = threshold_k
        return AverageRemover(**kw)
    if method == "envelope":
        return EnvelopeRemover(
            window=24 if window is None else window,
            netd_k=netd_k,
            threshold_k=threshold_k,
            edge_px=edge,
            tolerance_px=2 if tolerance_px is None else int(tolerance_px),
            polarity=polarity,
        )
    raise ValueError(f"method must be 'paper' or 'envelope', got {method!r}")


def homography_from_pose(T_cam_plate: npt.ArrayLike) -> Array:
    """(3, 3) homography from plate metres to normalised camera coordinates for a plate pose.

    A plate point ``(x, y, 0)`` maps to ``R[:, 0]·x + R[:, 1]·y + t`` in the camera frame, so the
    homography is ``[r1 r2 t]`` (divide by its third row to get ``(X/Z, Y/Z)``).
    """
    T = np.asarray(T_cam_plate, dtype=np.float64)
    if T.shape != (4, 4):
        raise ValueError(f"T_cam_plate must have shape (4, 4), got {T.shape}")
    H = np.column_stack([T[:3, 0], T[:3, 1], T[:3, 3]])
    return check_homography(H, "homography of T_cam_plate")


@dataclass(frozen=True)
class CorrectedFrame:
    """One corrected frame.

    Attributes
    ----------
    corrected_k
        (H, W) float32 kelvin in the frame's own view: the input except where the mask is set.
    mask
        (H, W) bool reflection mask in the frame's view.
    step
        The remover's output in the reference view.
    H_img_plate
        (3, 3) homography used (plate metres to image coordinates: pixels without a camera,
        normalised undistorted coordinates with one).
    """

    corrected_k: ImageF
    mask: npt.NDArray[np.bool_]
    step: RemovalStep
    H_img_plate: Array


class ReflectionPipeline:
    """Stateful reflection removal for a sequence of frames of one marked plate.

    Parameters
    ----------
    target
        The marked plate (marker layout, diameter, polarity, shapes).
    remover
        A streaming remover; default the envelope method (:func:`make_remover`).
    camera
        Camera model of the frames: with it, registration follows the lens distortion exactly;
        without it the frames are treated as distortion-free.
    m_per_px
        Reference view pixel size on the plate, metres; ``None``: the plate's scale in the first frame.
    aligner
        Refines homographies given to :meth:`process` (e.g. by the 3D model) by the plate's own
        texture (:class:`~thermomap.reflection.refine.TextureAligner`); marker registration never uses it.

    Attributes
    ----------
    alignment
        The aligner's result for the last frame (None without an aligner or with markers).
    """

    def __init__(
        self,
        target: MarkedPlateTarget,
        remover: Remover | None = None,
        *,
        camera: CameraModel | None = None,
        m_per_px: float | None = None,
        aligner: TextureAligner | None = None,
    ) -> None:
        self.target = target
        self.aligner = aligner
        self.alignment: Alignment | None = None
        self.remover: Remover = remover if remover is not None else make_remover()
        self.camera = camera
        self.m_per_px = m_per_px
        self.tracker = MarkerTracker(target)
        self.registration: FrameRegistration | None = None
        self.frames = 0
        self.rejected = 0
        self._tiles: npt.NDArray[np.uint8] | None = None

    def _registration(self, shape: tuple[int, int], H_px: Array) -> FrameRegistration:
        if self.registration is None:
            m_per_px = self.m_per_px
            if m_per_px is None:
                c = np.asarray(self.target.plate_size_m) / 2
                J = _jacobian(H_px, c)
                m_per_px = float(1.0 / np.sqrt(abs(np.linalg.det(J))))
            view = PlateView.for_target(self.target, m_per_px)
            self.registration = FrameRegistration(view, shape[1], shape[0], self.camera)
        return self.registration

    def homography(self, image_k: ImageF) -> tuple[Array, Array]:
        """Markers → (homography in pixels, homography in the registration's image coordinates)."""
        found = self.tracker.find(image_k)
        if self.camera is None:
            return found.H_img_plate, found.H_img_plate
        reg = self._registration(image_k.shape, found.H_img_plate)
        xy = reg.to_image_coords(found.centres_px)
        H, _ = cv2.findHomography(np.asarray(self.target.markers_m, dtype=np.float64), xy, 0)
        if H is None:
            raise MarkerNotFoundError("the marker centres give no homography")
        return found.H_img_plate, check_homography(H)

    def process(
        self, image_k: npt.ArrayLike, H_img_plate: npt.ArrayLike | None = None
    ) -> CorrectedFrame | None:
        """Correct the next frame; ``None`` when its markers are not all found (frame rejected).

        Parameters
        ----------
        image_k
            (H, W) apparent temperature, kelvin.
        H_img_plate
            Optional registration from elsewhere (e.g. :func:`homography_from_pose` of the plate pose
            in a 3D model): plate metres to image coordinates (normalised when there is a camera).
            The markers are not needed then, but the first frame must then come with ``m_per_px``.
            With an ``aligner`` it is refined first (the result's ``H_img_plate`` is the refined one).
        """
        image = check_image_k(image_k)
        if H_img_plate is None:
            try:
                H_px, H = self.homography(image)
            except MarkerNotFoundError as err:
                self.rejected += 1
                logger.info("frame %d rejected: %s", self.frames, err)
                return None
        else:
            H = check_homography(H_img_plate)
            if self.registration is None and self.m_per_px is None:
                raise ValueError("registering by a given homography needs m_per_px for the reference view")
            H_px = H
        reg = self._registration(image.shape, H_px)
        ref, _valid = reg.to_reference(image, H)
        if H_img_plate is not None and self.aligner is not None:
            self.alignment = self.aligner.align(ref)
            if self.alignment.ok and self.alignment.shift_px > 0:
                A = reg.view.A_plate_ref
                H = check_homography(H @ A @ self.alignment.W_ref @ np.linalg.inv(A))
                ref, _valid = reg.to_reference(image, H)
        step = self.remover.update(ref)
        self.frames += 1
        return self._back(image, reg, H, step)

    def _back(self, image: ImageF, reg: FrameRegistration, H: Array, step: RemovalStep) -> CorrectedFrame:
        corrected = image.copy()
        mask = np.zeros(image.shape, dtype=bool)
        rows, cols = step.mask.shape
        if self._tiles is None or self._tiles.shape != (-(-rows // _TILE_PX), -(-cols // _TILE_PX)):
            self._tiles = np.empty((-(-rows // _TILE_PX), -(-cols // _TILE_PX)), dtype=np.uint8)
        if mask_tiles(step.mask, _TILE_PX, self._tiles):
            H_ref_img = np.linalg.inv(reg.H_img_ref(H))
            back_warp(
                reg.image_coords,
                H_ref_img,
                step.mask,
                step.background_k,
                self._tiles,
                _TILE_PX,
                corrected,
                mask,
            )
        return CorrectedFrame(corrected, mask, step, H)


def _jacobian(H: Array, xy: Array) -> Array:
    p = H @ np.array([xy[0], xy[1], 1.0])
    w = p[2]
    return np.asarray((H[:2, :2] * w - np.outer(p[:2], H[2, :2])) / w**2, dtype=np.float64)
