"""``voxbench leaderboard`` and ``voxbench evaluate``: the suite's tables and plots, rebuilt from predictions.

The leaderboard generates (or reuses) the datasets of ``generators/``, trains or loads the
baselines, predicts every test split, and writes ``leaderboard/README.md`` (a Table I
analog of per-voxel RMS, an ROC table overall and per cause, a Table II analog of
scan-level registration on the scene recipes' test scan pairs, regenerated and checked:
D2D with voxel rejection beside the peer methods, and the static control's NEES;
:mod:`voxbench.scan.table`), ``results.csv``, ``scan_table.csv`` and PNG plots. Submitted
predictions in ``leaderboard/submissions/<name>/`` are re-scored, never trusted; a submission
that cannot be scored is listed with its reason in the README and ``rejected_submissions.csv``.

The package, one concern a module:

- :mod:`~voxbench.leaderboard.suite`: the suite as data (datasets, baseline rows, the paper's figures)
  and the checkout's folders (``generators/``, ``baselines/``, ``leaderboard/``: arguments with defaults
  found from the current directory, so an installed voxbench run from a checkout reads that checkout);
- :mod:`~voxbench.leaderboard.scoring`: one dataset's predictions and metrics (Table I, ROC, ratios);
- :mod:`~voxbench.leaderboard.table_ii`: Table II on regenerated scan pairs, and the KITTI rows;
- :mod:`~voxbench.leaderboard.tables`: ``results.csv`` and the README's tables and sentences;
- :mod:`~voxbench.leaderboard.submissions`: ``voxbench evaluate`` and the re-scoring of submissions;
- :mod:`~voxbench.leaderboard.readme`: ``README.md`` and its plots;
- :mod:`~voxbench.leaderboard.run`: :func:`run_leaderboard`, a short sequence of those steps.

Every public name of these modules is importable from ``voxbench.leaderboard``.
"""

from voxbench.leaderboard.readme import kitti_section, roc_curves_path, sweeps_section, table_ii_section, write_readme
from voxbench.leaderboard.run import run_leaderboard
from voxbench.leaderboard.scoring import (
    DatasetResults,
    EvaluationFile,
    check_checkpoints,
    class_ratios,
    evaluation_file,
    hybrid_from,
    score_dataset,
    trained_pointnet,
)
from voxbench.leaderboard.submissions import (
    RECORD_KEYS,
    SUBMISSION_ARRAYS,
    SubmissionError,
    evaluate_submission,
    parse_submission_record,
    read_submission_arrays,
    rejected_frame,
    rescore_submission,
    rescore_submissions,
)
from voxbench.leaderboard.suite import (
    BASELINE_ROWS,
    BOOTSTRAP_SEED,
    CONTROL,
    CONTROL_NETWORK,
    DETECTOR_ROWS,
    FINDING_RULES,
    FINDINGS,
    HONEST_NEES,
    KITTI_RECIPE,
    KITTI_URL,
    PAPER_TABLE_I,
    PAPER_TABLE_II,
    QUICK_SCAN_FRAMES,
    RATIO_AXES,
    RATIO_D2D,
    SCENES,
    SEMANTIC_KITTI_URL,
    SUBMISSION_FILES,
    SUITE,
    SWEEPS,
    BaselineRow,
    base_name,
    checkout_root,
    current_dataset,
    default_baselines,
    default_generators,
    default_out,
    ensure_dataset,
)
from voxbench.leaderboard.table_ii import (
    ScanTableResults,
    kitti_recipe,
    run_kitti,
    run_scan_tables,
    score_kitti_scan_table,
    score_scan_table,
)
from voxbench.leaderboard.tables import (
    CAUSE_GROUPINGS,
    TABLE_I_COLUMNS,
    cause_rows,
    data_source,
    dataset_rows,
    finding_sentences,
    ratio_rows,
    results_frame,
    roc_rows,
    table_i,
    table_i_axes,
)
from voxbench.leaderboard.scan_tables import control_sentences, missing_peer_lines, peer_comparison_sentences, table_ii

__all__ = [
    "BASELINE_ROWS",
    "BOOTSTRAP_SEED",
    "BaselineRow",
    "CAUSE_GROUPINGS",
    "CONTROL",
    "CONTROL_NETWORK",
    "DETECTOR_ROWS",
    "DatasetResults",
    "EvaluationFile",
    "FINDINGS",
    "FINDING_RULES",
    "HONEST_NEES",
    "KITTI_RECIPE",
    "KITTI_URL",
    "PAPER_TABLE_I",
    "PAPER_TABLE_II",
    "QUICK_SCAN_FRAMES",
    "RATIO_AXES",
    "RATIO_D2D",
    "RECORD_KEYS",
    "SCENES",
    "SEMANTIC_KITTI_URL",
    "SUBMISSION_ARRAYS",
    "SUBMISSION_FILES",
    "SUITE",
    "SWEEPS",
    "ScanTableResults",
    "SubmissionError",
    "TABLE_I_COLUMNS",
    "base_name",
    "cause_rows",
    "check_checkpoints",
    "checkout_root",
    "class_ratios",
    "control_sentences",
    "data_source",
    "dataset_rows",
    "default_baselines",
    "default_generators",
    "default_out",
    "current_dataset",
    "ensure_dataset",
    "evaluation_file",
    "evaluate_submission",
    "finding_sentences",
    "hybrid_from",
    "kitti_recipe",
    "kitti_section",
    "missing_peer_lines",
    "parse_submission_record",
    "peer_comparison_sentences",
    "ratio_rows",
    "read_submission_arrays",
    "rejected_frame",
    "rescore_submission",
    "rescore_submissions",
    "results_frame",
    "roc_curves_path",
    "roc_rows",
    "run_kitti",
    "run_leaderboard",
    "run_scan_tables",
    "score_dataset",
    "score_kitti_scan_table",
    "score_scan_table",
    "sweeps_section",
    "table_i",
    "table_i_axes",
    "table_ii",
    "table_ii_section",
    "trained_pointnet",
    "write_readme",
]
