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
        self._coords_planar = np.ascontiguousarray(np.moveaxis(self._coords, 2, 0))
        if camera is not None:
            intr = camera.intrinsics
            self._K = np.asarray(intr.K, dtype=np.float64)
            self._dist = np.asarray(intr.dist, dtype=np.float64)
            self._fisheye = intr.model == "fisheye"

    # ----------------------------------------------------------------- coordinates
    @property
    def image_coords(self) -> npt.NDArray[np.float32]:
        """(2, height, width) float32 image coordinates ``x``, ``y`` of every pixel (normalised with a
        camera), planar for vectorised loops."""
        return self._coords_planar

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

    def footprint(
        self,
        H_img_plate: npt.ArrayLike,
        margin_px: int = 2,
        roi: tuple[int, int, int, int] | None = None,
    ) -> tuple[slice, slice]:
        """Row and column slices of the frame that hold the plate (plus a margin).

        ``roi = (row0, row1, col0, col1)`` (half-open, reference pixels) limits it to that part of the
        reference view.
        """
        rows, cols = self.view.shape
        box = np.array([(0, rows, 0, cols) if roi is None else roi], dtype=np.intp)
        v0, v1, u0, u1 = (int(x) for x in self.footprints(H_img_plate, box, margin_px)[0])
        return slice(v0, v1), slice(u0, u1)

    def footprints(
        self, H_img_plate: npt.ArrayLike, rois: npt.ArrayLike, margin_px: int = 2
    ) -> npt.NDArray[np.intp]:
        """Frame rectangles ``(row0, row1, col0, col1)`` (K, 4) holding reference rectangles (K, 4).

        Each reference rectangle ``(row0, row1, col0, col1)`` is half-open in reference pixels; its
        image is bounded through its corners (no camera: edges stay straight) or 8 samples per edge
        (the lens bends them), grown by ``margin_px`` and clipped to the frame (empty: ``row0 == row1``).
        """
        boxes = np.asarray(rois, dtype=np.float64).reshape(-1, 4)
        H = self.H_img_ref(H_img_plate)
        t = np.linspace(0.0, 1.0, 2 if self.camera is None else 8)
        r0, r1 = boxes[:, 0:1], boxes[:, 1:2] - 1
        c0, c1 = boxes[:, 2:3], boxes[:, 3:4] - 1
        along_u = c0 + (c1 - c0) * t  # (K, S)
        along_v = r0 + (r1 - r0) * t
        ones = np.ones_like(along_u)
        edge_u = np.concatenate([along_u, along_u, c0 * ones, c1 * ones], axis=1)
        edge_v = np.concatenate([r0 * ones, r1 * ones, along_v, along_v], axis=1)
        p = np.stack([edge_u, edge_v, np.ones_like(edge_u)], axis=-1) @ H.T  # (K, 4S, 3)
        with np.errstate(divide="ignore", invalid="ignore"):
            xy = p[..., :2] / p[..., 2:3]
        if self.camera is not None:
            flat = xy.reshape(-1, 2)
            uv_flat, _ = self.camera.project(np.column_stack([flat, np.ones(len(flat))]))
            xy = uv_flat.reshape(xy.shape)
        finite = np.isfinite(xy).all(axis=-1)
        u = np.where(finite, xy[..., 0], np.nan)
        v = np.where(finite, xy[..., 1], np.nan)
        out = np.zeros((len(boxes), 4), dtype=np.intp)
        ok = finite.any(axis=1)
        if ok.any():
            with np.errstate(invalid="ignore"):
                out[ok, 0] = np.clip(np.floor(np.nanmin(v[ok], axis=1)) - margin_px, 0, self.height)
                out[ok, 1] = np.clip(np.ceil(np.nanmax(v[ok], axis=1)) + margin_px + 1, 0, self.height)
                out[ok, 2] = np.clip(np.floor(np.nanmin(u[ok], axis=1)) - margin_px, 0, self.width)
                out[ok, 3] = np.clip(np.ceil(np.nanmax(u[ok], axis=1)) + margin_px + 1, 0, self.width)
        return out

    def from_reference(
        self,
        image_ref: npt.ArrayLike,
        H_img_plate: npt.ArrayLike,
        *,
        nearest: bool = False,
        origin_rc: tuple[int, int] = (0, 0),
    ) -> tuple[ImageF, tuple[slice, slice]]:
        """Warp a reference image (or a part of it) back into the frame, over its footprint only.

        Parameters
        ----------
        image_ref
            (rows, cols) or (rows, cols, channels) reference image, or a part of it whose top-left
            pixel is reference pixel ``origin_rc`` = (row, col).
        H_img_plate
            Plate metres to image coordinates.
        nearest
            Nearest-neighbour instead of bilinear sampling.

        Returns
        -------
        patch
            float32 image over ``rows × cols`` of the footprint (channels kept); NaN outside the part.
        footprint
            ``(rows, cols)`` slices of the frame the patch covers.
        """
        ref = np.ascontiguousarray(image_ref, dtype=np.float32)
        rows, cols = self.view.shape
        r0, c0 = int(origin_rc[0]), int(origin_rc[1])
        if (
            ref.ndim not in (2, 3)
            or r0 < 0
            or c0 < 0
            or r0 + ref.shape[0] > rows
            or c0 + ref.shape[1] > cols
            or min(ref.shape[:2]) < 1
        ):
            raise ValueError(
                f"image_ref must fit the reference view {self.view.shape} (+ channels) at {origin_rc}, "
                f"got shape {ref.shape}"
            )
        roi = (r0, r0 + ref.shape[0], c0, c0 + ref.shape[1])
        rs, cs = self.footprint(H_img_plate, roi=roi)
        coords = self._coords[rs, cs]
        if coords.size == 0:
            return np.empty((0, 0), dtype=np.float32), (rs, cs)
        shift = np.array([[1.0, 0.0, -c0], [0.0, 1.0, -r0], [0.0, 0.0, 1.0]])
        H_part_img = shift @ np.linalg.inv(self.H_img_ref(H_img_plate))
        ref_uv = cv2.perspectiveTransform(coords, H_part_img)
        flags = cv2.INTER_NEAREST if nearest else cv2.INTER_LINEAR
        patch = cv2.remap(ref, ref_uv, None, flags, borderMode=cv2.BORDER_CONSTANT, borderValue=float("nan"))
        return np.asarray(patch, dtype=np.float32), (rs, cs)
