"""Checkpoint cards keyed on a dataset's definition: the same data loads silently, the same definition regenerated
elsewhere (another content hash) loads with a warning when the fingerprints agree, anything else is refused."""

from __future__ import annotations

import json
import warnings

import numpy as np
import pytest
import torch

from _baseline_data import write_dataset
from voxbench.data import open_dataset
from voxbench.data.fingerprint import compare_fingerprints
from voxbench.estimators import (
    CheckpointMismatch,
    CheckpointNotFound,
    DatasetIdentity,
    RegeneratedDataWarning,
    find_checkpoint,
    load,
    synthetic_tasks,
)
from voxbench.training import train

DIGEST = "d" * 64
OTHER_DIGEST = "e" * 64


@pytest.fixture(autouse=True)
def _isolated(tmp_path, monkeypatch):
    for name in ("HOME", "VOXBENCH_DATA_DIR", "VOXBENCH_CACHE_DIR"):
        monkeypatch.setenv(name, str(tmp_path / name.lower()))


def _splits(seed: int = 3) -> dict:
    rng = np.random.default_rng(seed)
    out = {}
    for split, n in (("train", 96), ("val", 32), ("test", 16)):
        tasks = synthetic_tasks(n, 1, rng, n_points=16, shadowed=True, t_sigma_m=0.25)
        tasks["frame"] = np.arange(n, dtype=np.int32)
        out[split] = tasks
    return out


def _write(path, splits: dict, digest: str | None = DIGEST):
    """A dataset of ``splits`` whose metadata names a definition (as ``voxbench generate`` writes it)."""
    extra = {} if digest is None else {"definition_digest": digest, "generator_version": 2}
    return open_dataset(write_dataset(path, splits, name="defined", **extra))


def _regenerated(splits: dict) -> dict:
    """The same data as another CPU makes it: one value of one task differs in its last bit."""
    out = {s: {k: v.copy() for k, v in t.items()} for s, t in splits.items()}
    x = out["train"]["t_true"]
    x[5, 1] = np.nextafter(x[5, 1], np.inf)
    return out


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    """A PointNet trained for one epoch on a dataset that names its definition; the splits it was made from."""
    folder = tmp_path_factory.mktemp("defined")
    splits = _splits()
    ds = _write(folder / "d.h5", splits)
    card = train(
        "baselines/pointnet", folder / "d.h5", seed=0, epochs=1, out=folder / "ckpt" / "defined", progress=False
    )
    return folder, splits, ds, card


def test_the_card_records_the_definition_and_the_fingerprint(trained):
    folder, _, ds, card = trained
    saved = json.loads((folder / "ckpt" / "defined" / "card-small.json").read_text())
    assert saved["dataset_id"] == "voxbench/defined-v1" and saved["content_hash"] == ds.content_hash
    assert saved["definition_digest"] == DIGEST == card["definition_digest"]
    assert saved["fingerprint"] == ds.metadata["fingerprint"] and saved["fingerprint"]["splits"]["train"]["tasks"] == 96


def _load_silently(dataset, folder):
    """The PointNet loaded for ``dataset`` from ``folder``'s checkpoints, a RegeneratedDataWarning an error."""
    with warnings.catch_warnings():
        warnings.simplefilter("error", RegeneratedDataWarning)
        return load("baselines/pointnet", dataset=dataset, checkpoint_dirs=[str(folder / "ckpt")])


def test_the_same_content_hash_loads_silently(trained):
    folder, _, ds, _ = trained
    est = _load_silently(ds, folder)
    assert est.trained and est.checkpoint == folder / "ckpt" / "defined" / "card-small.json"


def test_the_same_definition_regenerated_elsewhere_loads_with_the_fingerprint_comparison(trained, tmp_path):
    folder, splits, ds, _ = trained
    copy = _write(tmp_path / "regenerated.h5", _regenerated(splits))
    assert copy.content_hash != ds.content_hash and copy.metadata["definition_digest"] == DIGEST
    with pytest.warns(RegeneratedDataWarning) as record:
        est = load("baselines/pointnet", dataset=copy, checkpoint_dirs=[str(folder / "ckpt")])
    message = str(record[0].message)
    assert f"definition {DIGEST[:16]}" in message and copy.content_hash[:16] in message
    assert "fingerprints trained on vs this dataset:" in message and "quantities within tolerance" in message
    assert "\n" not in message and "VOXBENCH_DEBUG=1" in message  # one line in a run's output
    assert est.trained and est.checkpoint == folder / "ckpt" / "defined" / "card-small.json"
    same = load("baselines/pointnet", dataset=ds, checkpoint_dirs=[str(folder / "ckpt")])
    assert all(torch.equal(a, b) for a, b in zip(est.net.state_dict().values(), same.net.state_dict().values()))


def test_the_regenerated_warning_shows_the_closest_quantities_with_debug(trained, tmp_path, monkeypatch):
    folder, splits, _, _ = trained
    copy = _write(tmp_path / "regenerated.h5", _regenerated(splits))
    monkeypatch.setenv("VOXBENCH_DEBUG", "1")
    with pytest.warns(RegeneratedDataWarning) as record:
        load("baselines/pointnet", dataset=copy, checkpoint_dirs=[str(folder / "ckpt")])
    lines = str(record[0].message).splitlines()
    assert len(lines) > 2 and "closest to their tolerance" in lines[1]


def test_the_same_definition_with_other_statistics_is_refused_with_the_comparison(trained, tmp_path):
    folder, splits, _, _ = trained
    other = {s: {k: v.copy() for k, v in t.items()} for s, t in splits.items()}
    for t in other.values():  # the code changed without a GENERATOR_VERSION bump: 10 % larger motions
        for key in ("t_true", "err_full", "err_sampled"):
            t[key] = t[key] * 1.1
    copy = _write(tmp_path / "changed.h5", other)
    with pytest.raises(CheckpointMismatch) as info:
        load("baselines/pointnet", dataset=copy, checkpoint_dirs=[str(folder / "ckpt")])
    message = str(info.value)
    assert "its data differ beyond tolerance" in message and "outside tolerance:" in message
    assert "test err_full.rms[0]: trained on 0.1" in message and "Retrain it: voxbench train" in message
    assert info.value.cards == (folder / "ckpt" / "defined" / "card-small.json",)


def test_another_definition_is_refused_as_another_version(trained, tmp_path):
    folder, splits, ds, _ = trained
    copy = _write(tmp_path / "other-definition.h5", _regenerated(splits), digest=OTHER_DIGEST)
    with pytest.raises(CheckpointMismatch, match=r"trained on another version of the data\)\. Retrain it"):
        load("baselines/pointnet", dataset=copy, checkpoint_dirs=[str(folder / "ckpt")])
    # a dataset made before datasets recorded a definition: exact content hash only
    legacy = _write(tmp_path / "legacy.h5", _regenerated(splits), digest=None)
    with pytest.raises(CheckpointMismatch, match="trained on another version of the data"):
        load("baselines/pointnet", dataset=legacy, checkpoint_dirs=[str(folder / "ckpt")])
    # another id with the same definition is another dataset
    with pytest.raises(CheckpointNotFound, match="no checkpoint trained on voxbench/renamed-v1"):
        find_checkpoint(
            DatasetIdentity("voxbench/renamed-v1", ds.content_hash, DIGEST, ds.metadata["fingerprint"]),
            [folder / "ckpt"],
            card_name="card-small.json",
            baseline="baselines/pointnet",
        )


# --------------------------------------------------------------------------------------
# canonical releases: a file of the test and val splits, cut from a dataset (release_of)
# --------------------------------------------------------------------------------------


def _release(source, out) -> object:
    from voxbench.data.release import publish

    entry = publish(source, out)  # test and val
    return open_dataset(out / entry["name"])


def test_a_release_cut_from_the_data_trained_on_loads_silently(trained, tmp_path):
    folder, _, ds, _ = trained
    release = _release(folder / "d.h5", tmp_path / "rel")
    identity = DatasetIdentity.of(release)
    assert release.content_hash != ds.content_hash and identity.source_content_hash == ds.content_hash
    assert release.splits == ("test", "val")
    est = _load_silently(release, folder)
    assert est.trained and est.checkpoint == folder / "ckpt" / "defined" / "card-small.json"


def test_a_release_of_the_same_definition_regenerated_elsewhere_compares_only_the_splits_it_holds(trained, tmp_path):
    folder, splits, ds, _ = trained
    _write(tmp_path / "regenerated.h5", _regenerated(splits)).close()  # another content hash: train's last bit
    release = _release(tmp_path / "regenerated.h5", tmp_path / "rel")
    assert DatasetIdentity.of(release).source_content_hash not in (None, ds.content_hash)
    with pytest.warns(RegeneratedDataWarning) as record:
        est = load("baselines/pointnet", dataset=release, checkpoint_dirs=[str(folder / "ckpt")])
    message = str(record[0].message)
    assert "a release cut from content hash" in message and est.trained
    # the card's train split, which the release lacks, is not a difference: test and val only
    report = compare_fingerprints(ds.metadata["fingerprint"], release.metadata["fingerprint"], splits=["test", "val"])
    assert f"{len(report.rows)} of {len(report.rows)} quantities within tolerance" in message
    assert not compare_fingerprints(ds.metadata["fingerprint"], release.metadata["fingerprint"]).ok  # train: absent


def test_a_release_whose_data_differ_from_the_data_trained_on_is_refused(trained, tmp_path):
    folder, splits, _, _ = trained
    other = {s: {k: v.copy() for k, v in t.items()} for s, t in splits.items()}
    for key in ("t_true", "err_full", "err_sampled"):
        other["test"][key] = other["test"][key] * 1.1
    _write(tmp_path / "changed.h5", other).close()
    release = _release(tmp_path / "changed.h5", tmp_path / "rel")
    with pytest.raises(CheckpointMismatch, match=r"its data differ beyond tolerance(.|\n)*test err_full\.rms"):
        load("baselines/pointnet", dataset=release, checkpoint_dirs=[str(folder / "ckpt")])


# --------------------------------------------------------------------------------------
# find_checkpoint on hand-made cards
# --------------------------------------------------------------------------------------

FP = {"version": 1, "splits": {"train": {"tasks": 50, "frames": -1, "bias_share": 0.5, "fields": {}}}}


def _card(path, content_hash, **keys):
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps({"dataset_id": "ns/d-v0", "content_hash": content_hash, "weights": "w.pt", **keys}))
    return path


def _find(identity, tmp_path, dirs=("a", "b")):
    return find_checkpoint(identity, list(dirs), card_name="card-small.json", baseline=tmp_path)


def test_a_card_without_a_definition_keeps_the_exact_content_hash(tmp_path):
    h1, h2 = "1" * 64, "2" * 64
    _card(tmp_path / "a" / "card-small.json", h1)  # a card committed before cards recorded a definition
    with pytest.raises(CheckpointMismatch, match=f"content hash {h2[:16]}: .*has content hash {h1[:16]}"):
        _find(DatasetIdentity("ns/d-v0", h2, DIGEST, FP), tmp_path)
    assert _find(DatasetIdentity("ns/d-v0", h1, DIGEST, FP), tmp_path) == tmp_path / "a" / "card-small.json"


def test_an_exact_card_wins_over_an_earlier_card_of_the_same_definition(tmp_path):
    h1, h2 = "1" * 64, "2" * 64
    _card(tmp_path / "a" / "card-small.json", h1, definition_digest=DIGEST, fingerprint=FP)
    exact = _card(tmp_path / "b" / "card-small.json", h2, definition_digest=DIGEST, fingerprint=FP)
    with warnings.catch_warnings():
        warnings.simplefilter("error", RegeneratedDataWarning)
        assert _find(DatasetIdentity("ns/d-v0", h2, DIGEST, FP), tmp_path) == exact
    with pytest.warns(RegeneratedDataWarning, match="3 of 3 quantities within tolerance"):
        assert _find(DatasetIdentity("ns/d-v0", "3" * 64, DIGEST, FP), tmp_path) == tmp_path / "a" / "card-small.json"


def test_a_missing_fingerprint_cannot_vouch_for_regenerated_data(tmp_path):
    h1, h2 = "1" * 64, "2" * 64
    _card(tmp_path / "a" / "card-small.json", h1, definition_digest=DIGEST)
    with pytest.raises(CheckpointMismatch, match="the card records no fingerprint"):
        _find(DatasetIdentity("ns/d-v0", h2, DIGEST, FP), tmp_path)
    with pytest.raises(CheckpointMismatch, match="the card and the dataset record no fingerprint"):
        _find(DatasetIdentity("ns/d-v0", h2, DIGEST), tmp_path)
    other = json.loads(json.dumps(FP))
    other["splits"]["train"]["tasks"] = 51
    _card(tmp_path / "b" / "card-small.json", h1, definition_digest=DIGEST, fingerprint=FP)
    with pytest.raises(CheckpointMismatch, match=r"train tasks: trained on 50, this dataset 51"):
        _find(DatasetIdentity("ns/d-v0", h2, DIGEST, other), tmp_path, dirs=("b",))


def test_a_release_matches_the_card_of_its_source_by_id_definition_and_the_sources_content_hash(tmp_path):
    h1, h2, h3 = "1" * 64, "2" * 64, "3" * 64
    test_only = {"version": 1, "splits": {"test": {"tasks": 20, "frames": -1, "bias_share": 0.5, "fields": {}}}}
    _card(tmp_path / "a" / "card-small.json", h3, definition_digest=DIGEST, fingerprint=FP)
    source = _card(tmp_path / "b" / "card-small.json", h1, definition_digest=DIGEST, fingerprint=FP)
    release = DatasetIdentity("ns/d-v0", h2, DIGEST, test_only, release_of={"content_hash": h1, "counts": {}})
    with warnings.catch_warnings():
        warnings.simplefilter("error", RegeneratedDataWarning)
        assert _find(release, tmp_path) == source  # before the earlier card of the same definition
    # another definition: the source's hash alone does not match it
    other = DatasetIdentity("ns/d-v0", h2, OTHER_DIGEST, test_only, release_of={"content_hash": h1})
    with pytest.raises(CheckpointMismatch, match="trained on another version of the data"):
        _find(other, tmp_path)
    # a release of another source: the definition's card, compared on the splits both fingerprints hold (none here)
    stranger = DatasetIdentity("ns/d-v0", h2, DIGEST, test_only, release_of={"content_hash": "4" * 64})
    with pytest.raises(CheckpointMismatch, match=r"\(train\) and the release's \(test\) have no split in common"):
        _find(stranger, tmp_path)
