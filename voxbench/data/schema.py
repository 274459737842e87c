"""The per-task and per-frame fields of a voxbench dataset: names, shapes, dtypes, meaning.

This is the one place the dataset layout is defined. A task is one voxel of one scan
pair (or one object, for the ModelNet40-style families). ``VISIBLE_FIELDS`` are what an
estimator may see (a :class:`voxbench.estimators.TaskBatch`); everything else (truth,
labels, causes) stays with the evaluator.

Frames: ``keyframe`` is the reference scan, ``new`` the scan to register. All vectors
are in the keyframe sensor frame unless said otherwise; ``points_*`` are in the
voxel-local frame, i.e. keyframe frame minus ``mean_ref``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

FORMAT_VERSION = 3  # 2: the sweep_smear_m cause; 3: the frames table's placement_sigma_m
# A file without a frames table (the object families) is the same in formats 2 and 3: it is written as format 2,
# so that its bytes and content hash stay those of the voxbench that made it before format 3.
FRAMELESS_FORMAT_VERSION = 2
DEFAULT_POINTS_PER_VOXEL = 100


@dataclass(frozen=True)
class Field:
    """One array field: per-item ``shape`` (``"N"`` stands for points per voxel) and dtype."""

    name: str
    shape: tuple
    dtype: str
    doc: str

    def concrete_shape(self, n_points: int) -> tuple[int, ...]:
        """Per-item shape with ``"N"`` replaced by the dataset's points per voxel."""
        return tuple(n_points if s == "N" else s for s in self.shape)


TASK_FIELDS: tuple[Field, ...] = (
    # --- what estimators see -------------------------------------------------------------
    Field("points_ref", ("N", 3), "float32", "keyframe points sampled in the voxel, voxel-local frame, m"),
    Field(
        "points_new",
        ("N", 3),
        "float32",
        "new-scan points sampled in the voxel, voxel-local frame, m; scenes: placed where a converged solver sees them "
        "(T_keyframe_new composed with a small residual error, the frames table's T_correction undoes it)",
    ),
    Field("U", (3, 3), "float64", "eigenvectors (columns) of the keyframe voxel covariance, eigenvalues ascending"),
    Field("eigvals", (3,), "float64", "eigenvalues of the keyframe voxel covariance, ascending, m^2"),
    Field("L", (3,), "bool", "compact-axis mask: True where axis k of U is compact (kept)"),
    Field(
        "mean_ref",
        (3,),
        "float64",
        "mean of all keyframe points in the voxel, keyframe frame, m (the voxel-local origin)",
    ),
    Field("mean_new", (3,), "float64", "mean of all new-scan points in the voxel, keyframe frame, m"),
    Field("cov_ref", (3, 3), "float64", "covariance of all keyframe points in the voxel, m^2"),
    Field("cov_new", (3, 3), "float64", "covariance of all new-scan points in the voxel, m^2"),
    Field(
        "bounds_lo",
        (3,),
        "float64",
        "voxel lower bounds in grid coordinates (cartesian x,y,z m; spherical range m, azimuth rad, elevation rad)",
    ),
    Field("bounds_hi", (3,), "float64", "voxel upper bounds in grid coordinates"),
    Field("center", (3,), "float64", "voxel centre, keyframe frame, m"),
    Field("d2d_full", (3,), "float64", "D2D estimate mean_ref - mean_new from all points, m"),
    Field(
        "d2d_sampled", (3,), "float64", "D2D estimate mean(points_ref) - mean(points_new) from the N sampled points, m"
    ),
    Field("count_ref", (), "int32", "keyframe points in the voxel before sampling"),
    Field("count_new", (), "int32", "new-scan points in the voxel before sampling"),
    Field(
        "frame",
        (),
        "int32",
        "index of the scan pair (row of the frames table) this voxel belongs to; for object tasks the task's own index",
    ),
    Field("voxel", (), "int32", "index of the voxel within its frame"),
    # --- truth and labels (evaluator only) -----------------------------------------------
    Field("t_true", (3,), "float64", "translation that, added to the new points, aligns them with the keyframe, m"),
    Field("err_full", (3,), "float64", "d2d_full - t_true, m"),
    Field("err_sampled", (3,), "float64", "d2d_sampled - t_true, m"),
    Field("err_full_compact", (3,), "float64", "L U^T (d2d_full - t_true), eigen frame, m"),
    Field("err_sampled_compact", (3,), "float64", "L U^T (d2d_sampled - t_true), eigen frame, m"),
    Field("bias_label", (), "bool", "|L U^T (d2d_full - t_true)| > bias_threshold_m"),
    # --- causes (evaluator only) ---------------------------------------------------------
    Field("moving_share", (), "float32", "share of the voxel's points (both scans) that hit moving actors"),
    Field("overlap", (), "float32", "share of keyframe returns whose triangle is also hit in the new scan"),
    Field("foliage_share", (), "float32", "share of the voxel's points (both scans) on foliage, bushes or hedges"),
    Field("range_m", (), "float32", "distance of the keyframe mean from the keyframe sensor, m"),
    Field("incidence_rad", (), "float32", "mean incidence angle of the keyframe returns, rad"),
    Field("class_id", (), "int16", "object class index (object families) or dominant semantic class id (scenes)"),
    Field(
        "sweep_smear_m",
        (),
        "float32",
        "sweep smear: how far what the voxel's returns hit moves, relative to the frame its points are reported in, "
        "while they fire (the larger of the two scans), m",
    ),
)

VISIBLE_FIELDS: tuple[str, ...] = (
    "points_ref",
    "points_new",
    "U",
    "eigvals",
    "L",
    "mean_ref",
    "mean_new",
    "cov_ref",
    "cov_new",
    "bounds_lo",
    "bounds_hi",
    "center",
    "d2d_full",
    "d2d_sampled",
    "count_ref",
    "count_new",
    "frame",
    "voxel",
)
TRUTH_FIELDS: tuple[str, ...] = (
    "t_true",
    "err_full",
    "err_sampled",
    "err_full_compact",
    "err_sampled_compact",
    "bias_label",
)
CAUSE_FIELDS: tuple[str, ...] = (
    "moving_share",
    "overlap",
    "foliage_share",
    "range_m",
    "incidence_rad",
    "class_id",
    "sweep_smear_m",
)

FRAME_FIELDS: tuple[Field, ...] = (
    Field(
        "T_correction",
        (4, 4),
        "float64",
        "true rigid correction: applied to the new scan as the tasks place it (keyframe frame; scenes: T_keyframe_new "
        "@ T_residual, the converged placement), aligns it with the keyframe; t_true is its displacement at each "
        "voxel's mean_new",
    ),
    Field(
        "T_world_keyframe",
        (4, 4),
        "float64",
        "keyframe sensor pose at its reference time (the start of its sweep, whatever the motion compensation)",
    ),
    Field("T_world_new", (4, 4), "float64", "new-scan sensor pose at its reference time"),
    Field(
        "T_perturbation",
        (4, 4),
        "float64",
        "scan-level initial-estimate error: a scan solve starts from T_init = T_keyframe_new @ T_perturbation "
        "(T_keyframe_new = T_world_keyframe^-1 T_world_new; see voxbench.tasks.frame_poses)",
    ),
    Field("time_s", (), "float64", "keyframe reference time, s"),
    Field("speed_mps", (), "float64", "vehicle speed at the keyframe, m/s"),
    Field("n_voxels", (), "int32", "voxel tasks kept in this frame"),
    Field("n_dropped", (), "int32", "keyframe voxels dropped for too few points in either scan"),
    Field("sequence", (), "int32", "index of the sequence (scene instance) the frame belongs to"),
    Field(
        "placement_sigma_m",
        (),
        "float64",
        "horizontal sigma of the error the tasks' placement was drawn with (T_correction undoes it), m: "
        "perturbation.residual_translation_sigma_m[0] times the pair's placement_scale factor; bands: "
        "voxbench.evaluation.placement_band",
    ),
)

TASK_FIELD_BY_NAME: dict[str, Field] = {f.name: f for f in TASK_FIELDS}
FRAME_FIELD_BY_NAME: dict[str, Field] = {f.name: f for f in FRAME_FIELDS}


def empty_tasks(n_tasks: int, n_points: int = DEFAULT_POINTS_PER_VOXEL) -> dict[str, np.ndarray]:
    """Zero-filled arrays for ``n_tasks`` tasks, one per field of :data:`TASK_FIELDS`."""
    return {f.name: np.zeros((n_tasks, *f.concrete_shape(n_points)), dtype=f.dtype) for f in TASK_FIELDS}


def validate_arrays(arrays: dict[str, np.ndarray], fields=TASK_FIELDS, *, where: str = "tasks") -> int:
    """Check that ``arrays`` has every field with the right per-item shape and dtype.

    Returns the number of items; raises ``ValueError`` naming the first bad field.
    """
    names = {f.name for f in fields}
    missing = sorted(names - set(arrays))
    extra = sorted(set(arrays) - names)
    if missing or extra:
        raise ValueError(f"{where}: missing fields {missing}, unknown fields {extra}")
    n_points = arrays["points_ref"].shape[1] if "points_ref" in arrays else 0
    count = None
    for f in fields:
        a = np.asarray(arrays[f.name])
        want = f.concrete_shape(n_points)
        if a.shape[1:] != want:
            raise ValueError(f"{where}: field {f.name!r} has per-item shape {a.shape[1:]}, expected {want}")
        if a.dtype != np.dtype(f.dtype):
            raise ValueError(f"{where}: field {f.name!r} has dtype {a.dtype}, expected {f.dtype}")
        if count is None:
            count = len(a)
        elif len(a) != count:
            raise ValueError(f"{where}: field {f.name!r} has {len(a)} items, others have {count}")
    return int(count or 0)
