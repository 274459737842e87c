"""A plug-in estimator that misbehaves inside :mod:`voxbench.pool`'s workers: it raises, or hangs past the per-call
time limit. One named error (naming it, through ``describe``), every worker ended, what was handed back before
kept. (Its NaN or wrong-shaped output is the caller's check: ``predict_split_checked`` for Table I,
tests/faults/test_evaluate.py.)"""

from __future__ import annotations

import multiprocessing as mp
import time

import pytest

from voxbench.estimators import load
from voxbench.estimators.loading import plugin_folders
from voxbench.pool import JOIN_S, CallFailed, CallTimedOut, call_timeout_from_env, run_calls

PLUGIN = """
import time


class Faulty:
    name = "faulty-plugin"
    context = "voxel"

    def score(self, k):
        if k == {bad}:
            {fault}
        return k * k

    def predict(self, batch):
        raise NotImplementedError


ESTIMATOR = Faulty()
"""


def _plugin(tmp_path, fault: str, bad: int = 3):
    folder = tmp_path / "plugin"
    folder.mkdir()
    (folder / "estimator.py").write_text(PLUGIN.format(bad=bad, fault=fault))
    return load(str(folder))


def _run(est, workers: int, kept: list, **options) -> None:
    calls = [(k, est.score, (k,)) for k in range(6)]
    run_calls(
        calls,
        workers,
        lambda key, value: kept.append((key, value)),
        folders=plugin_folders(),
        describe=lambda key: f"estimator {est.name!r} on call {key}",
        **options,
    )


@pytest.mark.parametrize("workers", [1, 2])
def test_a_plugin_that_raises_in_a_worker_is_one_error_naming_it_and_no_worker_is_left(tmp_path, workers):
    est = _plugin(tmp_path, "raise RuntimeError('the plug-in broke')", bad=5)
    kept: list = []
    with pytest.raises(CallFailed) as err:
        _run(est, workers, kept)
    message = str(err.value)
    assert message.startswith("estimator 'faulty-plugin' on call 5: Faulty.score failed: RuntimeError: the plug-in")
    assert err.value.key == 5 and isinstance(err.value.__cause__, RuntimeError)
    assert kept and all(value == key * key for key, value in kept)  # what came before is kept
    assert not mp.active_children()


@pytest.mark.parametrize("workers", [1, 2])
def test_a_plugin_that_hangs_past_the_call_limit_is_ended_and_named(tmp_path, workers):
    est = _plugin(tmp_path, "time.sleep(600)")
    kept: list = []
    start = time.perf_counter()
    with pytest.raises(CallTimedOut) as err:
        _run(est, workers, kept, call_timeout_s=3.0)
    assert time.perf_counter() - start < 3.0 + 2 * JOIN_S + 15  # spawn and import, the limit, the joins
    assert "estimator 'faulty-plugin' on call 3: Faulty.score ran past the per-call limit of 3 s" in str(err.value)
    assert (0, 0) in kept and not mp.active_children()


def test_the_call_limit_is_read_from_the_environment_and_checked(tmp_path, monkeypatch):
    est = _plugin(tmp_path, "time.sleep(600)")
    monkeypatch.setenv("VOXBENCH_CALL_TIMEOUT_S", "2")
    with pytest.raises(CallTimedOut, match="per-call limit of 2 s"):
        _run(est, 1, [])
    assert not mp.active_children()
    for bad in ("nan", "inf", "0", "-1", "soon"):
        monkeypatch.setenv("VOXBENCH_CALL_TIMEOUT_S", bad)
        with pytest.raises(ValueError, match=f"VOXBENCH_CALL_TIMEOUT_S='{bad}': expected a finite number"):
            call_timeout_from_env()
    with pytest.raises(ValueError, match="call_timeout_s must be a finite number of seconds > 0"):
        run_calls([], 1, lambda k, v: None, call_timeout_s=float("nan"))
