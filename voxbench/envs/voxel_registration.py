"""``voxbench/VoxelRegistration-v0``: one episode is one voxel task, one step: estimate its translation.

Observation (``Dict``), voxel-local frame (keyframe frame minus ``mean_ref``):

- ``points_ref``, ``points_new``: (N, 3) float32 Box ``[-point_bound_m, point_bound_m]``, m.
- ``U``: (3, 3) float64 Box ``[-1, 1]``, eigenvectors (columns) of the keyframe covariance.
- ``L``: ``MultiBinary(3)`` (int8), 1 where axis k of ``U`` is compact.

Action: (3,) float32 Box ``[-1, 1]``; the translation estimate is ``action * action_scale``
(m, keyframe frame; actions outside the box are clipped). An action of another shape ((1, 3),
(3, 1)), of a bool or complex dtype, or not finite raises ``ValueError`` naming the space. Reward:
``-|L U^T (action * action_scale - t_true)|`` (m), the compact error of the estimate.
The episode terminates after the one step.

Info has the same keys at reset and at step. Visible at reset: ``task_index``, ``unit``,
``frame``, ``voxel``. Revealed only after the step (NaN or -1 at reset, and
``revealed`` tells which): ``estimate``, ``t_true``, ``d2d_full``, ``d2d_sampled``,
``error_compact`` (L U^T (estimate - t_true), eigen frame, m), ``error_m`` (= -reward),
``d2d_error_m`` (|err_full_compact|, the D2D estimate's compact error), ``bias_label`` (1.0 or 0.0; NaN at reset) and
the causes ``moving_share``, ``overlap``, ``foliage_share``, ``range_m``, ``incidence_rad``,
``class_id``. A cause the task family does not define (NaN in the dataset) reads -1 after
the step, so that equal episodes give equal infos (gymnasium compares infos without NaN).

Bounds (all from the voxel geometry, see :mod:`voxbench.envs._source`): by default
``point_bound_m`` is the split's largest voxel extent (``bounds_lo``/``bounds_hi``) x 1.01,
rounded up to 0.1 m, so every point and every D2D estimate lies inside it; live from a
recipe it is the recipe's bound (:meth:`RecipeTasks.point_bound_m`), and a task outside it
raises. ``action_scale`` defaults to ``point_bound_m``, so a D2D estimate is never clipped.

Randomness: ``reset(seed=s)`` draws the order of the tasks (a permutation, from
``self.np_random``); each later ``reset()`` serves the next task, and a new permutation
is drawn when one is used up. Live from a recipe the permutation is over units, and the
tasks of each unit are shuffled from ``self.np_random`` when the unit is built.
``reset(options={"task_index": i})`` serves task ``i`` of a dataset split directly (``i`` an
integer: ``1.5`` or ``"3"`` raise ``ValueError``).
"""

from __future__ import annotations

import numpy as np
import gymnasium as gym
from gymnasium import spaces

from voxbench.data.schema import CAUSE_FIELDS
from voxbench.envs._source import DatasetTasks, RecipeTasks, check_action, index_option, reset_options, round_up

#: Tasks of the order read from a dataset in one call.
READ_AHEAD = 256
_INFO_VECTORS = ("estimate", "t_true", "d2d_full", "d2d_sampled", "error_compact")
_INFO_FLOAT_CAUSES = tuple(c for c in CAUSE_FIELDS if c != "class_id")


def _compact(v: np.ndarray, U: np.ndarray, L: np.ndarray) -> np.ndarray:
    """``L U^T v`` for one voxel: v (3,), U (3, 3), L (3,) bool -> (3,) float64, eigen frame."""
    return np.where(L, U.T @ v, 0.0)


class VoxelRegistrationEnv(gym.Env):
    """One voxel task per episode; see the module docstring for spaces, reward and info.

    Args:
        dataset: dataset id or path (``voxbench.data.open_dataset``); or give ``recipe``.
        split: split to serve (``"train"``, ``"val"``, ``"test"``).
        recipe: path to a recipe TOML; tasks are simulated at reset (``voxbench.tasks.build_unit``).
        action_scale: metres per action unit (default: ``point_bound_m``).
        point_bound_m: per-coordinate bound of the point Boxes, m (default: from the geometry).
        render_mode: None or ``"rgb_array"``.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 4}

    def __init__(
        self,
        dataset: str | None = None,
        split: str = "test",
        recipe: str | None = None,
        action_scale: float | None = None,
        point_bound_m: float | None = None,
        render_mode: str | None = None,
    ):
        if (dataset is None) == (recipe is None):
            raise ValueError("VoxelRegistration-v0: give exactly one of dataset= (id or path) and recipe= (TOML path)")
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(
                f"VoxelRegistration-v0: render_mode {render_mode!r} not in {self.metadata['render_modes']}"
            )
        self.render_mode = render_mode
        self.split = split
        if dataset is not None:
            self.source = DatasetTasks(dataset, split)
            self.n_tasks = self.source.n_tasks
            default_bound = round_up(self.source.geometry_bounds()["extent_m"])
        else:
            self.source = RecipeTasks(recipe, split)
            self.n_tasks = None  # units are known, tasks per unit only once built
            default_bound = self.source.point_bound_m()
        self.point_bound_m = float(default_bound if point_bound_m is None else point_bound_m)
        self.action_scale = float(self.point_bound_m if action_scale is None else action_scale)
        for name, value in (("point_bound_m", self.point_bound_m), ("action_scale", self.action_scale)):
            if not (np.isfinite(value) and value > 0):
                raise ValueError(f"VoxelRegistration-v0: {name} must be a positive length in m, got {value!r}")
        n, b = self.source.n_points, np.float32(self.point_bound_m)
        self.observation_space = spaces.Dict(
            {
                "points_ref": spaces.Box(-b, b, shape=(n, 3), dtype=np.float32),
                "points_new": spaces.Box(-b, b, shape=(n, 3), dtype=np.float32),
                "U": spaces.Box(-1.0, 1.0, shape=(3, 3), dtype=np.float64),
                "L": spaces.MultiBinary(3),
            }
        )
        self.action_space = spaces.Box(-1.0, 1.0, shape=(3,), dtype=np.float32)
        self._order: np.ndarray | None = None  # dataset: task indices; recipe: unit indices
        self._pos = 0
        self._unit_tasks: list = []  # recipe: (unit, row) pairs still to serve from the current unit
        self._block: tuple[dict, dict] = ({}, {})  # dataset: (row -> slot, field -> (K, ...)) read ahead
        self._task: dict | None = None
        self._task_id = (-1, -1)
        self._estimate: np.ndarray | None = None
        self._done = False

    # --- task order ------------------------------------------------------------------
    def _next_dataset_task(self) -> tuple[int, int]:
        if self._order is None or self._pos >= len(self._order):
            self._order, self._pos = self.np_random.permutation(self.n_tasks), 0
        i = int(self._order[self._pos])
        self._pos += 1
        return i, -1

    def _next_recipe_task(self) -> tuple[int, int]:
        n_units = self.source.n_units
        for _ in range(2 * n_units + 1):
            if self._unit_tasks:
                return self._unit_tasks.pop(0)
            if self._order is None or self._pos >= len(self._order):
                self._order, self._pos = self.np_random.permutation(n_units), 0
            unit = int(self._order[self._pos])
            self._pos += 1
            n = len(self.source.unit(unit)["t_true"])
            self._unit_tasks = [(int(r), unit) for r in self.np_random.permutation(n)]
        raise RuntimeError(
            f"recipe {self.source.recipe_path}: split {self.split!r} produced no task in two passes over its units"
        )

    def _load(self, row: int, unit: int) -> dict:
        if isinstance(self.source, DatasetTasks):
            slots, block = self._block
            if row not in slots:
                # read the next READ_AHEAD tasks of the order in one call: the reader then
                # decompresses each chunk once, not once per task
                ahead = [row]
                if self._order is not None and self._pos > 0 and int(self._order[self._pos - 1]) == row:
                    ahead = self._order[self._pos - 1 : self._pos - 1 + READ_AHEAD]
                block = self.source.read(ahead)
                slots = {int(r): k for k, r in enumerate(ahead)}
                self._block = (slots, block)
            rows = {k: v[slots[row] : slots[row] + 1] for k, v in block.items()}
        else:
            tasks = self.source.unit(unit)
            rows = {k: v[row : row + 1] for k, v in tasks.items()}
        return {k: np.asarray(v[0]) for k, v in rows.items()}

    # --- gymnasium API ---------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        """Start an episode on the next task -> (observation, info). See the module docstring."""
        super().reset(seed=seed)
        if seed is not None:
            self._order, self._unit_tasks = None, []
        options = reset_options("VoxelRegistration-v0", options, ("task_index",))
        if "task_index" in options:
            if not isinstance(self.source, DatasetTasks):
                raise ValueError("VoxelRegistration-v0: options['task_index'] needs a dataset-backed env")
            row, unit = index_option("VoxelRegistration-v0", options, "task_index"), -1
            if not 0 <= row < self.n_tasks:
                raise ValueError(f"VoxelRegistration-v0: options['task_index']={row} outside [0, {self.n_tasks})")
        elif isinstance(self.source, DatasetTasks):
            row, unit = self._next_dataset_task()
        else:
            row, unit = self._next_recipe_task()
        self._task, self._task_id = self._load(row, unit), (row, unit)
        self._estimate, self._done = None, False
        obs = self._observation()
        if not self.observation_space.contains(obs):
            worst = max(float(np.max(np.abs(obs["points_ref"]))), float(np.max(np.abs(obs["points_new"]))))
            raise ValueError(
                f"VoxelRegistration-v0: task {row} (unit {unit}) has a point {worst:.3f} m from mean_ref, "
                f"beyond point_bound_m={self.point_bound_m} m; pass a larger point_bound_m"
            )
        return obs, self._info(revealed=False)

    def step(self, action):
        """Score the translation estimate ``action * action_scale`` -> (obs, reward, True, False, info)."""
        if self._task is None:
            raise RuntimeError("VoxelRegistration-v0: call reset() before step()")
        if self._done:
            raise RuntimeError("VoxelRegistration-v0: the episode has terminated; call reset()")
        a = check_action("VoxelRegistration-v0", self.action_space, action).astype(np.float64)
        if not np.all(np.isfinite(a)):
            raise ValueError(f"VoxelRegistration-v0: action must be 3 finite numbers, got {action!r}")
        self._estimate = np.clip(a, -1.0, 1.0) * self.action_scale
        self._done = True
        info = self._info(revealed=True)
        return self._observation(), -float(info["error_m"]), True, False, info

    def render(self):
        """rgb_array: (320, 320, 3) uint8 of both point sets, the compact axes and the estimate."""
        if self.render_mode is None:
            gym.logger.warn("VoxelRegistration-v0: render() called without a render_mode; pass render_mode='rgb_array'")
            return None
        if self._task is None:
            raise RuntimeError("VoxelRegistration-v0: call reset() before render()")
        from voxbench.plots.envs import render_voxel

        t = self._task
        truth = t["t_true"] if self._done else None
        title = f"task {self._task_id[0]}" + (f"  error {self._info(True)['error_m']:.3f} m" if self._done else "")
        return render_voxel(
            t["points_ref"], t["points_new"], t["U"], t["eigvals"], t["L"], self._estimate, truth, title
        )

    def close(self):
        """Close the dataset file, if any (closing twice is fine)."""
        if isinstance(getattr(self, "source", None), DatasetTasks):
            self.source.close()

    # --- helpers -----------------------------------------------------------------------
    def _observation(self) -> dict:
        t = self._task
        return {
            "points_ref": np.array(t["points_ref"], dtype=np.float32),
            "points_new": np.array(t["points_new"], dtype=np.float32),
            "U": np.clip(np.array(t["U"], dtype=np.float64), -1.0, 1.0),
            "L": np.array(t["L"], dtype=np.int8),
        }

    def _info(self, revealed: bool) -> dict:
        t = self._task
        row, unit = self._task_id
        info = {
            "task_index": int(row),
            "unit": int(unit),
            "frame": int(t["frame"]),
            "voxel": int(t["voxel"]),
            "revealed": bool(revealed),
        }
        if not revealed:
            info.update({k: np.full(3, np.nan) for k in _INFO_VECTORS})
            # NaN, not False: an unrevealed label is unknown, not "unbiased"
            info.update({"error_m": float("nan"), "d2d_error_m": float("nan"), "bias_label": float("nan")})
            info.update({c: float("nan") for c in _INFO_FLOAT_CAUSES})
            info["class_id"] = -1
            return info
        U, L, t_true = np.asarray(t["U"], float), np.asarray(t["L"], bool), np.asarray(t["t_true"], float)
        err = _compact(self._estimate - t_true, U, L)
        info.update(
            {
                "estimate": self._estimate.copy(),
                "t_true": t_true.copy(),
                "d2d_full": np.array(t["d2d_full"], dtype=np.float64),
                "d2d_sampled": np.array(t["d2d_sampled"], dtype=np.float64),
                "error_compact": err,
                "error_m": float(np.linalg.norm(err)),
                "d2d_error_m": float(np.linalg.norm(t["err_full_compact"])),
                "bias_label": float(bool(t["bias_label"])),  # 1.0 or 0.0: a float, as the NaN at reset
            }
        )
        for c in _INFO_FLOAT_CAUSES:
            v = float(t[c])
            info[c] = v if np.isfinite(v) else -1.0
        info["class_id"] = int(t["class_id"])
        return info
