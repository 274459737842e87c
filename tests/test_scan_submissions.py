"""Table II for a plug-in (voxbench.leaderboard.scan_submissions): a plug-in written outside the repository gets its
rows on a scene's test pairs from the command line, the leaderboard re-scores them from their poses and shows them
beside the baselines with the paired ratio, and a plug-in that misbehaves in the workers is a named error."""

import json
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from voxbench.leaderboard.scan_submissions import (
    SCAN_POSES_FILE,
    PluginFailed,
    rescore_scan_submissions,
    scan_submission_lines,
    submission_row,
)
from voxbench.leaderboard.submissions import evaluate_submission, rescore_submissions

PLUGIN = '''
import numpy as np
from voxbench.estimators import Prediction


class HalfD2D:
    """Half of the D2D estimate: a translation, so it runs as the DNN filter of 2-sigma + DNN."""

    name = "half-d2d"
    context = "voxel"

    def predict(self, batch):
        return Prediction(translation=0.5 * np.asarray(batch.d2d_full, dtype=np.float64))


class Shift:
    """How far D2D moves the voxel, as a bias score: a filter alone."""

    name = "shift"
    context = "voxel"

    def predict(self, batch):
        return Prediction(bias_score=np.linalg.norm(np.asarray(batch.d2d_full), axis=1))


class NaNAfterVal(HalfD2D):
    """Fine on the val split (>= 100 tasks at once), NaN on a frame's voxels inside Table II."""

    name = "nan-later"

    def predict(self, batch):
        x = 0.5 * np.asarray(batch.d2d_full, dtype=np.float64)
        if _inside_table():
            x[0] = np.nan
        return Prediction(translation=x)


class Raises(HalfD2D):
    name = "raises-later"

    def predict(self, batch):
        if _inside_table():
            raise RuntimeError("out of coffee")
        return super().predict(batch)


def _inside_table() -> bool:
    """Called from the scan solver (Table II), not from the val split's prediction."""
    import inspect

    return any("voxbench/scan/" in f.filename.replace("\\\\", "/") for f in inspect.stack())
'''


@pytest.fixture(scope="module")
def scene(tmp_path_factory):
    from tiny_forest import generate_tiny_forest

    return generate_tiny_forest(
        tmp_path_factory.mktemp("scan-submissions"), train=0, val=2, test=2, shard_size=1, frames_per_sequence=2
    )


@pytest.fixture(scope="module")
def plugin_folder(tmp_path_factory):
    folder = tmp_path_factory.mktemp("outside")  # not in the repository, not on sys.path
    (folder / "myplugins.py").write_text(textwrap.dedent(PLUGIN))
    return folder


@pytest.fixture(scope="module")
def baseline_table(scene):
    """Table II's baseline rows on the tiny scene, the DNN filter the hybrid filter around ``zero``."""
    from voxbench.estimators import load
    from voxbench.leaderboard.scoring import _baseline_module
    from voxbench.leaderboard.table_ii import score_scan_table

    recipe, path = scene
    root = Path(__file__).resolve().parents[1]
    hybrid = _baseline_module("hybrid_filter").HybridFilter(load(str(root / "baselines" / "zero")), threshold_m=0.05)
    return score_scan_table(recipe.path, path, hybrid=hybrid, dnn="zero's hybrid filter", progress=False)


def _submit(plugin_folder, spec: str, scene, out: Path, **options):
    sys.path.insert(0, str(plugin_folder))
    try:
        return evaluate_submission(
            spec, scene[1], out=out, scan_table=True, tuning_dir=out.parent / "tuning", **options
        )
    finally:
        sys.path.remove(str(plugin_folder))


def test_a_plugin_from_outside_the_repository_gets_table_ii_rows_from_the_command_line(scene, plugin_folder, tmp_path):
    out = tmp_path / "subs" / "half-d2d-tiny"
    cmd = [
        sys.executable,
        "-m",
        "voxbench.cli",
        "evaluate",
        "--estimator",
        "myplugins:HalfD2D",
        "--data",
        str(scene[1]),
    ]
    cmd += ["--out", str(out), "--scan-table", "--scan-frames", "2", "--workers", "2"]
    proc = subprocess.run(cmd, cwd=plugin_folder, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    record = json.loads((out / "record.json").read_text())
    rows = record["scan_table"]["rows"]
    assert set(rows) == {
        submission_row("half-d2d", "2-sigma + DNN"),
        submission_row("half-d2d", "consensus + 2-sigma + DNN"),
    }
    assert record["scan_table"]["frames"] == 2 and "defaults" in record["scan_table"]["settings"]
    with np.load(out / SCAN_POSES_FILE) as z:
        assert z["T"].shape == (4, 4, 4) and np.isfinite(z["T"]).all()


def test_the_leaderboard_rescores_the_poses_and_shows_the_rows_with_the_paired_ratio(
    scene, plugin_folder, tmp_path, baseline_table
):
    root = tmp_path / "subs"
    _submit(plugin_folder, "myplugins:HalfD2D", scene, root / "half")
    _submit(plugin_folder, "myplugins:Shift", scene, root / "shift")
    datasets = {baseline_table.name: scene[1]}
    accepted, rejected = rescore_submissions(root, datasets)
    assert not rejected and len(accepted) == 2
    scored, scan_rejected = rescore_scan_submissions(root, accepted, [baseline_table])
    assert not scan_rejected and len(scored) == 2
    half = next(s for s in scored if s["record"]["name"] == "half-d2d")
    # the errors are recomputed from the poses: the same as the rows the run reported
    reported = __import__("pandas").read_csv(root / "half" / "scan_table.csv")
    np.testing.assert_allclose(half["frames"]["forward_m"], reported["forward_m"], atol=1e-12)
    lines = "\n".join(scan_submission_lines(scored))
    assert "### Submissions in Table II" in lines
    assert submission_row("half-d2d", "2-sigma + DNN") in lines and submission_row("shift", "filter") in lines
    assert "D2D 2-sigma + DNN" in lines  # the baseline row each is paired with
    # an edited pose is what is scored, never the reported errors
    with np.load(root / "half" / SCAN_POSES_FILE) as z:
        arrays = dict(z)
    arrays["T"][:, :3, 3] += 1.0
    np.savez(root / "half" / SCAN_POSES_FILE, **arrays)
    moved, _ = rescore_scan_submissions(root, accepted, [baseline_table])
    moved_half = next(s for s in moved if s["record"]["name"] == "half-d2d")
    assert (moved_half["frames"]["translation_m"] > 1.0).all()


def test_rows_on_another_dataset_are_rejected_with_the_reason(scene, plugin_folder, tmp_path, baseline_table):
    root = tmp_path / "subs"
    _submit(plugin_folder, "myplugins:HalfD2D", scene, root / "half")
    accepted, _ = rescore_submissions(root, {baseline_table.name: scene[1]})
    record = json.loads((root / "half" / "record.json").read_text())
    accepted[0]["scan_table"] = {**record["scan_table"], "content_hash": "0" * 64}
    scored, rejected = rescore_scan_submissions(root, accepted, [baseline_table])
    assert not scored and "Table II: run on" in rejected[0].reason


@pytest.mark.parametrize("spec, what", [("myplugins:NaNAfterVal", "not finite"), ("myplugins:Raises", "out of coffee")])
def test_a_plugin_that_misbehaves_in_the_workers_is_a_named_error(scene, plugin_folder, tmp_path, spec, what):
    with pytest.raises(PluginFailed, match=rf"estimator '[a-z-]+' \({spec}\) .*{what}.*frame"):
        _submit(plugin_folder, spec, scene, tmp_path / "bad", workers=2)
    assert not (tmp_path / "bad" / "record.json").exists()  # no record: not a submission
