"""The estimator contract: the Estimator protocol, the loader of baselines and plug-ins, and check_estimator.

An estimator sees a :class:`TaskBatch` (the schema's visible fields, never the truth)
and returns a :class:`Prediction`: a per-voxel translation ``(B, 3)`` (keyframe frame,
m), a bias score ``(B,)`` (higher = more likely biased), or both::

    est = load("baselines/pointnet")                 # a baseline folder
    est = load("baselines/pointnet", dataset=ds)     # ... with the checkpoint trained on ds (id + content hash)
    est = load("mypkg.estimators:MyEstimator")       # module:attr (instance, class or factory)
    est = load("my-estimator")                       # entry point in group "voxbench.estimators"
    check_estimator(est)                             # the contract a plug-in must pass
    pred = predict_split(est, ds["test"])            # whole split, 1024 tasks per call

An estimator has ``context = "voxel"`` (the default: each task is predicted on its own)
or ``context = "scan"`` (a task's prediction may use the other voxels of its frame, e.g.
the 2-sigma filter; such estimators are always given whole frames).

The package, one concern a module: :mod:`~voxbench.estimators.protocol` (the protocol, Prediction, the errors,
DatasetIdentity), :mod:`~voxbench.estimators.loading` (folders, ``module:attr``, entry points, checkpoints),
:mod:`~voxbench.estimators.predict` (whole splits in batches), :mod:`~voxbench.estimators.checks`
(``check_estimator`` as ``check_*`` steps, and the checked prediction of a split) and
:mod:`~voxbench.estimators.synthetic` (tasks with a known answer). Every name below is importable from
``voxbench.estimators``.
"""

from voxbench.estimators.checks import (
    SPOT_CHECK_TASKS,
    check_batch_hides_truth,
    check_batch_independent,
    check_context,
    check_deterministic,
    check_estimator,
    check_name,
    predict_split_checked,
    value_problem,
)
from voxbench.estimators.loading import (
    CONFIG_FILES,
    ESTIMATOR_FILE,
    RegeneratedDataWarning,
    baseline_module,
    find_checkpoint,
    folder_config,
    load,
)
from voxbench.estimators.predict import frame_chunks, predict_batches, predict_split
from voxbench.estimators.protocol import (
    CONTEXTS,
    DEFAULT_BATCH_SIZE,
    ENTRY_POINT_GROUP,
    MAX_TRANSLATION_M,
    CheckFailed,
    CheckpointMismatch,
    CheckpointNotFound,
    DatasetIdentity,
    Estimator,
    EstimatorLoadError,
    Prediction,
    TaskBatch,
    UntrainedEstimator,
    estimator_context,
)
from voxbench.estimators.synthetic import _surface_samples, check_tasks, synthetic_tasks  # noqa: F401 (_surface_samples: tests)

__all__ = [
    "TaskBatch",
    "Prediction",
    "Estimator",
    "ENTRY_POINT_GROUP",
    "CONTEXTS",
    "EstimatorLoadError",
    "CheckpointNotFound",
    "CheckpointMismatch",
    "RegeneratedDataWarning",
    "UntrainedEstimator",
    "CheckFailed",
    "DatasetIdentity",
    "load",
    "folder_config",
    "find_checkpoint",
    "baseline_module",
    "estimator_context",
    "frame_chunks",
    "predict_batches",
    "predict_split",
    "predict_split_checked",
    "value_problem",
    "MAX_TRANSLATION_M",
    "synthetic_tasks",
    "check_tasks",
    "check_estimator",
    "check_name",
    "check_context",
    "check_batch_hides_truth",
    "check_deterministic",
    "check_batch_independent",
    "CONFIG_FILES",
    "DEFAULT_BATCH_SIZE",
    "ESTIMATOR_FILE",
    "SPOT_CHECK_TASKS",
]
