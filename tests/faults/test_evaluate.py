"""``voxbench evaluate`` under faulty estimators: the same contract as check_estimator and rescoring, one message each."""

from __future__ import annotations

import json

import pytest

from voxbench.cli import main
from voxbench.data import DatasetWriter, open_dataset
from voxbench.estimators import CheckFailed, check_estimator
from voxbench.leaderboard import evaluate_submission

from .conftest import env_data

HEADER = """
import sys
import numpy as np
from voxbench.estimators import Prediction
"""

# name -> (predict body using `batch`, what the one message must say)
FAULTS = {
    "inf_score": ("return Prediction(bias_score=np.full(len(batch), np.inf))", "bias_score is not finite at task 0"),
    "huge": (
        "return Prediction(translation=np.full((len(batch), 3), 1e300))",
        "translation is beyond ±1000 m at task 0",
    ),
    "random": (
        "return Prediction(translation=np.random.default_rng().normal(size=(len(batch), 3)))",
        "not deterministic",
    ),
    "mutating": (
        "batch.d2d_full[:] += 1.0\nreturn Prediction(translation=batch.d2d_full.copy())",
        "predict modified the batch's 'd2d_full' field",
    ),
    "keyerror": ("raise KeyError('weights')", "predict raised KeyError"),
    "exits": ("sys.exit(0)", "predict raised SystemExit"),
    "late_failure": (
        "CALLS.append(1)\nif len(CALLS) > 2:  # after the spot check's two calls\n    raise RuntimeError('boom')\n"
        "return Prediction(translation=np.zeros((len(batch), 3)))",
        "predict raised RuntimeError on split test",
    ),
}


def _estimator_folder(tmp_path, name: str, body: str):
    folder = tmp_path / name
    folder.mkdir()
    lines = "".join(f"        {line}\n" for line in body.splitlines())
    (folder / "estimator.py").write_text(
        f"{HEADER}\nCALLS = []\n\n\nclass Faulty:\n    name = {name!r}\n    context = 'voxel'\n\n"
        f"    def predict(self, batch):\n{lines}\n\nESTIMATOR = Faulty()\n"
    )
    return folder


@pytest.mark.parametrize("fault", sorted(FAULTS))
def test_evaluate_refuses_a_faulty_estimator_with_one_message_naming_it(
    fault, object_dataset, tmp_path, capsys, monkeypatch
):
    monkeypatch.delenv("VOXBENCH_DEBUG", raising=False)
    body, message = FAULTS[fault]
    folder = _estimator_folder(tmp_path, fault, body)
    out = tmp_path / "submission"
    with pytest.raises(CheckFailed, match=f"estimator '{fault}': .*") as info:
        evaluate_submission(str(folder), object_dataset, out=out)
    assert message in str(info.value)
    assert not (out / "record.json").exists()
    code = main(["evaluate", "--estimator", str(folder), "--data", str(object_dataset), "--out", str(out)])
    err = capsys.readouterr().err
    errors = [line for line in err.splitlines() if "voxbench evaluate: error:" in line]
    assert code == 2 and "Traceback (most recent call last)" not in err and len(errors) == 1
    assert f"estimator '{fault}'" in errors[0] and (message in errors[0] or fault == "late_failure")


def test_check_estimator_and_evaluate_agree_on_infinite_scores_and_huge_translations(tmp_path):
    import importlib.util

    for fault in ("inf_score", "huge"):
        folder = _estimator_folder(tmp_path, fault, FAULTS[fault][0])
        spec = importlib.util.spec_from_file_location(f"faulty_{fault}", folder / "estimator.py")
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
        with pytest.raises(CheckFailed, match=FAULTS[fault][1]):
            check_estimator(module.ESTIMATOR)


def test_a_good_estimator_still_writes_a_finite_record(object_dataset, tmp_path):
    folder = _estimator_folder(tmp_path, "copies", "return Prediction(translation=np.array(batch.d2d_full))")
    record = evaluate_submission(str(folder), object_dataset, out=tmp_path / "sub")
    text = (tmp_path / "sub" / "record.json").read_text()
    assert "Infinity" not in text and "NaN" not in text
    assert json.loads(text)["metrics"]["rms_full_m"] == pytest.approx(record["metrics"]["rms_full_m"])


def test_evaluating_an_empty_split_says_the_split_is_empty(tmp_path, capsys):
    from voxbench.data.schema import empty_tasks

    path = tmp_path / "empty.h5"
    w = DatasetWriter(path, env_data._metadata("faults-empty", "modelnet-uniform", {"kind": "object-box"}, 16))
    w.write_shard("test", 0, empty_tasks(0, 16), None)
    w.finalize()
    with open_dataset(path) as ds:
        assert len(ds["test"]) == 0
    code = main(["evaluate", "--estimator", "baselines/mean_d2d", "--data", str(path), "--out", str(tmp_path / "s")])
    err = capsys.readouterr().err
    assert code == 2 and "split test of dataset voxbench/faults-empty-v0 has no tasks" in err
    assert "Traceback (most recent call last)" not in err


def test_an_estimator_that_exits_while_it_is_loaded_is_a_load_error(object_dataset, tmp_path, capsys, monkeypatch):
    monkeypatch.delenv("VOXBENCH_DEBUG", raising=False)
    folder = tmp_path / "exits_on_import"
    folder.mkdir()
    (folder / "estimator.py").write_text("import sys\nsys.exit(0)\n")
    code = main(["evaluate", "--estimator", str(folder), "--data", str(object_dataset), "--out", str(tmp_path / "s")])
    err = capsys.readouterr().err
    assert code == 2 and f"importing {folder / 'estimator.py'} failed: SystemExit" in err
