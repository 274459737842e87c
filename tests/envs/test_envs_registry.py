"""Tests of voxbench/envs/__init__.py: registration, gymnasium's check_env, make / make_vec, seeds, pickling, rollouts."""

import json
import pickle
import re
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import voxbench.envs
from voxbench.envs import ENV_IDS, register_envs

# Warnings check_env may raise that are not a defect of these environments: (pattern, why).
ALLOWED_WARNINGS: tuple[tuple[str, str], ...] = ()


def _voxbench_ids():
    return sorted(i for i in gym.registry if i.startswith("voxbench/"))


def _check_env_clean(env):
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env.unwrapped)
    bad = [str(w.message) for w in caught if not any(re.search(p, str(w.message)) for p, _ in ALLOWED_WARNINGS)]
    assert not bad, f"check_env warned: {bad}"


def test_every_voxbench_id_is_one_of_ours():
    assert _voxbench_ids() == sorted(ENV_IDS)


@pytest.mark.parametrize("env_id", sorted(ENV_IDS))
def test_check_env_is_clean_on_every_registered_spec(env_id, scene_dataset):
    env = gym.make(env_id, dataset=scene_dataset, render_mode="rgb_array")
    _check_env_clean(env)
    env.close()


def test_check_env_is_clean_on_an_object_dataset(object_dataset):
    _check_env_clean(gym.make("voxbench/VoxelRegistration-v0", dataset=object_dataset))


def test_check_env_is_clean_on_the_score_action(scene_dataset):
    _check_env_clean(gym.make("voxbench/ScanRegistration-v0", dataset=scene_dataset, action_type="score"))


def test_check_env_is_clean_live_from_a_recipe(recipe_path):
    _check_env_clean(gym.make("voxbench/VoxelRegistration-v0", recipe=recipe_path, render_mode="rgb_array"))


def test_register_envs_is_idempotent():
    specs = {i: gym.spec(i) for i in ENV_IDS}
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        assert register_envs() == ENV_IDS
        assert voxbench.envs.register_envs() == ENV_IDS
    assert not caught
    assert all(gym.spec(i) is specs[i] for i in ENV_IDS)


@pytest.mark.parametrize("env_id", sorted(ENV_IDS))
def test_specs_use_string_entry_points_and_json_kwargs(env_id, scene_dataset):
    spec = gym.spec(env_id)
    assert isinstance(spec.entry_point, str) and spec.entry_point.startswith("voxbench.envs.")
    json.dumps(spec.kwargs)
    assert gym.envs.registration.EnvSpec.from_json(spec.to_json()) == spec
    made = gym.make(env_id, dataset=scene_dataset).spec
    assert json.loads(made.to_json())["kwargs"]["dataset"] == scene_dataset


def test_make_vec_runs_two_sync_envs(scene_dataset):
    envs = gym.make_vec("voxbench/VoxelRegistration-v0", num_envs=2, vectorization_mode="sync", dataset=scene_dataset)
    obs, info = envs.reset(seed=0)
    assert obs["points_ref"].shape == (2, 16, 3) and obs["U"].shape == (2, 3, 3)
    assert info["task_index"].shape == (2,) and np.isnan(info["t_true"]).all()
    envs.action_space.seed(0)
    for _ in range(4):  # alternating steps and autoresets
        obs, reward, terminated, truncated, info = envs.step(envs.action_space.sample())
        assert reward.shape == (2,) and np.all(np.isfinite(reward))
    envs.close()
    scans = gym.make_vec("voxbench/ScanRegistration-v0", num_envs=2, vectorization_mode="sync", dataset=scene_dataset)
    obs, _ = scans.reset(seed=0)
    obs, reward, *_ = scans.step(obs["mask"])
    assert reward.shape == (2,) and np.all(reward <= 0)
    scans.close()


@pytest.mark.parametrize("env_id", sorted(ENV_IDS))
def test_same_seed_same_episodes(env_id, scene_dataset):
    def rollout(seed):
        env = gym.make(env_id, dataset=scene_dataset)
        env.action_space.seed(seed)
        out = []
        obs, info = env.reset(seed=seed)
        for _ in range(8):
            obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
            out.append((reward, json.dumps({k: np.asarray(v).tolist() for k, v in obs.items()})))
            if terminated or truncated:
                obs, info = env.reset()
        return out

    assert rollout(11) == rollout(11)
    assert rollout(11) != rollout(12)


@pytest.mark.parametrize("env_id", sorted(ENV_IDS))
def test_env_and_spaces_pickle(env_id, scene_dataset):
    env = gym.make(env_id, dataset=scene_dataset)
    obs, _ = env.reset(seed=5)
    clone = pickle.loads(pickle.dumps(env))
    assert pickle.loads(pickle.dumps(env.observation_space)) == env.observation_space
    assert pickle.loads(pickle.dumps(env.action_space)) == env.action_space
    obs_a, _ = env.reset(seed=9)
    obs_b, _ = clone.reset(seed=9)
    for key in obs_a:
        np.testing.assert_array_equal(obs_a[key], obs_b[key])
    action = env.action_space.sample()
    assert env.step(action)[1] == clone.step(action)[1]


def test_random_policy_rollouts(scene_dataset):
    env = gym.make("voxbench/VoxelRegistration-v0", dataset=scene_dataset)
    env.action_space.seed(1)
    rewards = []
    env.reset(seed=1)
    for _ in range(30):
        _, reward, terminated, _, info = env.step(env.action_space.sample())
        assert terminated and reward == -info["error_m"]
        rewards.append(reward)
        env.reset()
    assert np.all(np.isfinite(rewards)) and max(rewards) <= 0 and min(rewards) < 0
    scan = gym.make("voxbench/ScanRegistration-v0", dataset=scene_dataset)
    scan.action_space.seed(1)
    scan.reset(seed=1)
    steps, terminated = 0, False
    while not terminated:
        _, reward, terminated, truncated, info = scan.step(scan.action_space.sample())
        assert reward <= 0 and np.isfinite(reward) and not truncated
        steps += 1
    assert steps == 3  # frames per sequence in the test dataset
