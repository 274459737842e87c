"""Task building: sampling, truth under a known perturbation, bias labels on constructed objects."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from voxbench.recipes import parse_recipe
from voxbench.pose import make_pose
from voxbench.tasks import (
    fill_labels,
    perturbed_placement,
    sample_per_voxel,
    translation_at,
)
from voxbench.tasks.objects import _object_task
from pathlib import Path

GENERATORS = Path(__file__).resolve().parents[1] / "generators"


def test_sample_per_voxel_draws_without_replacement_when_enough_and_keeps_all_when_not():
    voxel_of = np.array([0] * 10 + [1] * 3 + [-1] * 4 + [2] * 5)
    idx = sample_per_voxel(voxel_of, np.array([0, 1, 2]), 5, key=7)
    assert idx.shape == (3, 5)
    assert np.all(voxel_of[idx[0]] == 0) and len(set(idx[0])) == 5  # 10 points: no repeats
    assert set(idx[1]) == {10, 11, 12}  # 3 points: all kept, the rest drawn again
    assert sorted(idx[2]) == [17, 18, 19, 20, 21]  # exactly 5: each once


def test_sample_per_voxel_rejects_an_empty_voxel():
    with pytest.raises(ValueError, match="no points"):
        sample_per_voxel(np.array([0, 0]), np.array([0, 1]), 2, key=0)


def test_a_voxel_sample_depends_on_its_own_points_key_and_id_only():
    # two voxels of 40 points and one of 3; then a point of voxel 0 moves to voxel 1 and a voxel
    # appears before them (the indices of every other voxel shift): voxel 2's sample is unchanged
    voxel_of = np.array([0] * 40 + [1] * 40 + [2] * 3 + [-1] * 5)
    ids = np.array([100, 200, 300])
    before = sample_per_voxel(voxel_of, np.array([0, 1, 2]), 10, key=11, ids=ids)
    moved = voxel_of.copy()
    moved[0] = 1
    shifted = np.concatenate([[3] * 20, np.where(moved >= 0, moved, -1)])  # voxel 3 first, 20 points
    after = sample_per_voxel(shifted, np.array([3, 0, 1, 2]), 10, key=11, ids=np.array([50, 100, 200, 300]))
    assert np.array_equal(after[3] - 20, before[2])  # the untouched voxel: the same points in the same order
    assert not np.array_equal(after[1] - 20, before[0])  # the voxel that lost a point: another sample
    # another key or another id: another sample; the same arguments: the same sample
    assert not np.array_equal(sample_per_voxel(voxel_of, np.array([0]), 10, key=12, ids=ids[:1]), before[:1])
    assert not np.array_equal(sample_per_voxel(voxel_of, np.array([0]), 10, key=11, ids=ids[1:2]), before[:1])
    assert np.array_equal(sample_per_voxel(voxel_of, np.array([0, 1, 2]), 10, key=11, ids=ids), before)


def test_keyed_draws_are_uniform_and_independent_of_the_item():
    from voxbench.kernels import keyed_uniform

    u = np.array([keyed_uniform(5, item, k) for item in range(200) for k in range(100)]).reshape(200, 100)
    assert 0.0 <= u.min() and u.max() < 1.0
    assert abs(u.mean() - 0.5) < 0.005 and abs(u.var() - 1 / 12) < 0.002
    assert abs(np.corrcoef(u[:-1].ravel(), u[1:].ravel())[0, 1]) < 0.02  # neighbouring items
    assert abs(np.corrcoef(u[:, :-1].ravel(), u[:, 1:].ravel())[0, 1]) < 0.02  # neighbouring counters


def test_correction_undoes_the_perturbation_and_t_true_aligns_the_means():
    T_kn = make_pose(Rotation.from_euler("z", 10, degrees=True).as_matrix(), [1.5, 0.2, 0.0])
    T_p = make_pose(Rotation.from_euler("xyz", [0.3, -0.2, 1.0], degrees=True).as_matrix(), [0.1, -0.2, 0.03])
    T_init, T_corr = perturbed_placement(T_kn, T_p)
    rng = np.random.default_rng(1)
    p = rng.normal(size=(50, 3)) * 5  # points in the new sensor frame
    truth = p @ T_kn[:3, :3].T + T_kn[:3, 3]
    placed = p @ T_init[:3, :3].T + T_init[:3, 3]
    np.testing.assert_allclose(placed @ T_corr[:3, :3].T + T_corr[:3, 3], truth, atol=1e-12)
    # t_true at the mean: adding it to the placed points moves their mean onto the true mean
    m = placed.mean(axis=0, keepdims=True)
    np.testing.assert_allclose(m + translation_at(T_corr, m), truth.mean(axis=0, keepdims=True), atol=1e-12)
    # a pure translation perturbation gives t_true = -(its translation rotated into the keyframe)
    _, T_corr2 = perturbed_placement(T_kn, make_pose(translation=[0.2, 0, 0]))
    np.testing.assert_allclose(translation_at(T_corr2, m)[0], -T_kn[:3, :3] @ [0.2, 0, 0], atol=1e-12)


def _sphere(n, rng, radius=1.0):
    v = rng.normal(size=(n, 3))
    return radius * v / np.linalg.norm(v, axis=1, keepdims=True)


@pytest.fixture
def recipe():
    return parse_recipe((GENERATORS / "modelnet40-uniform-mini.toml").read_text())


def _labelled(recipe, ref, new, t_true):
    task = _object_task(recipe, ref, new, 1.0, t_true, 0, np.random.default_rng(0), {"incidence_rad": 0.0, "frame": 0})
    values = {k: np.asarray(v)[None] for k, v in task.items()}
    fill_labels(values, recipe.dataset.bias_threshold_m)
    return values


def test_half_shadowed_object_is_labelled_biased_and_fully_visible_one_is_not(recipe):
    rng = np.random.default_rng(2)
    d = np.array([0.3, -0.1, 0.05])
    ref = _sphere(20000, rng)
    full = _sphere(20000, rng) + d
    half = _sphere(40000, rng)
    half = half[half[:, 0] > 0][:20000] + d  # the new scan sees only the x > 0 hemisphere
    visible = _labelled(recipe, ref, full, -d)
    shadowed = _labelled(recipe, ref, half, -d)
    assert not visible["bias_label"][0]
    assert shadowed["bias_label"][0]
    # the hemisphere's centroid sits r/2 = 0.5 m along +x: the D2D error is -0.5 m in x
    np.testing.assert_allclose(shadowed["err_full"][0], [-0.5, 0, 0], atol=0.02)
    np.testing.assert_allclose(visible["d2d_full"][0], -d, atol=0.02)


def test_object_task_points_are_in_the_voxel_local_frame(recipe):
    rng = np.random.default_rng(3)
    ref = _sphere(5000, rng) + [4.0, 1.0, 0.0]
    new = _sphere(5000, rng) + [4.2, 1.0, 0.0]
    v = _labelled(recipe, ref, new, np.array([-0.2, 0, 0]))
    np.testing.assert_allclose(v["mean_ref"][0], ref.mean(axis=0))
    assert v["points_ref"].shape == (1, 100, 3)
    np.testing.assert_allclose(v["points_ref"][0].mean(axis=0), 0, atol=0.25)
    np.testing.assert_allclose(v["d2d_sampled"][0], v["points_ref"][0].mean(0) - v["points_new"][0].mean(0))
    assert v["L"].all()  # a compact blob inside its box: every axis observable


# --------------------------------------------------------------------------------------
# Scene family: scan pairs, the converged placement, the frames table
# --------------------------------------------------------------------------------------


def tiny_forest(**perturbation):
    """forest-mini on a small stretch of forest (two pairs per sequence), with [perturbation] fields replaced."""
    import re

    text = (GENERATORS / "forest-mini.toml").read_text()
    text = text.replace("params = { length_m = 80.0 }", "params = { length_m = 60.0, width_m = 30.0 }")
    text = re.sub(r"(?m)^frames_per_sequence = .*$", "frames_per_sequence = 2", text)
    for key, value in perturbation.items():
        text = re.sub(rf"(?m)^{key} = .*$", f"{key} = {value}", text)
    return parse_recipe(text, path="tiny-forest.toml")


@pytest.fixture(scope="module")
def forest_pair():
    from voxbench.tasks import build_unit, scan_pair

    recipe = tiny_forest()
    return recipe, scan_pair(recipe, "train", 1), build_unit(recipe, "train", 1)


def test_scan_pair_poses_match_the_frames_table_of_its_unit(forest_pair):
    from voxbench.tasks import frame_poses

    recipe, pair, unit = forest_pair
    assert (pair.sequence, pair.keyframe_scan, pair.frame_index) == (0, 1, 1)
    assert pair.time_s == pytest.approx(recipe.scene.start_s + 0.1) and pair.compensation == "ego"
    poses = frame_poses(unit.frames, 0)
    np.testing.assert_allclose(poses["T_key_new"], pair.T_key_new, atol=1e-12)
    np.testing.assert_allclose(poses["T_init"], pair.T_init, atol=1e-12)
    np.testing.assert_allclose(poses["T_init_correction"], pair.T_correction, atol=1e-12)
    np.testing.assert_allclose(poses["T_residual"], pair.T_residual, atol=1e-9)
    np.testing.assert_allclose(unit.frames["T_correction"][0], pair.T_converged_correction, atol=1e-12)
    np.testing.assert_allclose(pair.T_init, pair.T_key_new @ pair.T_perturbation, atol=1e-12)
    np.testing.assert_allclose(pair.T_correction @ pair.T_init, pair.T_key_new, atol=1e-12)
    # the tasks' placement is off by the pair's drawn sigma (1-20 cm across), stored in its frames row
    assert unit.frames["placement_sigma_m"][0] == pair.placement_sigma_m
    assert 0.01 <= pair.placement_sigma_m <= 0.2
    assert np.linalg.norm(pair.T_residual[:3, 3]) < 5 * pair.placement_sigma_m
    np.testing.assert_allclose(pair.T_converged, pair.T_key_new @ pair.T_residual, atol=1e-12)
    # ego compensation: the scans' deskewed points, in float64; the voxels are the keyframe's
    np.testing.assert_array_equal(pair.points_ref, pair.key_scan.points_deskewed.astype(np.float64))
    np.testing.assert_array_equal(pair.points_new, pair.new_scan.points_deskewed.astype(np.float64))
    np.testing.assert_array_equal(pair.voxelization.voxel_of, pair.grid.fit(pair.points_ref).voxel_of)


def test_scene_tasks_are_binned_at_the_converged_placement_and_t_true_is_the_residual_correction(forest_pair):
    from voxbench.voxels import voxel_statistics

    _, pair, unit = forest_pair
    t = unit.tasks
    # recompute the voxels' new-scan means from the pair placed by T_converged
    placed = pair.points_new @ pair.T_converged[:3, :3].T + pair.T_converged[:3, 3]
    stats = voxel_statistics(placed, pair.voxelization.assign(placed), len(pair.voxelization.centers))
    np.testing.assert_allclose(t["mean_new"], stats.mean[t["voxel"]], atol=1e-9)
    # t_true: the residual correction's displacement R m + t - m at each voxel's new mean
    T = pair.T_key_new @ np.linalg.inv(pair.T_converged)
    m = t["mean_new"]
    np.testing.assert_allclose(t["t_true"], m @ T[:3, :3].T + T[:3, 3] - m, atol=1e-9)
    # its size, by hand: a rigid correction moves a point m by at most |t| + angle * |m|
    angle = np.arccos(np.clip((np.trace(T[:3, :3]) - 1) / 2, -1, 1))
    bound = np.linalg.norm(T[:3, 3]) + angle * np.linalg.norm(m, axis=1)
    assert (np.linalg.norm(t["t_true"], axis=1) <= bound + 1e-12).all() and np.abs(t["t_true"]).max() > 0


def test_a_translation_only_residual_gives_every_voxel_the_same_known_t_true():
    from voxbench.tasks import build_unit, scan_pair

    recipe = tiny_forest(residual_rotation_sigma_deg="[0.0, 0.0, 0.0]")
    pair, unit = scan_pair(recipe, "train", 0), build_unit(recipe, "train", 0)
    # placed by T_key_new @ Trans(r): the correction moves every point by -R_key_new r
    expect = -pair.T_key_new[:3, :3] @ pair.T_residual[:3, 3]
    np.testing.assert_allclose(pair.T_residual[:3, :3], np.eye(3), atol=1e-15)
    np.testing.assert_allclose(unit.tasks["t_true"], np.broadcast_to(expect, unit.tasks["t_true"].shape), atol=1e-12)
    zero = build_unit(
        tiny_forest(residual_rotation_sigma_deg="[0.0, 0.0, 0.0]", residual_translation_sigma_m="[0.0, 0.0, 0.0]"),
        "train",
        0,
    )
    np.testing.assert_allclose(zero.tasks["t_true"], 0.0, atol=1e-12)  # placed at the truth: nothing to correct
    np.testing.assert_allclose(zero.frames["T_correction"][0], np.eye(4), atol=1e-12)


def test_scan_pair_takes_the_recipes_compensation_and_refuses_other_families_and_indices():
    import re

    from voxbench.tasks import scan_pair

    text = re.sub(r"(?m)^compensation = .*$", 'compensation = "none"', tiny_forest().text)
    raw = scan_pair(parse_recipe(text, path="raw.toml"), "train", 0)
    np.testing.assert_array_equal(raw.points_ref, raw.key_scan.points.astype(np.float64))
    assert raw.compensation == "none"
    with pytest.raises(IndexError, match=r"tiny-forest\.toml: scan pair 6 outside split 'train' of 6 pairs"):
        scan_pair(tiny_forest(), "train", 6)
    with pytest.raises(ValueError, match="scene-family recipe"):
        scan_pair(parse_recipe((GENERATORS / "modelnet40-uniform-mini.toml").read_text()), "train", 0)
