"""Tests of voxbench.kitti (the KITTI odometry layout, read and written) and of the ``kitti`` recipe family
(voxbench.tasks.kitti_pair / build_kitti_unit) that cuts tasks from a folder in that layout: the export of a
-mini scene recipe, its round trip through the kitti family, KISS-ICP's own pipeline on the export, a
hand-made KITTI folder with a non-identity Tr, camera-0 poses and SemanticKITTI labels, and every bad input."""

from __future__ import annotations

import json
import os
import re
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from voxbench import kitti
from voxbench.cli import main
from voxbench.data.schema import TASK_FIELDS
from voxbench.kitti import KittiFormatError
from voxbench.recipes import RecipeError, load_recipe, parse_recipe
from voxbench.tasks import (
    build_unit,
    compensated_points,
    kitti_pair,
    local_incidence,
    scan_pair,
    scene_and_trajectory,
    sequence_scan,
)

ROOT = Path(__file__).resolve().parents[1]
FOREST_MINI = ROOT / "generators" / "forest-mini.toml"
#: KISS-ICP's own pipeline on the forest-mini export: largest per-pair translation (m) and rotation (rad) error.
KISS_TOLERANCE_M = 0.10
KISS_TOLERANCE_RAD = 0.005


def pose(rotvec_deg=(0.0, 0.0, 0.0), translation=(0.0, 0.0, 0.0)) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = Rotation.from_rotvec(np.deg2rad(rotvec_deg)).as_matrix()
    T[:3, 3] = translation
    return T


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    """forest-mini's test split exported (no stored dataset: an empty data folder)."""
    base = tmp_path_factory.mktemp("kitti")
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("VOXBENCH_DATA_DIR", str(base / "data"))
        kitti.export_kitti(FOREST_MINI, base / "export")
    return base / "export"


# --------------------------------------------------------------------------------------
# export
# --------------------------------------------------------------------------------------


def test_export_writes_each_scan_compensated_in_its_start_frame_with_its_pose_time_and_firing_times(exported):
    recipe = load_recipe(FOREST_MINI)
    seq = kitti.open_sequence(exported, "00")
    assert len(seq) == 5  # 4 test pairs of sequence 0 with stride 1: scans 0-4
    _, trajectory = scene_and_trajectory(recipe, "test", 0)
    for k in (0, 4):
        scan = sequence_scan(recipe, "test", 0, k)
        data = seq.scan(k)
        assert (exported / "sequences/00/velodyne" / f"{k:06d}.bin").stat().st_size == 16 * len(scan.points)
        expected = compensated_points(scan, trajectory, "ego", 0.1).astype(np.float32)
        np.testing.assert_array_equal(data[:, :3], expected)
        np.testing.assert_allclose(data[:, 3], np.cos(scan.incidence_rad), atol=1e-6)  # the intensity stand-in
        stamps = np.load(exported / "sequences/00/timestamps" / f"{k:06d}.npy")
        np.testing.assert_allclose(stamps, scan.time_s - scan.t0, atol=1e-12)
        assert 0.0 <= stamps.min() and stamps.max() < 0.1  # one sweep of a 10 Hz sensor
        assert seq.times[k] == pytest.approx(scan.t0, abs=1e-9)
    np.testing.assert_array_equal(seq.poses[0], np.eye(4))  # KITTI's world: the first scan's frame
    np.testing.assert_array_equal(seq.Tr, np.eye(4))
    for index in (0, 3):
        pair = scan_pair(recipe, "test", index)
        got = np.linalg.inv(seq.poses[index]) @ seq.poses[index + 1]
        np.testing.assert_allclose(got, pair.T_key_new, atol=1e-12)
    record = json.loads((exported / "voxbench.json").read_text())
    assert record["dataset_id"] == "voxbench/forest-mini-v3" and record["compensation"] == "ego"
    assert record["recipe"] == FOREST_MINI.read_text() and record["sensor"]["preset"] == "hdl64e"
    assert record["content_hash"] is None and record["regeneration_checked"] is False
    assert record["sequences"]["00"] == {"voxbench_sequence": 0, "scans": 5, "pairs": 4, "first_unit": 0, "t0_s": 1.0}


def test_export_twice_is_byte_identical_and_the_cli_writes_the_same(exported, tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("VOXBENCH_DATA_DIR", str(tmp_path / "data"))
    assert main(["export-kitti", str(FOREST_MINI), "--out", str(tmp_path / "again"), "-q"]) == 0
    assert "sequence 00: 5 scans, 4 pairs" in capsys.readouterr().out
    files = sorted(p.relative_to(exported) for p in exported.rglob("*") if p.is_file())
    assert files == sorted(p.relative_to(tmp_path / "again") for p in (tmp_path / "again").rglob("*") if p.is_file())
    assert len(files) == 5 * 3 + 5  # per scan .bin, .npy, .label; calib, times, poses, voxbench.json, the import recipe
    for f in files:
        assert (exported / f).read_bytes() == (tmp_path / "again" / f).read_bytes(), f
    assert main(["export-kitti", str(FOREST_MINI), "--out", str(tmp_path / "again"), "-q"]) == 2  # exists
    assert "exists" in capsys.readouterr().err


def test_max_frames_exports_the_first_pairs_only_and_its_import_recipe_cuts_them(tmp_path, monkeypatch):
    monkeypatch.setenv("VOXBENCH_DATA_DIR", str(tmp_path / "data"))
    summary = kitti.export_kitti(FOREST_MINI, tmp_path / "two", max_frames=2)
    assert summary.sequences["00"]["scans"] == 3 and summary.record["pairs"] == 2
    assert load_recipe(tmp_path / "two" / kitti.IMPORT_RECIPE).splits.test == 2
    with pytest.raises(ValueError, match="max_frames must be >= 1"):
        kitti.export_kitti(FOREST_MINI, tmp_path / "none", max_frames=0)


def test_an_export_that_fails_leaves_nothing_under_the_final_name(tmp_path, monkeypatch):
    monkeypatch.setenv("VOXBENCH_DATA_DIR", str(tmp_path / "data"))
    written = []

    def fail_on_third(path, points, intensity):
        written.append(path)
        if len(written) == 3:
            raise OSError("disk full")
        np.zeros(4, np.float32).tofile(path)

    monkeypatch.setattr(kitti, "write_scan", fail_on_third)
    with pytest.raises(OSError, match="disk full"):
        kitti.export_kitti(FOREST_MINI, tmp_path / "out")
    assert not (tmp_path / "out").exists()
    assert list(tmp_path.iterdir()) == []  # no temporary folder left either


def test_export_of_a_dataset_checks_the_regenerated_scans_and_records_its_content_hash(tmp_path, monkeypatch):
    from voxbench.generate import generate

    text = (
        FOREST_MINI.read_text()
        .replace("train = 6", "train = 0")
        .replace("val = 2", "val = 0")
        .replace("test = 4", "test = 1")
    )
    recipe_path = tmp_path / "forest-mini.toml"
    recipe_path.write_text(text)
    summary = generate(recipe_path, tmp_path / "one.h5", progress=False)
    record = kitti.export_kitti(tmp_path / "one.h5", tmp_path / "out").record
    assert record["content_hash"] == summary.content_hash and record["regeneration_checked"] is True
    assert record["recipe"] == text
    # a dataset made by another recipe (another seed) is refused, naming it
    other = tmp_path / "other.toml"
    other.write_text(text.replace("seed = 3", "seed = 4"))
    generate(other, tmp_path / "other.h5", progress=False)
    monkeypatch.setenv("VOXBENCH_DATA_DIR", str(tmp_path / "data"))
    (tmp_path / "data" / "voxbench").mkdir(parents=True)
    os.replace(tmp_path / "other.h5", tmp_path / "data" / "voxbench" / "forest-mini-v3.h5")
    from voxbench.regeneration import RegenerationError

    with pytest.raises(RegenerationError, match="forest-mini-v3"):
        kitti.export_kitti(recipe_path, tmp_path / "out2")
    assert not (tmp_path / "out2").exists()


def test_export_refuses_another_family_and_an_empty_split(tmp_path):
    with pytest.raises(ValueError, match="scene-family"):
        kitti.export_kitti(ROOT / "generators" / "modelnet40-uniform-mini.toml", tmp_path / "a")
    with pytest.raises(ValueError, match="split 'val' is empty"):
        kitti.export_kitti(ROOT / "generators" / "control-static-mini.toml", tmp_path / "b", split="val")


# --------------------------------------------------------------------------------------
# round trip: the export cut by the kitti family = the scene family's tasks
# --------------------------------------------------------------------------------------

#: Causes the kitti family computes otherwise (from points, not meshes) or cannot compute.
NOT_COMPARED = {"incidence_rad", "overlap", "sweep_smear_m"}


def test_round_trip_gives_the_scene_familys_voxels_labels_and_causes(exported):
    scene = load_recipe(FOREST_MINI)
    imported = load_recipe(exported / kitti.IMPORT_RECIPE)
    assert imported.dataset.family == "kitti" and imported.source.frame_stride == scene.scene.frame_stride
    for index in (0, 3):
        a, b = build_unit(scene, "test", index), build_unit(imported, "test", index)
        assert len(a) == len(b) > 100
        np.testing.assert_array_equal(a.tasks["voxel"], b.tasks["voxel"])
        for f in TASK_FIELDS:
            if f.name in NOT_COMPARED:
                continue
            x, y = a.tasks[f.name], b.tasks[f.name]
            if x.dtype.kind in "biu":
                np.testing.assert_array_equal(x, y, err_msg=f.name)
            else:  # float32 points read back: the same floats, composed through text poses (17 digits)
                np.testing.assert_allclose(y, x, rtol=0, atol=1e-6, err_msg=f.name)
        np.testing.assert_array_equal(a.tasks["bias_label"], b.tasks["bias_label"])
        np.testing.assert_allclose(b.frames["T_correction"], a.frames["T_correction"], atol=1e-12)
        np.testing.assert_array_equal(b.frames["T_perturbation"], a.frames["T_perturbation"])
        assert np.isnan(b.tasks["overlap"]).all() and np.isnan(b.tasks["sweep_smear_m"]).all()  # need the meshes
        # incidence from local normals estimates the mesh's: close on most voxels (foliage is rough)
        diff = np.abs(b.tasks["incidence_rad"] - a.tasks["incidence_rad"])
        assert np.median(diff) < 0.1


def test_kitti_pair_feeds_voxbenchs_scan_solver_as_the_scene_pair_does(exported):
    from voxbench.scan.frames import register_scan_pair

    scene = scan_pair(load_recipe(FOREST_MINI), "test", 1)
    pair = kitti_pair(load_recipe(exported / kitti.IMPORT_RECIPE), "test", 1)
    np.testing.assert_allclose(pair.T_init, scene.T_init, atol=1e-12)
    _, e_scene = register_scan_pair(scene)
    _, e_kitti = register_scan_pair(pair)
    assert e_kitti.translation_m == pytest.approx(e_scene.translation_m, abs=1e-6)
    assert e_kitti.translation_m < 0.05


def test_kiss_icp_pipeline_on_the_export_tracks_the_ground_truth(exported):
    pytest.importorskip("kiss_icp", reason='KISS-ICP is the peers extra: pip install -e ".[peers]"')
    from voxbench.scan import peers

    rows = peers.kiss_pipeline_rows(exported, "00")
    assert [r["frame"] for r in rows] == [0, 1, 2, 3]
    assert {r["method"] for r in rows} == {peers.KISS_PIPELINE_ROW}
    for r in rows:
        assert r["translation_m"] < KISS_TOLERANCE_M and r["rotation_rad"] < KISS_TOLERANCE_RAD, r
    poses = peers.kiss_pipeline(exported, "00")
    truth = kitti.open_sequence(exported, "00").poses
    # over the sequence (4 scans, 6-9 m): its end within the per-pair tolerance times the pairs
    assert np.linalg.norm(poses[-1][:3, 3] - truth[-1][:3, 3]) < 4 * KISS_TOLERANCE_M
    # its KITTI loader (KITTI's vertical-angle correction of each scan, which a simulated sensor does not need)
    for r in peers.kiss_pipeline_rows(exported, "00", dataloader="kitti"):
        assert r["translation_m"] < KISS_TOLERANCE_M and r["rotation_rad"] < KISS_TOLERANCE_RAD, r
    with pytest.raises(ValueError, match="dataloader"):
        peers.kiss_pipeline(exported, "00", dataloader="ouster")


# --------------------------------------------------------------------------------------
# a hand-made KITTI folder: non-identity Tr, camera-0 poses, SemanticKITTI labels
# --------------------------------------------------------------------------------------

TR = pose((90.0, -90.0, 0.0), (0.27, -0.08, -0.06))  # a velodyne-to-camera-0 transform, not the identity
CUBE_CENTRES = np.array([[11.0, 1.0, 1.0], [11.0, -1.0, 1.0]])  # middles of two 2 m cartesian voxels


def write_folder(root: Path, rng, *, sequence="04", n_scans=3, labels=True, with_poses=True) -> np.ndarray:
    """Two 1 m cubes of 200 points each, scanned from velodyne poses V_k; written with KITTI's camera-0 poses
    ``P_k = Tr V_k Tr^-1``. Labels of every scan: cube 0 is 120 car (10) + 80 moving-car (252), cube 1
    vegetation (70). Returns the velodyne poses (n_scans, 4, 4)."""
    world = np.concatenate([c + rng.uniform(-0.5, 0.5, (200, 3)) for c in CUBE_CENTRES])
    V = np.array([pose((0.0, 0.0, 0.4 * k), (0.3 * k, 0.05 * k, 0.0)) for k in range(n_scans)])
    folder = root / "sequences" / sequence
    (folder / "velodyne").mkdir(parents=True)
    label = np.r_[np.full(120, 10), np.full(80, 252), np.full(200, 70)].astype("<u4")
    for k in range(n_scans):
        points = (world - V[k][:3, 3]) @ V[k][:3, :3]
        kitti.write_scan(folder / "velodyne" / f"{k:06d}.bin", points, np.ones(len(points)))
        if labels:
            (folder / "labels").mkdir(exist_ok=True)
            label.tofile(folder / "labels" / f"{k:06d}.label")
    tr = " ".join(f"{v:.17e}" for v in TR[:3].ravel())
    (folder / "calib.txt").write_text(
        "".join(f"P{i}: " + " ".join(["1"] * 12) + "\n" for i in range(4)) + f"Tr: {tr}\n"
    )
    (folder / "times.txt").write_text("".join(f"{0.1 * k:e}\n" for k in range(n_scans)))
    if with_poses:
        (root / "poses").mkdir(exist_ok=True)
        (root / "poses" / f"{sequence}.txt").write_text(kitti.pose_text(TR @ V @ np.linalg.inv(TR)))
    return V


def folder_recipe(root: Path, sequences=("04",), pairs: int = 2) -> str:
    return f"""
[dataset]
name = "hand-kitti"
version = 1
family = "kitti"
seed = 1
points_per_voxel = 50
[splits]
test = {pairs}
[source]
path = "{root}"
sequences = {json.dumps(list(sequences))}
frames_per_sequence = {pairs}
[grid]
kind = "cartesian"
edge_m = 2.0
min_points = 50
"""


def test_camera_poses_are_turned_into_velodyne_poses_by_tr(tmp_path):
    V = write_folder(tmp_path, np.random.default_rng(0))
    seq = kitti.open_sequence(tmp_path, 4)
    np.testing.assert_allclose(seq.Tr, TR, atol=1e-12)
    np.testing.assert_allclose(seq.poses, V, atol=1e-12)  # Tr^-1 (Tr V Tr^-1) Tr
    np.testing.assert_allclose(seq.times, [0.0, 0.1, 0.2])


def test_kitti_family_on_a_hand_made_folder_labels_truth_and_causes(tmp_path):
    V = write_folder(tmp_path, np.random.default_rng(1))
    recipe = parse_recipe(folder_recipe(tmp_path))
    pair = kitti_pair(recipe, "test", 1)
    np.testing.assert_allclose(pair.T_key_new, np.linalg.inv(V[1]) @ V[2], atol=1e-12)
    assert pair.speed_mps == pytest.approx(np.linalg.norm([0.3, 0.05]) / 0.1, rel=1e-6)
    unit = build_unit(recipe, "test", 1)
    t = unit.tasks
    assert len(unit) == 2 and (t["count_ref"] == 200).all() and (t["count_new"] == 200).all()
    # the same points in both scans: the residual correction carries the new mean onto the keyframe's exactly
    np.testing.assert_allclose(t["t_true"], t["mean_ref"] - t["mean_new"], atol=1e-5)
    np.testing.assert_allclose(t["err_full"], 0.0, atol=1e-5)
    assert not t["bias_label"].any()
    np.testing.assert_allclose(t["range_m"], np.linalg.norm(t["mean_ref"], axis=1))
    order = np.argsort(t["mean_ref"][:, 1])[::-1]  # cube 0 (the car, y = +1 in the world) has the larger y
    names = kitti.semantic_kitti_space().names
    car, veg = order
    assert names[t["class_id"][car]] == "car" and names[t["class_id"][veg]] == "vegetation"
    assert t["moving_share"][car] == pytest.approx(0.4) and t["moving_share"][veg] == 0.0
    assert t["foliage_share"][car] == 0.0 and t["foliage_share"][veg] == 1.0
    assert np.isnan(t["overlap"]).all() and np.isnan(t["sweep_smear_m"]).all()
    assert unit.frames["sequence"][0] == 4


def test_without_labels_the_class_causes_are_unavailable(tmp_path):
    write_folder(tmp_path, np.random.default_rng(2), labels=False)
    t = build_unit(parse_recipe(folder_recipe(tmp_path)), "test", 0).tasks
    assert (t["class_id"] == -1).all() and np.isnan(t["moving_share"]).all() and np.isnan(t["foliage_share"]).all()
    assert np.isfinite(t["incidence_rad"]).all()


def test_local_incidence_of_a_ground_plane_is_the_beam_angle_to_its_normal():
    x, y = np.meshgrid(np.linspace(4, 14, 60), np.linspace(-5, 5, 60))
    points = np.c_[x.ravel(), y.ravel(), np.full(x.size, -2.0)]  # flat ground 2 m below the sensor
    got = local_incidence(points)
    want = np.arccos(2.0 / np.linalg.norm(points, axis=1))  # normal (0, 0, 1)
    np.testing.assert_allclose(got, want, atol=1e-6)


def test_a_kitti_test_sequence_without_poses_cannot_be_labelled(tmp_path):
    write_folder(tmp_path, np.random.default_rng(3), sequence="11", with_poses=False)
    seq = kitti.open_sequence(tmp_path, "11")
    assert seq.poses is None and len(seq) == 3
    with pytest.raises(KittiFormatError, match=r"poses/11\.txt: missing.*cannot be labelled.*11-21"):
        build_unit(parse_recipe(folder_recipe(tmp_path, sequences=("11",))), "test", 0)


def test_a_pair_past_the_last_scan_names_the_sequence(tmp_path):
    write_folder(tmp_path, np.random.default_rng(4))
    recipe = parse_recipe(folder_recipe(tmp_path, pairs=3))
    with pytest.raises(KittiFormatError, match=r"sequences/04: pair 2 .* needs scan 3, the sequence has 3"):
        build_unit(recipe, "test", 2)


# --------------------------------------------------------------------------------------
# bad input, one by one: each names the file (and line)
# --------------------------------------------------------------------------------------


def test_a_folder_without_sequences(tmp_path):
    with pytest.raises(KittiFormatError, match=re.escape(f"{tmp_path}: no sequences/ folder")):
        kitti.open_sequence(tmp_path, "00")


def test_a_sequence_id_that_is_not_there(tmp_path):
    write_folder(tmp_path, np.random.default_rng(5))
    with pytest.raises(KittiFormatError, match=r"sequences/07: no sequence 07 .*present: 04"):
        kitti.open_sequence(tmp_path, 7)
    with pytest.raises(KittiFormatError, match="sequence id 'x7'"):
        kitti.open_sequence(tmp_path, "x7")


def test_a_bin_whose_size_is_not_a_multiple_of_16(tmp_path):
    write_folder(tmp_path, np.random.default_rng(6))
    path = tmp_path / "sequences/04/velodyne/000001.bin"
    path.write_bytes(path.read_bytes()[:-4])
    with pytest.raises(KittiFormatError, match=r"000001\.bin: 6396 bytes is not a multiple of 16"):
        kitti.open_sequence(tmp_path, 4).scan(1)


def test_a_poses_file_with_a_wrong_line_count_or_numbers_on_a_line(tmp_path):
    write_folder(tmp_path, np.random.default_rng(7))
    path = tmp_path / "poses/04.txt"
    good = path.read_text().splitlines()
    path.write_text("\n".join(good[:2]) + "\n")
    with pytest.raises(KittiFormatError, match=r"poses/04\.txt: 2 poses \(lines\), but the sequence has 3 scans"):
        kitti.open_sequence(tmp_path, 4)
    path.write_text("\n".join([good[0], good[1] + " 1.0", good[2]]) + "\n")
    with pytest.raises(KittiFormatError, match=r"poses/04\.txt, line 2: 13 numbers, expected 12"):
        kitti.open_sequence(tmp_path, 4)
    tokens = good[2].split()
    tokens[3] = "nope"
    path.write_text("\n".join([good[0], good[1], " ".join(tokens)]) + "\n")
    with pytest.raises(KittiFormatError, match=r"poses/04\.txt, line 3: 'nope' is not a number"):
        kitti.open_sequence(tmp_path, 4)


def test_a_non_rigid_pose(tmp_path):
    write_folder(tmp_path, np.random.default_rng(8))
    path = tmp_path / "poses/04.txt"
    lines = path.read_text().splitlines()
    scaled = np.array(lines[1].split(), dtype=float).reshape(3, 4)
    scaled[:, :3] *= 1.01  # a 1 % scale: not a rotation
    lines[1] = " ".join(f"{v:.9e}" for v in scaled.ravel())
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(KittiFormatError, match=r"poses/04\.txt, line 2: not a rigid pose"):
        kitti.open_sequence(tmp_path, 4)


def test_a_missing_or_bad_calib(tmp_path):
    write_folder(tmp_path, np.random.default_rng(9))
    calib = tmp_path / "sequences/04/calib.txt"
    text = calib.read_text()
    calib.unlink()
    with pytest.raises(KittiFormatError, match=r"sequences/04/calib\.txt: missing"):
        kitti.open_sequence(tmp_path, 4)
    calib.write_text(text.replace("Tr:", "Tx:"))
    with pytest.raises(KittiFormatError, match=r"calib\.txt: no 'Tr:' line"):
        kitti.open_sequence(tmp_path, 4)
    calib.write_text(text.replace("P2: 1 1", "P2: 1"))
    with pytest.raises(KittiFormatError, match=r"calib\.txt, line 3: expected 'KEY: <12 numbers>'"):
        kitti.open_sequence(tmp_path, 4)


def test_scans_numbered_with_a_gap_and_labels_of_the_wrong_size(tmp_path):
    write_folder(tmp_path, np.random.default_rng(10))
    velodyne = tmp_path / "sequences/04/velodyne"
    os.replace(velodyne / "000001.bin", velodyne / "000005.bin")
    with pytest.raises(KittiFormatError, match=r"000002\.bin: expected 000001\.bin"):
        kitti.open_sequence(tmp_path, 4)
    os.replace(velodyne / "000005.bin", velodyne / "000001.bin")
    (tmp_path / "sequences/04/labels/000000.label").write_bytes(b"\0" * 8)
    with pytest.raises(KittiFormatError, match=r"000000\.label: 8 bytes, expected 1600"):
        kitti.open_sequence(tmp_path, 4).labels(0, 400)


def test_kitti_recipes_are_checked_before_any_work(tmp_path):
    with pytest.raises(RecipeError, match="source.path"):
        parse_recipe(folder_recipe(tmp_path).replace(f'path = "{tmp_path}"', 'path = ""'))
    with pytest.raises(RecipeError, match=r"splits.test.*3 pairs, but source.sequences has 1 sequences"):
        parse_recipe(folder_recipe(tmp_path).replace("test = 2", "test = 3"))
    with pytest.raises(RecipeError, match="source.sequences"):
        parse_recipe(folder_recipe(tmp_path, sequences=("4a",)))
