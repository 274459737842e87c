"""Tests of the ``voxbench`` command (voxbench/cli/): ``evaluate`` refuses untrained weights and uses the
checkpoint a baseline folder picks for the dataset; ``info`` shows a scene dataset's motion compensation;
``leaderboard --scan-frames`` reaches ``run_leaderboard``; ``train --variant`` makes the checkpoint a
"no checkpoint" error asks for."""

from __future__ import annotations

import inspect
import json
import shlex
import shutil
import sys
from pathlib import Path

import pytest

from voxbench.cli import build_parser, leaderboard_options, main, scene_compensation

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests" / "baselines"))
from _baseline_data import frames_table, shadowed_dataset  # noqa: E402


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    path = tmp_path_factory.mktemp("cli") / "d.h5"
    shadowed_dataset(path, n_train=8, n_val=4, n_test=6, seed=3).close()
    return path


def pointnet_copy(tmp_path: Path) -> Path:
    """A copy of the pointnet baseline folder (code and config), so that its checkpoints are the test's own."""
    folder = tmp_path / "pointnet"
    folder.mkdir()
    for name in ("estimator.py", "config.toml"):
        shutil.copy(ROOT / "baselines" / "pointnet" / name, folder / name)
    return folder


def test_evaluate_of_an_untrained_pointnet_exits_non_zero_naming_the_train_command(dataset, tmp_path, capsys):
    code = main(
        ["evaluate", "--estimator", "baselines/pointnet", "--data", str(dataset), "--out", str(tmp_path / "sub")]
    )
    err = capsys.readouterr().err
    assert code == 2
    assert (
        "voxbench train baselines/pointnet --data voxbench/estimator-test-v1 "
        "--out baselines/pointnet/weights/estimator-test"
    ) in err
    assert "--allow-untrained" in err and not (tmp_path / "sub").exists()


def test_allow_untrained_lets_an_untrained_pointnet_through_and_says_so(dataset, tmp_path, capsys):
    code = main(
        [
            "evaluate",
            "--estimator",
            "baselines/hybrid_filter",
            "--data",
            str(dataset),
            "--out",
            str(tmp_path / "sub"),
            "--allow-untrained",
        ]
    )
    assert code == 0
    record = json.loads((tmp_path / "sub" / "record.json").read_text())
    assert record["untrained"] is True and record["checkpoint"] is None and "rms_full_m" in record["metrics"]
    assert "untrained" in capsys.readouterr().err


def test_evaluate_uses_the_checkpoint_whose_card_names_the_dataset_without_flags(dataset, tmp_path):
    from voxbench.data import open_dataset
    from voxbench.estimators import load

    folder = pointnet_copy(tmp_path)
    with open_dataset(dataset) as ds:
        net = load(folder, weights=None)
        net.fit(ds["train"], seed=0, val=ds["val"], epochs=1, progress=False)
        net.save(
            folder / "weights" / "estimator-test",
            card={"dataset_id": ds.metadata["dataset_id"], "content_hash": ds.content_hash},
        )
    code = main(["evaluate", "--estimator", str(folder), "--data", str(dataset), "--out", str(tmp_path / "sub")])
    assert code == 0
    record = json.loads((tmp_path / "sub" / "record.json").read_text())
    assert record["untrained"] is False
    assert record["checkpoint"] == str(folder / "weights" / "estimator-test" / "card-small.json")


def scene_dataset(path: Path, recipe_name: str) -> Path:
    """A small scene-family dataset whose metadata is the one ``voxbench generate`` writes for ``generators/<recipe_name>.toml``
    (synthetic tasks: ``info`` reads the metadata and the per-task fields, not the scans)."""
    import numpy as np

    from voxbench.data import DatasetWriter
    from voxbench.estimators import synthetic_tasks
    from voxbench.generate import dataset_metadata
    from voxbench.recipes import load_recipe

    meta = dataset_metadata(load_recipe(ROOT / "generators" / f"{recipe_name}.toml"))
    tasks = synthetic_tasks(2, 3, np.random.default_rng(0), n_points=meta["points_per_voxel"])
    writer = DatasetWriter(path, meta, resume=False)
    writer.write_shard("test", 0, tasks, frames_table(tasks))
    writer.finalize()
    return path


@pytest.mark.parametrize(
    "recipe_name, mode", [("forest-raw-mini", "none"), ("forest-cv-mini", "constant-velocity"), ("forest-mini", "ego")]
)
def test_info_shows_a_scene_datasets_motion_compensation(recipe_name, mode, tmp_path, capsys):
    path = scene_dataset(tmp_path / "scene.h5", recipe_name)
    assert main(["info", str(path)]) == 0
    out = capsys.readouterr().out
    assert f"  motion compensation {mode}\n" in out


def test_info_of_an_object_dataset_shows_no_motion_compensation(dataset, capsys):
    assert main(["info", str(dataset)]) == 0
    assert "compensation" not in capsys.readouterr().out


def test_scene_compensation_falls_back_to_the_recipe_text_then_to_the_raw_sweep():
    assert (
        scene_compensation(
            {"recipe_resolved": {"scene": {"compensation": "ego"}}, "recipe": '[scene]\ncompensation = "none"\n'}
        )
        == "ego"
    )  # the resolved fields win
    assert scene_compensation({"recipe": '[scene]\ncompensation = "constant-velocity"\n'}) == "constant-velocity"
    # made before the option existed: the resolved scene section has no such field, the text none
    old = scene_compensation({"recipe_resolved": {"scene": {"speed_mps": [11.0, 22.0]}}, "recipe": "[scene]\n"})
    assert old.startswith("none (not recorded")


def test_leaderboard_scan_frames_is_run_leaderboards_scan_frames():
    from voxbench.leaderboard import run_leaderboard

    options = leaderboard_options(build_parser().parse_args(["leaderboard", "--quick", "--scan-frames", "3"]))
    inspect.signature(run_leaderboard).bind(**options)  # every option is one of its parameters
    assert options["scan_frames"] == 3 and options["quick"] is True
    assert leaderboard_options(build_parser().parse_args(["leaderboard"]))["scan_frames"] is None  # the run's default


def test_leaderboard_refuses_a_scan_frames_below_one(capsys):
    with pytest.raises(SystemExit) as exc:
        build_parser().parse_args(["leaderboard", "--scan-frames", "0"])
    assert exc.value.code == 2 and "--scan-frames: must be at least 1, got 0" in capsys.readouterr().err


def test_train_variant_runs_the_command_a_missing_paper_checkpoint_names(tmp_path, monkeypatch):
    from voxbench.data import dataset_path, open_dataset
    from voxbench.estimators import CheckpointNotFound, load

    monkeypatch.setenv("VOXBENCH_DATA_DIR", str(tmp_path / "data"))  # the command names the dataset by id
    path = dataset_path("voxbench/estimator-test-v1")
    path.parent.mkdir(parents=True)
    shadowed_dataset(path, n_train=8, n_val=4, n_test=2, seed=4).close()
    folder = pointnet_copy(tmp_path)
    with open_dataset(path) as ds:
        with pytest.raises(CheckpointNotFound) as missing:
            load(folder, dataset=ds, variant="paper")
    command = missing.value.train_command
    assert command == (
        f"voxbench train {folder} --data voxbench/estimator-test-v1 "
        f"--out {folder / 'weights' / 'estimator-test'} --variant paper"
    )
    argv = shlex.split(command)
    assert main(argv[1:] + ["--epochs", "1"]) == 0
    with open_dataset(path) as ds:
        net = load(folder, dataset=ds, variant="paper")
        assert net.checkpoint == folder / "weights" / "estimator-test" / "card-paper.json"
        assert net.card["variant"] == "paper" and net.card["network"]["point_layers"] == [256, 256, 512, 1024]
        with pytest.raises(CheckpointNotFound):  # the default variant's checkpoint is still missing
            load(folder, dataset=ds)


def test_train_variant_of_a_baseline_without_variants_names_the_setting(dataset, tmp_path, capsys):
    code = main(
        ["train", "baselines/prior", "--data", str(dataset), "--variant", "paper", "--out", str(tmp_path / "prior")]
    )
    assert code == 2 and "unexpected keyword argument 'variant'" in capsys.readouterr().err
    assert not (tmp_path / "prior").exists()


def test_leaderboard_kitti_options_reach_run_leaderboard():
    from voxbench.leaderboard import run_leaderboard

    options = leaderboard_options(
        build_parser().parse_args(["leaderboard", "--kitti", "DIR", "--kitti-sequences", "09", "10"])
    )
    inspect.signature(run_leaderboard).bind(**options)
    assert options["kitti"] == "DIR" and options["kitti_sequences"] == ("09", "10")
    default = leaderboard_options(build_parser().parse_args(["leaderboard"]))
    assert default["kitti"] is None and default["kitti_sequences"] is None


def test_export_kitti_names_a_bad_source(tmp_path, capsys):
    assert (
        main(["export-kitti", str(ROOT / "generators" / "modelnet40-uniform-mini.toml"), "--out", str(tmp_path / "o")])
        == 2
    )
    assert "needs a scene-family recipe" in capsys.readouterr().err and not (tmp_path / "o").exists()


def test_train_iterations_overrides_the_variants_passes_and_the_card_keeps_them(dataset, tmp_path):
    from voxbench.data import open_dataset
    from voxbench.estimators import load

    folder = pointnet_copy(tmp_path)
    out = tmp_path / "one-pass"
    argv = ["train", str(folder), "--data", str(dataset), "--epochs", "1", "--iterations", "1", "--out", str(out)]
    assert main(argv) == 0
    with open_dataset(dataset) as ds:
        net = load(folder, dataset=ds, checkpoint_dirs=[str(out)])
    assert net.card["network"]["iterations"] == 1 and net.network_config.iterations == 1  # run as it was trained


def test_check_prints_what_passed_for_a_baseline(capsys):
    assert main(["check", "baselines/zero"]) == 0
    out = capsys.readouterr().out
    assert out.count("  ok  ") == 5 and "context 'voxel'" in out
    assert "zero keeps the estimator contract (5 checks, on synthetic tasks)" in out


def test_check_on_a_dataset_uses_its_tasks(dataset, capsys):
    assert main(["check", "baselines/mean_d2d", "--data", str(dataset), "--split", "test", "--tasks", "6"]) == 0
    assert "on the first 6 tasks of" in capsys.readouterr().out


def test_check_of_an_estimator_that_breaks_the_contract_exits_2_naming_it(tmp_path, monkeypatch, capsys):
    # a module of the working folder (found without PYTHONPATH) whose predictions depend on the batch size
    (tmp_path / "batchy.py").write_text(
        "import numpy as np\n"
        "from voxbench.estimators import Prediction\n"
        "class Batchy:\n"
        "    name = 'batchy'\n"
        "    context = 'voxel'\n"
        "    def predict(self, batch):\n"
        "        return Prediction(translation=np.full((len(batch), 3), 0.001 * len(batch)))\n"
    )
    monkeypatch.chdir(tmp_path)
    assert main(["check", "batchy:Batchy"]) == 2
    err = capsys.readouterr().err
    assert "batchy" in err and "depends on the batch" in err
