"""What the ``reflection_removal`` node does with each image, without ROS.

:class:`ReflectionStream` feeds one radiometric frame at a time to the library's streaming remover
(:mod:`thermomap.reflection`) and returns the corrected frame in the input's own encoding, stamp and
frame id, plus the reflection mask:

- with a ``marked_plate`` target, each frame is registered by the plate's markers
  (:class:`thermomap.reflection.ReflectionPipeline`: find the markers, warp into the plate's
  reference view, remove, warp the fill back); frames whose markers are not all found are rejected
  (``None``), as ``thermomap reflections`` does;
- without a target (a static camera), the remover works on the frames as they are: the image is
  its own reference view.

mono16 results are ``rint(kelvin / kelvin_per_count)`` clipped to 0…65535 (the same counts as the
PNGs of ``thermomap reflections``); 32FC1 results are float32 kelvin. The mask is mono8, 255 where
the remover replaced the pixel.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from thermomap.camera import CameraModel
from thermomap.errors import InputError
from thermomap.reflection import ReflectionPipeline, Remover, make_remover
from thermomap.reflection.pipeline import Method
from thermomap.targets import MarkedPlateTarget
from thermomap.types import ThermalFrame

__all__ = ["ReflectionStream", "RemovalParams", "RemovedFrame", "encode_like"]

logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class RemovalParams:
    """Remover settings (ROS parameters of the same names; ``None`` keeps the library's default).

    Attributes
    ----------
    method
        ``envelope`` (lower temporal envelope, the library's default) or ``paper`` (the seed's two
        weighted moving averages, Appendix B §4.2).
    w_fast, w_slow
        ``paper``: weights of the newest frame in ``I_avg1`` (0.3) and ``I_avg2`` (0.1).
    threshold_k
        Mask threshold, kelvin (``paper``: 0.15; ``envelope``: 5 × ``netd_k``).
    window
        ``envelope``: frames the envelope spans (24).
    netd_k
        ``envelope``: noise of one frame, kelvin.
    """

    method: Method = "envelope"
    w_fast: float | None = None
    w_slow: float | None = None
    threshold_k: float | None = None
    window: int | None = None
    netd_k: float = 0.03

    def make_remover(self) -> Remover:
        """The remover these settings describe.

        Raises
        ------
        ValueError
            Unknown method or out-of-range values.
        """
        return make_remover(
            self.method,
            w_fast=self.w_fast,
            w_slow=self.w_slow,
            threshold_k=self.threshold_k,
            window=self.window,
            netd_k=self.netd_k,
        )


@dataclass(frozen=True)
class RemovedFrame:
    """One corrected image.

    Attributes
    ----------
    corrected
        The input frame's encoding, stamp and frame id with the reflections replaced.
    mask
        mono8 (H, W), 255 where the pixel was replaced, 0 elsewhere; same stamp and frame id.
    corrected_k
        (H, W) float32 kelvin before encoding.
    """

    corrected: ThermalFrame
    mask: ThermalFrame
    corrected_k: npt.NDArray[np.float32]


def encode_like(frame: ThermalFrame, temperature_k: npt.ArrayLike) -> ThermalFrame:
    """A frame with ``frame``'s encoding, stamp, frame id and scale holding ``temperature_k``.

    Parameters
    ----------
    frame
        The radiometric input frame (mono16 or 32FC1).
    temperature_k
        (H, W) kelvin of the frame's size.

    Returns
    -------
    ThermalFrame
        mono16: ``rint(kelvin / kelvin_per_count)`` clipped to 0…65535 as uint16; 32FC1: float32 kelvin.

    Raises
    ------
    ValueError
        ``temperature_k`` not of the frame's (H, W) shape.
    InputError
        A frame that is not radiometric.
    """
    kelvin = np.asarray(temperature_k)
    if kelvin.shape != frame.image.shape[:2] or kelvin.ndim != 2:
        raise ValueError(f"temperature_k must have shape {frame.image.shape[:2]}, got {kelvin.shape}")
    if frame.encoding == "mono16":
        counts = np.rint(kelvin / frame.kelvin_per_count)
        image: npt.NDArray[np.generic] = np.clip(counts, 0, 65535).astype(np.uint16)
    elif frame.encoding == "32FC1":
        image = kelvin.astype(np.float32)
    else:
        raise InputError(f"frames must be radiometric (mono16 or 32FC1), got {frame.encoding}")
    return ThermalFrame(image, frame.encoding, frame.stamp_ns, frame.frame_id, frame.kelvin_per_count)


class ReflectionStream:
    """Stateful reflection removal of an image stream (one camera, frames in order).

    Parameters
    ----------
    target
        The marked plate whose markers register the frames, or ``None`` for a static camera.
    params
        Remover settings.
    camera
        Camera model for distortion-aware registration (with a target); ``None``: distortion-free.

    Attributes
    ----------
    frames
        Frames corrected so far.
    rejected
        Frames rejected (markers not all found).
    """

    def __init__(
        self,
        target: MarkedPlateTarget | None,
        params: RemovalParams | None = None,
        camera: CameraModel | None = None,
    ) -> None:
        self.params = params or RemovalParams()
        self.remover = self.params.make_remover()
        self.target = target
        self.camera = camera
        self.pipeline = (
            ReflectionPipeline(target, self.remover, camera=camera) if target is not None else None
        )
        self.frames = 0
        self._shape: tuple[int, ...] | None = None

    @property
    def rejected(self) -> int:
        return 0 if self.pipeline is None else self.pipeline.rejected

    @property
    def warmup_frames(self) -> int:
        """Frames the remover needs before its background is settled."""
        return int(self.remover.warmup_frames)

    def warm_up(self, width: int | None = None, height: int | None = None) -> float:
        """Run throwaway copies of the remover (and the marker pipeline) on synthetic frames.

        Compiles the numba kernels (removal, back-warp, marker search and tracking) before the first
        real frame, which would otherwise wait seconds for them on a cold cache. The stream's own
        remover, pipeline and counters are not touched.

        Parameters
        ----------
        width, height
            Frame size, pixels; default the camera's, else 640×480 (the kernels do not depend on it).

        Returns
        -------
        float
            Seconds it took (wall clock).
        """
        start = time.perf_counter()
        if width is None or height is None:
            width, height = (640, 480) if self.camera is None else (self.camera.width, self.camera.height)
        frames = _warm_up_frames(self.target, int(width), int(height))
        remover = self.params.make_remover()
        if self.target is None:
            for image_k in frames:
                remover.update(image_k)
        else:
            pipeline = ReflectionPipeline(self.target, remover, camera=self.camera)
            for image_k in frames:
                pipeline.process(image_k)  # markers not found: None (logged), not raised
            logger.debug("warm-up: %d of %d synthetic frames registered", pipeline.frames, len(frames))
        return time.perf_counter() - start

    def process(self, frame: ThermalFrame) -> RemovedFrame | None:
        """Correct the next frame; ``None`` when it is rejected (its markers are not all found).

        Parameters
        ----------
        frame
            mono16 counts or 32FC1 kelvin, (H, W), the same size as the first frame.

        Raises
        ------
        InputError
            A frame that is not radiometric.
        ValueError
            A frame of another size than the first.
        """
        if not frame.is_radiometric:
            raise InputError(f"frames must be radiometric (mono16 or 32FC1), got {frame.encoding}")
        if self._shape is not None and frame.image.shape != self._shape:
            raise ValueError(f"frames must all have shape {self._shape}, got {frame.image.shape}")
        self._shape = frame.image.shape
        temperature_k = frame.temperature_k()
        if self.pipeline is None:
            step = self.remover.update(temperature_k)
            corrected_k, mask = step.corrected_k, step.mask
        else:
            result = self.pipeline.process(temperature_k)
            if result is None:
                return None
            corrected_k, mask = result.corrected_k, result.mask
        self.frames += 1
        mask_frame = ThermalFrame(
            mask.astype(np.uint8) * np.uint8(255), "mono8", frame.stamp_ns, frame.frame_id
        )
        return RemovedFrame(encode_like(frame, corrected_k), mask_frame, np.asarray(corrected_k, np.float32))


def _warm_up_frames(
    target: MarkedPlateTarget | None, width: int, height: int
) -> list[npt.NDArray[np.float32]]:
    """Three (height, width) kelvin frames: a 300 K scene, then with a 20 K warm disc moving across.

    With a target, the scene is the plate (its painted parts 20 K warmer, or colder for cold markers)
    drawn upright over the middle of the frame, so that its markers are found, then tracked.
    """
    v, u = np.mgrid[0:height, 0:width].astype(np.float32)
    scene = np.full((height, width), 300.0, dtype=np.float32)
    if target is not None:
        w_m, h_m = target.plate_size_m
        scale_px = 0.7 * min(width / w_m, height / h_m)
        x_m = (u - width / 2) / scale_px + w_m / 2
        y_m = (v - height / 2) / scale_px + h_m / 2
        on = (x_m >= 0) & (x_m <= w_m) & (y_m >= 0) & (y_m <= h_m)
        painted = np.zeros(scene.shape, dtype=bool)
        painted[on] = target.painted_mask(np.column_stack([x_m[on], y_m[on]]))
        scene += np.where(painted, 20.0 if target.polarity == "hot" else -20.0, 0.0).astype(np.float32)
    frames = [scene]
    for k in (1, 2):
        disc = (u - width * (0.4 + 0.1 * k)) ** 2 + (v - height / 2) ** 2 < (0.05 * height) ** 2
        frames.append(scene + np.float32(20.0) * disc.astype(np.float32))
    return frames
