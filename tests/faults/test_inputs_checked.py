"""Inputs once accepted silently, or checked late: each is refused before any work, in one message naming it:
PointNet weights files, recipe values out of their declared range, KITTI files, environment
reset options and the leaderboard's --kitti and --out."""

from __future__ import annotations

import dataclasses
import os
import re
from pathlib import Path

import numpy as np
import pytest

from voxbench import kitti
from voxbench.estimators import EstimatorLoadError, load
from voxbench.kitti import KittiFormatError
from voxbench.recipes import _SECTIONS, RecipeError, parse_recipe

GENERATORS = Path(__file__).resolve().parents[2] / "generators"


# --------------------------------------------------------------------------------------
# baselines/pointnet: an explicitly named weights file must be usable
# --------------------------------------------------------------------------------------


@pytest.mark.parametrize("kind", ["missing", "folder", "device"])
def test_pointnet_weights_that_cannot_be_used_are_named(tmp_path, kind):
    weights = {"missing": str(tmp_path / "nope.pt"), "folder": str(tmp_path), "device": "/dev/null"}[kind]
    what = {"missing": "no such weights file", "folder": "is a folder", "device": "is a character device"}[kind]
    with pytest.raises(EstimatorLoadError, match=rf"^pointnet: weights='{re.escape(weights)}': .*{what}"):
        load("baselines/pointnet", weights=weights)


def test_pointnet_relative_weights_are_relative_to_the_working_folder(tmp_path, monkeypatch):
    trained = load("baselines/pointnet", weights=None)
    trained.save(tmp_path)
    monkeypatch.chdir(tmp_path)
    assert load("baselines/pointnet", weights="weights-small.pt").weights_path == tmp_path / "weights-small.pt"
    with pytest.raises(EstimatorLoadError, match=re.escape(f"{tmp_path / 'config.toml'}: no such weights file")):
        load("baselines/pointnet", weights="config.toml")  # the baseline folder's own file, not the working one's


def test_pointnet_weights_with_a_dataset_are_refused(tmp_path):
    with pytest.raises(EstimatorLoadError, match=r"weights='x\.pt' and a dataset \(voxbench/d-v1\) given"):
        load("baselines/pointnet", weights="x.pt", dataset=("voxbench/d-v1", "0" * 64))


@pytest.mark.parametrize(
    "settings, message",
    [
        ({"inference": {"device": "gpu"}}, r"InferenceConfig\.device: must be 'auto', 'cpu' or 'cuda', got 'gpu'"),
        ({"inference": {"threads": -2}}, r"InferenceConfig\.threads: must be >= 0"),
        ({"output_scale_m": float("inf")}, r"NetworkConfig\.output_scale_m: must be a finite length"),
        ({"point_layers": [64, 2.5]}, r"NetworkConfig\.point_layers: widths must be whole numbers, got \[64, 2\.5\]"),
        ({"head_layers": [True]}, r"NetworkConfig\.head_layers: widths must be whole numbers"),
        ({"iterations": 1.5}, r"NetworkConfig\.iterations: must be a whole number >= 1, got 1\.5"),
    ],
)
def test_pointnet_settings_out_of_range_are_named(settings, message):
    with pytest.raises(EstimatorLoadError, match=message):
        load("baselines/pointnet", weights=None, **settings)


# --------------------------------------------------------------------------------------
# recipes: every numeric field has a declared unit and range, checked by parse_recipe
# --------------------------------------------------------------------------------------


def test_every_numeric_recipe_field_declares_a_range_its_default_lies_in():
    from voxbench.recipes import _is_numeric

    for name, cls in _SECTIONS.items():
        numeric = {f.name for f in dataclasses.fields(cls) if _is_numeric(f.default)}
        assert set(getattr(cls, "ranges", {})) == numeric, name
        for f in dataclasses.fields(cls):
            if f.name in numeric:
                values = f.default if isinstance(f.default, tuple) else (f.default,)
                assert all(cls.ranges[f.name].holds(v) for v in values), (name, f.name)


@pytest.mark.parametrize("path", sorted(GENERATORS.glob("*.toml")), ids=lambda p: p.stem)
def test_every_shipped_recipe_parses_within_the_ranges(path):
    parse_recipe(path.read_text(), path=str(path))


def _with(base: str, section: str, line: str) -> str:
    """Recipe ``base`` with ``line`` (``field = value``) in ``[section]``, replacing the field's own line."""
    text = (GENERATORS / base).read_text()
    start = text.index(f"[{section}]\n") + len(f"[{section}]\n")
    end = text.find("\n[", start) + 1 or len(text)
    body, hits = re.subn(rf"(?m)^{line.split(' = ')[0]} = .*$", line, text[start:end])
    return text[:start] + (body if hits else f"{line}\n{body}") + text[end:]


@pytest.mark.parametrize(
    "base, section, line, message",
    [
        ("modelnet40-uniform-mini.toml", "motion", "surface_noise_m = -1.0", r"must be in \[0, 1\] m, got -1\.0"),
        (
            "modelnet40-lidar-mini.toml",
            "motion",
            "sensor_velocity_sigma_mps = [-1.0, 0.0, 0.0]",
            r"must be in \[0, 100\] m/s, got \[-1\.0, 0\.0, 0\.0\]",
        ),
        ("modelnet40-uniform-mini.toml", "objects", "random_tilt_deg = -1e9", r"must be in \[0, 90\] degrees"),
        (
            "modelnet40-uniform-mini.toml",
            "motion",
            "translation_sigma_m = [inf, 0.3, 0.3]",
            r"must be in \[0, 10\] m, got \[inf, 0\.3",
        ),
        ("modelnet40-lidar-mini.toml", "motion", "dt_s = nan", r"must be in \(0, 10\] s, got nan"),
        ("forest-mini.toml", "grid", "gap_m = -0.5", r"must be in \[0, 100\] m, got -0\.5"),
        ("forest-mini.toml", "scene", "start_s = inf", r"must be in \[0, 3600\] s, got inf"),
        ("forest-mini.toml", "dataset", "seed = -1", r"must be in \[0, 9,223,372,036,854,775,807\], got -1"),
        ("kitti-mini.toml", "source", "frame_stride = 0", r"must be in \[1, 1,000\], got 0"),
    ],
)
def test_a_recipe_value_out_of_its_range_names_file_field_value_and_range(base, section, line, message):
    field = line.split(" = ")[0]
    with pytest.raises(RecipeError, match=rf"^r\.toml: {section}\.{field}: {message}"):
        parse_recipe(_with(base, section, line), path="r.toml")


def test_an_infinite_recipe_value_fails_gym_make_as_a_recipe_error(tmp_path):
    gym = pytest.importorskip("gymnasium")
    from voxbench.envs import register_envs

    register_envs()

    recipe = tmp_path / "inf.toml"
    recipe.write_text(_with("modelnet40-lidar-mini.toml", "motion", "sensor_velocity_sigma_mps = [inf, 0.0, 0.0]"))
    with pytest.raises(RecipeError, match=r"inf\.toml: motion\.sensor_velocity_sigma_mps: must be in"):
        gym.make("voxbench/VoxelRegistration-v0", recipe=str(recipe))


# --------------------------------------------------------------------------------------
# KITTI import: poses, scans, times and calib
# --------------------------------------------------------------------------------------


def _kitti_folder(root: Path, n_scans: int = 3) -> Path:
    """Sequence 04 of ``n_scans`` scans of 100 random points, identity Tr, poses 0.3 m apart along x."""
    folder = root / "sequences" / "04"
    (folder / "velodyne").mkdir(parents=True)
    rng = np.random.default_rng(0)
    for k in range(n_scans):
        kitti.write_scan(folder / "velodyne" / f"{k:06d}.bin", rng.uniform(-10, 10, (100, 3)), np.ones(100))
    (folder / "calib.txt").write_text(kitti.calib_text())
    (folder / "times.txt").write_text("".join(f"{0.1 * k:e}\n" for k in range(n_scans)))
    poses = np.tile(np.eye(4), (n_scans, 1, 1))
    poses[:, 0, 3] = 0.3 * np.arange(n_scans)
    (root / "poses").mkdir()
    (root / "poses" / "04.txt").write_text(kitti.pose_text(poses))
    return folder


def _replace_token(path: Path, line: int, token: int, value: str) -> None:
    lines = path.read_text().splitlines()
    words = lines[line].split()
    words[token] = value
    lines[line] = " ".join(words)
    path.write_text("\n".join(lines) + "\n")


@pytest.mark.parametrize("value", ["nan", "inf", "1e200"])
def test_a_pose_translation_that_is_not_finite_or_far_away_names_the_line(tmp_path, value):
    _kitti_folder(tmp_path)
    _replace_token(tmp_path / "poses/04.txt", 1, 3, value)
    with pytest.raises(KittiFormatError, match=r"poses/04\.txt, line 2: "):
        kitti.open_sequence(tmp_path, 4)


def test_a_scan_of_nan_points_is_named(tmp_path):
    folder = _kitti_folder(tmp_path)
    kitti.write_scan(folder / "velodyne/000001.bin", np.full((50, 3), np.nan), np.ones(50))
    with pytest.raises(KittiFormatError, match=r"000001\.bin: point 0 is \[nan, nan, nan\]: 50 of its 50 points"):
        kitti.open_sequence(tmp_path, 4).scan(1)


def test_an_empty_scan_is_named_when_the_sequence_is_opened(tmp_path):
    folder = _kitti_folder(tmp_path)
    (folder / "velodyne/000002.bin").write_bytes(b"")
    with pytest.raises(KittiFormatError, match=r"000002\.bin: 0 bytes: an empty velodyne scan"):
        kitti.open_sequence(tmp_path, 4)


@pytest.mark.parametrize(
    "times, message",
    [
        ("0.2\n0.1\n0.0\n", r"times\.txt, line 2: time 0\.1 s is not after the previous line's 0\.2 s"),
        ("0.0\nnan\n0.2\n", r"times\.txt, line 2: 'nan' is not a finite number"),
    ],
)
def test_reversed_or_nan_times_are_named(tmp_path, times, message):
    folder = _kitti_folder(tmp_path)
    (folder / "times.txt").write_text(times)
    with pytest.raises(KittiFormatError, match=message):
        kitti.open_sequence(tmp_path, 4)


@pytest.mark.parametrize("line, token", [(0, 2), (4, 4)])  # a P0 value, Tr's x translation
def test_nan_in_calib_is_named(tmp_path, line, token):
    folder = _kitti_folder(tmp_path)
    _replace_token(folder / "calib.txt", line, token, "nan")
    with pytest.raises(KittiFormatError, match=rf"calib\.txt, line {line + 1}: a value of \w+ is not finite"):
        kitti.open_sequence(tmp_path, 4)


@pytest.mark.parametrize("name", ["sequences/04/times.txt", "poses/04.txt", "sequences/04/velodyne/000001.bin"])
def test_a_kitti_file_that_is_a_fifo_is_refused_by_name(tmp_path, name):
    _kitti_folder(tmp_path)
    (tmp_path / name).unlink()
    os.mkfifo(tmp_path / name)
    with pytest.raises(KittiFormatError, match=rf"{re.escape(name)}: .* is a FIFO"):
        kitti.open_sequence(tmp_path, 4)


# --------------------------------------------------------------------------------------
# environments: reset options
# --------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "options, message",
    [
        ({"task_idx": 0}, r"unknown reset option 'task_idx' \(did you mean 'task_index'\?\); known: task_index"),
        ([("task_index", 0)], r"reset options must be a dict, got \[\('task_index', 0\)\] \(list\)"),
    ],
)
def test_voxel_env_reset_options_are_checked(object_dataset, options, message):
    from voxbench.envs.voxel_registration import VoxelRegistrationEnv

    env = VoxelRegistrationEnv(dataset=str(object_dataset))
    with pytest.raises(ValueError, match=r"^VoxelRegistration-v0: " + message):
        env.reset(options=options)


def test_scan_env_reset_options_are_checked(scene_dataset):
    from voxbench.envs.scan_registration import ScanRegistrationEnv

    env = ScanRegistrationEnv(dataset=str(scene_dataset))
    with pytest.raises(ValueError, match=r"^ScanRegistration-v0: unknown reset option 'seq'.*known: sequence"):
        env.reset(options={"seq": 0})
    env.reset(options={"sequence": int(env.sequences[0])})


# --------------------------------------------------------------------------------------
# the leaderboard: --kitti and --out checked before any work
# --------------------------------------------------------------------------------------


@pytest.fixture
def no_work(monkeypatch):
    """The leaderboard's first stage, replaced by a failure: a check that comes later is a test failure."""
    from voxbench.leaderboard import run

    def started(*args, **kwargs):
        raise AssertionError("the leaderboard started its work before the check")

    monkeypatch.setattr(run, "_datasets", started)


def test_a_missing_kitti_folder_fails_the_leaderboard_before_any_work(tmp_path, no_work, capsys):
    from voxbench.cli import main

    code = main(["leaderboard", "--quick", "--out", str(tmp_path / "lb"), "--kitti", str(tmp_path / "nope")])
    err = capsys.readouterr().err
    assert code == 2 and "nope: no sequences/ folder" in err and len(err.strip().splitlines()) == 1


def test_a_kitti_folder_without_a_sequence_of_its_recipe_fails_before_any_work(tmp_path, no_work):
    from voxbench.leaderboard import run_leaderboard

    _kitti_folder(tmp_path / "k")
    with pytest.raises(KittiFormatError, match=r"no sequence 00"):
        run_leaderboard(quick=True, out=tmp_path / "lb", kitti=tmp_path / "k", kitti_sequences=("00",), progress=False)


def test_a_read_only_out_fails_the_leaderboard_before_any_work(tmp_path, no_work, monkeypatch):
    from voxbench.leaderboard import run, run_leaderboard

    out = tmp_path / "lb"
    (out / "plots").mkdir(parents=True)
    out.chmod(0o555)
    real = os.access
    # as root a mode of 0o555 does not stop writes: stand in for a read-only file system there
    monkeypatch.setattr(run.os, "access", lambda p, mode: real(p, mode) and not Path(p) == out)
    try:
        with pytest.raises(
            ValueError, match=rf"out='{re.escape(str(out))}' \(--out\): cannot write in {re.escape(str(out))},"
        ):
            run_leaderboard(quick=True, out=out, progress=False)
    finally:
        out.chmod(0o755)


def test_a_module_estimator_of_the_working_folder_is_found_without_pythonpath(tmp_path, monkeypatch):
    """``voxbench evaluate --estimator mymodule:Half`` from the folder holding ``mymodule.py`` (console scripts do
    not put the working folder on sys.path); a module found nowhere is still named."""
    import sys

    from voxbench.estimators import EstimatorLoadError, load

    (tmp_path / "voxbench_cwd_plugin.py").write_text(
        "from voxbench.estimators import Prediction\n"
        "class Half:\n"
        "    name = 'half'\n"
        "    def predict(self, batch):\n"
        "        return Prediction(translation=0.5 * batch.d2d_full)\n"
    )
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(sys, "path", [p for p in sys.path if p not in ("", str(tmp_path))])
    assert load("voxbench_cwd_plugin:Half").name == "half"
    with pytest.raises(EstimatorLoadError, match="cannot import module 'voxbench_nowhere_plugin'"):
        load("voxbench_nowhere_plugin:Half")


@pytest.mark.parametrize("option", ["weights", "state"])
def test_hybrid_filter_files_that_are_named_must_be_there(tmp_path, option):
    """An explicitly named weights or state file of the hybrid filter that is missing (or a folder) is an error naming
    it; it used to fall back silently to the PointNet folder's weights and the default threshold."""
    from voxbench.estimators import EstimatorLoadError, load

    for value, what in ((str(tmp_path / "missing.pt"), "no such"), (str(tmp_path), "is a folder")):
        with pytest.raises(EstimatorLoadError, match=f"hybrid_filter: {option}=.*{what}"):
            load("baselines/hybrid_filter", **{option: value})
