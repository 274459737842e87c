"""Tests of voxbench/envs/voxel_registration.py: spaces, reward, info, task order, both data sources."""

import numpy as np
import pytest

from voxbench.data import open_dataset
from voxbench.envs.voxel_registration import VoxelRegistrationEnv


def _split(path, split="test"):
    with open_dataset(path) as ds:
        return ds[split].arrays()


def test_observation_holds_only_points_and_axes(scene_dataset):
    env = VoxelRegistrationEnv(dataset=scene_dataset)
    obs, info = env.reset(seed=0)
    assert set(obs) == {"points_ref", "points_new", "U", "L"}
    assert obs["points_ref"].shape == (16, 3) and obs["points_ref"].dtype == np.float32
    assert obs["L"].dtype == np.int8 and obs in env.observation_space
    tasks = _split(scene_dataset)
    i = info["task_index"]
    np.testing.assert_array_equal(obs["points_new"], tasks["points_new"][i])
    np.testing.assert_array_equal(obs["L"], tasks["L"][i].astype(np.int8))


def test_point_bound_is_the_largest_voxel_extent_rounded_up(scene_dataset):
    tasks = _split(scene_dataset)
    extent = np.max(tasks["bounds_hi"] - tasks["bounds_lo"])
    env = VoxelRegistrationEnv(dataset=scene_dataset)
    assert extent * 1.01 <= env.point_bound_m < extent * 1.01 + 0.1 + 1e-9
    assert env.action_scale == env.point_bound_m
    assert np.max(np.abs(tasks["points_new"])) <= env.point_bound_m
    assert VoxelRegistrationEnv(dataset=scene_dataset, action_scale=0.5).action_scale == 0.5


def test_d2d_full_action_scores_minus_its_compact_error(scene_dataset):
    tasks = _split(scene_dataset)
    env = VoxelRegistrationEnv(dataset=scene_dataset)
    for i in range(len(tasks["d2d_full"])):
        env.reset(options={"task_index": i})
        action = np.clip(tasks["d2d_full"][i] / env.action_scale, -1, 1).astype(np.float32)
        _, reward, terminated, truncated, info = env.step(action)
        assert reward == pytest.approx(-np.linalg.norm(tasks["err_full_compact"][i]), abs=1e-6)
        assert info["d2d_error_m"] == pytest.approx(np.linalg.norm(tasks["err_full_compact"][i]))
        assert terminated is True and truncated is False


def test_true_translation_scores_zero_and_zero_action_scores_compact_truth(scene_dataset):
    tasks = _split(scene_dataset)
    env = VoxelRegistrationEnv(dataset=scene_dataset)
    env.reset(options={"task_index": 2})
    _, reward, *_ = env.step((tasks["t_true"][2] / env.action_scale).astype(np.float32))
    assert reward == pytest.approx(0.0, abs=1e-6)
    env.reset(options={"task_index": 2})
    _, reward, *_ = env.step(np.zeros(3, np.float32))
    U, L, t = tasks["U"][2], tasks["L"][2], tasks["t_true"][2]
    by_hand = np.sqrt(sum((U[:, k] @ t) ** 2 for k in range(3) if L[k]))
    assert reward == pytest.approx(-by_hand, abs=1e-12)


def test_masked_axis_error_is_not_scored(scene_dataset):
    tasks = _split(scene_dataset)
    i = int(np.flatnonzero(~tasks["L"].all(axis=1))[0])
    k = int(np.flatnonzero(~tasks["L"][i])[0])
    env = VoxelRegistrationEnv(dataset=scene_dataset, action_scale=10.0)
    estimate = tasks["t_true"][i] + 0.5 * tasks["U"][i][:, k]  # wrong only along an ambiguous axis
    env.reset(options={"task_index": i})
    _, reward, *_ = env.step((estimate / 10.0).astype(np.float32))
    assert reward == pytest.approx(0.0, abs=1e-5)


def test_actions_outside_the_box_are_clipped(scene_dataset):
    env = VoxelRegistrationEnv(dataset=scene_dataset, action_scale=1.0)
    env.reset(options={"task_index": 0})
    _, _, _, _, info = env.step(np.array([5.0, -5.0, 0.5], np.float32))
    np.testing.assert_allclose(info["estimate"], [1.0, -1.0, 0.5])


def test_info_reveals_truth_only_after_the_step(scene_dataset):
    tasks = _split(scene_dataset)
    env = VoxelRegistrationEnv(dataset=scene_dataset)
    _, before = env.reset(seed=1)
    _, _, _, _, after = env.step(env.action_space.sample())
    assert before.keys() == after.keys()
    for key in before:
        assert type(before[key]) is type(after[key]), key
    assert before["revealed"] is False and after["revealed"] is True
    assert np.isnan(before["t_true"]).all() and np.isnan(before["d2d_full"]).all() and np.isnan(before["overlap"])
    assert np.isnan(before["bias_label"]) and before["class_id"] == -1
    i = after["task_index"]
    np.testing.assert_array_equal(after["t_true"], tasks["t_true"][i])
    np.testing.assert_array_equal(after["d2d_full"], tasks["d2d_full"][i])
    assert after["bias_label"] == bool(tasks["bias_label"][i])
    assert after["overlap"] == pytest.approx(float(tasks["overlap"][i]))
    assert after["class_id"] == int(tasks["class_id"][i])
    assert after["frame"] == before["frame"] == int(tasks["frame"][i])


def test_undefined_cause_reads_minus_one(object_dataset):
    tasks = _split(object_dataset)
    env = VoxelRegistrationEnv(dataset=object_dataset)
    env.reset(options={"task_index": 0})  # incidence_rad is NaN for tasks 0, 3, 6, ...
    _, _, _, _, info = env.step(np.zeros(3, np.float32))
    assert np.isnan(tasks["incidence_rad"][0]) and info["incidence_rad"] == -1.0
    env.reset(options={"task_index": 1})
    _, _, _, _, info = env.step(np.zeros(3, np.float32))
    assert info["incidence_rad"] == pytest.approx(float(tasks["incidence_rad"][1]))


def test_seeded_resets_walk_a_permutation_of_the_tasks(object_dataset):
    env = VoxelRegistrationEnv(dataset=object_dataset)
    order = [env.reset(seed=7)[1]["task_index"]] + [env.reset()[1]["task_index"] for _ in range(11)]
    assert sorted(order) == list(range(12))
    again = [env.reset(seed=7)[1]["task_index"]] + [env.reset()[1]["task_index"] for _ in range(11)]
    assert again == order
    other = [env.reset(seed=8)[1]["task_index"]] + [env.reset()[1]["task_index"] for _ in range(11)]
    assert other != order
    expected = np.random.default_rng(np.random.SeedSequence(7)).permutation(12)  # gymnasium's seeding
    assert order == expected.tolist()


def test_a_thirteenth_reset_starts_a_new_permutation(object_dataset):
    env = VoxelRegistrationEnv(dataset=object_dataset)
    env.reset(seed=3)
    for _ in range(11):
        env.reset()
    nxt = [env.reset()[1]["task_index"] for _ in range(12)]
    assert sorted(nxt) == list(range(12))


def test_step_needs_a_fresh_reset(object_dataset):
    env = VoxelRegistrationEnv(dataset=object_dataset)
    with pytest.raises(RuntimeError, match="reset"):
        env.step(np.zeros(3, np.float32))
    env.reset(seed=0)
    env.step(np.zeros(3, np.float32))
    with pytest.raises(RuntimeError, match="terminated"):
        env.step(np.zeros(3, np.float32))


def test_bad_arguments_are_named(object_dataset):
    with pytest.raises(ValueError, match="exactly one of dataset"):
        VoxelRegistrationEnv()
    with pytest.raises(ValueError, match="point_bound_m"):
        VoxelRegistrationEnv(dataset=object_dataset, point_bound_m=-1.0)
    env = VoxelRegistrationEnv(dataset=object_dataset, point_bound_m=0.01)
    with pytest.raises(ValueError, match="beyond point_bound_m"):
        env.reset(seed=0)
    with pytest.raises(ValueError, match="task_index"):
        VoxelRegistrationEnv(dataset=object_dataset).reset(options={"task_index": 99})


def test_live_recipe_tasks_match_build_unit(recipe_path):
    from voxbench.recipes import load_recipe
    from voxbench.tasks import build_unit

    env = VoxelRegistrationEnv(recipe=recipe_path)
    recipe = load_recipe(recipe_path)
    units = set()
    obs, info = env.reset(seed=0)
    for _ in range(3):
        assert obs in env.observation_space
        unit = build_unit(recipe, "test", info["unit"]).tasks
        row = info["task_index"]
        np.testing.assert_array_equal(obs["points_ref"], unit["points_ref"][row])
        d2d_sampled = obs["points_ref"].astype(np.float64).mean(0) - obs["points_new"].astype(np.float64).mean(0)
        _, reward, _, _, after = env.step(np.clip(d2d_sampled / env.action_scale, -1, 1).astype(np.float32))
        assert reward == pytest.approx(-np.linalg.norm(unit["err_sampled_compact"][row]), abs=1e-5)
        units.add(info["unit"])
        obs, info = env.reset()
    assert units == {0, 1, 2}  # one task per unit: three resets visit every unit once


def test_live_recipe_bound_covers_the_objects(recipe_path):
    env = VoxelRegistrationEnv(recipe=recipe_path)
    # scale_min + scale_range = 6 m (z), sigma 0.3 m: 2 * 6 + 6 * 0.3 + 0.1 = 13.9 m (x 1.01, to 0.1 m)
    assert env.point_bound_m == pytest.approx(14.1)


def test_read_ahead_serves_the_right_rows_across_blocks(object_dataset, monkeypatch):
    import voxbench.envs.voxel_registration as module

    monkeypatch.setattr(module, "READ_AHEAD", 5)  # 12 tasks: blocks of 5, 5, 2
    tasks = _split(object_dataset)
    env = VoxelRegistrationEnv(dataset=object_dataset)
    obs, info = env.reset(seed=2)
    for _ in range(14):
        i = info["task_index"]
        np.testing.assert_array_equal(obs["points_ref"], tasks["points_ref"][i])
        _, _, _, _, after = env.step(np.zeros(3, np.float32))
        np.testing.assert_array_equal(after["t_true"], tasks["t_true"][i])
        obs, info = env.reset()
