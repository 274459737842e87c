"""How much each voxel, and the voxels of moving actors together, steer a D2D scan solve.

A Gauss-Newton step of :func:`voxbench.scan.icet.solve_scan_points` is
``delta = -A^+ sum_j g_j`` (``A = sum_j H_j^T W_j H_j``, ``g_j = H_j^T W_j y_j``), so voxel ``j``
contributes ``-A^+ g_j`` to the step: its *influence*. At the true pose a voxel of a static,
unbiased surface has ``y_j`` near 0 and no influence; a voxel whose contents moved (a passing
car) pulls the solution by its share of the information times its residual. The information
share of a group of voxels along an axis is ``A_group[a, a] / A[a, a]``.

    inf = actor_influence(pair)          # at the truth, pair from voxbench.tasks.scan_pair
    inf.forward_information_share         # e.g. 0.14: one car holds 14 % of the forward information
    inf.actor_pull_m[0]                   # e.g. 0.09: ... and drags the first step 9 cm forward
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from voxbench.scan.rebin import _Rebinner, _placed_voxels, keyframe_voxels
from voxbench.scan.solver import DEFAULT_CONDITION_THRESHOLD, _conditioned_inverse, _linear_system


@dataclass(frozen=True)
class ActorInfluence:
    """The pull of the voxels holding actor points on one Gauss-Newton step, at a pose.

    voxels: (n,) int keyframe voxel ids used by the step; actor: (n,) bool, the voxel holds an actor's
    point in either scan (the new scan placed by the pose); influence_m: (n, 6) each voxel's
    contribution ``-A^+ g_j`` to the step ``(tx, ty, tz, rx, ry, rz)``, m and rad (keyframe frame);
    actor_pull_m: (6,) the actor voxels' summed influence; step_m: (6,) the whole step;
    information_share: (6,) ``diag(A_actor) / diag(A)``, the actor voxels' share of the information
    per parameter (x forward first).
    """

    voxels: np.ndarray
    actor: np.ndarray
    influence_m: np.ndarray
    actor_pull_m: np.ndarray
    step_m: np.ndarray
    information_share: np.ndarray

    @property
    def forward_information_share(self) -> float:
        """The actor voxels' share of the forward (x) information, 0..1."""
        return float(self.information_share[0])


def actor_influence(pair, T: np.ndarray | None = None, *, min_points: int | None = None) -> ActorInfluence:
    """Influence of the voxels with actor points on a step of the re-binning D2D solve from pose ``T``.

    pair: a :class:`voxbench.tasks.ScanPair` (``points_ref``, ``points_new``, ``voxelization``,
    ``T_key_new`` and ``key_scan.actor`` / ``new_scan.actor``: (P,) / (Q,) int, -1 for static
    geometry, row for row with the points); T: (4, 4) pose of the new sensor in the keyframe frame,
    default the truth ``pair.T_key_new``. The voxels are those a step of
    :func:`~voxbench.scan.icet.solve_scan_points` would use at ``T`` (no filter, no kernel).
    """
    T = np.asarray(pair.T_key_new if T is None else T, dtype=np.float64)
    if T.shape != (4, 4) or not np.isfinite(T).all():
        raise ValueError(f"actor_influence: T must be a finite (4, 4) pose, got shape {T.shape}")
    actor_ref = np.asarray(pair.key_scan.actor) >= 0
    actor_new = np.asarray(pair.new_scan.actor) >= 0
    if actor_ref.shape != (len(pair.points_ref),) or actor_new.shape != (len(pair.points_new),):
        raise ValueError(
            f"actor_influence: key_scan.actor has {actor_ref.size} rows and new_scan.actor "
            f"{actor_new.size}; the points have {len(pair.points_ref)} and {len(pair.points_new)}"
        )
    kf = keyframe_voxels(pair.points_ref, pair.voxelization, min_points=min_points)
    R, t = T[:3, :3], T[:3, 3]
    rebin = _Rebinner(kf, np.asarray(pair.points_new, dtype=np.float64), T)
    s_new = rebin.at(R, t)
    V = kf.n_voxels
    voxel_ref, voxel_new = np.asarray(pair.voxelization.voxel_of), rebin.voxel
    has_actor = np.zeros(V, dtype=bool)
    has_actor[voxel_ref[actor_ref & (voxel_ref >= 0)]] = True
    has_actor[voxel_new[actor_new & (voxel_new >= 0)]] = True
    idx = np.flatnonzero(kf.shared(s_new.count) & kf.L.any(axis=1))  # the voxels a solver step uses
    if len(idx) == 0:
        raise ValueError("actor_influence: no voxel with a compact axis has enough points in both scans at T")
    voxels = _placed_voxels(kf, idx, s_new, np.eye(3), np.zeros(3))
    everyone = np.ones(len(idx), dtype=bool)
    A, g, _ = _linear_system(voxels, everyone, R, t)
    A_pinv, _ = _conditioned_inverse(A, kf.scale_m, DEFAULT_CONDITION_THRESHOLD)
    influence = -(g @ A_pinv.T)
    actor = has_actor[idx]
    A_actor = _linear_system(voxels, actor, R, t)[0] if actor.any() else np.zeros((6, 6))
    diag = np.diag(A)
    share = np.divide(np.diag(A_actor), diag, out=np.zeros(6), where=diag > 0)
    return ActorInfluence(idx, actor, influence, influence[actor].sum(axis=0), influence.sum(axis=0), share)
