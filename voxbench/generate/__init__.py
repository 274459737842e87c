"""``voxbench generate``: build a dataset from a recipe, in shards, over worker processes or a Dask cluster.

Shards are contiguous blocks of units. Each shard is built independently (from the
recipe's seed and its own index) and written as it finishes; the writer orders them by
index, so the dataset and its content hash do not depend on the number of workers or on
the executor (``processes``: local worker processes; ``dask``: tasks of a dask.distributed
cluster whose results are written here). An interrupted run resumes from its finished
shards: SIGINT and SIGTERM keep them, cancel the rest and end the workers, which also die
with their parent when it is killed. One run at a time writes an output (``<output>.lock``).

The package: :mod:`~voxbench.generate.shards` (the shard plan and the queue that hands shards out),
:mod:`~voxbench.generate.executors` (the worker processes and the Dask cluster) and
:mod:`~voxbench.generate.run` (:func:`generate`, the output lock, the signals, the metadata and the summary).
The names below are its API.
"""

from voxbench.generate.executors import DASK_CONNECT_TIMEOUT_S, EXECUTORS, MissingExtra, WorkerDied, dask_client
from voxbench.generate.run import (
    COMPRESSIONS,
    GenerateSummary,
    GenerationInterrupted,
    OutputInUse,
    dataset_metadata,
    default_output,
    generate,
    output_lock,
)
from voxbench.generate.shards import ShardQueue, SwitchCost, build_shard, shard_group, shard_plan

__all__ = [
    "COMPRESSIONS",
    "DASK_CONNECT_TIMEOUT_S",
    "EXECUTORS",
    "GenerateSummary",
    "GenerationInterrupted",
    "MissingExtra",
    "OutputInUse",
    "ShardQueue",
    "SwitchCost",
    "WorkerDied",
    "build_shard",
    "dask_client",
    "dataset_metadata",
    "default_output",
    "generate",
    "output_lock",
    "shard_group",
    "shard_plan",
]
