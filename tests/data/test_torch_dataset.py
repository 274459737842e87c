"""VoxelTorchDataset: per-task tensors, batched reads, DataLoader with and without worker processes."""

from __future__ import annotations

import pickle

import numpy as np
import pytest
import torch
from torch.utils.data import DataLoader

from voxbench.data import open_dataset

from ._helpers import expected_split, standard_shards, write_dataset

FIELDS = ["points_ref", "L", "t_true", "bias_label", "frame"]


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    path = tmp_path_factory.mktemp("torch") / "d.h5"
    shards = standard_shards()
    write_dataset(path, shards, chunk_tasks=5)
    return path, expected_split(shards["train"])[0]


def test_items_are_dicts_of_tensors_with_schema_dtypes(dataset):
    path, want = dataset
    with open_dataset(path) as ds:
        tds = ds["train"].torch_dataset(FIELDS)
    assert len(tds) == 22
    item = tds[7]
    assert list(item) == FIELDS
    assert item["points_ref"].shape == (8, 3) and item["points_ref"].dtype == torch.float32
    assert item["L"].dtype == torch.bool and item["bias_label"].shape == () and item["frame"].dtype == torch.int32
    np.testing.assert_array_equal(item["t_true"].numpy(), want["t_true"][7])
    np.testing.assert_array_equal(tds[-1]["frame"].numpy(), want["frame"][21])
    with pytest.raises(IndexError, match="22 tasks"):
        tds[22]
    clone = pickle.loads(pickle.dumps(tds))
    np.testing.assert_array_equal(clone[3]["points_ref"].numpy(), want["points_ref"][3])


@pytest.mark.parametrize("num_workers", [0, 2])
@pytest.mark.parametrize("in_memory", [False, True])
def test_dataloader_yields_every_task_once(dataset, num_workers, in_memory):
    path, want = dataset
    with open_dataset(path) as ds:
        tds = ds["train"].torch_dataset(FIELDS, in_memory=in_memory)
    loader = DataLoader(
        tds, batch_size=4, shuffle=True, num_workers=num_workers, generator=torch.Generator().manual_seed(0)
    )
    seen = []
    for batch in loader:
        assert batch["points_ref"].shape[1:] == (8, 3) and batch["bias_label"].dtype == torch.bool
        seen.append(batch)
    frames = torch.cat([b["frame"] for b in seen]).numpy()
    t_true = torch.cat([b["t_true"] for b in seen]).numpy()
    # 22 tasks, shuffled: match each row back by its t_true (distinct random values)
    order = np.array([np.flatnonzero((want["t_true"] == row).all(axis=1))[0] for row in t_true])
    assert sorted(order.tolist()) == list(range(22))
    np.testing.assert_array_equal(frames, want["frame"][order])
    points = torch.cat([b["points_ref"] for b in seen]).numpy()
    np.testing.assert_array_equal(points, want["points_ref"][order])


def test_default_fields_are_all_task_fields(dataset):
    path, _ = dataset
    with open_dataset(path) as ds:
        tds = ds["val"].torch_dataset()
        assert list(tds[0]) == list(ds["val"].arrays(index=0))
        with pytest.raises(KeyError, match="nope"):
            ds["val"].torch_dataset(["nope"])
