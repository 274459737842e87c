"""The fit loop shared by translation networks: the compact L1 loss, the step schedule, the device and the
deterministic torch set-up, the epochs with early stopping, the validation metrics and the run's card.
"""

from __future__ import annotations

import contextlib
import copy
import math
import os
import platform
import time
from dataclasses import asdict

import numpy as np

from voxbench.training.cards import dataset_info
from voxbench.training.inputs import (
    TRAINING_FIELDS,
    augment_tasks,
    augmentation_rotations,
    input_frame_rotations,
    split_validation,
    to_input_frame,
    training_arrays,
)
from voxbench.training.settings import TrainResult, TrainSettings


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
