"""The :class:`Evaluator` of one task (translation, detection or registration), with its expected input
format, and :func:`evaluate_prediction`, which scores a Prediction against the truth.
"""

from __future__ import annotations

from typing import Mapping

import numpy as np

from .detection import DEFAULT_FALSE_ALARM_RATE, DEFAULT_FPR_TARGETS, detection_metrics
from .trajectory import DEFAULT_SIGMA_BOUND, trajectory_metrics
from .translation import translation_metrics

# --------------------------------------------------------------------------------------
# the Evaluator
# --------------------------------------------------------------------------------------


_EXPECTED_INPUT = {
    "translation": (
        "dict with 'translation': (B, 3) float predicted per-voxel translation, keyframe frame, m; "
        "'t_true': (B, 3) float; 'U': (B, 3, 3) float; 'L': (B, 3) bool"
    ),
    "detection": "dict with 'bias_score': (B,) float, higher = more likely biased; 'bias_label': (B,) bool, both classes present",
    "registration": (
        "dict with 'T_est': (F, 4, 4) float estimated corrections; 'T_true': (F, 4, 4) float true corrections "
        "(frames field T_correction); optional 'covariance': (F, 6, 6) float predicted covariance of "
        "(tx, ty, tz, rx, ry, rz), m and rad"
    ),
}


class Evaluator:
    """Scores one task from a dict of arrays and returns a dict of named scalar metrics.

    task: ``"translation"`` (:func:`translation_metrics`), ``"detection"``
    (:func:`detection_metrics`) or ``"registration"`` (:func:`trajectory_metrics`).
    See :attr:`expected_input_format` for the keys each expects::

        ev = Evaluator("detection")
        ev.eval({"bias_score": score, "bias_label": label})["auc"]
    """

    TASKS = tuple(_EXPECTED_INPUT)

    def __init__(
        self,
        task: str,
        *,
        fpr_targets: tuple[float, ...] = DEFAULT_FPR_TARGETS,
        false_alarm_rate: float = DEFAULT_FALSE_ALARM_RATE,
        sigma_bound: float = DEFAULT_SIGMA_BOUND,
    ):
        if task not in _EXPECTED_INPUT:
            raise ValueError(f"Evaluator: unknown task {task!r}, expected one of {self.TASKS}")
        self.task = task
        self.fpr_targets = tuple(fpr_targets)
        self.false_alarm_rate = float(false_alarm_rate)
        self.sigma_bound = float(sigma_bound)

    def __repr__(self) -> str:
        return f"Evaluator({self.task!r})"

    @property
    def expected_input_format(self) -> str:
        """What :meth:`eval` takes, in words."""
        return f"==== Expected input format of Evaluator({self.task!r})\n{_EXPECTED_INPUT[self.task]}"

    def eval(self, input_dict: Mapping[str, object]) -> dict[str, float]:
        """The task's metrics from ``input_dict`` (see :attr:`expected_input_format`)."""
        if not isinstance(input_dict, Mapping):
            raise ValueError(f"Evaluator({self.task!r}).eval: input must be a dict, got {type(input_dict).__name__}")
        d = input_dict
        missing = [k for k in self._required() if k not in d]
        if missing:
            raise ValueError(f"Evaluator({self.task!r}).eval: missing keys {missing}; {self.expected_input_format}")
        if self.task == "translation":
            return translation_metrics(d["translation"], d["t_true"], d["U"], d["L"])
        if self.task == "detection":
            return detection_metrics(
                d["bias_score"], d["bias_label"], fpr_targets=self.fpr_targets, false_alarm_rate=self.false_alarm_rate
            )
        return trajectory_metrics(d["T_est"], d["T_true"], d.get("covariance"), sigma_bound=self.sigma_bound)

    def _required(self) -> tuple[str, ...]:
        return {
            "translation": ("translation", "t_true", "U", "L"),
            "detection": ("bias_score", "bias_label"),
            "registration": ("T_est", "T_true"),
        }[self.task]


def evaluate_prediction(prediction, truth: Mapping[str, np.ndarray], **evaluator_options) -> dict[str, float]:
    """Translation and detection metrics of one estimator's :class:`~voxbench.estimators.Prediction`.

    prediction: has ``translation`` (B, 3) or None and ``bias_score`` (B,) or None;
    truth: arrays of the split with ``t_true``, ``U``, ``L`` and ``bias_label``
    (e.g. ``split.arrays(["t_true", "U", "L", "bias_label"])``). Runs the translation
    metrics when a translation is predicted and the detection metrics when a score is;
    the names do not clash (see :func:`translation_metrics`, :func:`detection_metrics`).
    """
    out: dict[str, float] = {}
    translation = getattr(prediction, "translation", None)
    score = getattr(prediction, "bias_score", None)
    if translation is None and score is None:
        raise ValueError("evaluate_prediction: the prediction has neither translation nor bias_score")
    if translation is not None:
        out.update(Evaluator("translation", **evaluator_options).eval({"translation": translation, **truth}))
    if score is not None:
        out.update(
            Evaluator("detection", **evaluator_options).eval(
                {"bias_score": score, "bias_label": truth.get("bias_label")}
            )
        )
    return out
