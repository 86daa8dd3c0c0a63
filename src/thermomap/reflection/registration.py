"""Register thermal frames of a plate into one fixed reference view of it, and back.

The reference view is the plate itself, sampled on a regular grid: reference pixel ``(u, v)`` (centre
of the pixel) shows plate point ``((u + 0.5)·m_per_px, (v + 0.5)·m_per_px)`` metres. A frame is tied to
it by a homography ``H_img_plate`` from plate metres to image coordinates. Those image coordinates are
raw pixels when no camera is given (the lens is assumed free of distortion), or undistorted normalised
coordinates ``(X/Z, Y/Z)`` when a camera model is given; then warping goes through the distortion
exactly (OpenCV's ``initUndistortRectifyMap`` with the homography as its "rectification"), which a
plain homography on a distorted image cannot do.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
import numpy.typing as npt

from thermomap.camera import CameraModel
from thermomap.targets import MarkedPlateTarget

__all__ = ["FrameRegistration", "PlateView", "check_homography"]

Array = npt.NDArray[np.float64]
ImageF = npt.NDArray[np.float32]


def check_homography(H: npt.ArrayLike, name: str = "H") -> Array:
    """Return a finite, invertible (3, 3) homography scaled to ``H[2, 2] = 1`` (or as is if 0)."""
    M = np.asarray(H, dtype=np.float64)
    if M.shape != (3, 3):
        raise ValueError(f"{name} must have shape (3, 3), got {M.shape}")
    if not np.isfinite(M).all() or abs(np.linalg.det(M)) < 1e-300:
        raise ValueError(f"{name} must be finite and invertible")
    return M / M[2, 2] if M[2, 2] != 0 else M


@dataclass(frozen=True)
class PlateView:
    """The reference view: the plate sampled every ``m_per_px`` metres.

    Attributes
    ----------
    plate_size_m
        ``(width, height)`` of the plate, metres.
    m_per_px
        Reference pixel size on the plate, metres.
    """

    plate_size_m: tuple[float, float]
    m_per_px: float

    def __post_init__(self) -> None:
        if not (np.isfinite(self.m_per_px) and self.m_per_px > 0):
            raise ValueError(f"m_per_px must be positive, got {self.m_per_px}")
        if min(self.plate_size_m) < 4 * self.m_per_px:
            raise ValueError(f"m_per_px {self.m_per_px} is too coarse for a plate of {self.plate_size_m} m")

    @classmethod
    def for_target(cls, target: MarkedPlateTarget, m_per_px: float) -> PlateView:
        return cls(target.plate_size_m, float(m_per_px))

    @property
    def shape(self) -> tuple[int, int]:
        """``(rows, cols)`` of reference images."""
        w, h = self.plate_size_m
        return round(h / self.m_per_px), round(w / self.m_per_px)

    @property
    def A_plate_ref(self) -> Array:
        """(3, 3) affine map from reference pixels to plate metres."""
        s = self.m_per_px
        return np.array([[s, 0.0, 0.5 * s], [0.0, s, 0.5 * s], [0.0, 0.0, 1.0]])

    def plate_points_m(self) -> Array:
        """(rows·cols, 2) plate coordinates of the reference pixel centres, metres, row-major."""
        rows, cols = self.shape
        u, v = np.meshgrid(np.arange(cols), np.arange(rows))
        return np.asarray((np.column_stack([u.ravel(), v.ravel()]) + 0.5) * self.m_per_px, dtype=np.float64)


def _inverse_maps(camera: CameraModel | None, width: int, height: int) -> npt.NDArray[np.float32]:
    """(H, W, 2) float32 image coordinates of every pixel: pixels, or normalised undistorted."""
    u, v = np.meshgrid(np.arange(width, dtype=np.float64), np.arange(height, dtype=np.float64))
    uv = np.column_stack([u.ravel(), v.ravel()])
    if camera is not None:
        rays = camera.unproject(uv)
        with np.errstate(divide="ignore", invalid="ignore"):
            uv = rays[:, :2] / rays[:, 2:3]
        uv[~np.isfinite(uv)] = 1e6
    return np.asarray(uv.reshape(height, width, 2), dtype=np.float32)


class FrameRegistration:
    """Warps between frames of one camera and the plate's reference view.

    Parameters
    ----------
    view
        The reference view.
    width, height
        Frame size, pixels.
    camera
        Camera model: homographies then map plate metres to normalised undistorted coordinates and
        warping honours the distortion; ``None``: they map to raw pixels (no distortion).
    """

    def __init__(self, view: PlateView, width: int, height: int, camera: CameraModel | None = None) -> None:
        if width < 8 or height < 8:
            raise ValueError(f"frame size must be at least 8×8, got {width}×{height}")
        if camera is not None and (camera.width, camera.height) != (width, height):
            raise ValueError(f"camera is {camera.width}×{camera.height} but frames are {width}×{height}")
        self.view = view
        self.width, self.height = int(width), int(height)
        self.camera = camera
        self._coords = _inverse_maps(camera, self.width, self.height)
        if camera is not None:
            intr = camera.intrinsics
            self._K = np.asarray(intr.K, dtype=np.float64)
            self._dist = np.asarray(intr.dist, dtype=np.float64)
            self._fisheye = intr.model == "fisheye"

    # ----------------------------------------------------------------- coordinates
    def to_image_coords(self, uv_px: npt.ArrayLike) -> Array:
        """(N, 2) pixels → the homography's image coordinates (normalised if there is a camera)."""
        uv = np.asarray(uv_px, dtype=np.float64).reshape(-1, 2)
        if self.camera is None:
            return uv
        rays = self.camera.unproject(uv)
        return rays[:, :2] / rays[:, 2:3]

    def H_img_ref(self, H_img_plate: npt.ArrayLike) -> Array:
        """(3, 3) homography from reference pixels to image coordinates."""
        return check_homography(H_img_plate, "H_img_plate") @ self.view.A_plate_ref

    # ----------------------------------------------------------------- warping
    def to_reference(
        self, image: npt.ArrayLike, H_img_plate: npt.ArrayLike
    ) -> tuple[ImageF, npt.NDArray[np.bool_]]:
        """Warp a frame into the reference view (bilinear).

        Returns
        -------
        image_ref
            (rows, cols) float32 reference image; NaN where the plate is outside the frame.
        valid
            (rows, cols) bool, True where the frame covers the reference pixel.
        """
        src = np.ascontiguousarray(image, dtype=np.float32)
        if src.shape != (self.height, self.width):
            raise ValueError(f"image must have shape {(self.height, self.width)}, got {src.shape}")
        H = self.H_img_ref(H_img_plate)
        rows, cols = self.view.shape
        if self.camera is None:
            out = cv2.warpPerspective(
                src,
                H,
                (cols, rows),
                flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
                borderMode=cv2.BORDER_CONSTANT,
                borderValue=float("nan"),
            )
        else:
            R = np.linalg.inv(H)  # OpenCV maps reference pixel p to inv(newK·R)·p = H·p
            if self._fisheye:
                m1, m2 = cv2.fisheye.initUndistortRectifyMap(
                    self._K, self._dist[:4], R, np.eye(3), (cols, rows), cv2.CV_32FC1
                )
            else:
                m1, m2 = cv2.initUndistortRectifyMap(
                    self._K, self._dist, R, np.eye(3), (cols, rows), cv2.CV_32FC1
                )
            out = cv2.remap(
                src, m1, m2, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=float("nan")
            )
        image_ref = np.asarray(out, dtype=np.float32)
        return image_ref, np.isfinite(image_ref)

    def footprint(self, H_img_plate: npt.ArrayLike, margin_px: int = 2) -> tuple[slice, slice]:
        """Row and column slices of the frame that hold the plate (plus a margin)."""
        H = self.H_img_ref(H_img_plate)
        rows, cols = self.view.shape
        edge_u = np.concatenate([np.arange(cols), np.full(rows, cols - 1), np.arange(cols), np.zeros(rows)])
        edge_v = np.concatenate([np.zeros(cols), np.arange(rows), np.full(cols, rows - 1), np.arange(rows)])
        p = np.column_stack([edge_u, edge_v, np.ones_like(edge_u)]) @ H.T
        xy = p[:, :2] / p[:, 2:3]
        if self.camera is None:
            uv = xy
        else:
            uv, _ = self.camera.project(np.column_stack([xy, np.ones(len(xy))]))
        uv = uv[np.isfinite(uv).all(axis=1)]
        if len(uv) == 0:
            return slice(0, 0), slice(0, 0)
        u0 = int(np.clip(np.floor(uv[:, 0].min()) - margin_px, 0, self.width))
        u1 = int(np.clip(np.ceil(uv[:, 0].max()) + margin_px + 1, 0, self.width))
        v0 = int(np.clip(np.floor(uv[:, 1].min()) - margin_px, 0, self.height))
        v1 = int(np.clip(np.ceil(uv[:, 1].max()) + margin_px + 1, 0, self.height))
        return slice(v0, v1), slice(u0, u1)

    def from_reference(
        self, image_ref: npt.ArrayLike, H_img_plate: npt.ArrayLike, *, nearest: bool = False
    ) -> tuple[ImageF, tuple[slice, slice]]:
        """Warp a reference image back into the frame, over the plate's footprint only.

        Returns
        -------
        patch
            float32 image over ``rows × cols`` of the footprint (channels kept); NaN outside the plate.
        footprint
            ``(rows, cols)`` slices of the frame the patch covers.
        """
        ref = np.ascontiguousarray(image_ref, dtype=np.float32)
        if ref.shape[:2] != self.view.shape or ref.ndim not in (2, 3):
            raise ValueError(f"image_ref must have shape {self.view.shape} (+ channels), got {ref.shape}")
        rs, cs = self.footprint(H_img_plate)
        coords = self._coords[rs, cs]
        if coords.size == 0:
            return np.empty((0, 0), dtype=np.float32), (rs, cs)
        H_ref_img = np.linalg.inv(self.H_img_ref(H_img_plate))
        ref_uv = cv2.perspectiveTransform(coords, H_ref_img)
        flags = cv2.INTER_NEAREST if nearest else cv2.INTER_LINEAR
        patch = cv2.remap(ref, ref_uv, None, flags, borderMode=cv2.BORDER_CONSTANT, borderValue=float("nan"))
        return np.asarray(patch, dtype=np.float32), (rs, cs)
