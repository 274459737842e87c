"""Tests of voxbench.estimators: the loader (folder, module:attr, entry point), check_estimator, batching helpers."""

from __future__ import annotations

import sys
import textwrap

import numpy as np
import pytest

import voxbench.estimators as E
from voxbench.data.schema import TRUTH_FIELDS, VISIBLE_FIELDS
from voxbench.estimators import CheckFailed, EstimatorLoadError, Prediction, TaskBatch, check_estimator, load


# --------------------------------------------------------------------------------------
# plug-ins used by the tests (module-level, so that "tests.test_estimators:..." style specs
# work through this module's import name)
# --------------------------------------------------------------------------------------


class ZeroEstimator:
    """Predicts t = 0 and a score equal to the D2D's compact norm: a valid plug-in."""

    name = "zero"

    def __init__(self, scale: float = 1.0):
        self.scale = scale

    def predict(self, batch):
        score = self.scale * np.linalg.norm(np.einsum("bji,bj->bi", batch.U, batch.d2d_full) * batch.L, axis=1)
        return Prediction(translation=np.zeros((len(batch), 3)), bias_score=score)


ZERO = ZeroEstimator()


def make_zero(scale: float = 1.0):
    return ZeroEstimator(scale)


class _Namespace:
    def __init__(self, **kw):
        self.__dict__.update(kw)


class WrongShape:
    name = "foo"

    def predict(self, batch):
        # a duck-typed result (not built through Prediction, which would refuse it)
        return _Namespace(translation=np.zeros((len(batch), 2)), bias_score=None)


class BatchMean:
    """Depends on the other tasks of the batch: breaks batch-size independence."""

    name = "batch_mean"

    def predict(self, batch):
        return Prediction(translation=np.broadcast_to(batch.d2d_full.mean(axis=0), (len(batch), 3)).copy())


class Noisy:
    name = "noisy"

    def __init__(self):
        self.rng = np.random.default_rng(0)

    def predict(self, batch):
        return Prediction(translation=self.rng.normal(size=(len(batch), 3)))


class ReadsTruth:
    name = "cheater"

    def predict(self, batch):
        return Prediction(translation=np.asarray(batch.t_true))


class Mutates:
    name = "mutator"

    def predict(self, batch):
        batch.points_new += 1.0
        return Prediction(translation=batch.d2d_full.copy())


class NotFinite:
    name = "nan"

    def predict(self, batch):
        t = batch.d2d_full.copy()
        t[3, 1] = np.nan
        return _Namespace(translation=t, bias_score=None)


class FrameMean:
    """Scan context: the score is the voxel's D2D norm minus its frame's mean (uses whole frames only)."""

    name = "frame_mean"
    context = "scan"

    def predict(self, batch):
        n = np.linalg.norm(batch.d2d_full, axis=1)
        _, inv = np.unique(batch.frame, return_inverse=True)
        mean = np.bincount(inv, weights=n) / np.bincount(inv)
        return Prediction(bias_score=n - mean[inv])


class BadContext:
    name = "bad_context"
    context = "scene"

    def predict(self, batch):
        return Prediction(bias_score=np.zeros(len(batch)))


# --------------------------------------------------------------------------------------
# check_estimator
# --------------------------------------------------------------------------------------


def test_check_estimator_accepts_a_valid_plugin():
    check_estimator(ZeroEstimator())


def test_check_estimator_names_the_plugin_and_the_wrong_shape():
    with pytest.raises(CheckFailed, match=r"^estimator 'foo': translation has shape \(48, 2\), expected \(48, 3\)$"):
        check_estimator(WrongShape())


def test_check_estimator_rejects_a_prediction_that_depends_on_the_batch():
    with pytest.raises(
        CheckFailed, match="estimator 'batch_mean': translation differs when the batch is predicted in two halves"
    ):
        check_estimator(BatchMean())


def test_check_estimator_rejects_nondeterminism():
    with pytest.raises(CheckFailed, match="estimator 'noisy': translation differs between two calls"):
        check_estimator(Noisy())


def test_check_estimator_rejects_reading_truth():
    with pytest.raises(CheckFailed, match="estimator 'cheater': predict reads 't_true'"):
        check_estimator(ReadsTruth())


def test_check_estimator_rejects_modifying_the_batch():
    with pytest.raises(CheckFailed, match="estimator 'mutator': predict modified the batch's 'points_new' field"):
        check_estimator(Mutates())


def test_check_estimator_rejects_non_finite_translation():
    with pytest.raises(CheckFailed, match="estimator 'nan': translation is not finite at task 3"):
        check_estimator(NotFinite())


def test_check_estimator_rejects_prediction_errors_raised_inside_predict():
    class Builds(WrongShape):
        name = "builds"

        def predict(self, batch):
            return Prediction(translation=np.zeros((len(batch), 2)))

    with pytest.raises(
        CheckFailed, match=r"estimator 'builds': predict raised ValueError: Prediction.translation has shape \(48, 2\)"
    ):
        check_estimator(Builds())


def test_check_estimator_checks_scan_estimators_across_whole_frames():
    check_estimator(FrameMean())  # depends on its frame, not on other frames: passes

    class CrossFrame(FrameMean):
        name = "cross_frame"

        def predict(self, batch):
            n = np.linalg.norm(batch.d2d_full, axis=1)
            return Prediction(bias_score=n - n.mean())

    with pytest.raises(
        CheckFailed,
        match="estimator 'cross_frame': bias_score differs when the batch is predicted in two halves of whole frames",
    ):
        check_estimator(CrossFrame())


def test_check_estimator_requires_a_name_and_a_valid_context():
    class Nameless:
        def predict(self, batch):
            return Prediction(bias_score=np.zeros(len(batch)))

    with pytest.raises(CheckFailed, match="estimator Nameless: 'name' must be a non-empty string"):
        check_estimator(Nameless())
    with pytest.raises(CheckFailed, match="estimator 'bad_context': context 'scene' is not one of"):
        check_estimator(BadContext())


def test_check_batch_holds_no_truth_fields():
    t = E.check_tasks(0)
    batch = TaskBatch.from_arrays(t)
    assert not any(hasattr(batch, f) for f in TRUTH_FIELDS)
    assert set(batch.as_dict()) == set(VISIBLE_FIELDS)


# --------------------------------------------------------------------------------------
# synthetic tasks: answers known by construction
# --------------------------------------------------------------------------------------


def test_synthetic_tasks_new_scan_is_the_keyframe_shifted_by_minus_t_true():
    rng = np.random.default_rng(3)
    t = E.synthetic_tasks(4, 5, rng, n_points=16, candidates_per_point=400)
    # frames are rigid: one t_true per frame
    for f in range(4):
        assert np.ptp(t["t_true"][t["frame"] == f], axis=0).max() == 0
    # unshadowed: both scans sample the same surface, so the full-point D2D is t_true up to sampling noise
    assert np.abs(t["d2d_full"] - t["t_true"]).max() < 0.03
    np.testing.assert_allclose(t["err_full"], t["d2d_full"] - t["t_true"])
    # the points are in the voxel-local frame: keyframe minus mean_ref
    np.testing.assert_allclose(t["d2d_sampled"], t["points_ref"].mean(1) - t["points_new"].mean(1), atol=1e-6)
    assert t["frame"].tolist() == np.repeat(np.arange(4), 5).tolist()
    assert t["voxel"].tolist() == np.tile(np.arange(5), 4).tolist()


def test_synthetic_shadowed_tasks_bias_the_d2d_estimate():
    rng = np.random.default_rng(4)
    t = E.synthetic_tasks(200, 1, rng, n_points=16, shadowed=True)
    err = np.linalg.norm(t["err_full_compact"], axis=1)
    assert np.median(err) > 0.05  # half a 0.15-0.6 m object missing moves the mean by ~0.1 m
    np.testing.assert_array_equal(t["bias_label"], err > 0.05)
    assert (t["count_new"] < t["count_ref"]).all()


def test_synthetic_tasks_box_points_lie_on_the_box_surface():
    rng = np.random.default_rng(5)
    half = np.array([[0.2, 0.3, 0.5]])
    p = E._surface_samples(np.array([0]), half, 2000, rng)[0]
    on_face = np.isclose(np.abs(p), half).any(axis=1)
    assert on_face.all() and (np.abs(p) <= half + 1e-12).all()
    # faces are drawn by area: the z faces (0.4 m x 0.6 m) hold 0.06 / (0.15 + 0.1 + 0.06) of the points
    z_share = np.isclose(np.abs(p[:, 2]), 0.5).mean()
    assert abs(z_share - 0.06 / 0.31) < 0.03
    e = E._surface_samples(np.array([1]), half, 500, rng)[0]
    np.testing.assert_allclose(((e / half) ** 2).sum(axis=1), 1.0)


# --------------------------------------------------------------------------------------
# loading
# --------------------------------------------------------------------------------------


def test_load_module_attr_instance_class_and_factory():
    assert load("test_estimators:ZERO") is ZERO
    est = load("test_estimators:ZeroEstimator", scale=2.0)
    assert isinstance(est, ZeroEstimator) and est.scale == 2.0
    assert load("test_estimators:make_zero", scale=3.0).scale == 3.0
    check_estimator(load("test_estimators:ZERO"))


def test_load_errors_name_the_spec_and_the_failure():
    with pytest.raises(
        EstimatorLoadError, match="estimator spec 'no_such_module_xyz:thing': cannot import module 'no_such_module_xyz'"
    ):
        load("no_such_module_xyz:thing")
    with pytest.raises(
        EstimatorLoadError,
        match="estimator spec 'test_estimators:Missing': module 'test_estimators' has no attribute 'Missing'",
    ):
        load("test_estimators:Missing")
    with pytest.raises(
        EstimatorLoadError, match="estimator spec 'test_estimators:ZERO': is an instance, it takes no settings"
    ):
        load("test_estimators:ZERO", scale=2)
    with pytest.raises(
        EstimatorLoadError, match=r"estimator spec 'test_estimators:make_zero': calling .* failed: TypeError"
    ):
        load("test_estimators:make_zero", bogus=1)
    with pytest.raises(
        EstimatorLoadError,
        match="estimator spec 'not-registered-anywhere': not a folder, not 'module:attr', and not an entry point",
    ):
        load("not-registered-anywhere")
    with pytest.raises(EstimatorLoadError, match="estimator spec 'baselines/no_such_baseline': no such folder"):
        load("baselines/no_such_baseline")


def _write_folder(path, body: str, config: str | None = None):
    path.mkdir(parents=True)
    (path / "estimator.py").write_text(textwrap.dedent(body))
    if config is not None:
        (path / "config.toml").write_text(textwrap.dedent(config))
    return path


def test_load_folder_imports_under_unique_names_and_reads_config(tmp_path):
    body = """
        import numpy as np
        from voxbench.estimators import Prediction
        TAG = {tag!r}
        class Const:
            def __init__(self, value):
                self.name, self.value = "const_" + TAG, value
            def predict(self, batch):
                return Prediction(translation=np.full((len(batch), 3), float(self.value)))
        def make_estimator(value=0.0):
            return Const(value)
    """
    a = _write_folder(tmp_path / "one" / "const", body.format(tag="a"), "value = 1.5\n")
    b = _write_folder(tmp_path / "two" / "const", body.format(tag="b"), "value = -2.0\n")
    ea, eb = load(a), load(str(b))
    assert (ea.name, ea.value, eb.name, eb.value) == ("const_a", 1.5, "const_b", -2.0)
    assert type(ea).__module__ != type(eb).__module__
    assert type(ea).__module__.startswith("voxbench_baseline_const_") and type(ea).__module__ in sys.modules
    assert load(a, value=4.0).value == 4.0  # keyword settings override the config file
    check_estimator(ea)


def test_load_folder_errors(tmp_path):
    (tmp_path / "empty").mkdir()
    with pytest.raises(EstimatorLoadError, match=r"estimator spec '.*empty': folder .* has no estimator.py"):
        load(tmp_path / "empty")
    broken = _write_folder(tmp_path / "broken", "raise RuntimeError('boom')\n")
    with pytest.raises(EstimatorLoadError, match=r"importing .*estimator.py failed: RuntimeError: boom"):
        load(broken)
    neither = _write_folder(tmp_path / "neither", "X = 1\n")
    with pytest.raises(EstimatorLoadError, match="defines neither make_estimator nor ESTIMATOR"):
        load(neither)
    badcfg = _write_folder(tmp_path / "badcfg", "def make_estimator(**kw):\n    pass\n", "value = = 1\n")
    with pytest.raises(EstimatorLoadError, match="cannot parse .*config.toml"):
        load(badcfg)
    notest = _write_folder(tmp_path / "notest", "def make_estimator():\n    return 42\n")
    with pytest.raises(EstimatorLoadError, match="produced 42, which lacks a 'name' or a 'predict' method"):
        load(notest)


def test_load_entry_point_from_a_dist_info_on_sys_path(tmp_path, monkeypatch):
    dist = tmp_path / "voxbench_test_plugin-1.0.dist-info"
    dist.mkdir()
    (dist / "METADATA").write_text("Metadata-Version: 2.1\nName: voxbench-test-plugin\nVersion: 1.0\n")
    (dist / "entry_points.txt").write_text(
        "[voxbench.estimators]\n"
        "zero-plugin = test_estimators:ZeroEstimator\n"
        "wrong-shape = test_estimators:WrongShape\n"
        "broken-plugin = no_such_module_xyz:thing\n"
    )
    monkeypatch.syspath_prepend(str(tmp_path))
    est = load("zero-plugin")
    assert isinstance(est, ZeroEstimator)
    check_estimator(est)
    with pytest.raises(CheckFailed, match=r"estimator 'foo': translation has shape \(48, 2\), expected \(48, 3\)"):
        check_estimator(load("wrong-shape"))
    with pytest.raises(
        EstimatorLoadError,
        match="estimator spec 'broken-plugin': loading entry point 'no_such_module_xyz:thing' failed",
    ):
        load("broken-plugin")


def test_dataset_identity_from_a_pair_a_card_and_a_dataset_like_object():
    from types import SimpleNamespace

    h = "c" * 64
    a = E.DatasetIdentity.of(("voxbench/modelnet40-lidar-v12", h))
    assert a == E.DatasetIdentity.of({"dataset_id": "voxbench/modelnet40-lidar-v12", "content_hash": h, "seed": 0})
    ds = SimpleNamespace(metadata={"dataset_id": "voxbench/modelnet40-lidar-v12"}, content_hash=h)
    assert E.DatasetIdentity.of(ds) == a and E.DatasetIdentity.of(SimpleNamespace(dataset=ds)) == a
    assert a.name == "modelnet40-lidar" and E.DatasetIdentity("x/forest-mini-v0", h).name == "forest-mini"
    with pytest.raises(ValueError, match="content_hash: expected a non-empty string"):
        E.DatasetIdentity.of({"dataset_id": "voxbench/a-v0"})
    with pytest.raises(ValueError, match="expected a VoxelDataset"):
        E.DatasetIdentity.of(42)


def _card(path, dataset_id, content_hash):
    import json

    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps({"dataset_id": dataset_id, "content_hash": content_hash, "weights": "w.pt"}))
    return path


def test_find_checkpoint_takes_the_first_card_naming_id_and_hash_in_folder_order(tmp_path):
    h1, h2 = "1" * 64, "2" * 64
    first = _card(tmp_path / "a" / "x" / "card-small.json", "ns/d-v0", h1)
    _card(tmp_path / "b" / "card-small.json", "ns/d-v0", h1)  # also matches, later folder
    _card(tmp_path / "a" / "y" / "card-paper.json", "ns/d-v0", h2)  # another variant's card
    assert E.find_checkpoint(("ns/d-v0", h1), ["a", "b"], card_name="card-small.json", baseline=tmp_path) == first
    assert (
        E.find_checkpoint(("ns/d-v0", h1), ["b", "a"], card_name="card-small.json", baseline=tmp_path)
        == tmp_path / "b" / "card-small.json"
    )
    assert (
        E.find_checkpoint(("ns/d-v0", h2), [tmp_path / "a"], card_name="card-paper.json", baseline=tmp_path).parent.name
        == "y"
    )
    with pytest.raises(
        E.CheckpointMismatch, match=f"content hash {h2[:16]}: .*card-small.json has content hash {h1[:16]}"
    ):
        E.find_checkpoint(("ns/d-v0", h2), ["a"], card_name="card-small.json", baseline=tmp_path)
    with pytest.raises(
        E.CheckpointNotFound,
        match=rf"no checkpoint trained on ns/e-v3 .*Train it: voxbench train {tmp_path} "
        rf"--data ns/e-v3 --out {tmp_path / 'a' / 'e'}$",
    ):
        E.find_checkpoint(("ns/e-v3", h1), ["a", "b"], card_name="card-small.json", baseline=tmp_path)
    (tmp_path / "c").mkdir()
    (tmp_path / "c" / "card-small.json").write_text("{not json")
    with pytest.raises(EstimatorLoadError, match=r"checkpoint card .*c/card-small.json: cannot read it as JSON"):
        E.find_checkpoint(("ns/d-v0", h1), ["c"], card_name="card-small.json", baseline=tmp_path)


def test_load_for_a_dataset_passes_its_identity_to_factories_that_take_one_and_refuses_untrained(tmp_path):
    body = """
        import numpy as np
        from voxbench.estimators import Prediction
        class Fitted:
            def __init__(self, dataset, trained):
                self.name, self.dataset, self.trained = "fitted", dataset, trained
            def predict(self, batch):
                return Prediction(translation=np.zeros((len(batch), 3)))
        def make_estimator(trained=True, dataset=None):
            return Fitted(dataset, trained)
    """
    folder = _write_folder(tmp_path / "fitted", body)
    h = "d" * 64
    assert load(folder).dataset is None  # as before: no dataset, nothing passed
    assert load(folder, dataset=("ns/d-v0", h)).dataset == E.DatasetIdentity("ns/d-v0", h)
    with pytest.raises(
        E.UntrainedEstimator,
        match=r"'fitted' reports untrained weights for ns/d-v0; train it first "
        r"\(voxbench train .*fitted --data ns/d-v0\)",
    ):
        load(folder, dataset=("ns/d-v0", h), trained=False)
    assert load(folder, dataset=("ns/d-v0", h), trained=False, allow_untrained=True).trained is False
    assert load(folder, trained=False).trained is False  # without a dataset nothing is refused
    # a factory without a dataset parameter is dataset-independent: loads as usual
    assert load("baselines/mean_d2d", dataset=("ns/d-v0", h)).name == "mean_d2d"
    assert load("test_estimators:make_zero", dataset=("ns/d-v0", h), scale=2.0).scale == 2.0


def test_load_finds_the_repository_baselines_from_any_working_directory(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    est = load("baselines/mean_d2d")
    assert est.name == "mean_d2d"


# --------------------------------------------------------------------------------------
# batching helpers
# --------------------------------------------------------------------------------------


def test_frame_chunks_keep_frames_whole_and_cover_every_task_once():
    frame = np.array([3, 3, 1, 1, 1, 7, 3, 2, 2, 2, 2, 2, 2, 0])
    chunks = E.frame_chunks(frame, batch_size=4)
    allidx = np.concatenate(chunks)
    assert sorted(allidx.tolist()) == list(range(len(frame)))
    for c in chunks:
        for f in np.unique(frame[c]):
            assert set(np.flatnonzero(frame == f)) <= set(c.tolist())  # whole frames
        assert len(c) <= 4 or len(np.unique(frame[c])) == 1  # a frame bigger than the batch stands alone
    # frames 0 (1 task), 1 (3), 2 (6), 3 (3), 7 (1) in id order: [0,1] [2] [3,7]
    assert [sorted(set(frame[c].tolist())) for c in chunks] == [[0, 1], [2], [3, 7]]


def test_predict_batches_matches_one_call_and_keeps_order():
    t = E.check_tasks(1)
    batch = TaskBatch.from_arrays(t)
    whole = FrameMean().predict(batch)
    parts = E.predict_batches(FrameMean(), batch, batch_size=10)
    np.testing.assert_allclose(parts.bias_score, whole.bias_score)
    z = E.predict_batches(ZeroEstimator(), batch, batch_size=7)
    np.testing.assert_allclose(z.bias_score, ZeroEstimator().predict(batch).bias_score)
