"""Tests of the ``voxbench`` command (voxbench/cli.py): ``evaluate`` refuses untrained weights and uses the
checkpoint a baseline folder picks for the dataset."""

from __future__ import annotations

import json
import shutil
import sys
from pathlib import Path

import pytest

from voxbench.cli import main

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests" / "baselines"))
from _baseline_data import shadowed_dataset  # noqa: E402


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    path = tmp_path_factory.mktemp("cli") / "d.h5"
    shadowed_dataset(path, n_train=8, n_val=4, n_test=6, seed=3).close()
    return path


def test_evaluate_of_an_untrained_pointnet_exits_non_zero_naming_the_train_command(dataset, tmp_path, capsys):
    code = main(["evaluate", "--estimator", "baselines/pointnet", "--data", str(dataset), "--out", str(tmp_path / "sub")])
    err = capsys.readouterr().err
    assert code == 2
    assert ("voxbench train baselines/pointnet --data voxbench/estimator-test-v1 "
            "--out baselines/pointnet/weights/estimator-test") in err
    assert "--allow-untrained" in err and not (tmp_path / "sub").exists()


def test_allow_untrained_lets_an_untrained_pointnet_through_and_says_so(dataset, tmp_path, capsys):
    code = main(["evaluate", "--estimator", "baselines/hybrid_filter", "--data", str(dataset), "--out", str(tmp_path / "sub"),
                 "--allow-untrained"])
    assert code == 0
    record = json.loads((tmp_path / "sub" / "record.json").read_text())
    assert record["untrained"] is True and record["checkpoint"] is None and "rms_full_m" in record["metrics"]
    assert "untrained" in capsys.readouterr().err


def test_evaluate_uses_the_checkpoint_whose_card_names_the_dataset_without_flags(dataset, tmp_path):
    from voxbench.data import open_dataset
    from voxbench.estimators import load

    folder = tmp_path / "pointnet"  # a copy of the baseline folder, so that its checkpoints are the test's own
    folder.mkdir()
    for name in ("estimator.py", "config.toml"):
        shutil.copy(ROOT / "baselines" / "pointnet" / name, folder / name)
    with open_dataset(dataset) as ds:
        net = load(folder, weights=None)
        net.fit(ds["train"], seed=0, val=ds["val"], epochs=1, progress=False)
        net.save(folder / "weights" / "estimator-test", card={"dataset_id": ds.metadata["dataset_id"], "content_hash": ds.content_hash})
    code = main(["evaluate", "--estimator", str(folder), "--data", str(dataset), "--out", str(tmp_path / "sub")])
    assert code == 0
    record = json.loads((tmp_path / "sub" / "record.json").read_text())
    assert record["untrained"] is False
    assert record["checkpoint"] == str(folder / "weights" / "estimator-test" / "card-small.json")
