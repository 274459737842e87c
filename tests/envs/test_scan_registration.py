"""Tests of voxbench/envs/scan_registration.py: sequences, padded voxel features, keep masks and the scan solve."""

import numpy as np
import pytest

from voxbench.data import open_dataset
from voxbench.envs.scan_registration import ScanRegistrationEnv, rotation_angle_rad, solve_frame


def _split(path, split="test"):
    with open_dataset(path) as ds:
        return ds[split].arrays(), ds[split].frames()


def _frame_rows(tasks, frame):
    return np.flatnonzero(tasks["frame"] == frame)


def _exact(tasks, rows):
    """(K,) bool: the voxels whose new points were not shifted (their compact D2D error is 0)."""
    return np.linalg.norm(tasks["err_full_compact"][rows], axis=1) < 1e-9


def test_rotation_angle_of_a_known_rotation():
    c, s = np.cos(0.3), np.sin(0.3)
    assert rotation_angle_rad(np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])) == pytest.approx(0.3)
    assert rotation_angle_rad(np.eye(3)) == 0.0


def test_solve_frame_recovers_the_correction_from_unbiased_voxels(scene_dataset):
    tasks, frames = _split(scene_dataset)
    rows = _frame_rows(tasks, 0)
    vox = {k: tasks[k][rows] for k in tasks}
    keep = _exact(tasks, rows)
    T = solve_frame(vox, keep)
    np.testing.assert_allclose(T, frames["T_correction"][0], atol=1e-6)
    T_all = solve_frame(vox, np.ones(len(rows), bool))
    assert np.linalg.norm(T_all[:3, 3] - frames["T_correction"][0][:3, 3]) > 1e-3
    np.testing.assert_array_equal(solve_frame({k: v[:0] for k, v in vox.items()}, np.zeros(0, bool)), np.eye(4))


def test_episode_walks_one_sequence_in_time_order(scene_dataset):
    tasks, frames = _split(scene_dataset)
    env = ScanRegistrationEnv(dataset=scene_dataset)
    obs, info = env.reset(seed=0)
    seq = info["sequence"]
    expected = np.flatnonzero(frames["sequence"] == seq)
    expected = expected[np.argsort(frames["time_s"][expected], kind="stable")]
    seen, terminated = [info["next_frame"]], False
    while not terminated:
        obs, reward, terminated, truncated, info = env.step(obs["mask"].copy())
        assert truncated is False
        seen.append(info["next_frame"])
    assert seen[:-1] == expected.tolist() and seen[-1] == -1
    assert obs["mask"].sum() == 0 and obs in env.observation_space


def test_observation_pads_the_frames_voxels(scene_dataset):
    tasks, _ = _split(scene_dataset)
    env = ScanRegistrationEnv(dataset=scene_dataset)
    counts = np.bincount(tasks["frame"])
    assert env.max_voxels == counts.max()
    obs, info = env.reset(seed=2)
    rows = _frame_rows(tasks, info["next_frame"])
    n = len(rows)
    assert obs["mask"].sum() == n and obs["mask"][:n].all()
    np.testing.assert_allclose(obs["d2d_full"][:n], tasks["d2d_full"][rows], rtol=1e-6, atol=1e-6)
    compact = np.where(tasks["L"][rows], np.einsum("vji,vj->vi", tasks["U"][rows], tasks["d2d_full"][rows]), 0)
    np.testing.assert_allclose(obs["d2d_compact"][:n], compact, atol=1e-6)
    np.testing.assert_allclose(obs["range_m"][:n], np.linalg.norm(tasks["mean_ref"][rows], axis=1), rtol=1e-6)
    np.testing.assert_array_equal(obs["counts"][:n, 0], tasks["count_ref"][rows])
    np.testing.assert_allclose(obs["center"][:n], tasks["center"][rows], rtol=1e-6)
    assert not obs["d2d_full"][n:].any() and not obs["L"][n:].any()
    assert obs in env.observation_space


def test_rejecting_the_biased_voxels_removes_the_error(scene_dataset):
    tasks, frames = _split(scene_dataset)
    env = ScanRegistrationEnv(dataset=scene_dataset)
    obs, info = env.reset(seed=0)
    rows = _frame_rows(tasks, info["next_frame"])
    keep_all = obs["mask"].copy()
    _, reward_all, _, _, info_all = env.step(keep_all)
    obs, info = env.reset(seed=0)
    keep = obs["mask"].copy()
    keep[: len(rows)] = _exact(tasks, rows)
    _, reward, _, _, info = env.step(keep)
    assert reward == pytest.approx(0.0, abs=1e-6)
    assert reward_all < -1e-3
    assert info["n_rejected"] == int((~_exact(tasks, rows)).sum()) > 0 and info_all["n_rejected"] == 0
    assert info["n_kept"] + info["n_rejected"] == info["n_voxels"] == len(rows)
    T_corr = frames["T_correction"][info["frame"]]
    np.testing.assert_array_equal(info["T_correction"], T_corr)
    assert -reward_all == pytest.approx(np.linalg.norm(info_all["T_estimate"][:3, 3] - T_corr[:3, 3]))
    assert info_all["translation_error_m"] == -reward_all


def test_score_action_rejects_above_the_threshold(scene_dataset):
    tasks, _ = _split(scene_dataset)
    by_mask = ScanRegistrationEnv(dataset=scene_dataset)
    by_score = ScanRegistrationEnv(dataset=scene_dataset, action_type="score", threshold=0.5)
    assert by_score.action_space.shape == (by_mask.max_voxels,)
    obs, info = by_mask.reset(seed=4)
    by_score.reset(seed=4)
    rows = _frame_rows(tasks, info["next_frame"])
    score = np.zeros(by_mask.max_voxels, np.float32)
    score[: len(rows)] = np.where(tasks["bias_label"][rows], 0.9, 0.1)
    keep = (score <= 0.5).astype(np.int8)
    _, r_mask, _, _, i_mask = by_mask.step(keep)
    _, r_score, _, _, i_score = by_score.step(score)
    assert r_mask == r_score and i_mask["n_rejected"] == i_score["n_rejected"]


def test_info_has_the_same_keys_at_reset_and_step(scene_dataset):
    env = ScanRegistrationEnv(dataset=scene_dataset)
    obs, before = env.reset(seed=0)
    _, _, _, _, after = env.step(env.action_space.sample())
    assert before.keys() == after.keys()
    for key in before:
        assert type(before[key]) is type(after[key]), key
    assert np.isnan(before["T_correction"]).all() and np.isnan(before["translation_error_m"])
    assert before["frame"] == -1 and after["frame"] == before["next_frame"]


def test_max_voxels_truncates_and_reports_it(scene_dataset):
    tasks, _ = _split(scene_dataset)
    env = ScanRegistrationEnv(dataset=scene_dataset, max_voxels=3)
    obs, info = env.reset(seed=0)
    n = len(_frame_rows(tasks, info["next_frame"]))
    assert obs["mask"].tolist() == [1, 1, 1]
    _, _, _, _, info = env.step(np.ones(3, np.int8))
    assert info["n_voxels"] == 3 and info["n_truncated"] == n - 3


@pytest.mark.parametrize("bad", [2.5, True, 0])
def test_max_voxels_must_be_a_positive_whole_number(scene_dataset, bad):
    with pytest.raises(ValueError, match=rf"max_voxels must be (an integer|>= 1), got {bad!r}"):
        ScanRegistrationEnv(dataset=scene_dataset, max_voxels=bad)


def test_reset_options_pick_a_sequence(scene_dataset):
    env = ScanRegistrationEnv(dataset=scene_dataset)
    assert env.reset(options={"sequence": 1})[1]["sequence"] == 1
    with pytest.raises(ValueError, match="sequence"):
        env.reset(options={"sequence": 9})


def test_object_dataset_has_no_frames_to_register(object_dataset):
    with pytest.raises(ValueError, match="no frames table"):
        ScanRegistrationEnv(dataset=object_dataset)


def test_bad_action_is_named(scene_dataset):
    env = ScanRegistrationEnv(dataset=scene_dataset)
    env.reset(seed=0)
    with pytest.raises(ValueError, match="entries"):
        env.step(np.ones(2, np.int8))
    with pytest.raises(ValueError, match="action_type"):
        ScanRegistrationEnv(dataset=scene_dataset, action_type="bits")
