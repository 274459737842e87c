"""Every ``generators/*-mini.toml`` recipe generates the dataset recorded in ``tests/recorded/<name>.json``.

What is promised, and so asserted, on any CPU (see docs/reproducibility.md):

- at least :data:`MIN_SHARE_EQUAL` of the tasks and frame rows, matched by (split, frame, voxel), are the same bit for
  bit as recorded (per-task digests, :mod:`voxbench.data.task_digests`), or all but :data:`MIN_DIFFERING_ALLOWED`
  where that allows more (a 350-task recipe would otherwise fail on two rays); a change to the data changes nearly
  all of them and fails here, while a ray that another CPU's kernels decide differently changes only the voxels it
  falls in;
- the statistical fingerprint agrees with the recorded one within the default tolerance;
- on a CPU of the kind the record was made on (``cpu_kind()``'s first part, e.g. ``x86_64 AVX2``), the content hash
  is the recorded one, bit for bit.

The records hold under the other numeric code paths of one machine too: tests/test_platform.py generates under
numpy's baseline loops, OpenBLAS's Prescott kernels and Embree's SSE2 and AVX kernels. A change that is not meant
to change the data must keep them; one that is must re-record them (``python -m tests.record_minis NAME``), bump
the recipes' versions or ``voxbench.definition.GENERATOR_VERSION`` where it changes what the arrays mean, and say so.
``kitti-mini`` reads a KITTI odometry folder, which is not in the repository: it has no record (its format is tested
in tests/test_kitti.py on a folder made by hand).
"""

import json
from pathlib import Path

import h5py
import pytest

from tests.record_minis import NOT_RECORDED, RECORDED, ungrouped
from voxbench.data.fingerprint import compare_fingerprints
from voxbench.data.task_digests import compare_task_digests, cpu_kind, task_digests
from voxbench.generate import generate
from voxbench.recipes import load_recipe

GENERATORS = Path(__file__).resolve().parents[1] / "generators"
MIN_SHARE_EQUAL = 0.995
MIN_DIFFERING_ALLOWED = 3
RECORDS = {p.stem: json.loads(p.read_text()) for p in sorted(RECORDED.glob("*.json"))}


def same_cpu_kind(recorded: str) -> bool:
    """Whether this CPU is of the kind a record was made on (architecture and vector width; not the model)."""
    return cpu_kind().split(" (")[0] == recorded.split(" (")[0]


def within_promise(comparison) -> bool:
    """Whether a comparison with a record is within what another CPU may change (the module docstring)."""
    differing = comparison.total - comparison.equal
    return comparison.share_equal >= MIN_SHARE_EQUAL or differing <= MIN_DIFFERING_ALLOWED


def check_against_record(name: str, path: Path, content_hash: str, exact: bool = True) -> None:
    """Assert what is promised of ``path``, generated from ``name`` here, against its record; ``exact=False``: what is
    promised for a CPU of another kind whatever this one is (the code paths of tests/test_platform.py that stand for
    another CPU's Embree)."""
    record = RECORDS[name]
    comparison = compare_task_digests(ungrouped(record["digests"]), task_digests(path))
    assert within_promise(comparison), f"{name}: the dataset changed\n{comparison.format()}"
    with h5py.File(path, "r") as f:
        fingerprint = json.loads(f.attrs["metadata"])["fingerprint"]
    report = compare_fingerprints(record["fingerprint"], fingerprint, labels=("recorded", "generated"))
    assert report.ok, f"{name}: the fingerprint moved\n{report.format(limit=10)}"
    if exact and same_cpu_kind(record["cpu"]):
        assert content_hash == record["content_hash"], (
            f"{name}: on a CPU of the recorded kind ({record['cpu']}) the content hash changed\n{comparison.format()}"
        )


def test_every_mini_recipe_has_a_record():
    minis = {p.stem for p in GENERATORS.glob("*-mini.toml")}
    assert minis == set(RECORDS) | set(NOT_RECORDED)
    for name, record in RECORDS.items():
        assert record["recipe"] == name and len(record["content_hash"]) == 64 and record["digests"]


@pytest.mark.parametrize("name", sorted(RECORDS))
def test_mini_recipe_gives_the_recorded_dataset(name, tmp_path):
    summary = generate(load_recipe(GENERATORS / f"{name}.toml"), tmp_path / f"{name}.h5", progress=False)
    check_against_record(name, tmp_path / f"{name}.h5", summary.content_hash)


def test_a_change_to_the_data_fails_the_comparison():
    # what the tests above would see if one field of every task moved: nothing is equal
    record = ungrouped(RECORDS["modelnet40-lidar-mini"]["digests"])
    changed = {k: ("0" * 8 if v != "0" * 8 else "1" * 8) for k, v in record.items()}
    assert compare_task_digests(record, changed).share_equal == 0.0
    assert not within_promise(compare_task_digests(record, changed))
    # three tasks out of 350 differing are within the promise, four are not (1.1 % > 0.5 %)
    few = dict(record)
    for k, key in enumerate(sorted(few)[:4]):
        few[key] = "f" * 8 if few[key] != "f" * 8 else "e" * 8
        comparison = compare_task_digests(record, few)
        assert len(comparison.different) == k + 1 and within_promise(comparison) == (k < 3)
