"""The calibration of a thermal camera + LiDAR rig, in memory: what every stage after calibration takes.

A :class:`Calibration` holds the camera's intrinsics, the extrinsic ``T_cam_lidar`` (LiDAR points into the
camera's optical frame, ``p_cam = R @ p_lidar + t``, metres), its covariance, the LiDAR's per-laser range
offsets and where it came from. It is read from and written to ``calibration_file.yml`` (or
``thermal_intrinsics.yml``, without an extrinsic) by :meth:`Calibration.load` and :meth:`Calibration.save`,
and applies its own corrections: :meth:`Calibration.lidar_points` moves every point of a cloud along its ray
by its ring's range offset (the extrinsic holds for the corrected points), so no caller has to remember to.

>>> import numpy as np
>>> from thermomap.camera import Intrinsics
>>> from thermomap.geometry import Transform
>>> K = np.array([[500.0, 0, 320], [0, 500, 240], [0, 0, 1]])
>>> cal = Calibration(Intrinsics("pinhole", K, np.zeros(5), 640, 480), Transform.identity())
>>> cal.camera().width, cal.has_extrinsic
(640, True)
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path

import numpy as np
import numpy.typing as npt

from thermomap.calib import DatasetCalibration, StaticTransform
from thermomap.camera import CameraModel, Intrinsics, camera_from_intrinsics
from thermomap.errors import InputError
from thermomap.geometry import Transform
from thermomap.io.calibration_file import (
    CalibrationFile,
    RingRangeOffsets,
    read_calibration,
    write_calibration,
)
from thermomap.pipeline.lidar_corrections import CloudCorrection, RingOffsetCorrector, ring_offset_corrector
from thermomap.types import PointCloud

__all__ = ["Calibration", "CalibrationLike", "as_calibration"]

PathLike = str | os.PathLike[str]
FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True, eq=False)
class Calibration:
    """A camera (and LiDAR→camera) calibration.

    Attributes
    ----------
    intrinsics
        The thermal camera's model, matrix, distortion and image size.
    T_cam_lidar
        LiDAR → camera optical frame, metres; None for an intrinsics-only calibration.
    covariance
        (6, 6) covariance of ``(ωx, ωy, ωz, tx, ty, tz)`` (rad, m; ``R_true = exp(ω) R``), if known.
    ring_offsets
        The LiDAR's per-ring range offsets estimated with the extrinsic, if any.
    rms_px
        The intrinsic calibration's reprojection RMS, pixels, if known.
    provenance
        What the file records beside the numbers (``pairs``, ``dataset``, ``parentFrame``, σ, …): the
        file's extra keys, written back by :meth:`save`.
    date
        Calibration date as C ``asctime`` prints it; empty: now, when saved.
    source
        The file it was loaded from, if any (named in error messages).
    warnings
        What loading repaired (unit guessed, rotation re-orthonormalised), one line each.
    solution
        The extrinsic solve when computed in this process (residuals, leave-one-out, weakest direction);
        None when loaded from a file.
    """

    intrinsics: Intrinsics
    T_cam_lidar: Transform | None = None
    covariance: FloatArray | None = None
    ring_offsets: RingRangeOffsets | None = None
    rms_px: float | None = None
    provenance: Mapping[str, object] = field(default_factory=dict)
    date: str = ""
    source: Path | None = None
    warnings: tuple[str, ...] = ()
    solution: DatasetCalibration | None = None
    _sized_cameras: dict[tuple[int, int], CameraModel] = field(
        default_factory=dict, init=False, repr=False, compare=False
    )

    # -- files ---------------------------------------------------------------------------------------

    @classmethod
    def load(cls, path: PathLike) -> Calibration:
        """Read ``calibration_file.yml`` or ``thermal_intrinsics.yml`` (see :mod:`thermomap.io.calibration_file`).

        Raises
        ------
        InputError
            Missing, unreadable or malformed file.
        """
        p = Path(path)
        if not p.exists():
            raise InputError("no such calibration file", p)
        return cls.from_file(read_calibration(p), p)

    @classmethod
    def from_file(cls, contents: CalibrationFile, source: PathLike | None = None) -> Calibration:
        """The calibration a file's contents describe."""
        T = None if contents.T_cam_lidar is None else Transform.from_matrix(contents.T_cam_lidar)
        return cls(
            intrinsics=contents.intrinsics,
            T_cam_lidar=T,
            covariance=contents.covariance,
            ring_offsets=contents.ring_offsets,
            rms_px=contents.rms,
            provenance=dict(contents.extra),
            date=contents.date,
            source=None if source is None else Path(source),
            warnings=contents.warnings,
        )

    def to_file(self) -> CalibrationFile:
        """The file's contents (what :meth:`save` writes)."""
        return CalibrationFile(
            intrinsics=self.intrinsics,
            T_cam_lidar=None if self.T_cam_lidar is None else self.T_cam_lidar.matrix,
            date=self.date,
            rms=self.rms_px,
            covariance=self.covariance,
            extra=dict(self.provenance),
            ring_offsets=self.ring_offsets,
        )

    def save(self, path: PathLike) -> Path:
        """Write the calibration file (OpenCV FileStorage YAML in the seed's layout), atomically.

        Returns
        -------
        Path
            The file written.
        """
        p = Path(path)
        if p.is_dir():
            raise InputError("is a folder; give the calibration file's name (calibration_file.yml)", p)
        write_calibration(p, self.to_file())
        return p

    # -- what the stages use -------------------------------------------------------------------------

    @property
    def has_extrinsic(self) -> bool:
        return self.T_cam_lidar is not None

    def camera(self) -> CameraModel:
        """The camera model of :attr:`intrinsics` (pinhole or fisheye), built once."""
        return self._camera

    @cached_property
    def _camera(self) -> CameraModel:
        return camera_from_intrinsics(self.intrinsics)

    def camera_for(self, width: int, height: int) -> CameraModel:
        """The camera model for images of ``width`` × ``height`` pixels.

        A calibration without ``imageSize`` takes the images' size; one with another size is refused.

        Raises
        ------
        InputError
            The images' size differs from the calibration's.
        """
        intr = self.intrinsics
        if intr.width <= 0 or intr.height <= 0:
            if (width, height) not in self._sized_cameras:
                sized = Intrinsics(intr.model, intr.K, intr.dist, width, height)
                self._sized_cameras[width, height] = camera_from_intrinsics(sized)
            return self._sized_cameras[width, height]
        if (intr.width, intr.height) != (width, height):
            raise InputError(
                f"images are {width}x{height} but the calibration is for {intr.width}x{intr.height}",
                self.source,
            )
        return self.camera()

    def extrinsic(self, needed_for: str = "this stage") -> Transform:
        """``T_cam_lidar``, or an :class:`InputError` saying that ``needed_for`` needs one."""
        if self.T_cam_lidar is None:
            raise InputError(
                f"has no extrinsicRotTrans (a thermal_intrinsics.yml? {needed_for} needs calibration_file.yml)",
                self.source,
            )
        return self.T_cam_lidar

    @cached_property
    def _corrector(self) -> CloudCorrection:
        return ring_offset_corrector(self.ring_offsets, self.source)

    @property
    def ring_offsets_applied(self) -> int:
        """How many rings carry a range offset that :meth:`lidar_points` applies."""
        corrector = self._corrector
        return corrector.num_applied if isinstance(corrector, RingOffsetCorrector) else 0

    def lidar_points(self, cloud: PointCloud, name: PathLike | None = None) -> PointCloud:
        """The cloud as the extrinsic expects it: every point moved along its ray by its ring's offset.

        Without ring offsets the cloud itself is returned (no cost). ``name`` (the cloud's file or bag)
        is named in errors.

        Raises
        ------
        InputError
            The cloud's rings are unknown (a ``ring`` field that does not index the offsets, or points off
            every laser elevation).
        """
        return self._corrector(cloud, name)

    def static_transform(self, parent: str | None = None, child: str | None = None) -> StaticTransform:
        """The camera's pose in the LiDAR frame for a tf publisher (frames default to the recording's)."""
        parent = parent or str(self.provenance.get("parentFrame") or "velodyne")
        child = child or str(self.provenance.get("childFrame") or "thermal_camera")
        return StaticTransform.from_calibration(self.extrinsic("a static transform"), parent, child)

    def summary_lines(self) -> list[str]:
        """Human-readable lines: the transform, its σ, the residual (when solved here), the offsets."""
        if self.solution is not None:
            return self.solution.summary_lines()
        lines = [f"{self.intrinsics.model} {self.intrinsics.width}x{self.intrinsics.height}"]
        if self.T_cam_lidar is not None:
            t_mm = 1000.0 * self.T_cam_lidar.t
            angle = math.degrees(self.T_cam_lidar.rotation_angle_to(Transform.identity()))
            lines.append(
                f"T_cam_lidar: rotation {angle:.3f}°, t ({t_mm[0]:.1f}, {t_mm[1]:.1f}, {t_mm[2]:.1f}) mm"
            )
        return lines


CalibrationLike = Calibration | PathLike
"""A :class:`Calibration`, or the path of a calibration file to load."""


def as_calibration(calibration: CalibrationLike) -> Calibration:
    """``calibration`` itself, or the calibration loaded from that file."""
    return calibration if isinstance(calibration, Calibration) else Calibration.load(calibration)
