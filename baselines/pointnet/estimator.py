"""PointNet per-voxel translation estimator: the paper's Iterative PCR-Net variant (section 3), in torch.

Both scans' N points (voxel-local frame, m) go through one shared per-point MLP
(Linear + ReLU per layer; optional BatchNorm, off by default as in PCR-Net's PointNet,
which trained as well here at half the cost), are max-pooled per scan, the two feature vectors
are concatenated and an MLP head regresses ``output_scale_m * tanh(.)`` (3,), the
translation that, added to the new points, aligns them with the keyframe. Refinement:
the estimate is applied to the new scan and the network predicts again
(``iterations`` passes, estimates summed). Training minimises the MAE of the compact
projection ``L U^T (t_pred - t_true)`` (:func:`voxbench.training.compact_l1_loss`).

Inference (:class:`FusedPCRNet`): any BatchNorm folded into the Linear layers, the keyframe
scan encoded once for all passes, voxels processed in cache-sized chunks under
``torch.inference_mode``; predictions are deterministic and equal the module's own
``eval()`` output to float32 rounding.
"""

from __future__ import annotations

import contextlib
import json
import numbers
import warnings
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch
from torch import nn

from voxbench.estimators import (
    CheckpointNotFound,
    DatasetIdentity,
    EstimatorLoadError,
    Prediction,
    TaskBatch,
    find_checkpoint,
)
from voxbench.data.files import NotARegularFile, regular_file
import voxbench.training as vtrain

FOLDER = Path(__file__).resolve().parent
#: config.toml's ``weights``: this folder's own checkpoint, loaded when present (any other value must exist).
DEFAULT_WEIGHTS = "weights-{variant}.pt"


def _is_whole(x) -> bool:
    """Whether ``x`` is an integer (Python's or numpy's), not a bool or a float."""
    return isinstance(x, numbers.Integral) and not isinstance(x, bool)


@dataclass(frozen=True)
class NetworkConfig:
    """Architecture. point_layers: widths of the shared per-point MLP; head_layers: widths of
    the head's hidden layers; output_scale_m: s in ``s * tanh(.)``, m; iterations: passes;
    batch_norm: BatchNorm after each per-point Linear (folded away at inference); input_frame: the
    frame the network sees a task in, ``"voxel"`` (voxel-local, keyframe axes) or
    ``"sensor-aligned"`` (turned about z so that x points from the sensor to the voxel; see
    :func:`voxbench.training.input_frame_rotations`)."""

    point_layers: tuple[int, ...] = (64, 64, 64)
    head_layers: tuple[int, ...] = (512, 256, 64)
    output_scale_m: float = 5.0
    iterations: int = 2
    batch_norm: bool = False
    input_frame: str = "voxel"

    def __post_init__(self):
        for name in ("point_layers", "head_layers"):
            given = getattr(self, name)
            if not all(_is_whole(x) for x in given):  # int() would make a width of 2.5 into 2 without a word
                raise ValueError(f"NetworkConfig.{name}: widths must be whole numbers, got {given!r}")
            v = tuple(int(x) for x in given)
            if not v or min(v) < 1:
                raise ValueError(f"NetworkConfig.{name}: need at least one positive width, got {getattr(self, name)!r}")
            object.__setattr__(self, name, v)
        if not 0 < self.output_scale_m < float("inf"):
            raise ValueError(
                f"NetworkConfig.output_scale_m: must be a finite length > 0 m, got {self.output_scale_m!r}"
            )
        if not _is_whole(self.iterations) or self.iterations < 1:
            raise ValueError(f"NetworkConfig.iterations: must be a whole number >= 1, got {self.iterations!r}")
        if self.input_frame not in vtrain.INPUT_FRAMES:
            raise ValueError(
                f"NetworkConfig.input_frame: must be one of {vtrain.INPUT_FRAMES}, got {self.input_frame!r}"
            )


@dataclass(frozen=True)
class InferenceConfig:
    """batch_size: tasks per forward call; chunk_voxels: voxels per fused encoder pass (cache
    blocking); threads: torch CPU threads while predicting (0: leave torch's setting); device:
    ``"auto"`` (CUDA when present), ``"cpu"`` or ``"cuda"``; precision: ``"float32"`` or
    ``"bfloat16"`` (weights and activations; on CPUs with AMX about 4x faster for ``paper``, with
    errors of a few mm: opt-in)."""

    batch_size: int = 1024
    chunk_voxels: int = 32
    threads: int = 0
    device: str = "auto"
    precision: str = "float32"

    def __post_init__(self):
        if self.precision not in PRECISIONS:
            raise ValueError(f"InferenceConfig.precision: must be one of {sorted(PRECISIONS)}, got {self.precision!r}")
        if self.batch_size < 1 or self.chunk_voxels < 1:
            raise ValueError(
                f"InferenceConfig: batch_size and chunk_voxels must be >= 1, got {self.batch_size}, {self.chunk_voxels}"
            )
        if self.threads < 0:
            raise ValueError(f"InferenceConfig.threads: must be >= 0 (0: torch's default), got {self.threads!r}")
        if self.device not in ("auto", "cpu", "cuda"):
            raise ValueError(f"InferenceConfig.device: must be 'auto', 'cpu' or 'cuda', got {self.device!r}")


PRECISIONS = {"float32": torch.float32, "bfloat16": torch.bfloat16}


class PCRNet(nn.Module):
    """The network. ``forward(points_ref (B, N, 3), points_new (B, N, 3)) -> (B, 3)``, float32, m."""

    def __init__(self, config: NetworkConfig):
        super().__init__()
        self.config = config
        self.point_linear = nn.ModuleList()
        self.point_norm = nn.ModuleList()
        width = 3
        for w in config.point_layers:
            self.point_linear.append(nn.Linear(width, w))
            self.point_norm.append(nn.BatchNorm1d(w) if config.batch_norm else nn.Identity())
            width = w
        self.head = nn.ModuleList()
        width *= 2
        for w in config.head_layers:
            self.head.append(nn.Linear(width, w))
            width = w
        self.out = nn.Linear(width, 3)

    def encode(self, points: torch.Tensor) -> torch.Tensor:
        """(B, N, 3) -> (B, C) max-pooled per-point features."""
        B, N, _ = points.shape
        x = points.reshape(B * N, 3)
        for lin, bn in zip(self.point_linear, self.point_norm):
            x = torch.relu_(bn(lin(x)))  # in place: Linear and BatchNorm backward do not need their output
        return x.view(B, N, -1).max(dim=1).values  # max (not amax): its backward is a cheap scatter

    def regress(self, f_ref: torch.Tensor, f_new: torch.Tensor) -> torch.Tensor:
        """Head: (B, C) + (B, C) -> (B, 3) translation, m."""
        x = torch.cat([f_ref, f_new], dim=1)
        for lin in self.head:
            x = torch.relu(lin(x))
        return self.config.output_scale_m * torch.tanh(self.out(x))

    def forward(self, points_ref: torch.Tensor, points_new: torch.Tensor) -> torch.Tensor:
        f_ref = self.encode(points_ref)
        total = self.regress(f_ref, self.encode(points_new))
        for _ in range(self.config.iterations - 1):
            moved = points_new + total.detach()[:, None, :]  # apply the estimate to the new scan
            total = total + self.regress(f_ref, self.encode(moved))
        return total


class FusedPCRNet:
    """Inference form of a :class:`PCRNet` (eval-mode semantics): BatchNorm folded into each
    Linear, the keyframe encoded once, chunks of ``chunk_voxels`` voxels per encoder pass."""

    def __init__(self, net: PCRNet, chunk_voxels: int = 32, dtype: torch.dtype = torch.float32):
        net = net.eval()
        self.config = net.config
        self.chunk_voxels = int(chunk_voxels)
        self.dtype = dtype
        self.point = []
        with torch.no_grad():
            for lin, bn in zip(net.point_linear, net.point_norm):
                if isinstance(bn, nn.BatchNorm1d):  # fold: bn(W x + b) = (s W) x + (b - mu) s + beta
                    s = bn.weight / torch.sqrt(bn.running_var + bn.eps)
                    w = (lin.weight * s[:, None]).t().contiguous()  # (in, out)
                    b = ((lin.bias - bn.running_mean) * s + bn.bias).contiguous()
                else:
                    w, b = lin.weight.t().contiguous(), lin.bias.detach().clone()
                self.point.append((w.to(dtype), b.to(dtype)))
            self.head = [(lin.weight.t().contiguous().to(dtype), lin.bias.detach().to(dtype)) for lin in net.head]
            self.out = (net.out.weight.t().contiguous().to(dtype), net.out.bias.detach().to(dtype))

    def to(self, device) -> "FusedPCRNet":
        self.point = [(w.to(device), b.to(device)) for w, b in self.point]
        self.head = [(w.to(device), b.to(device)) for w, b in self.head]
        self.out = (self.out[0].to(device), self.out[1].to(device))
        return self

    def encode(self, points: torch.Tensor) -> torch.Tensor:
        """(B, N, 3) float32 -> (B, C)."""
        B, N, _ = points.shape
        feats = []
        for s in range(0, B, self.chunk_voxels):
            x = points[s : s + self.chunk_voxels].reshape(-1, 3)
            for w, b in self.point:
                x = torch.addmm(b, x, w).relu_()
            feats.append(x.view(-1, N, x.shape[1]).amax(dim=1))
        return torch.cat(feats) if len(feats) > 1 else feats[0]

    def regress(self, f_ref: torch.Tensor, f_new: torch.Tensor) -> torch.Tensor:
        x = torch.cat([f_ref, f_new], dim=1)
        for w, b in self.head:
            x = torch.addmm(b, x, w).relu_()
        return torch.tanh(torch.addmm(self.out[1], x, self.out[0])).mul_(self.config.output_scale_m)

    def __call__(self, points_ref: torch.Tensor, points_new: torch.Tensor) -> torch.Tensor:
        """(B, N, 3) + (B, N, 3) -> (B, 3) translation (in ``dtype``), m."""
        points_ref, points_new = points_ref.to(self.dtype), points_new.to(self.dtype)
        f_ref = self.encode(points_ref)
        total = self.regress(f_ref, self.encode(points_new))
        for _ in range(self.config.iterations - 1):
            total = total + self.regress(f_ref, self.encode(points_new + total[:, None, :]))
        return total


@contextlib.contextmanager
def _threads(n: int):
    if n <= 0 or n == torch.get_num_threads():
        yield
        return
    before = torch.get_num_threads()
    torch.set_num_threads(n)
    try:
        yield
    finally:
        torch.set_num_threads(before)


def build_network(config: NetworkConfig, seed: int) -> PCRNet:
    """A freshly initialised network; the initial weights depend only on ``seed`` (global RNG untouched)."""
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        return PCRNet(config)


class PointNetEstimator:
    """The paper's per-voxel PointNet (translation only, no bias score).

    name: ``"pointnet-<variant>"``. ``fit(train, *, seed, ...)`` trains (see
    :meth:`fit`); ``save(folder)`` writes ``weights-<variant>.pt`` (state_dict) and
    ``card-<variant>.json``; :func:`make_estimator` loads them when present.
    """

    context = "voxel"

    def __init__(
        self,
        network: NetworkConfig,
        *,
        variant: str = "small",
        training_settings: vtrain.TrainSettings | None = None,
        inference: InferenceConfig | None = None,
        seed: int = 0,
        name: str | None = None,
    ):
        self.variant = variant
        self.name = name or f"pointnet-{variant}"
        self.network_config = network
        self.training_settings = training_settings or vtrain.TrainSettings()
        self.inference = inference or InferenceConfig()
        self.net = build_network(network, seed)
        self.trained = False
        self.card: dict = {}
        self.weights_path: Path | None = None
        self.checkpoint: Path | None = None  # the card of the checkpoint picked for a dataset
        self.checkpoint_error: Exception | None = None  # why none was (CheckpointNotFound), when loaded for one
        self._fused: FusedPCRNet | None = None
        self._warned = False

    # ---- weights -------------------------------------------------------------------
    def load_weights(self, path) -> None:
        """Load a state_dict saved by :meth:`save` (``torch.load(weights_only=True)``); its card too when beside it.

        The card's ``network`` (widths, iterations, input frame) is the one the weights were trained
        with: it replaces the configured one, so a checkpoint is always run as it was trained."""
        path = Path(path)
        card = path.with_name(path.name.replace("weights-", "card-")).with_suffix(".json")
        card_data = json.loads(card.read_text()) if card.is_file() else {}
        try:
            if isinstance(card_data.get("network"), dict):
                self.network_config = NetworkConfig(**card_data["network"])
                self.net = build_network(self.network_config, 0)
            state = torch.load(path, map_location="cpu", weights_only=True)
            self.net.load_state_dict(state)
        except Exception as e:
            raise ValueError(f"{self.name}: cannot load weights {path}: {type(e).__name__}: {e}") from e
        self.net.eval()
        self.card = card_data
        self.trained, self.weights_path, self._fused, self.checkpoint_error = True, path, None, None

    def save(self, folder=None, *, card: dict | None = None) -> list[Path]:
        """Write ``weights-<variant>.pt`` and ``card-<variant>.json`` in ``folder`` (default: this baseline's folder)."""
        folder = Path(folder) if folder is not None else FOLDER
        folder.mkdir(parents=True, exist_ok=True)
        weights = folder / f"weights-{self.variant}.pt"
        torch.save(self.net.state_dict(), weights)
        card = {
            **self.card,
            **(card or {}),
            "estimator": self.name,
            "variant": self.variant,
            "network": asdict(self.network_config),
            "weights": weights.name,
        }
        self.card = card
        return [weights, vtrain.write_card(card, folder / f"card-{self.variant}.json")]

    # ---- training ------------------------------------------------------------------
    def fit(
        self,
        train,
        *,
        seed: int = 0,
        epochs: int | None = None,
        batch_size: int | None = None,
        val=None,
        val_fraction: float | None = None,
        patience: int | None = None,
        max_seconds: float | None = None,
        learning_rates=None,
        precision: str | None = None,
        progress: bool = True,
    ) -> dict:
        """Train from scratch (weights initialised from ``seed``) on ``train`` (a ``VoxelSplit``).

        val: validation split (default: ``val_fraction`` of ``train`` held out); early stopping
        after ``patience`` epochs without a better validation compact MAE; ``max_seconds``
        caps the wall time. Other arguments override the config's ``[training]`` table.
        Keeps the best-validation weights; returns the training card.
        """
        settings = self.training_settings.replace(
            epochs=epochs,
            batch_size=batch_size,
            val_fraction=val_fraction,
            patience=patience,
            max_seconds=max_seconds,
            precision=precision,
            learning_rates=None if learning_rates is None else tuple(learning_rates),
        )
        self.net = build_network(self.network_config, seed)
        result = vtrain.fit_translation_network(
            self.net,
            train,
            seed=seed,
            settings=settings,
            val_split=val,
            progress=progress,
            desc=self.name,
            input_frame=self.network_config.input_frame,
        )
        self.net.load_state_dict(result.state_dict)
        self.net.eval()
        self.trained, self._fused, self.checkpoint_error = True, None, None
        self.card = {
            **result.card,
            "estimator": self.name,
            "variant": self.variant,
            "network": asdict(self.network_config),
        }
        return self.card

    # ---- inference -----------------------------------------------------------------
    def _device(self) -> str:
        return vtrain.pick_device(self.inference.device)

    def fused(self) -> FusedPCRNet:
        """The inference form of the current weights (rebuilt after fit/load)."""
        if self._fused is None:
            dtype = PRECISIONS[self.inference.precision]
            self._fused = FusedPCRNet(self.net, self.inference.chunk_voxels, dtype).to(self._device())
        return self._fused

    def translate(self, points_ref: np.ndarray, points_new: np.ndarray) -> np.ndarray:
        """Translation estimates for (B, N, 3) float32 point sets (voxel-local frame, m) -> (B, 3) float64, m."""
        if not self.trained and not self._warned:
            how = (
                self.checkpoint_error.train_command
                if getattr(self.checkpoint_error, "train_command", None)
                else f"voxbench train {FOLDER} --data FILE"
            )
            warnings.warn(
                f"{self.name}: predicting with untrained (randomly initialised) weights; train it first: {how}",
                stacklevel=3,
            )
            self._warned = True
        fused, device = self.fused(), self._device()
        ref = torch.from_numpy(np.ascontiguousarray(points_ref, dtype=np.float32))
        new = torch.from_numpy(np.ascontiguousarray(points_new, dtype=np.float32))
        out = np.empty((len(ref), 3), dtype=np.float64)
        if len(ref) == 0:
            return out
        step = self.inference.batch_size
        with torch.inference_mode(), _threads(self.inference.threads):
            for s in range(0, len(ref), step):
                t = fused(ref[s : s + step].to(device), new[s : s + step].to(device))
                out[s : s + step] = t.float().cpu().numpy()
        return out

    def predict(self, batch: TaskBatch) -> Prediction:
        """translation (B, 3) float64: the network's estimate of ``t_true``, keyframe frame, m.

        The points are turned into the network's input frame and its estimate turned back."""
        frame = self.network_config.input_frame
        if frame == "voxel":
            return Prediction(translation=self.translate(batch.points_ref, batch.points_new))
        R = vtrain.input_frame_rotations(batch.mean_ref, frame)  # keyframe -> input frame
        seen = vtrain.to_input_frame({"points_ref": batch.points_ref, "points_new": batch.points_new}, R)
        t = self.translate(seen["points_ref"], seen["points_new"])
        return Prediction(translation=np.einsum("bji,bj->bi", R, t))  # R^T t: back to the keyframe frame


def make_estimator(
    variant: str = "small",
    variants: dict | None = None,
    training: dict | None = None,
    inference: dict | None = None,
    seed: int = 0,
    weights: str | None = DEFAULT_WEIGHTS,
    checkpoint_dirs=("weights", "."),
    dataset: DatasetIdentity | None = None,
    **network_overrides,
) -> PointNetEstimator:
    """Build the estimator from ``config.toml``: ``variant`` picks a ``[variants.<name>]`` table
    (network widths); ``[training]`` and ``[inference]`` tables set :class:`voxbench.training.TrainSettings`
    and :class:`InferenceConfig`; keyword overrides change single network settings.

    Weights: with ``dataset`` (a :class:`voxbench.estimators.DatasetIdentity`, passed by
    ``voxbench.estimators.load(..., dataset=ds)``), the checkpoint whose ``card-<variant>.json`` names
    the dataset's id and content hash, searched in ``checkpoint_dirs`` and their subfolders (relative to
    this folder; :func:`voxbench.estimators.find_checkpoint`); when none does, the network stays untrained
    and ``checkpoint_error`` holds the error (naming the ``voxbench train`` command) that ``load``
    raises unless it allows untrained weights. Without ``dataset``: ``weights`` (``{variant}`` substituted):
    the default ``weights-{variant}.pt`` is this folder's checkpoint, loaded when it exists; any other file
    named (a relative path is relative to the working folder) must be a regular file, else
    :class:`~voxbench.estimators.EstimatorLoadError` names it; None: untrained. ``weights`` other than
    the default together with ``dataset`` is refused (the dataset's card picks the checkpoint).
    """
    variants = variants or {}
    if variant not in variants and variants:
        raise ValueError(f"pointnet: unknown variant {variant!r}; config.toml defines {sorted(variants)}")
    net_cfg = NetworkConfig(**{**variants.get(variant, {}), **network_overrides})
    train_cfg = vtrain.TrainSettings(**(training or {}))
    est = PointNetEstimator(
        net_cfg, variant=variant, training_settings=train_cfg, inference=InferenceConfig(**(inference or {})), seed=seed
    )
    named = weights is not None and weights != DEFAULT_WEIGHTS
    if dataset is not None and named:
        raise EstimatorLoadError(
            f"pointnet: weights={weights!r} and a dataset ({dataset.dataset_id}) given: the dataset's checkpoint "
            "card picks the weights; pass one of them"
        )
    if dataset is not None:
        dirs = [checkpoint_dirs] if isinstance(checkpoint_dirs, (str, Path)) else list(checkpoint_dirs)
        try:
            card_path = find_checkpoint(
                dataset,
                dirs,
                card_name=f"card-{variant}.json",
                baseline=FOLDER,
                variant=None if variant == "small" else variant,
            )
        except CheckpointNotFound as e:
            est.checkpoint_error = e
            return est
        card = json.loads(card_path.read_text())
        est.load_weights(card_path.parent / card.get("weights", f"weights-{variant}.pt"))
        est.card, est.checkpoint = card, card_path
    elif named:
        path = Path(str(weights).format(variant=variant)).absolute()
        try:
            regular_file(path, "weights file")
        except (FileNotFoundError, NotARegularFile) as e:
            raise EstimatorLoadError(f"pointnet: weights={str(weights)!r}: {e}") from None
        est.load_weights(path)
    elif weights is not None and (FOLDER / weights.format(variant=variant)).is_file():
        est.load_weights(FOLDER / weights.format(variant=variant))
    return est
