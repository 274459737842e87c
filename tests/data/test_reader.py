"""open_dataset: lazy reads by field and index, batches, truth, frames, dataframe, and errors naming the file."""

from __future__ import annotations

import json
import pickle

import h5py
import numpy as np
import pytest

from voxbench.data import (
    DatasetCorruptError,
    DatasetFormatError,
    DatasetWriter,
    TaskBatch,
    open_dataset,
    verify_dataset,
)
from voxbench.data.schema import CAUSE_FIELDS, TRUTH_FIELDS, VISIBLE_FIELDS

from ._helpers import expected_split, make_metadata, make_shards, standard_shards, write_dataset


@pytest.fixture
def dataset(tmp_path):
    shards = standard_shards()
    path = tmp_path / "d.h5"
    write_dataset(path, shards, chunk_tasks=4)
    return path, {s: expected_split(shards[s]) for s in shards}


def test_index_forms_return_rows_in_the_order_asked(dataset):
    path, want = dataset
    tasks = want["train"][0]
    with open_dataset(path) as ds:
        train = ds["train"]
        assert len(train) == 22 and train.n_points == 8 and train.n_frames == 8
        cases = [
            (3, [3]),
            (-1, [21]),
            (slice(2, 9), list(range(2, 9))),
            (slice(1, 20, 6), [1, 7, 13, 19]),
            ([21, 0, 5, 5, 13], [21, 0, 5, 5, 13]),
            ([], []),
            (None, list(range(22))),
        ]
        for idx, rows in cases:
            got = train.arrays(["U", "voxel"], idx)
            np.testing.assert_array_equal(got["U"], tasks["U"][rows])
            np.testing.assert_array_equal(got["voxel"], tasks["voxel"][rows])
        mask = np.zeros(22, bool)
        mask[[2, 17]] = True
        np.testing.assert_array_equal(train.arrays("points_ref", mask)["points_ref"], tasks["points_ref"][[2, 17]])
        with pytest.raises(IndexError, match="22 tasks"):
            train.arrays("U", [22])
        with pytest.raises(KeyError, match="no_such_field"):
            train.arrays(["no_such_field"])
        with pytest.raises(KeyError, match="'bogus'.*train"):
            ds["bogus"]


def test_batch_holds_only_visible_fields_and_truth_the_rest(dataset):
    path, want = dataset
    tasks = want["val"][0]
    with open_dataset(path) as ds:
        batch = ds["val"].batch([4, 1])
        truth = ds["val"].truth([4, 1])
    assert isinstance(batch, TaskBatch) and len(batch) == 2
    assert set(batch.as_dict()) == set(VISIBLE_FIELDS)
    assert not hasattr(batch, "t_true") and not hasattr(batch, "bias_label")
    np.testing.assert_array_equal(batch.points_new, tasks["points_new"][[4, 1]])
    assert list(truth) == list(TRUTH_FIELDS + CAUSE_FIELDS)
    np.testing.assert_array_equal(truth["t_true"], tasks["t_true"][[4, 1]])
    np.testing.assert_array_equal(truth["bias_label"], tasks["bias_label"][[4, 1]])


def test_dataframe_has_scalars_norms_class_names_and_frame_columns(tmp_path):
    shards = make_shards(5, [(3, 2)])
    t = shards[0][0]
    t["err_full"][:] = [[3, 4, 0], [0, 0, 0], [1, 2, 2]]  # norms 5, 0, 3
    t["err_sampled_compact"][:] = [[0, 0, -2], [6, 8, 0], [0, 0, 0]]  # norms 2, 10, 0
    t["class_id"][:] = [3, 1, 7]  # 7 has no name
    t["L"][:] = [[1, 1, 1], [0, 0, 1], [0, 0, 0]]
    t["frame"][:] = [1, 0, 1]
    shards[0][1]["sequence"][:] = [4, 9]
    path = tmp_path / "d.h5"
    write_dataset(path, {"train": shards})
    with open_dataset(path) as ds:
        df = ds["train"].to_dataframe()
        sub = ds["train"].to_dataframe(index=[2, 0])
    assert list(df.columns) == [
        "count_ref",
        "count_new",
        "frame",
        "voxel",
        "bias_label",
        "moving_share",
        "overlap",
        "foliage_share",
        "range_m",
        "incidence_rad",
        "class_id",
        "sweep_smear_m",
        "n_compact",
        "err_full_norm",
        "err_sampled_norm",
        "err_full_compact_norm",
        "err_sampled_compact_norm",
        "class_name",
        "sequence",
        "time_s",
        "speed_mps",
        "placement_sigma_m",
    ]
    assert df.index.name == "task" and list(df.index) == [0, 1, 2]
    np.testing.assert_allclose(df["err_full_norm"], [5, 0, 3])
    np.testing.assert_allclose(df["err_sampled_compact_norm"], [2, 10, 0])
    assert df["n_compact"].tolist() == [3, 1, 0]
    assert df["class_name"].tolist()[:2] == ["foliage", "ground"] and df["class_name"].isna().tolist() == [
        False,
        False,
        True,
    ]
    assert df["sequence"].tolist() == [9, 4, 9]
    assert df["bias_label"].dtype == bool and df["range_m"].dtype == np.float32
    assert list(sub.index) == [2, 0] and sub["err_full_norm"].tolist() == [3, 5]


def test_dataframe_without_class_names_or_frames(tmp_path):
    meta = make_metadata()
    del meta["class_names"]
    path = tmp_path / "o.h5"
    write_dataset(path, {"test": make_shards(6, [(4, 0)], with_frames=False)}, metadata=meta)
    with open_dataset(path) as ds:
        df = ds["test"].to_dataframe()
    assert "class_name" not in df and "sequence" not in df and len(df) == 4


def test_verify_passes_on_a_good_file_and_pickled_handles_reopen(dataset):
    path, want = dataset
    with open_dataset(path, verify=True) as ds:
        h = ds.content_hash
        split = pickle.loads(pickle.dumps(ds["val"]))
        np.testing.assert_array_equal(split.arrays("mean_ref")["mean_ref"], want["val"][0]["mean_ref"])
        split.dataset.close()
    assert verify_dataset(path) == h


def _flip_chunk_bytes(path, dataset_name):
    with h5py.File(path, "r") as f:
        info = f[dataset_name].id.get_chunk_info(0)
    with open(path, "r+b") as fh:
        fh.seek(info.byte_offset + info.size // 2)
        b = fh.read(8)
        fh.seek(info.byte_offset + info.size // 2)
        fh.write(bytes(x ^ 0x5A for x in b))


def test_flipped_bytes_in_a_chunk_fail_verify_naming_the_file(dataset):
    path, _ = dataset
    _flip_chunk_bytes(path, "val/tasks/cov_new")
    with pytest.raises(DatasetCorruptError, match=rf"{path}.*val/tasks/cov_new"):
        open_dataset(path, verify=True)
    with open_dataset(path) as ds:  # without verify, reading the damaged field fails too (fletcher32)
        ds["val"].arrays("cov_ref")
        with pytest.raises(DatasetCorruptError, match=str(path)):
            ds["val"].arrays("cov_new")


def test_values_changed_behind_the_writers_back_fail_verify(dataset):
    path, _ = dataset
    with h5py.File(path, "r+") as f:
        f["train/tasks/t_true"][0, 0] += 1.0
    with open_dataset(path) as ds:
        ds["train"].arrays("t_true")  # readable: only the hash can tell
    with pytest.raises(DatasetCorruptError, match=rf"{path}: content hash mismatch"):
        open_dataset(path, verify=True)


@pytest.mark.parametrize("keep", [0.9, 0.5, 0.05])
def test_truncated_file_gives_an_error_naming_the_file(dataset, keep):
    path, _ = dataset
    size = path.stat().st_size
    with open(path, "r+b") as fh:
        fh.truncate(int(size * keep))
    with pytest.raises(DatasetCorruptError, match=str(path)):
        open_dataset(path, verify=True)


def test_non_hdf5_file_gives_an_error_naming_the_file(tmp_path):
    path = tmp_path / "x.h5"
    path.write_text("this is not HDF5\n" * 100)
    with pytest.raises(DatasetCorruptError, match=rf"{path}: cannot open: not an HDF5 file"):
        open_dataset(path)
    with pytest.raises(FileNotFoundError, match="missing.h5"):
        open_dataset(tmp_path / "missing.h5")


def test_missing_field_gives_an_error_naming_file_and_field(dataset):
    path, _ = dataset
    with h5py.File(path, "r+") as f:
        del f["val/tasks/incidence_rad"]
    with pytest.raises(DatasetFormatError, match=rf"{path}: split 'val' is missing field tasks/incidence_rad"):
        open_dataset(path)


def test_wrong_dtype_or_shape_gives_an_error_naming_the_field(dataset):
    path, _ = dataset
    with h5py.File(path, "r+") as f:
        d = f["train/tasks/range_m"][()]
        del f["train/tasks/range_m"]
        f["train/tasks/range_m"] = d.astype(np.float64)
    with pytest.raises(DatasetFormatError, match=r"train/tasks/range_m has dtype float64, expected float32"):
        open_dataset(path)


def test_wrong_format_version_gives_an_error_naming_the_file(dataset):
    path, _ = dataset
    with h5py.File(path, "r+") as f:
        meta = json.loads(f.attrs["metadata"])
        meta["format_version"] = 99
        f.attrs["metadata"] = json.dumps(meta)
    with pytest.raises(
        DatasetFormatError,
        match=rf"{path}: format_version is 99, this voxbench reads format_version 3 \(and 2 without frames tables\)",
    ):
        open_dataset(path)


def test_missing_metadata_or_a_staging_file_is_not_a_dataset(dataset, tmp_path):
    path, _ = dataset
    with h5py.File(path, "r+") as f:
        del f.attrs["metadata"]
    with pytest.raises(DatasetFormatError, match=rf"{path}: no root attribute 'metadata'"):
        open_dataset(path)
    w = DatasetWriter(tmp_path / "s.h5", make_metadata())
    w.write_shard("train", 0, *make_shards(1, [(2, 1)])[0])
    w.close()
    with pytest.raises(DatasetFormatError, match=r"s\.h5\.tmp: an unfinished DatasetWriter staging file"):
        open_dataset(tmp_path / "s.h5.tmp")


def test_closed_dataset_refuses_reads(dataset):
    path, _ = dataset
    ds = open_dataset(path)
    split = ds["train"]
    ds.close()
    with pytest.raises(ValueError, match="closed"):
        split.arrays("U")
