"""Faults at the registration solver and the environments: reject-all filters, NaN masks, malformed actions and options."""

from __future__ import annotations

import numpy as np
import pytest

from voxbench.data import open_dataset
from voxbench.envs.scan_registration import FAILED_SOLVE_PENALTY_M, ScanRegistrationEnv
from voxbench.envs.voxel_registration import VoxelRegistrationEnv
from voxbench.scan.voxels import ScanVoxels
from voxbench.scan.solver import solve_scan


def _frame_voxels(path, frame=0) -> ScanVoxels:
    with open_dataset(path) as ds:
        t = ds["test"].arrays()
    rows = np.flatnonzero(t["frame"] == frame)
    return ScanVoxels(
        t["mean_ref"][rows],
        t["cov_ref"][rows],
        t["mean_new"][rows],
        t["cov_new"][rows],
        t["U"][rows],
        t["L"][rows],
        count_ref=t["count_ref"][rows],
        count_new=t["count_new"][rows],
    )


def test_solve_scan_with_a_filter_that_keeps_no_voxel_fails_instead_of_converging(scene_dataset):
    voxels = _frame_voxels(scene_dataset)
    plain = solve_scan(voxels)
    sol = solve_scan(voxels, voxel_filter=lambda v, prelim: np.zeros(len(v), bool))
    assert (
        sol.converged is False
        and sol.failure == f"the voxel filter kept 0 of {len(voxels)} voxels, none with a compact axis"
    )
    np.testing.assert_array_equal(sol.T, plain.T)  # the preliminary pose, reported as such
    assert sol.dropped_directions.shape == (6, 6) and not sol.kept.any()
    # keeping only voxels without a compact axis is the same failure
    L = voxels.L.copy()
    L[0] = False
    flat = ScanVoxels(
        voxels.mean_ref,
        voxels.cov_ref,
        voxels.mean_new,
        voxels.cov_new,
        voxels.U,
        L,
        count_ref=voxels.count_ref,
        count_new=voxels.count_new,
    )
    only_first = solve_scan(flat, voxel_filter=lambda v, prelim: np.arange(len(v)) == 0)
    assert not only_first.converged and "kept 1 of" in only_first.failure
    assert solve_scan(voxels, voxel_filter=lambda v, prelim: np.ones(len(v), bool)).failure is None


def test_a_reject_all_or_nan_mask_costs_the_documented_penalty_beyond_keeping_every_voxel(scene_dataset):
    env = ScanRegistrationEnv(dataset=scene_dataset)
    obs, info = env.reset(seed=0)
    _, r_all, _, _, i_all = env.step(obs["mask"].copy())
    for action in (np.zeros(env.max_voxels, np.int8), np.full(env.max_voxels, np.nan)):
        obs, _ = env.reset(seed=0)
        _, reward, _, _, info = env.step(action)
        assert reward == pytest.approx(r_all - FAILED_SOLVE_PENALTY_M)
        assert info["failure"] and info["n_kept"] == 0 and i_all["failure"] == ""
        np.testing.assert_allclose(info["T_estimate"], i_all["T_estimate"])  # the keep-all solve
    env.reset(seed=0)
    assert "NaN at" in env.step(np.full(env.max_voxels, np.nan))[4]["failure"]


@pytest.mark.parametrize(
    "make",
    [
        lambda V: np.ones((1, V), np.int8),
        lambda V: np.ones((V, 1), np.int8),
        lambda V: np.ones(V, complex),
        lambda V: np.ones(V + 1, np.int8),
    ],
)
def test_a_mask_of_the_wrong_shape_or_dtype_is_refused_naming_the_space(scene_dataset, make):
    env = ScanRegistrationEnv(dataset=scene_dataset)
    env.reset(seed=0)
    with pytest.raises(
        ValueError,
        match=rf"ScanRegistration-v0: action has (shape|dtype) .*expected .*"
        rf"MultiBinary\({env.max_voxels}\)",
    ):
        env.step(make(env.max_voxels))
    with pytest.raises(ValueError, match="mask entries must be 0 or 1, got 2.0 at slot 0"):
        env.step(np.full(env.max_voxels, 2))
    assert env.step(np.ones(env.max_voxels, bool))[4]["n_kept"] > 0  # bool masks are fine


@pytest.mark.parametrize(
    "action, what",
    [
        (np.zeros((1, 3), np.float32), r"shape \(1, 3\), expected \(3,\)"),
        (np.zeros((3, 1), np.float32), r"shape \(3, 1\), expected \(3,\)"),
        (np.zeros(3, complex), "dtype complex128, expected float32"),
        (np.zeros(3, bool), "dtype bool, expected float32"),
    ],
)
def test_a_voxel_action_of_the_wrong_shape_or_dtype_is_refused_naming_the_space(scene_dataset, action, what):
    env = VoxelRegistrationEnv(dataset=scene_dataset)
    env.reset(options={"task_index": 0})
    with pytest.raises(ValueError, match=f"VoxelRegistration-v0: action has {what} .*Box"):
        env.step(action)
    assert env.step([0.0, 0.0, 0.0])[2] is True  # a plain list of 3 numbers is fine


@pytest.mark.parametrize("value", [1.5, "3", True, None])
def test_reset_options_need_an_integer_index(scene_dataset, value):
    voxel = VoxelRegistrationEnv(dataset=scene_dataset)
    with pytest.raises(ValueError, match=r"options\['task_index'\] must be an integer, got"):
        voxel.reset(options={"task_index": value})
    assert voxel.reset(options={"task_index": np.int64(3)})[1]["task_index"] == 3
    scan = ScanRegistrationEnv(dataset=scene_dataset)
    with pytest.raises(ValueError, match=r"options\['sequence'\] must be an integer, got"):
        scan.reset(options={"sequence": value})
