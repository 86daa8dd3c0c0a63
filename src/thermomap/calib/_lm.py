"""The damped Gauss–Newton step the extrinsic solvers share (Levenberg–Marquardt with Marquardt's scaling)."""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from thermomap.errors import CalibrationError

Array = npt.NDArray[np.float64]


def damped_step(H: Array, g: Array, lam: float, what: str) -> Array | None:
    """Solve ``(H + λ diag(H)) δ = −g`` (diagonal floored at 1e-12 of its largest entry).

    Parameters
    ----------
    H, g
        (P, P) Gauss–Newton matrix and (P,) gradient.
    lam
        Damping λ.
    what
        The solver's name, for the error message.

    Returns
    -------
    numpy.ndarray or None
        (P,) step; ``None`` when the damped matrix is singular (the caller raises λ and retries).

    Raises
    ------
    CalibrationError
        When the step is not finite.
    """
    diag = np.diag(H)
    damping = lam * np.maximum(diag, 1e-12 * max(float(diag.max()), 1e-300))
    try:
        delta = np.asarray(-np.linalg.solve(H + np.diag(damping), g), dtype=np.float64)
    except np.linalg.LinAlgError:
        return None
    if not np.all(np.isfinite(delta)):
        raise CalibrationError(f"{what} produced a non-finite step")
    return delta
