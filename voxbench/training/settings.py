"""The settings of a training run (:class:`TrainSettings`, from a baseline's ``[training]`` table) and its result
(:class:`TrainResult`: the best state and the card).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

from voxbench.training.inputs import AUGMENTATIONS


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
