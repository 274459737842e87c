"""Training of the learned baselines: the compact L1 loss, the step schedule, the fit loop and ``voxbench train``.

The loss is the paper's (section 4.2): the mean absolute error of the compact projection
``L U^T (t_pred - t_true)`` (eigen frame of the keyframe voxel, ambiguous axes masked
out), so that a network is never trained on the axes the voxel cannot constrain.

    card = train("baselines/pointnet", "train-set.h5", seed=0, epochs=100)   # voxbench train ...

:func:`fit_translation_network` is the loop shared by translation networks: any
``torch.nn.Module`` mapping ``(points_ref (B, N, 3), points_new (B, N, 3))`` float32
tensors (voxel-local frame, m) to ``(B, 3)`` translations (keyframe frame, m).
"""

from __future__ import annotations

import contextlib
import copy
import json
import math
import os
import platform
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

__all__ = [
    "TRAINING_FIELDS",
    "TrainSettings",
    "TrainResult",
    "compact_l1_loss",
    "INPUT_FRAMES",
    "input_frame_rotations",
    "to_input_frame",
    "step_learning_rate",
    "training_arrays",
    "split_validation",
    "pick_device",
    "deterministic_torch",
    "fit_translation_network",
    "dataset_info",
    "write_card",
    "train",
    "Subset",
]

#: The fields a translation network is trained on (visible points + the truth and the compact frame).
TRAINING_FIELDS = ("points_ref", "points_new", "U", "L", "t_true", "d2d_full")


@dataclass(frozen=True)
class TrainSettings:
    """Settings of :func:`fit_translation_network` (defaults are the paper-like schedule).

    epochs: maximum epochs; the learning rate steps through ``learning_rates`` over equal
    parts of them (Adam; default 5e-4, 1e-4, 5e-5, 1e-5 over quarters). batch_size: tasks per
    step. val_fraction: share of the train split held out for validation when no validation
    split is given. patience: epochs without a better validation error before stopping
    (0: never stop early). max_seconds: wall-time budget, s (None: none). threads: torch CPU
    threads during training (0: torch's default). device: ``"auto"`` (CUDA when present),
    ``"cpu"`` or ``"cuda"``. weight_decay: Adam's L2 term. val_batch_size: tasks per
    validation forward pass. precision: ``"float32"``, or ``"bfloat16"`` for mixed precision
    (forward under ``torch.autocast``, float32 weights, loss and validation; about 2.7x faster
    for the ``paper`` network on CPUs with AMX; opt-in). augment: ``"none"``, ``"yaw"`` (each
    training task turned about the vertical by a random angle: both point sets, ``t_true`` and
    ``U`` together, so the task stays exact) or ``"yaw-mirror"`` (and mirrored left-right with
    probability 1/2) or ``"mirror"`` (the mirror alone, for a ``"sensor-aligned"`` input frame).
    A task turned about the vertical is the same object seen from another azimuth, so for a
    sensor that fires all azimuths alike it is as real as the drawn one. max_grad_norm: clip
    the gradient's global norm to this before each step (None: no clipping). adam_eps: Adam's
    epsilon, the floor under the root of each weight's second-moment estimate: a weight whose
    gradients were near zero for long gets a step of up to ``lr * g / adam_eps`` when one comes
    (torch's default 1e-8 lets that be 10^4 times the usual step). amsgrad: Adam's AMSGrad
    variant (the second-moment estimate never decreases, so no step is larger than the largest
    seen so far).
    """

    epochs: int = 100
    batch_size: int = 256
    learning_rates: tuple[float, ...] = (5e-4, 1e-4, 5e-5, 1e-5)
    val_fraction: float = 0.1
    patience: int = 10
    max_seconds: float | None = None
    threads: int = 0
    device: str = "auto"
    weight_decay: float = 0.0
    val_batch_size: int = 1024
    precision: str = "float32"
    augment: str = "none"
    max_grad_norm: float | None = None
    adam_eps: float = 1e-8
    amsgrad: bool = False

    def __post_init__(self):
        if self.epochs < 1:
            raise ValueError(f"TrainSettings.epochs: must be >= 1, got {self.epochs}")
        if self.batch_size < 1:
            raise ValueError(f"TrainSettings.batch_size: must be >= 1, got {self.batch_size}")
        if not self.learning_rates or any(not (lr > 0) for lr in self.learning_rates):
            raise ValueError(f"TrainSettings.learning_rates: must be positive numbers, got {self.learning_rates}")
        if not 0 <= self.val_fraction < 1:
            raise ValueError(f"TrainSettings.val_fraction: must be in [0, 1), got {self.val_fraction}")
        if self.patience < 0:
            raise ValueError(f"TrainSettings.patience: must be >= 0, got {self.patience}")
        if self.device not in ("auto", "cpu", "cuda"):
            raise ValueError(f"TrainSettings.device: must be 'auto', 'cpu' or 'cuda', got {self.device!r}")
        if self.precision not in ("float32", "bfloat16"):
            raise ValueError(f"TrainSettings.precision: must be 'float32' or 'bfloat16', got {self.precision!r}")
        if self.max_grad_norm is not None and not self.max_grad_norm > 0:
            raise ValueError(f"TrainSettings.max_grad_norm: must be > 0 or None, got {self.max_grad_norm!r}")
        if not 0 < self.adam_eps < 1:
            raise ValueError(f"TrainSettings.adam_eps: must be in (0, 1), got {self.adam_eps!r}")
        if self.augment not in AUGMENTATIONS:
            raise ValueError(f"TrainSettings.augment: must be one of {AUGMENTATIONS}, got {self.augment!r}")
        object.__setattr__(self, "learning_rates", tuple(float(x) for x in self.learning_rates))

    def replace(self, **changes) -> "TrainSettings":
        """A copy with ``changes`` (None values are ignored)."""
        kw = asdict(self)
        kw.update({k: v for k, v in changes.items() if v is not None})
        return TrainSettings(**kw)


@dataclass
class TrainResult:
    """The best model state (by validation error, CPU tensors) and the training card (JSON-ready)."""

    state_dict: dict
    card: dict = field(default_factory=dict)


AUGMENTATIONS = ("none", "yaw", "yaw-mirror", "mirror")
# The frame a network sees a task in: "voxel" (voxel-local, the keyframe's axes) or
# "sensor-aligned" (turned about the vertical so that x points from the keyframe sensor to the
# voxel's keyframe mean: where the sensor stands, hence which side is in shadow, is the same for
# every task).
INPUT_FRAMES = ("voxel", "sensor-aligned")


def input_frame_rotations(mean_ref: np.ndarray, frame: str) -> np.ndarray:
    """(B, 3, 3) float64 rotations R taking keyframe-frame vectors into ``frame`` (``v_frame = R v``).

    mean_ref: (B, 3) voxel means in the keyframe sensor frame, m. ``"voxel"``: identity;
    ``"sensor-aligned"``: a turn about z by minus the mean's azimuth (a voxel straight
    above or below the sensor, with no azimuth, is left as it is).
    """
    if frame not in INPUT_FRAMES:
        raise ValueError(f"input frame must be one of {INPUT_FRAMES}, got {frame!r}")
    mean_ref = np.asarray(mean_ref, dtype=np.float64)
    R = np.broadcast_to(np.eye(3), (len(mean_ref), 3, 3)).copy()
    if frame == "sensor-aligned":
        az = np.arctan2(mean_ref[:, 1], mean_ref[:, 0])
        c, s = np.cos(az), np.sin(az)
        R[:, 0, 0], R[:, 0, 1], R[:, 1, 0], R[:, 1, 1] = c, s, -s, c
    return R


def to_input_frame(arrays: dict, R: np.ndarray) -> dict:
    """Training arrays (points (B, N, 3), t_true / d2d_full (B, 3), U (B, 3, 3)) turned by R (B, 3, 3);
    other fields as they are. The compact error of a prediction turned alike is unchanged."""
    out = dict(arrays)
    for k, v in arrays.items():
        if k.startswith("points_"):
            out[k] = np.einsum("bij,bnj->bni", R, v).astype(v.dtype)
        elif k in ("t_true", "d2d_full", "d2d_sampled"):
            out[k] = np.einsum("bij,bj->bi", R, v)
        elif k == "U":
            out[k] = R @ v
    return out


def augmentation_rotations(n: int, kind: str, rng: np.random.Generator) -> np.ndarray:
    """(n, 3, 3) float32 random orthogonal maps for ``TrainSettings.augment``: turns about z by
    U(-pi, pi) (``"yaw"``), each followed by ``y -> -y`` with probability 1/2 (``"yaw-mirror"``),
    or that mirror alone (``"mirror"``: the augmentation that keeps a ``"sensor-aligned"`` frame)."""
    yaw = rng.uniform(-np.pi, np.pi, n)
    c, s = np.cos(yaw), np.sin(yaw)
    R = np.zeros((n, 3, 3))
    R[:, 0, 0], R[:, 0, 1], R[:, 1, 0], R[:, 1, 1], R[:, 2, 2] = c, -s, s, c, 1.0
    if kind == "mirror":
        R = np.broadcast_to(np.eye(3), (n, 3, 3)).copy()
    if kind in ("yaw-mirror", "mirror"):
        R[:, 1, :] *= np.where(rng.random(n) < 0.5, -1.0, 1.0)[:, None]
    return R.astype(np.float32)


def augment_tasks(R, points_ref, points_new, t_true, U):
    """Apply per-task maps R (B, 3, 3) to a training batch (tensors): points (B, N, 3) -> p R^T,
    t_true (B, 3) -> R t, U (B, 3, 3) -> R U. The compact error ``L U^T (pred - t)`` of a
    prediction mapped the same way is unchanged, so the loss means the same thing."""
    import torch

    rot = lambda p: torch.einsum("bij,bnj->bni", R, p)  # noqa: E731
    return rot(points_ref), rot(points_new), torch.einsum("bij,bj->bi", R, t_true), torch.matmul(R, U)


def compact_l1_loss(pred, t_true, U, L):
    """Mean absolute compact error ``|L U^T (pred - t_true)|`` over the compact components.

    pred, t_true: (B, 3) tensors, keyframe frame, m; U: (B, 3, 3) eigenvector columns;
    L: (B, 3) bool compact mask. Returns a scalar tensor, m (0 when no axis is compact).
    """
    import torch

    err = torch.einsum("bji,bj->bi", U.to(pred.dtype), pred - t_true.to(pred.dtype))
    mask = L.to(pred.dtype)
    return (err.abs() * mask).sum() / mask.sum().clamp_min(1.0)


def step_learning_rate(epoch: int, epochs: int, learning_rates) -> float:
    """The step schedule: ``learning_rates[k]`` for the k-th of ``len(learning_rates)`` equal parts of ``epochs``."""
    k = min(len(learning_rates) - 1, (epoch * len(learning_rates)) // max(epochs, 1))
    return float(learning_rates[k])


def training_arrays(split, index=None, fields=TRAINING_FIELDS) -> dict[str, np.ndarray]:
    """The arrays a translation network trains on, read from a split (``split.arrays(fields, index)``).

    Returns points_ref, points_new (T, N, 3) float32; U (T, 3, 3), t_true, d2d_full (T, 3)
    float64; L (T, 3) bool. Raises ValueError naming the split when a field is missing.
    """
    try:
        arrays = split.arrays(list(fields), index)
    except (KeyError, ValueError) as e:
        raise ValueError(f"training_arrays: cannot read {list(fields)} from split {split!r}: {e}") from e
    missing = [f for f in fields if f not in arrays]
    if missing:
        raise ValueError(f"training_arrays: split {split!r} has no fields {missing}")
    return {k: np.asarray(arrays[k]) for k in fields}


def split_validation(n: int, val_fraction: float, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Random (train, val) index arrays (ascending) holding out ``round(val_fraction * n)`` of ``n`` tasks (at least 1 when the fraction is > 0)."""
    n_val = 0 if val_fraction <= 0 else min(n - 1, max(1, int(round(val_fraction * n))))
    perm = rng.permutation(n)
    return np.sort(perm[n_val:]), np.sort(perm[:n_val])


def pick_device(device: str = "auto") -> str:
    """``"cuda"`` when asked for or ``"auto"`` with CUDA present, else ``"cpu"``."""
    import torch

    if device == "cuda" and not torch.cuda.is_available():
        raise ValueError("device 'cuda' was asked for, but torch sees no CUDA device")
    if device == "auto":
        return "cuda" if torch.cuda.is_available() else "cpu"
    return device


@contextlib.contextmanager
def deterministic_torch(seed: int, threads: int = 0):
    """Within the block: torch's global RNG seeded with ``seed`` (restored after), deterministic
    algorithms on, and ``threads`` CPU threads when > 0 (restored after)."""
    import torch

    was_det = torch.are_deterministic_algorithms_enabled()
    was_threads = torch.get_num_threads()
    devices = list(range(torch.cuda.device_count())) if torch.cuda.is_available() else []
    cublas = os.environ.get("CUBLAS_WORKSPACE_CONFIG")
    if devices and cublas is None:
        os.environ["CUBLAS_WORKSPACE_CONFIG"] = ":4096:8"  # deterministic cuBLAS
    with torch.random.fork_rng(devices=devices):
        torch.manual_seed(seed)
        torch.use_deterministic_algorithms(True)
        if threads > 0:
            torch.set_num_threads(threads)
        try:
            yield
        finally:
            torch.use_deterministic_algorithms(was_det)
            torch.set_num_threads(was_threads)
            if devices and cublas is None:
                os.environ.pop("CUBLAS_WORKSPACE_CONFIG", None)


def _to_tensors(arrays: dict, device: str) -> dict:
    import torch

    out = {}
    for k, v in arrays.items():
        t = torch.from_numpy(np.ascontiguousarray(v))
        if t.dtype == torch.float64:
            t = t.float()
        out[k] = t.to(device)
    return out


def _evaluate(model, data: dict, batch_size: int) -> dict[str, float]:
    """Compact MAE and RMS of the model on ``data`` (tensors), and the D2D's for reference."""
    import torch

    model.eval()
    abs_sum, sq_sum, d2d_abs, kept = 0.0, 0.0, 0.0, 0.0
    n = len(data["t_true"])
    with torch.inference_mode():
        for s in range(0, n, batch_size):
            sl = slice(s, s + batch_size)
            pred = model(data["points_ref"][sl], data["points_new"][sl])
            U, L, t = data["U"][sl], data["L"][sl].float(), data["t_true"][sl]
            err = torch.einsum("bji,bj->bi", U, pred - t) * L
            d2d = torch.einsum("bji,bj->bi", U, data["d2d_full"][sl] - t) * L
            abs_sum += float(err.abs().sum())
            sq_sum += float((err**2).sum())
            d2d_abs += float(d2d.abs().sum())
            kept += float(L.sum())
    kept = max(kept, 1.0)
    return {
        "mae_compact_m": abs_sum / kept,
        "rms_compact_m": math.sqrt(sq_sum / max(n, 1)),
        "d2d_full_mae_compact_m": d2d_abs / kept,
    }


def fit_translation_network(
    model,
    train_split,
    *,
    seed: int,
    settings: TrainSettings = TrainSettings(),
    val_split=None,
    progress: bool = True,
    desc: str = "train",
    input_frame: str = "voxel",
) -> TrainResult:
    """Train ``model`` on ``train_split`` with the compact L1 loss; return the best state and a card.

    model: ``torch.nn.Module``, ``model(points_ref (B, N, 3), points_new (B, N, 3)) -> (B, 3)``
    (float32 tensors, voxel-local frame, m), already initialised (seed it before). train_split,
    val_split: splits with ``.arrays(fields, index)`` (``VoxelSplit``); without ``val_split``,
    ``settings.val_fraction`` of the train split is held out (drawn with ``seed``). The model
    is left holding the best validation state, on the CPU, in eval mode. input_frame: the frame
    the model sees each task in (:data:`INPUT_FRAMES`, :func:`input_frame_rotations`); the
    model's predictions are then in that frame too (the caller turns them back).

    Card keys: seed, epochs_max, epochs_run, best_epoch, stopped (``"epochs"``,
    ``"patience"`` or ``"max_seconds"``), wall_time_s, seconds_per_epoch, train_tasks,
    val_tasks, val_mae_compact_m, val_rms_compact_m, val_d2d_full_mae_compact_m, device,
    settings, history (per epoch: lr, train_loss_m, val_mae_compact_m, seconds).
    """
    import torch
    from tqdm.auto import tqdm

    t_start = time.perf_counter()
    rng = np.random.default_rng(seed)
    train_arrays, val_arrays = _training_data(train_split, val_split, settings, rng, input_frame)
    n_train, n_val = len(train_arrays["t_true"]), len(val_arrays["t_true"])
    device = pick_device(settings.device)
    history: list[dict] = []
    best = {"score": math.inf, "epoch": -1, "state": copy.deepcopy(model.state_dict()), "metrics": {}}
    stopped = "epochs"
    with deterministic_torch(seed, settings.threads):
        model.to(device)
        train_t = _to_tensors(train_arrays, device)
        val_t = _to_tensors(val_arrays, device)
        opt = torch.optim.Adam(
            model.parameters(),
            lr=settings.learning_rates[0],
            weight_decay=settings.weight_decay,
            eps=settings.adam_eps,
            amsgrad=settings.amsgrad,
        )
        bar = tqdm(range(settings.epochs), desc=desc, disable=not progress, unit="epoch")
        for epoch in bar:
            t_epoch = time.perf_counter()
            lr, train_loss = _train_epoch(model, opt, train_t, epoch, settings, rng, device)
            metrics = _evaluate(model, val_t if n_val else train_t, settings.val_batch_size)
            row = {
                "epoch": epoch,
                "lr": lr,
                "train_loss_m": train_loss,
                "val_mae_compact_m": metrics["mae_compact_m"],
                "seconds": time.perf_counter() - t_epoch,
            }
            history.append(row)
            bar.set_postfix(loss=f"{row['train_loss_m']:.4f}", val=f"{row['val_mae_compact_m']:.4f}")
            if metrics["mae_compact_m"] < best["score"]:
                best = {
                    "score": metrics["mae_compact_m"],
                    "epoch": epoch,
                    "state": {k: v.detach().to("cpu").clone() for k, v in model.state_dict().items()},
                    "metrics": metrics,
                }
            stop = _stop_reason(epoch, best["epoch"], settings, t_start)
            if stop is not None:
                stopped = stop
                break
        bar.close()
        model.to("cpu")
        model.load_state_dict(best["state"])
        model.eval()
    card = _training_card(
        seed,
        settings,
        history,
        best,
        stopped,
        time.perf_counter() - t_start,
        n_train,
        n_val,
        device,
        input_frame,
        train_split,
    )
    return TrainResult(state_dict=best["state"], card=card)


def _training_data(
    train_split, val_split, settings: TrainSettings, rng: np.random.Generator, input_frame: str
) -> tuple[dict, dict]:
    """The train and validation arrays (:func:`training_arrays`, in ``input_frame``): ``val_split``'s, or
    ``settings.val_fraction`` of the train split held out (drawn from ``rng``). ValueError naming the split when it
    has too few tasks."""
    fields = TRAINING_FIELDS if input_frame == "voxel" else (*TRAINING_FIELDS, "mean_ref")

    def read(split):
        arrays = training_arrays(split, fields=fields)
        if input_frame != "voxel":
            arrays = to_input_frame(arrays, input_frame_rotations(arrays.pop("mean_ref"), input_frame))
        return arrays

    if val_split is None:
        arrays = read(train_split)
        n_total = len(arrays["t_true"])
        if n_total < 2:
            raise ValueError(f"fit_translation_network: split {train_split!r} has {n_total} tasks, need at least 2")
        tr_idx, va_idx = split_validation(n_total, settings.val_fraction, rng)
        train_arrays = {k: v[tr_idx] for k, v in arrays.items()}
        val_arrays = {k: v[va_idx] for k, v in arrays.items()}
    else:
        train_arrays = read(train_split)
        val_arrays = read(val_split)
    if len(train_arrays["t_true"]) == 0:
        raise ValueError(f"fit_translation_network: split {train_split!r} has no training tasks")
    return train_arrays, val_arrays


def _train_epoch(
    model, opt, train_t: dict, epoch: int, settings: TrainSettings, rng: np.random.Generator, device: str
) -> tuple[float, float]:
    """One epoch over the train tensors in a random order (from ``rng``), augmented as ``settings.augment`` says,
    with the compact L1 loss at the epoch's step learning rate. Returns (learning rate, mean loss m)."""
    import torch

    lr = step_learning_rate(epoch, settings.epochs, settings.learning_rates)
    for group in opt.param_groups:
        group["lr"] = lr
    model.train()
    n_train = len(train_t["t_true"])
    mixed = settings.precision == "bfloat16"
    order = torch.from_numpy(rng.permutation(n_train)).to(device)
    loss_sum, steps = 0.0, 0
    for s in range(0, n_train, settings.batch_size):
        idx = order[s : s + settings.batch_size]
        p_ref, p_new, t_true, U = (train_t[k][idx] for k in ("points_ref", "points_new", "t_true", "U"))
        if settings.augment != "none":
            R = torch.from_numpy(augmentation_rotations(len(idx), settings.augment, rng)).to(device)
            p_ref, p_new, t_true, U = augment_tasks(R, p_ref, p_new, t_true, U)
        with torch.autocast(device, dtype=torch.bfloat16, enabled=mixed):
            pred = model(p_ref, p_new)
        loss = compact_l1_loss(pred.float(), t_true, U, train_t["L"][idx])
        opt.zero_grad(set_to_none=True)
        loss.backward()
        if settings.max_grad_norm is not None:
            torch.nn.utils.clip_grad_norm_(model.parameters(), settings.max_grad_norm)
        opt.step()
        loss_sum += float(loss.detach())
        steps += 1
    return lr, loss_sum / max(steps, 1)


def _stop_reason(epoch: int, best_epoch: int, settings: TrainSettings, t_start: float) -> str | None:
    """``"patience"`` when ``settings.patience`` epochs passed without a better validation score, ``"max_seconds"``
    when the time budget is spent, else None (go on)."""
    if settings.patience and epoch - best_epoch >= settings.patience:
        return "patience"
    if settings.max_seconds is not None and time.perf_counter() - t_start >= settings.max_seconds:
        return "max_seconds"
    return None


def _training_card(
    seed: int,
    settings: TrainSettings,
    history: list[dict],
    best: dict,
    stopped: str,
    wall: float,
    n_train: int,
    n_val: int,
    device: str,
    input_frame: str,
    train_split,
) -> dict:
    """The card of a finished fit (keys: see :func:`fit_translation_network`)."""
    import torch

    return {
        "seed": int(seed),
        "epochs_max": settings.epochs,
        "epochs_run": len(history),
        "best_epoch": best["epoch"],
        "stopped": stopped,
        "wall_time_s": round(wall, 3),
        "seconds_per_epoch": round(float(np.mean([h["seconds"] for h in history])), 4) if history else None,
        "train_tasks": n_train,
        "val_tasks": n_val,
        "val_mae_compact_m": best["metrics"].get("mae_compact_m"),
        "val_rms_compact_m": best["metrics"].get("rms_compact_m"),
        "val_d2d_full_mae_compact_m": best["metrics"].get("d2d_full_mae_compact_m"),
        "device": device,
        "torch": torch.__version__,
        "host": platform.node(),
        "settings": asdict(settings),
        "input_frame": input_frame,
        "history": history,
        **dataset_info(train_split),
    }


def dataset_info(split) -> dict:
    """What a checkpoint card records of the dataset a split belongs to, where the split knows it (else {}):
    ``dataset_id`` and ``content_hash`` (its integrity), and, for a dataset that records its definition,
    ``definition_digest`` and ``fingerprint`` (its identity, and the statistics a regenerated copy is compared
    with: :func:`voxbench.estimators.find_checkpoint`)."""
    for holder in (split, getattr(split, "dataset", None)):
        if holder is None:
            continue
        meta = getattr(holder, "metadata", None)
        if isinstance(meta, dict) and ("dataset_id" in meta or "content_hash" in meta):
            info = {
                "dataset_id": meta.get("dataset_id"),
                "content_hash": getattr(holder, "content_hash", None) or meta.get("content_hash"),
            }
            if meta.get("definition_digest") is not None:
                info["definition_digest"] = meta["definition_digest"]
                info["fingerprint"] = _fingerprint_of(holder, meta)
            return info
    return {}


def _fingerprint_of(holder, meta: dict) -> dict | None:
    """The dataset's stored fingerprint; computed from its file when it has none (a dataset written by hand)."""
    if isinstance(meta.get("fingerprint"), dict):
        return meta["fingerprint"]
    from voxbench.data import VoxelDataset
    from voxbench.data.fingerprint import compute_fingerprint

    return compute_fingerprint(holder) if isinstance(holder, VoxelDataset) else None


def write_card(card: dict, path: Path) -> Path:
    """Write a training card as indented JSON (numpy scalars converted); returns the path."""

    def default(o):
        if isinstance(o, np.generic):
            return o.item()
        if isinstance(o, (Path, tuple)):
            return str(o) if isinstance(o, Path) else list(o)
        raise TypeError(f"write_card: {type(o).__name__} is not JSON serialisable")

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(card, indent=2, default=default) + "\n")
    return path


def train(
    estimator_dir,
    data_path,
    *,
    seed: int = 0,
    epochs: int | None = None,
    out=None,
    progress: bool = True,
    config: dict | None = None,
    max_train_tasks: int | None = None,
    **fit_options: Any,
) -> dict:
    """``voxbench train ESTIMATOR_DIR --data FILE``: fit a baseline on a dataset and save what it learned.

    estimator_dir: a baseline folder or any spec :func:`voxbench.estimators.load` takes.
    data_path: dataset file or id (:func:`voxbench.data.open_dataset`); its ``train`` split
    is fitted and its ``val`` split, when present, validates. epochs: None = the baseline's
    configured maximum. out: folder for the checkpoint and card (default: the estimator's
    own folder). config: settings for the loader (e.g. ``{"variant": "paper"}``, see
    :func:`voxbench.estimators.load`). max_train_tasks: fit on the first that many tasks of the
    ``train`` split only (None: all; recorded in the card). fit_options go to the estimator's ``fit``.
    Returns the training card (dataset id and content hash, the dataset's ``definition_digest`` and
    ``fingerprint`` when it records them, seed, epochs, wall time, validation error, and the paths written
    under ``"files"``).
    """
    from voxbench.data import open_dataset
    from voxbench.estimators import load

    est = load(estimator_dir, **(config or {}))
    if not callable(getattr(est, "fit", None)):
        raise ValueError(
            f"train: estimator {est.name!r} from {str(estimator_dir)!r} has no fit method; nothing to train"
        )
    ds = open_dataset(data_path)
    if "train" not in ds.splits:
        raise ValueError(f"train: dataset {str(data_path)!r} has no 'train' split (splits: {list(ds.splits)})")
    val = ds["val"] if "val" in ds.splits else None
    train_split = ds["train"]
    if max_train_tasks is not None:
        if not 1 <= max_train_tasks <= len(train_split):
            raise ValueError(
                f"train: max_train_tasks must be in 1..{len(train_split)} (the train split of "
                f"{str(data_path)!r}), got {max_train_tasks}"
            )
        train_split = Subset(train_split, np.arange(max_train_tasks))
    card = est.fit(train_split, seed=seed, epochs=epochs, val=val, progress=progress, **fit_options) or {}
    card = dict(card, max_train_tasks=max_train_tasks)
    card.update(dataset_info(ds), data=str(data_path))  # id, content hash; definition digest and fingerprint
    save = getattr(est, "save", None)
    if callable(save):
        card["files"] = [str(p) for p in save(out, card=card)]
    return card


class Subset:
    """The tasks ``index`` of a split, as a split: ``len()``, ``arrays(fields, index)``, ``batch(index)``,
    ``truth(index)`` (indices relative to the subset). Used to hold out a validation part of a train split.

    split: a ``VoxelSplit`` (or another Subset); index: (n,) int task indices of ``split``.
    """

    def __init__(self, split, index):
        self.split = split
        self.index = np.asarray(index, dtype=np.int64)
        self.dataset = getattr(split, "dataset", None)
        self.name = f"{getattr(split, 'name', 'split')}[{len(self.index)} tasks]"

    def __len__(self) -> int:
        return len(self.index)

    def _rows(self, index):
        return self.index if index is None else self.index[np.asarray(index) if not isinstance(index, slice) else index]

    def arrays(self, fields=None, index=None) -> dict:
        return self.split.arrays(fields, self._rows(index))

    def batch(self, index=None):
        return self.split.batch(self._rows(index))

    def truth(self, index=None) -> dict:
        return self.split.truth(self._rows(index))

    def __repr__(self) -> str:
        return f"Subset({self.split!r}, {len(self.index)} tasks)"
