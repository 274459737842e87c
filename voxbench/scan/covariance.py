"""The errors of a solved pair (:func:`pair_errors`) and the NEES of a solution against ICET's or the sandwich
covariance (:func:`solution_nees`), with the Jacobian that carries a correction's covariance to the pose."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from voxbench.pose import skew
from voxbench.scan.voxels import ScanSolution


def _correction_jacobian(T_correction: np.ndarray, T_init: np.ndarray) -> np.ndarray:
    """(6, 6) d(pose parameters) / d(correction parameters) for the pose ``T_correction @ T_init``.

    A correction's ``(t, r)`` moves the scan placed by ``T_init``: ``t_pose = R_c t_init + t_c``,
    so ``d t_pose = dt - [R_c t_init]x dr``; the rotation parameters are the same.
    """
    J = np.eye(6)
    J[:3, 3:] = -skew(T_correction[:3, :3] @ T_init[:3, 3])
    return J


def _correction_to_pose(cov: np.ndarray | None, T_correction: np.ndarray, T_init: np.ndarray) -> np.ndarray | None:
    """A covariance (6, 6) of a correction's ``(t, r)`` as one of the pose ``T_correction @ T_init`` (None stays None)."""
    if cov is None:
        return None
    J = _correction_jacobian(T_correction, T_init)
    return J @ cov @ J.T


@dataclass(frozen=True)
class PairErrors:
    """Errors of a solved pose against the truth, keyframe sensor axes (x forward, y left, z up).

    forward_m, lateral_m, vertical_m: ``t_est - t_true`` along x, y, z, m; rotation_rad: angle of
    ``R_est R_true^T``, rad.
    """

    forward_m: float
    lateral_m: float
    vertical_m: float
    rotation_rad: float

    @property
    def translation_m(self) -> float:
        """Norm of the translation error, m."""
        return float(np.linalg.norm([self.forward_m, self.lateral_m, self.vertical_m]))


def pair_errors(T_est, T_true) -> PairErrors:
    """:class:`PairErrors` of a pose ``T_est`` (4, 4) of the new sensor in the keyframe frame against ``T_true`` (4, 4)."""
    from voxbench.evaluation import pose_errors

    e = pose_errors(np.asarray(T_est, dtype=np.float64)[None], np.asarray(T_true, dtype=np.float64)[None])[0]
    return PairErrors(float(e[0]), float(e[1]), float(e[2]), float(np.linalg.norm(e[3:])))


def solution_nees(solution: ScanSolution, T_true, *, covariance: str = "icet", translation_only: bool = False):
    """NEES ``e^T P^+ e`` of a solution's error against its ICET (``"icet"``) or robust (``"sandwich"``) covariance.

    T_true: (4, 4) true pose (or correction, for :func:`solve_scan`); the error is
    :func:`voxbench.evaluation.pose_errors` ``(t (m), rotation vector (rad))``, 6 values or the 3
    translations with ``translation_only``. Returns (nees float, degrees of freedom int: the rank of
    P, :func:`voxbench.evaluation.nees`); about the degrees of freedom on average when P is honest.
    """
    from voxbench.evaluation import nees, pose_errors

    P = {"icet": solution.covariance, "sandwich": solution.covariance_sandwich}.get(covariance, False)
    if P is False:
        raise ValueError(f"solution_nees: covariance must be 'icet' or 'sandwich', got {covariance!r}")
    if P is None or not np.isfinite(P).all():
        raise ValueError(
            f"solution_nees: the solution has no finite {covariance} covariance"
            + (f" ({solution.failure})" if solution.failure else "")
        )
    e = pose_errors(solution.T[None], np.asarray(T_true, dtype=np.float64)[None])
    k = 3 if translation_only else 6
    n, dof = nees(e[:, :k], P[None, :k, :k])
    return float(n[0]), int(dof[0])
