"""Leave-one-out (jackknife): the spread of the extrinsic solution when each calibration pair in turn is
left out, and the pairs without which the problem is degenerate."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from thermomap.calib.extrinsic import ExtrinsicResult, refine_extrinsic
from thermomap.calib.problem import ExtrinsicProblem, Observations
from thermomap.calib.uncertainty import translation_covariance
from thermomap.errors import DegenerateError
from thermomap.geometry import Transform

__all__ = ["LeaveOneOut", "leave_one_out"]

Array = npt.NDArray[np.float64]


@dataclass(frozen=True, eq=False)
class LeaveOneOut:
    """The spread of the solution when each pair in turn is left out.

    Attributes
    ----------
    pair_ids
        (P,) the pair left out in each run.
    deltas
        (P, 6) ``log(T_i T_ref⁻¹)`` (``ρ`` metres, ``φ`` radians), NaN where leaving the pair out made the
        problem degenerate.
    rotation_deg, translation_m
        (P,) angle and translation distance between each run and the reference.
    covariance
        (6, 6) jackknife covariance ``(n−1)/n Σ (δ_i − δ̄)(δ_i − δ̄)ᵀ`` over the valid runs.
    std_rotation_deg, std_translation_m
        (3,) jackknife standard deviations (rotation about the camera axes; components of ``t``).
    degenerate_pairs
        Pairs without which the problem is degenerate (each is indispensable).
    """

    pair_ids: tuple[str, ...]
    deltas: Array
    rotation_deg: Array
    translation_m: Array
    covariance: Array
    std_rotation_deg: Array
    std_translation_m: Array
    degenerate_pairs: tuple[str, ...]

    @property
    def most_influential_pair(self) -> str:
        """The pair whose removal moves the solution most (by rotation angle)."""
        return self.pair_ids[int(np.nanargmax(self.rotation_deg))]


def leave_one_out(
    observations: Observations,
    reference: ExtrinsicResult | None = None,
    **refine_kwargs: Any,
) -> LeaveOneOut:
    """Re-run the refinement with each pair left out, starting from the full solution.

    Parameters
    ----------
    observations
        The plane observations.
    reference
        The solution on all pairs (computed with :meth:`ExtrinsicResult.from_estimate` if not given).
    **refine_kwargs
        Passed to :func:`~thermomap.calib.extrinsic.refine_extrinsic` (loss, loss_scale_m, ...).

    Returns
    -------
    LeaveOneOut

    Raises
    ------
    ValueError
        With fewer than two pairs.
    """
    problem = ExtrinsicProblem.of(observations)
    ids = problem.pair_ids
    if len(ids) < 2:
        raise ValueError(f"leave-one-out needs at least 2 pairs, got {len(ids)}")
    if reference is None:
        reference = ExtrinsicResult.from_estimate(problem, **refine_kwargs)
    T_ref: Transform = reference.T_cam_lidar
    deltas = np.full((len(ids), 6), np.nan)
    trans = np.full(len(ids), np.nan)
    degenerate = []
    for i, pid in enumerate(ids):
        try:
            res = refine_extrinsic(problem.without_pair(pid), T_ref, **refine_kwargs)
        except DegenerateError:
            degenerate.append(pid)
            continue
        deltas[i] = (res.T_cam_lidar @ T_ref.inverse()).log()
        trans[i] = res.T_cam_lidar.translation_distance_to(T_ref)
    valid = ~np.isnan(deltas[:, 0])
    dv = deltas[valid]
    nv = dv.shape[0]
    cov = (
        (nv - 1) / nv * (dv - dv.mean(axis=0)).T @ (dv - dv.mean(axis=0))
        if nv > 1
        else np.full((6, 6), np.nan)
    )
    rot = np.degrees(np.linalg.norm(deltas[:, 3:], axis=1))
    cov_t = translation_covariance(cov, T_ref.t) if nv > 1 else np.full((3, 3), np.nan)
    return LeaveOneOut(
        pair_ids=ids,
        deltas=deltas,
        rotation_deg=rot,
        translation_m=trans,
        covariance=cov,
        std_rotation_deg=np.degrees(np.sqrt(np.clip(np.diag(cov)[3:], 0, None))),
        std_translation_m=np.sqrt(np.clip(np.diag(cov_t), 0, None)),
        degenerate_pairs=tuple(degenerate),
    )
