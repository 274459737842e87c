"""The suite as data: which datasets, which baselines, the paper's figures, and where the checkout's folders are.

Nothing here computes a metric; the other modules of :mod:`voxbench.leaderboard` read these declarations.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from voxbench.checkout import BASELINES_DIR, GENERATORS_DIR, LEADERBOARD_DIR, checkout_root, output_root  # noqa: F401
from voxbench.data import open_dataset
from voxbench.evaluation import BOOTSTRAP_SEED  # noqa: F401 - the leaderboard's modules import it from here

# --------------------------------------------------------------------------------------
# the checkout's folders: arguments with these defaults
# --------------------------------------------------------------------------------------

# the checkout's folders (voxbench.checkout) are the defaults of these arguments


def default_out(quick: bool, root: str | Path | None = None) -> Path:
    """Where results go: ``<root>/leaderboard/`` or, for ``--quick``, ``<root>/leaderboard/quick/``, ``root`` the
    current folder by default (:func:`~voxbench.checkout.output_root`): in a checkout's root the committed
    ``leaderboard/``; anywhere else a folder of its own, never site-packages or a checkout above it."""
    folder = output_root(root) / LEADERBOARD_DIR
    return folder / "quick" if quick else folder


def default_generators(root: str | Path | None = None) -> Path:
    """``<checkout>/generators``: the recipes (``<name>.toml``, ``<name>-mini.toml``)."""
    return checkout_root(root) / GENERATORS_DIR


def default_baselines(root: str | Path | None = None) -> Path:
    """``<checkout>/baselines``: the baseline folders the leaderboard loads."""
    return checkout_root(root) / BASELINES_DIR


# --------------------------------------------------------------------------------------
# the suite
# --------------------------------------------------------------------------------------

#: The datasets of the suite, by recipe base name (``generators/<name>.toml``; ``--quick``: ``<name>-mini.toml``).
SUITE: tuple[str, ...] = ("modelnet40-uniform", "modelnet40-lidar", "forest", "city", "residential")

SCENES: tuple[str, ...] = ("forest", "city", "residential")


@dataclass(frozen=True)
class BaselineRow:
    """One baseline the leaderboard scores on every dataset.

    name: its row (the key of the results); folder: ``baselines/<folder>``; how: how it is built
    (``load``: ``load(folder, **options)``; ``fit``: loaded and fitted on the train split with seed 0;
    ``pointnet``: the dataset's checkpoint, :func:`~voxbench.leaderboard.scoring.trained_pointnet`;
    ``hybrid``: the hybrid filter around that PointNet, its bias score only; ``oracle``: the folder's
    ``Oracle`` read from the test split's truth); scenes_only: scored on scene and KITTI datasets only.
    """

    name: str
    folder: str
    how: str = "load"
    options: dict = field(default_factory=dict)
    scenes_only: bool = False


#: The baselines, in the order they are scored (and listed in results.csv).
BASELINE_ROWS: tuple[BaselineRow, ...] = (
    BaselineRow("zero", "zero"),
    BaselineRow("mean_d2d", "mean_d2d"),
    BaselineRow("mean_d2d_sampled", "mean_d2d", options={"source": "d2d_sampled"}),
    BaselineRow("prior", "prior", how="fit"),
    BaselineRow("pointnet", "pointnet", how="pointnet"),
    BaselineRow("hybrid_filter", "hybrid_filter", how="hybrid"),
    BaselineRow("oracle", "oracle", how="oracle"),
    BaselineRow("sigma2", "sigma2", scenes_only=True),
    BaselineRow("frame_solve", "frame_solve", scenes_only=True),
)

# Table I rows (translation estimators); the oracle is shown apart from the ranking.
TRANSLATION_ROWS: tuple[str, ...] = ("zero", "mean_d2d", "mean_d2d_sampled", "prior", "pointnet", "frame_solve")

DETECTOR_ROWS: tuple[str, ...] = ("zero", "hybrid_filter", "sigma2", "frame_solve")

#: Every estimator is ranked within its track, its ``context``: a ``voxel`` estimator sees one voxel's points, a
#: ``scan`` estimator the whole frame (it can solve the frame, which a per-voxel one cannot). Each track has its floor.
TRACKS: tuple[str, ...] = ("voxel", "scan")
TRACK_FLOORS = {"voxel": "zero", "scan": "frame_solve"}
#: The baselines of the scan track (every other one is ``voxel``).
SCAN_TRACK_BASELINES = ("sigma2", "frame_solve")


def track_of(row: str, context: str | None = None) -> str:
    """The track of a Table I / detection row: ``context`` when given (a submission's estimator's), else the
    baseline's (:data:`SCAN_TRACK_BASELINES`)."""
    if context is not None:
        return context
    return "scan" if row in SCAN_TRACK_BASELINES else "voxel"


def floor_of(row: str, context: str | None = None) -> str:
    """The floor a row is compared with: its track's (:data:`TRACK_FLOORS`)."""
    return TRACK_FLOORS[track_of(row, context)]


# The floor of Table I and of the ROC table (baselines/zero): translation 0, and the detector that uses no
# estimator, |L U^T d2d_full|. Every other row's gain over it gets a bootstrap interval; a row helps only where
# the interval clears it.
FLOOR = "zero"

# The learned rows' other training seeds: baselines/pointnet/<SEED_DIRS>/<dataset name>/card-small.json, trained with
# `voxbench train baselines/pointnet --seed K --out baselines/pointnet/seeds/seed-K/<name>`; weights/ holds seed 0.
SEED_DIRS = "seeds/seed-*"

# The placement bands a scene's tables are cut into (voxbench.evaluation.PLACEMENT_BANDS_M), and "all".
BANDS: tuple[str, ...] = ("all", "converged", "middle", "far")

# What the far band must show for the scene tasks to tell estimators apart: the floor's compact RMS at least
# FAR_RMS_FACTOR times the best estimator's, and the floor detector's AUC at most FAR_FLOOR_AUC.
FAR_RMS_FACTOR, FAR_FLOOR_AUC = 3.0, 0.85

# The paper's Table I (cm): per-voxel RMS of the DNN and of D2D.
PAPER_TABLE_I = {"modelnet40-uniform": (5.48, 3.61), "modelnet40-lidar": (5.82, 15.29), "kitti": (9.79, 14.04)}

# The paper's findings on the object datasets, by dataset family: (letter, claim, PAPER_TABLE_I key, holds(low, high)).
# The ratio tested is RMS(D2D) / RMS(DNN) with its class-bootstrap interval: (a) holds unless the
# interval lies above 1 (the DNN clearly better), (b) holds when it lies above 1.
FINDINGS = {
    "modelnet-uniform": (
        "a",
        "on uniform samples D2D is about as good as or better than the DNN",
        "modelnet40-uniform",
        lambda low, high: low <= 1.0,
    ),
    "modelnet-lidar": ("b", "on shadowed objects the DNN beats D2D", "modelnet40-lidar", lambda low, high: low > 1.0),
}

FINDING_RULES = {"a": "the interval's lower end is at most 1", "b": "the interval's lower end is above 1"}

# The D2D estimates and error axes of the ratio (x, y, z: keyframe frame, z up).
RATIO_D2D = {"mean_d2d_sampled": "D2D from the same N points", "mean_d2d": "D2D from all points"}

RATIO_AXES = {"norm": [0, 1, 2], "horizontal": [0, 1]}


# The paper's Table II (cm): RMS forward error, no rejection / 2-sigma / 2-sigma + DNN.
PAPER_TABLE_II = {"city": (1.47, 1.32, 1.34), "forest": (5.09, 4.63, 4.45), "residential": (3.70, 2.75, 2.60)}

# Table II's control: a static scene (no moving actor, ego compensation) where an honest covariance gives NEES
# near its degrees of freedom; its DNN filter is the network of the scene it is a static copy of.
CONTROL = "control-static"

CONTROL_NETWORK = {"control-static": "city"}

HONEST_NEES = (3.0, 12.0)  # the control's mean NEES (6 dof) of a covariance called honest

QUICK_SCAN_FRAMES = 6  # Table II frames per recipe in the quick run
#: Table II's test pairs per scene recipe in the full run (the first ones; ``--scan-frames all``: every pair): 150 pairs
#: give intervals a few tenths of a centimetre wide and keep the run within its 20 minutes on 2 cores
#: (residential alone has 800).
FULL_SCAN_FRAMES = 150

SUBMISSION_FILES = ("record.json", "predictions.npz")

KITTI_RECIPE = "kitti"  # generators/kitti.toml (kitti-mini.toml with --quick)

KITTI_URL = "https://www.cvlibs.net/datasets/kitti/eval_odometry.php"

SEMANTIC_KITTI_URL = "https://www.semantic-kitti.org/dataset.html"

SWEEPS = ("speed", "foliage")


def ensure_dataset(recipe_path: Path, *, workers: int = 1, progress: bool = True) -> Path:
    """The full dataset of a recipe (``<data folder>/voxbench/<name>-v<N>.h5``, every split), generated unless an
    up-to-date file exists.

    A file made from a different recipe text (an edited recipe) is regenerated. A fetched canonical release lies
    apart (``<data folder>/releases/``, :func:`voxbench.data.release.release_path`) and is never written here; a
    release found where the full dataset goes (installed there by a voxbench before ``releases/`` existed) is
    refused, naming where to move it, rather than generated over.
    """
    from voxbench.generate import default_output, generate
    from voxbench.recipes import load_recipe

    current = current_dataset(recipe_path)
    if current is not None:
        return current
    recipe = load_recipe(recipe_path)
    path = default_output(recipe)
    summary = generate(recipe, path, workers=workers, overwrite=True, progress=progress)
    print(summary.format())
    return path


def current_dataset(recipe_path: Path) -> Path | None:
    """The recipe's full dataset when an up-to-date file of it exists (made from this recipe text), else None (to be
    generated); a release found where the full dataset goes raises :class:`~voxbench.data.release.ReleaseError`
    (see :func:`ensure_dataset`)."""
    from voxbench.data.release import ReleaseError, release_path
    from voxbench.generate import default_output
    from voxbench.recipes import load_recipe

    recipe = load_recipe(recipe_path)
    path = default_output(recipe)
    if not path.exists():
        return None
    with open_dataset(path) as ds:
        release_of, splits = ds.metadata.get("release_of"), list(ds.splits)
        if release_of is None and ds.metadata.get("recipe") == recipe.text:
            return path
    if release_of is not None:
        raise ReleaseError(
            f"{path} is a release of {recipe.dataset_id} (splits {', '.join(splits)}), not the full dataset the "
            f"leaderboard trains on, and is not generated over: move it and its .release.json to "
            f"{release_path(recipe.dataset_id)} (its test split is then scored) or away, and run again"
        )
    return None


def base_name(dataset_name: str) -> str:
    """``forest-mini`` -> ``forest``: the full recipe a mini variant shrinks (its family of tables)."""
    return dataset_name[: -len("-mini")] if dataset_name.endswith("-mini") else dataset_name


def _shown(path: Path, root: Path | None = None) -> str:
    """``path`` relative to the checkout (``root``, default :func:`checkout_root`) when inside it, else absolute."""
    path, root = Path(path).resolve(), Path(root if root is not None else checkout_root()).resolve()
    return str(path.relative_to(root)) if path.is_relative_to(root) else str(path)
