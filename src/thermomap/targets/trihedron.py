"""The heated calibration trihedron: three mutually orthogonal square faces meeting at a concave corner.

Trihedron frame (``docs/targets.md``): origin at the inner corner, axes ``X, Y, Z`` along the three
edges. Face 0 spans ``(X, Y)``, face 1 ``(Y, Z)``, face 2 ``(Z, X)``; a face's pattern has its
columns along the face's first axis and its rows along the second, so face point ``(a, b)``
is ``a·first + b·second``. Each face's normal ``first × second`` (``+Z``, ``+X``, ``+Y``) points
out of the concave side, towards the sensors.

Handedness note: seen from the sensors, a plate's ``x → y`` turns clockwise (``z`` points away
from the viewer), while a trihedron face's ``first → second`` turns counter-clockwise (its
normal points at the viewer): the same grid appears mirrored between the two, which matters
for ordering detections of a chiral (asymmetric) grid.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np
import numpy.typing as npt

from thermomap.targets.patterns import CircleGridPattern, positive

__all__ = ["FACE_AXES", "TrihedronTarget"]

# (first, second) axis index of each face.
FACE_AXES: tuple[tuple[int, int], ...] = ((0, 1), (1, 2), (2, 0))
_FIT_TOL_M = 1e-9


def _check_face(face: int) -> int:
    if isinstance(face, bool) or not isinstance(face, (int, np.integer)) or not 0 <= face <= 2:
        raise ValueError(f"face must be 0, 1 or 2, got {face!r}")
    return int(face)


@dataclass(frozen=True)
class TrihedronTarget:
    """Three square faces of side ``face_size_m``, each carrying the same circle grid.

    Attributes
    ----------
    face_size_m
        Side of each square face, metres.
    pattern
        The circle grid in face coordinates (first, second axis); circles lie wholly on the face.
    """

    type: ClassVar[str] = "trihedron"

    face_size_m: float
    pattern: CircleGridPattern

    def __post_init__(self) -> None:
        size = positive(self.face_size_m, "face_size_m")
        object.__setattr__(self, "face_size_m", size)
        if not isinstance(self.pattern, CircleGridPattern):
            raise ValueError(f"a trihedron needs a CircleGridPattern, got {type(self.pattern).__name__}")
        x_min, y_min, x_max, y_max = self.pattern.extent_m()
        if min(x_min, y_min) < -_FIT_TOL_M or max(x_max, y_max) > size + _FIT_TOL_M:
            raise ValueError(
                f"the circle grid (circles included) spans {x_min:.4g}..{x_max:.4g} m x "
                f"{y_min:.4g}..{y_max:.4g} m and does not fit on the {size:.4g} m face"
            )

    def face_transform(self, face: int) -> npt.NDArray[np.float64]:
        """(4, 4) ``T_trihedron_face``: maps face-pattern coordinates ``(a, b, c)`` into the trihedron frame.

        The face-pattern frame has ``x`` along the face's first axis, ``y`` along its second and
        ``z`` along the normal towards the sensors; its origin is the trihedron's corner.
        """
        first, second = FACE_AXES[_check_face(face)]
        T = np.eye(4)
        T[:3, :3] = 0.0
        T[first, 0] = 1.0
        T[second, 1] = 1.0
        T[:3, 2] = np.cross(T[:3, 0], T[:3, 1])
        return T

    def _to_trihedron(self, face: int, points_face: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
        R = self.face_transform(face)[:3, :3]
        return np.asarray(points_face @ R.T, dtype=np.float64)

    def face_object_points(self, face: int) -> npt.NDArray[np.float64]:
        """(N, 3) circle centres of ``face`` in the trihedron frame, metres, in OpenCV's detection order."""
        return self._to_trihedron(face, self.pattern.object_points())

    def face_corner_points(self, face: int) -> npt.NDArray[np.float64]:
        """(4, 3) corners of ``face`` in the trihedron frame, metres.

        Order: the inner corner, the end of the first edge, the far corner, the end of the second edge.
        """
        s = self.face_size_m
        square = np.array([[0.0, 0.0, 0.0], [s, 0.0, 0.0], [s, s, 0.0], [0.0, s, 0.0]])
        return self._to_trihedron(face, square)

    def face_plane(self, face: int) -> tuple[npt.NDArray[np.float64], float]:
        """``face``'s plane in Hesse form ``n · p = d`` in the trihedron frame.

        Returns
        -------
        normal
            (3,) unit normal pointing out of the concave side (towards the sensors).
        distance
            ``d`` in metres; 0, since every face contains the trihedron's origin.
        """
        return self.face_transform(face)[:3, 2].copy(), 0.0
