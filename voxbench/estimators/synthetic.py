"""Synthetic tasks with a known translation, for :func:`~voxbench.estimators.check_estimator` and tests.

The labels are the project's own definitions: L from :func:`voxbench.voxels.compact_mask` (the ICET rule) on
the tasks' voxel cubes, the compact error from :func:`voxbench.d2d.compact`, the bias label from
:func:`voxbench.d2d.bias_label`.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from voxbench.data.schema import empty_tasks


def _surface_samples(shape_kind: np.ndarray, half: np.ndarray, m: int, rng: np.random.Generator) -> np.ndarray:
    """(B, m, 3) points on the surface of boxes (kind 0) or ellipsoids (kind 1) with half-extents ``half`` (B, 3), body frame."""
    B = len(half)
    # ellipsoid: scaled unit-sphere directions
    d = rng.standard_normal((B, m, 3))
    d /= np.linalg.norm(d, axis=2, keepdims=True)
    ellipsoid = d * half[:, None, :]
    # box: a face drawn by area, a uniform point on it
    a = half[:, [1, 0, 0]] * half[:, [2, 2, 1]]  # (B, 3) face areas / 4 of the faces normal to x, y, z
    p = np.repeat(a, 2, axis=1) / (2 * a.sum(axis=1, keepdims=True))  # (B, 6)
    face = (rng.random((B, m, 1)) > np.cumsum(p, axis=1)[:, None, :]).sum(axis=2)  # (B, m) in 0..5
    face = np.minimum(face, 5)
    box = (2 * rng.random((B, m, 3)) - 1) * half[:, None, :]
    axis, sign = face // 2, np.where(face % 2 == 0, 1.0, -1.0)
    np.put_along_axis(box, axis[..., None], (sign * np.take_along_axis(half, axis, axis=1))[..., None], axis=2)
    return np.where((shape_kind == 0)[:, None, None], box, ellipsoid)


def _visible_subset(cand: np.ndarray, visible: np.ndarray, n: int, rng: np.random.Generator):
    """Pick n of each row's visible candidates (all if fewer, repeated to fill); return (B, n, 3), counts (B,)."""
    key = rng.random(visible.shape) + (~visible) * 2.0
    order = np.argsort(key, axis=1)
    count = np.maximum(visible.sum(axis=1), 1)
    pick = order[np.arange(len(cand))[:, None], np.arange(n)[None, :] % count[:, None]]
    return np.take_along_axis(cand, pick[..., None], axis=1), count


def _masked_stats(cand: np.ndarray, visible: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Mean (B, 3) and sample covariance (B, 3, 3) of each row's visible candidates."""
    w = visible.astype(np.float64)
    count = np.maximum(w.sum(axis=1), 2.0)
    mean = (cand * w[..., None]).sum(axis=1) / count[:, None]
    d = (cand - mean[:, None, :]) * w[..., None]
    cov = np.einsum("bmi,bmj->bij", d, d) / (count - 1)[:, None, None]
    return mean, cov


def _cube_compact_mask(
    center: np.ndarray, half_edge_m: float, mean: np.ndarray, eigvals: np.ndarray, U: np.ndarray
) -> np.ndarray:
    """L (B, 3) bool of tasks whose voxels are cubes of half-edge ``half_edge_m`` m centred at ``center`` (B, 3):
    :func:`voxbench.voxels.compact_mask` (the ICET rule) on a cartesian :class:`~voxbench.voxels.Voxelization`
    of those cubes, one voxel per task. mean (B, 3) m, eigvals (B, 3) m^2, U (B, 3, 3): keyframe statistics."""
    from voxbench.voxels import CartesianGrid, Voxelization, compact_mask

    center = np.asarray(center, dtype=np.float64)
    cubes = Voxelization(
        voxel_of=np.zeros(0, dtype=np.int64),
        bounds_lo=center - half_edge_m,
        bounds_hi=center + half_edge_m,
        centers=center,
        kind="cartesian",
        grid=CartesianGrid(edge_m=2.0 * half_edge_m, min_points=1),
        cell=np.arange(len(center), dtype=np.int64),
    )
    return compact_mask(cubes, mean, eigvals, U)


def synthetic_tasks(
    n_frames: int,
    voxels_per_frame: int,
    rng: np.random.Generator,
    *,
    n_points: int = 32,
    shadowed: bool = False,
    rotate: bool = True,
    t_sigma_m: float = 0.1,
    candidates_per_point: int = 6,
    voxel_half_edge_m: float = 1.0,
    bias_threshold_m: float = 0.05,
) -> dict[str, np.ndarray]:
    """Small object-like tasks with a known translation, every field of ``schema.TASK_FIELDS``.

    Each task is one voxel (a cube of half-edge ``voxel_half_edge_m``) holding one random box
    or ellipsoid (half-extents 0.15-0.6 m, randomly rotated when ``rotate``), scanned twice
    with independent surface samples. The new scan is displaced by ``-t_true`` (one
    ``t_true ~ N(0, t_sigma_m)`` per frame: frames are rigid), so ``t_true`` added to the new
    points aligns them. ``shadowed``: the new scan sees only the half of the surface on one
    side of a random plane through the object's centre (a half-space cut), which biases the
    mean (D2D) estimate while the visible geometry still determines ``t_true``.

    The voxel's "all points" are ``candidates_per_point * n_points`` surface samples per
    scan (before the cut); ``n_points`` of them are sampled for the estimator. U, eigvals
    from the keyframe covariance, L by the ICET rule against the voxel cube, truth and
    bias labels as in the schema. Returns field name -> (B, ...) array, B = n_frames * voxels_per_frame.
    """
    from voxbench.d2d import bias_label, compact
    from voxbench.voxels import eigen_axes

    B = n_frames * voxels_per_frame
    m = candidates_per_point * n_points
    tasks = empty_tasks(B, n_points)
    frame = np.repeat(np.arange(n_frames), voxels_per_frame)
    kind = rng.integers(0, 2, B)
    half = rng.uniform(0.15, 0.6, (B, 3))
    R = Rotation.random(B, random_state=rng).as_matrix() if rotate else np.broadcast_to(np.eye(3), (B, 3, 3))
    center = rng.uniform(-20.0, 20.0, (B, 3)) * np.array([1.0, 1.0, 0.1])
    t_true = rng.normal(0.0, t_sigma_m, (n_frames, 3))[frame]

    def scan(visible_mask_fn):
        body = _surface_samples(kind, half, m, rng)
        visible = visible_mask_fn(body)
        world = center[:, None, :] + np.einsum("bij,bmj->bmi", R, body)
        return world, visible

    ref_w, ref_vis = scan(lambda body: np.ones(body.shape[:2], dtype=bool))
    if shadowed:
        cut = rng.standard_normal((B, 3))
        cut /= np.linalg.norm(cut, axis=1, keepdims=True)
        new_w, new_vis = scan(lambda body: np.einsum("bmi,bi->bm", body, cut) >= 0.0)
    else:
        new_w, new_vis = scan(lambda body: np.ones(body.shape[:2], dtype=bool))
    new_w = new_w - t_true[:, None, :]

    mean_ref, cov_ref = _masked_stats(ref_w, ref_vis)
    mean_new, cov_new = _masked_stats(new_w, new_vis)
    pts_ref, count_ref = _visible_subset(ref_w, ref_vis, n_points, rng)
    pts_new, count_new = _visible_subset(new_w, new_vis, n_points, rng)
    eigvals, U = eigen_axes(cov_ref)
    L = _cube_compact_mask(center, voxel_half_edge_m, mean_ref, eigvals, U)
    lo, hi = center - voxel_half_edge_m, center + voxel_half_edge_m

    d2d_full = mean_ref - mean_new
    d2d_sampled = pts_ref.mean(axis=1) - pts_new.mean(axis=1)

    tasks.update(
        points_ref=(pts_ref - mean_ref[:, None]).astype(np.float32),
        points_new=(pts_new - mean_ref[:, None]).astype(np.float32),
        U=U,
        eigvals=eigvals,
        L=L,
        mean_ref=mean_ref,
        mean_new=mean_new,
        cov_ref=cov_ref,
        cov_new=cov_new,
        bounds_lo=lo,
        bounds_hi=hi,
        center=center,
        d2d_full=d2d_full,
        d2d_sampled=d2d_sampled,
        count_ref=count_ref.astype(np.int32),
        count_new=count_new.astype(np.int32),
        frame=frame.astype(np.int32),
        voxel=(np.arange(B) % voxels_per_frame).astype(np.int32),
        t_true=t_true,
        err_full=d2d_full - t_true,
        err_sampled=d2d_sampled - t_true,
        err_full_compact=compact(d2d_full - t_true, U, L),
        err_sampled_compact=compact(d2d_sampled - t_true, U, L),
        bias_label=bias_label(d2d_full, t_true, U, L, threshold_m=bias_threshold_m),
        overlap=np.full(B, 0.5 if shadowed else 1.0, dtype=np.float32),
        range_m=np.linalg.norm(mean_ref, axis=1).astype(np.float32),
        class_id=kind.astype(np.int16),
    )
    return tasks


def check_tasks(seed: int = 0) -> dict[str, np.ndarray]:
    """The tasks :func:`check_estimator` uses by default: 6 frames of 8 voxels, 32 points each, half shadowed."""
    rng = np.random.default_rng(seed)
    a = synthetic_tasks(3, 8, rng, n_points=32, shadowed=False)
    b = synthetic_tasks(3, 8, rng, n_points=32, shadowed=True)
    b["frame"] = b["frame"] + 3
    return {k: np.concatenate([a[k], b[k]]) for k in a}
