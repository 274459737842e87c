"""Small, self-consistent voxbench datasets for the environment tests, written with the real DatasetWriter.

Each frame has a known rigid correction ``T = (R, t)``; each voxel's new points are the
keyframe points moved by ``T^-1`` (so ``R mean_new + t = mean_ref`` exactly), and a
chosen share of voxels has its new points shifted by ``b`` (a bias: the D2D error is
``-R b``). Every derived field follows the schema's definitions (``d2d_full =
mean_ref - mean_new``, ``t_true = R mean_new + t - mean_new``, ``err_* = d2d_* - t_true``,
their compact projections, the bias label), so answers are known by hand.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

import voxbench.envs  # noqa: F401 - registers the environments
from voxbench import d2d
from voxbench.data.schema import FRAME_FIELDS, TASK_FIELDS

N_POINTS = 16
N_FULL = 40


def _pose(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, t
    return T


def make_frame(
    rng: np.random.Generator,
    n_voxels: int,
    *,
    bias_m: float = 0.3,
    biased_share: float = 0.3,
    T_corr: np.ndarray | None = None,
    n_points: int = N_POINTS,
) -> dict:
    """The tasks of one scan pair: field -> (n_voxels, ...) array per TASK_FIELDS.

    Voxels sit 5..25 m from the keyframe sensor; each keyframe cloud is a flat ellipsoid
    (std 0.4, 0.25, 0.02 m about random axes). ``T_corr`` (4, 4) defaults to a random
    small correction (<= ~1 deg, ~0.1 m).
    """
    if T_corr is None:
        R = Rotation.from_rotvec(rng.normal(0, 0.01, 3)).as_matrix()
        T_corr = _pose(R, rng.normal(0, 0.1, 3))
    R, t = T_corr[:3, :3], T_corr[:3, 3]
    V = n_voxels
    direction = rng.normal(size=(V, 3)) * np.array([1.0, 1.0, 0.2])
    direction /= np.linalg.norm(direction, axis=1, keepdims=True)
    centre = direction * rng.uniform(5, 25, (V, 1))
    axes = Rotation.random(V, random_state=rng.integers(2**31)).as_matrix()  # (V, 3, 3)
    local = rng.normal(size=(V, N_FULL, 3)) * np.array([0.4, 0.25, 0.02])
    x_ref = centre[:, None, :] + np.einsum("vij,vnj->vni", axes, local)
    x_new = np.einsum("ji,vnj->vni", R, x_ref - t)  # R^T (x - t): the correction maps it back
    biased = rng.random(V) < biased_share
    shift = rng.normal(size=(V, 3))
    shift *= bias_m / np.linalg.norm(shift, axis=1, keepdims=True)
    x_new = x_new + np.where(biased[:, None], shift, 0.0)[:, None, :]
    mean_ref, mean_new = x_ref.mean(axis=1), x_new.mean(axis=1)
    cov_ref = np.einsum("vni,vnj->vij", x_ref - mean_ref[:, None], x_ref - mean_ref[:, None]) / (N_FULL - 1)
    cov_new = np.einsum("vni,vnj->vij", x_new - mean_new[:, None], x_new - mean_new[:, None]) / (N_FULL - 1)
    eigvals, U = np.linalg.eigh(cov_ref)
    L = rng.random((V, 3)) < 0.8
    L[:, 0] = True  # the normal is always compact
    both = np.concatenate([x_ref, x_new], axis=1)
    lo, hi = both.min(axis=1) - 0.05, both.max(axis=1) + 0.05
    pick_ref = rng.permuted(np.tile(np.arange(N_FULL), (V, 1)), axis=1)[:, :n_points]
    pick_new = rng.permuted(np.tile(np.arange(N_FULL), (V, 1)), axis=1)[:, :n_points]
    p_ref = (np.take_along_axis(x_ref, pick_ref[:, :, None], axis=1) - mean_ref[:, None]).astype(np.float32)
    p_new = (np.take_along_axis(x_new, pick_new[:, :, None], axis=1) - mean_ref[:, None]).astype(np.float32)
    t_true = mean_new @ R.T + t - mean_new
    d2d_full = d2d.d2d_estimate(mean_ref, mean_new)
    d2d_sampled = p_ref.astype(np.float64).mean(axis=1) - p_new.astype(np.float64).mean(axis=1)
    values = {
        "points_ref": p_ref,
        "points_new": p_new,
        "U": U,
        "eigvals": eigvals,
        "L": L,
        "mean_ref": mean_ref,
        "mean_new": mean_new,
        "cov_ref": cov_ref,
        "cov_new": cov_new,
        "bounds_lo": lo,
        "bounds_hi": hi,
        "center": (lo + hi) / 2,
        "d2d_full": d2d_full,
        "d2d_sampled": d2d_sampled,
        "count_ref": np.full(V, N_FULL),
        "count_new": np.full(V, N_FULL),
        "frame": np.zeros(V),
        "voxel": np.arange(V),
        "t_true": t_true,
        "err_full": d2d_full - t_true,
        "err_sampled": d2d_sampled - t_true,
        "err_full_compact": d2d.compact(d2d_full - t_true, U, L),
        "err_sampled_compact": d2d.compact(d2d_sampled - t_true, U, L),
        "bias_label": d2d.bias_label(d2d_full, t_true, U, L, 0.05),
        "moving_share": rng.random(V),
        "overlap": rng.random(V),
        "foliage_share": rng.random(V),
        "range_m": np.linalg.norm(mean_ref, axis=1),
        "incidence_rad": rng.uniform(0, 1.5, V),
        "class_id": rng.integers(0, 5, V),
        "sweep_smear_m": rng.uniform(0, 0.1, V),
    }
    return {f.name: np.asarray(values[f.name]).astype(f.dtype) for f in TASK_FIELDS}, T_corr


def _metadata(name: str, family: str, grid: dict, n_points: int) -> dict:
    return {
        "dataset_id": f"voxbench/{name}-v0",
        "recipe": "# synthetic test dataset\n",
        "seed": 0,
        "family": family,
        "sensor": "none",
        "grid": grid,
        "points_per_voxel": n_points,
        "bias_threshold_m": 0.05,
    }


def write_scene_dataset(
    path,
    *,
    seed: int = 0,
    n_sequences: int = 2,
    frames_per_sequence: int = 3,
    voxels_per_frame=(10, 16),
    splits=("test",),
    n_points: int = N_POINTS,
    name: str = "envtest-scene",
):
    """A scene-family dataset at ``path``: one shard per frame, frames grouped into sequences."""
    from voxbench.data import DatasetWriter

    rng = np.random.default_rng(seed)
    writer = DatasetWriter(path, _metadata(name, "scene", {"kind": "cartesian", "edge_m": 2.0}, n_points))
    for split in splits:
        shard = 0
        for s in range(n_sequences):
            for k in range(frames_per_sequence):
                tasks, T_corr = make_frame(rng, int(rng.integers(*voxels_per_frame)), n_points=n_points)
                T_key = _pose(np.eye(3), np.array([10.0 * k, 0.0, 1.7]))
                T_key_new = _pose(np.eye(3), np.array([1.0, 0.0, 0.0]))
                T_pert = np.linalg.inv(T_key_new) @ np.linalg.inv(T_corr) @ T_key_new
                row = {
                    "T_correction": T_corr,
                    "T_world_keyframe": T_key,
                    "T_world_new": T_key @ T_key_new,
                    "T_perturbation": T_pert,
                    "time_s": 1.0 + 0.1 * k,
                    "speed_mps": 10.0,
                    "n_voxels": len(tasks["frame"]),
                    "n_dropped": 0,
                    "sequence": s,
                    "placement_sigma_m": 0.02,
                }
                frames = {
                    f.name: np.asarray(row[f.name], dtype=f.dtype).reshape(1, *f.concrete_shape(n_points))
                    for f in FRAME_FIELDS
                }
                writer.write_shard(split, shard, tasks, frames)
                shard += 1
    writer.finalize()
    return path


def write_object_dataset(
    path, *, seed: int = 1, n_tasks: int = 12, n_points: int = N_POINTS, name: str = "envtest-objects"
):
    """An object-family dataset (no frames table): ``n_tasks`` tasks in the test split."""
    from voxbench.data import DatasetWriter

    rng = np.random.default_rng(seed)
    writer = DatasetWriter(path, _metadata(name, "modelnet-uniform", {"kind": "object-box"}, n_points))
    tasks, _ = make_frame(rng, n_tasks, n_points=n_points)
    tasks["frame"] = np.arange(n_tasks, dtype=np.int32)
    tasks["voxel"] = np.zeros(n_tasks, dtype=np.int32)
    tasks["incidence_rad"][::3] = np.nan  # a cause this family does not define
    writer.write_shard("test", 0, tasks, None)
    writer.finalize()
    return path


@pytest.fixture(scope="session")
def scene_dataset(tmp_path_factory) -> str:
    """Path of a small scene-family dataset (2 sequences x 3 frames x 10-15 voxels, split 'test')."""
    return str(write_scene_dataset(tmp_path_factory.mktemp("envs") / "scene.h5"))


@pytest.fixture(scope="session")
def object_dataset(tmp_path_factory) -> str:
    """Path of a small object-family dataset (12 tasks, split 'test', no frames)."""
    return str(write_object_dataset(tmp_path_factory.mktemp("envs") / "objects.h5"))


LIVE_RECIPE = """
[dataset]
name = "envtest-live"
family = "modelnet-uniform"
seed = 5
points_per_voxel = 16

[splits]
test = 3
shard_size = 3
"""


@pytest.fixture
def recipe_path(tmp_path) -> str:
    """Path of a tiny modelnet-uniform recipe (3 test units of one procedural object each, 16 points)."""
    path = tmp_path / "envtest-live.toml"
    path.write_text(LIVE_RECIPE)
    return str(path)
