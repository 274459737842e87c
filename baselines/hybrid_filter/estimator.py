"""The paper's consistency filter: PointNet per-voxel estimates checked against the voxel's D2D estimate.

bias score (the monitor statistic, paper section 2): ``|L U^T (x_PointNet - d2d_full)|``, m,
where the network sees the N sampled points of both scans and the D2D side is the voxel's
full-distribution estimate; a voxel is rejected when it exceeds the alert limit T
(default 0.05 m; :func:`pick_threshold` sets it for a target false-alarm rate on a
validation split). translation: the PointNet estimate. :meth:`HybridFilter.as_voxel_filter`
gives the same test as a :func:`voxbench.scan.solver.solve_scan` voxel filter.
"""

from __future__ import annotations

import json
from pathlib import Path
from types import SimpleNamespace

import numpy as np

from voxbench import d2d
from voxbench.scan.filters import monitor_filter
from voxbench.data.files import regular_file
from voxbench.estimators import DatasetIdentity, EstimatorLoadError, Prediction, TaskBatch, load, predict_split
import voxbench.training as vtrain

FOLDER = Path(__file__).resolve().parent
STATE_FILE = "hybrid.json"


def pick_threshold(scores, labels, target_fpr: float = 0.05) -> float:
    """The smallest alert limit T whose false-alarm rate on the unbiased voxels is at most ``target_fpr``.

    scores: (B,) float monitor statistic, m; labels: (B,) bool, True = biased. A voxel is
    rejected when its score is strictly above T, so T is the ``floor(target_fpr * n_unbiased)``-th
    largest unbiased score (0-based): e.g. unbiased scores 0, 1, ..., 99 and 5 % give T = 94,
    rejecting 95..99. Raises ValueError when there are no unbiased voxels.
    """
    scores = np.asarray(scores, dtype=np.float64)
    labels = np.asarray(labels, dtype=bool)
    if scores.shape != labels.shape or scores.ndim != 1:
        raise ValueError(f"pick_threshold: scores {scores.shape} and labels {labels.shape} must be the same (B,) shape")
    if not 0 <= target_fpr < 1:
        raise ValueError(f"pick_threshold: target_fpr must be in [0, 1), got {target_fpr!r}")
    neg = np.sort(scores[~labels])[::-1]
    if len(neg) == 0:
        raise ValueError("pick_threshold: no unbiased voxels (labels all True); the false-alarm rate is undefined")
    return float(neg[int(np.floor(target_fpr * len(neg)))])


class HybridFilter:
    """translation (B, 3): the PointNet estimate, m; bias_score (B,): the monitor statistic, m (> threshold_m: reject)."""

    context = "voxel"

    def __init__(
        self,
        pointnet,
        threshold_m: float = d2d.DEFAULT_BIAS_THRESHOLD_M,
        target_fpr: float = 0.05,
        name: str = "hybrid_filter",
    ):
        self.pointnet = pointnet
        self.threshold_m = float(threshold_m)
        self.target_fpr = float(target_fpr)
        self.name = name
        self.card: dict = {}

    @property
    def trained(self) -> bool:
        return bool(getattr(self.pointnet, "trained", False))

    @property
    def checkpoint_error(self):
        """Why the network has no checkpoint for the dataset it was loaded for (None when it has one)."""
        return getattr(self.pointnet, "checkpoint_error", None)

    def predict(self, batch: TaskBatch) -> Prediction:
        return self.predict_from(self.pointnet.predict(batch).translation, batch)

    @staticmethod
    def predict_from(translation, tasks) -> Prediction:
        """The prediction of tasks whose network translation (B, 3) is known already (e.g. the PointNet row's):
        ``tasks`` has ``d2d_full``, ``U`` and ``L`` (a TaskBatch, or any object with them)."""
        bias_score = d2d.monitor_statistic(translation, tasks.d2d_full, tasks.U, tasks.L)
        return Prediction(translation=translation, bias_score=bias_score)

    def reject(self, prediction: Prediction) -> np.ndarray:
        """(B,) bool: voxels the filter drops (monitor statistic above the threshold)."""
        return prediction.bias_score > self.threshold_m

    def as_voxel_filter(self, threshold_m: float | None = None):
        """A :func:`voxbench.scan.solver.solve_scan` voxel filter: ``(voxels, preliminary) -> keep (V,) bool``.

        Moves the new scan to the preliminary solution, runs the network, and keeps voxels whose
        monitor statistic is at most ``threshold_m`` (default: this filter's threshold)."""
        return monitor_filter(self.pointnet, self.threshold_m if threshold_m is None else float(threshold_m))

    def fit(
        self,
        train,
        *,
        seed: int = 0,
        val=None,
        train_network: bool | None = None,
        progress: bool = True,
        val_translation=None,
        **fit_options,
    ) -> dict:
        """Train the network when it has no weights (or ``train_network=True``), then pick the threshold.

        The threshold is picked on ``val`` (default: a held-out share of ``train`` the network
        did not see, ``val_fraction`` of the network's training settings) for ``target_fpr``
        false alarms (:func:`pick_threshold` with the split's ``bias_label``). val_translation: the
        network's (B, 3) translations of ``val`` when computed already (the network is then not run
        on it; not with ``train_network``). Returns the card.
        """
        if val_translation is not None and (val is None or train_network):
            raise ValueError(
                "HybridFilter.fit: val_translation needs the val split it was computed on, and no training"
            )
        if val is None:
            frac = fit_options.pop("val_fraction", None) or self.pointnet.training_settings.val_fraction or 0.1
            tr, va = vtrain.split_validation(len(train), frac, np.random.default_rng(seed))
            train, val = vtrain.Subset(train, tr), vtrain.Subset(train, va)
        network_card = None
        if train_network or (train_network is None and not self.trained):
            network_card = self.pointnet.fit(train, seed=seed, val=val, progress=progress, **fit_options)
        if val_translation is None:
            scores = predict_split(self, val).bias_score
        else:
            tasks = SimpleNamespace(**val.arrays(["d2d_full", "U", "L"]))
            scores = self.predict_from(np.asarray(val_translation, dtype=np.float64), tasks).bias_score
        labels = np.asarray(val.arrays(["bias_label"])["bias_label"], dtype=bool)
        self.threshold_m = pick_threshold(scores, labels, self.target_fpr)
        reject = scores > self.threshold_m
        self.card = {
            "estimator": self.name,
            "seed": int(seed),
            "threshold_m": self.threshold_m,
            "target_fpr": self.target_fpr,
            "val_tasks": int(len(labels)),
            "val_biased_share": float(labels.mean()),
            "val_false_alarm_rate": float(reject[~labels].mean()) if (~labels).any() else None,
            "val_detection_rate": float(reject[labels].mean()) if labels.any() else None,
            "network": network_card if network_card is not None else getattr(self.pointnet, "card", {}),
            **vtrain.dataset_info(train),
        }
        self._network_trained_here = network_card is not None
        return self.card

    def save(self, folder=None, *, card: dict | None = None) -> list[Path]:
        """Write ``hybrid.json`` (threshold and card) in ``folder`` (default: this baseline's folder), and the
        network's weights beside it when :meth:`fit` trained them."""
        folder = Path(folder) if folder is not None else FOLDER
        folder.mkdir(parents=True, exist_ok=True)
        written = []
        if getattr(self, "_network_trained_here", False):
            written += self.pointnet.save(folder)
        self.card = {**self.card, **(card or {}), "threshold_m": self.threshold_m, "target_fpr": self.target_fpr}
        written.append(vtrain.write_card(self.card, folder / STATE_FILE))
        return written


def make_estimator(
    pointnet: str = "../pointnet",
    variant: str = "small",
    threshold_m: float = d2d.DEFAULT_BIAS_THRESHOLD_M,
    target_fpr: float = 0.05,
    state: str = STATE_FILE,
    weights: str = "weights-{variant}.pt",
    checkpoint_dirs=None,
    dataset: DatasetIdentity | None = None,
) -> HybridFilter:
    """The filter of ``config.toml``: the PointNet baseline folder ``pointnet`` with ``variant``. Relative
    paths are relative to this folder; a ``weights`` or ``state`` other than the default must be a file
    (else :class:`~voxbench.estimators.EstimatorLoadError` naming it), the defaults may be absent.

    Without ``dataset``: network weights from the ``weights`` file when present (trained with the
    filter), else the PointNet folder's own; the threshold from ``state`` when present, else ``threshold_m``.
    With ``dataset`` (a :class:`voxbench.estimators.DatasetIdentity`, passed by ``load(..., dataset=ds)``):
    the PointNet is loaded for that dataset (its checkpoint picked by card; ``checkpoint_dirs``, when
    given, overrides the PointNet folder's), the filter's own ``weights`` are used only when their card
    names the same dataset id and content hash, and so is the ``state`` threshold; when no checkpoint
    matches, ``checkpoint_error`` says why (``load`` raises it unless untrained weights are allowed).
    """

    def here(p: str) -> Path:
        return Path(p) if Path(p).is_absolute() else (FOLDER / p).resolve()

    def for_dataset(card: dict) -> bool:
        return dataset is None or (card.get("dataset_id"), card.get("content_hash")) == (
            dataset.dataset_id,
            dataset.content_hash,
        )

    for name, value, default in (("weights", weights, "weights-{variant}.pt"), ("state", state, STATE_FILE)):
        if value != default:  # named by the caller: it must be there (the defaults are optional)
            try:
                regular_file(here(value.format(variant=variant) if name == "weights" else value), f"{name} file")
            except (FileNotFoundError, ValueError) as e:
                raise EstimatorLoadError(f"hybrid_filter: {name}={value!r}: {e}") from None
    settings = {"variant": variant, **({} if checkpoint_dirs is None else {"checkpoint_dirs": checkpoint_dirs})}
    net = load(here(pointnet), dataset=dataset, allow_untrained=True, **settings)
    own = here(weights.format(variant=variant))
    own_card = own.with_name(own.name.replace("weights-", "card-")).with_suffix(".json")
    if own.is_file() and (dataset is None or (own_card.is_file() and for_dataset(json.loads(own_card.read_text())))):
        net.load_weights(own)
        if dataset is not None:
            net.checkpoint = own_card
    est = HybridFilter(net, threshold_m=threshold_m, target_fpr=target_fpr)
    path = here(state)
    if path.is_file():
        card = json.loads(path.read_text())
        if for_dataset(card):
            est.card = card
            est.threshold_m = float(card["threshold_m"])
    return est
