"""The DNN filter of a sweep (:func:`sweep_dnn`): the base dataset and its PointNet, fetched through the leaderboard
(:func:`voxbench.leaderboard.ensure_dataset`, :func:`~voxbench.leaderboard.trained_pointnet`), for
:func:`voxbench.scan.sweeps.run_sweep`."""

from __future__ import annotations

from pathlib import Path

from voxbench.checkout import checkout_root


def sweep_dnn(base_recipe, *, checkpoints, generate: bool = False, progress: bool = False):
    """The DNN filter of a sweep: the hybrid filter around the base dataset's PointNet, or None and why.

    base_recipe: the recipe (path) of the dataset the PointNet was trained on (the forest's);
    its dataset is used when it exists and was made from this recipe text (``generate``: made
    here when absent, for the small ``-mini`` recipes). The network is the checkpoint whose card
    names that dataset's id and content hash (:func:`voxbench.leaderboard.trained_pointnet`,
    searching ``baselines/pointnet``'s folders and then ``checkpoints``; nothing is trained), and
    the monitor threshold is picked on the dataset's val split for the hybrid filter's false-alarm
    rate (:func:`voxbench.leaderboard.hybrid_from`), as Table II's ``2-sigma + DNN`` row.
    Returns (filter or None, a sentence saying which network and threshold, or why there is none).
    """
    from voxbench.data import open_dataset
    from voxbench.estimators import CheckpointNotFound
    from voxbench.generate import default_output
    from voxbench.leaderboard import ensure_dataset, hybrid_from, trained_pointnet
    from voxbench.recipes import load_recipe

    recipe = load_recipe(base_recipe)
    path = default_output(recipe)
    shown = Path(base_recipe).resolve()
    root = checkout_root()
    shown = shown.relative_to(root) if shown.is_relative_to(root) else shown  # no machine's paths in the outputs
    if generate:
        path = ensure_dataset(Path(base_recipe), progress=progress)
    elif not path.exists():
        return None, (
            f"no DNN filter: the PointNet's dataset {recipe.dataset_id} is not generated "
            f"(voxbench generate {shown}), so the 2sigma+dnn row is left out"
        )
    with open_dataset(path) as ds:
        if ds.metadata.get("recipe") != recipe.text:
            return None, (
                f"no DNN filter: the stored {recipe.dataset_id} was made from another recipe text than "
                f"{shown}; the 2sigma+dnn row is left out"
            )
        try:
            net, provenance = trained_pointnet(ds, checkpoints=Path(checkpoints), train_missing=False)
        except CheckpointNotFound as exc:
            return None, f"no DNN filter: {exc}; the 2sigma+dnn row is left out (the sweep trains nothing)"
        hybrid = hybrid_from(net, ds)
    return hybrid, (
        f"DNN filter: PointNet {provenance}; monitor threshold {hybrid.threshold_m:.3f} m picked for "
        f"{hybrid.target_fpr:.0%} false alarms on {recipe.dataset_id}'s val split"
    )
