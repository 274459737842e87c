"""``voxbench/ScanRegistration-v0``: one episode is one scene sequence; each step rejects voxels of one scan pair.

The frames of a split (scan pairs, rows of the frames table) are grouped by ``sequence``
and served in time order. Each observation shows the voxels of the next scan pair,
padded to ``max_voxels`` (``mask`` says which slots hold a voxel), all in the keyframe
sensor frame:

- ``mask``: ``MultiBinary(V)`` (int8), 1 where the slot holds a voxel.
- ``d2d_full``: (V, 3) float32 Box ``[-b, b]``, the D2D estimate ``mean_ref - mean_new``, m.
- ``d2d_compact``: (V, 3) float32, ``L U^T d2d_full`` (eigen frame, masked components 0), m.
- ``eigvals``: (V, 3) float32 ``[0, 2 b^2]``, keyframe covariance eigenvalues, ascending, m^2.
- ``U``: (V, 3, 3) float32 ``[-1, 1]``; ``L``: ``MultiBinary((V, 3))``, compact axes.
- ``counts``: (V, 2) int32 ``[0, 2^31 - 1]``, keyframe and new-scan points in the voxel.
- ``range_m``: (V,) float32 ``[0, R]``, ``|mean_ref|``, distance from the keyframe sensor, m.
- ``center``: (V, 3) float32 ``[-R, R]``, voxel centre, m.

``b`` is the split's largest voxel extent and ``R`` its largest voxel far range
(x 1.01, rounded up to 0.1 m; see :mod:`voxbench.envs._source`). Empty slots are 0.

Action: the voxels to keep. ``action_type="mask"``: ``MultiBinary(V)``, 1 keeps a voxel;
``action_type="score"``: (V,) float32 Box ``[0, 1]``, a bias score per voxel (higher: more
likely biased), and voxels with ``score > threshold`` are rejected. Empty slots are ignored.

The action must have the space's shape exactly ((V,); no reshaping) and a real dtype (bool,
integers or floats for a mask, floats or integers for a score; complex is refused); a mask's
entries must be 0 or 1 (or NaN, below), a score's finite: anything else raises ``ValueError``.

The env solves the scan-level registration with the kept voxels (:func:`solve_frame`:
``voxbench.scan.solver.solve_scan`` with the action as its voxel filter) and rewards ``-|t_estimate - t_correction|`` (m), the translation error of the solved
correction against the frame's ground truth ``T_correction``.

Failed solves are penalised: when the action keeps no voxel with a compact axis (reject-all,
or all it keeps are ambiguous) the solve fails (``solve_scan`` gives ``converged=False`` and a
``failure``), and a mask holding NaN is no decision at all. Either way ``T_estimate`` is the
keep-all solve (the preliminary solution on every voxel), ``info["failure"]`` says why, and
the reward is ``-(|t_keep_all - t_correction| + FAILED_SOLVE_PENALTY_M)``: always
:data:`FAILED_SOLVE_PENALTY_M` (1 m) worse than keeping every voxel. ``failure`` is ``""``
otherwise (and at reset). The episode terminates after
the sequence's last frame; the final observation has an all-zero ``mask``.

Info (same keys at reset and step): ``sequence``, ``frame`` (row just solved; -1 at reset),
``next_frame`` (row now shown; -1 when none), ``n_voxels``, ``n_kept``, ``n_rejected``
(voxels the action rejected), ``n_truncated`` (voxels beyond ``max_voxels``, never used),
``translation_error_m``, ``rotation_error_rad``, ``T_estimate`` and ``T_correction``
((4, 4), NaN at reset), ``revealed``, ``failure``.

Randomness: ``reset(seed=s)`` draws the order of the sequences (a permutation, from
``self.np_random``); each later ``reset()`` serves the next sequence, and a new permutation
is drawn when one is used up. ``reset(options={"sequence": k})`` serves sequence id ``k``
(an integer: ``1.5`` or ``"3"`` raise ``ValueError``).
"""

from __future__ import annotations

import numpy as np
import gymnasium as gym
from gymnasium import spaces

from voxbench.envs._source import (
    DatasetTasks,
    check_action,
    index_option,
    integer_argument,
    reset_options,
    round_up,
)

_VOXEL_FIELDS = (
    "mean_ref",
    "cov_ref",
    "mean_new",
    "cov_new",
    "U",
    "L",
    "eigvals",
    "d2d_full",
    "count_ref",
    "count_new",
    "center",
    "voxel",
)
_INT32_MAX = np.iinfo(np.int32).max
#: What a failed solve (no kept voxel with a compact axis, or a NaN mask) costs beyond keeping every voxel, m.
FAILED_SOLVE_PENALTY_M = 1.0


def solve_frame(voxels: dict, keep: np.ndarray) -> np.ndarray:
    """The scan-level correction of one scan pair with the voxels ``keep`` -> T (4, 4) float64.

    voxels: field -> (V, ...) arrays (``mean_ref, cov_ref, mean_new, cov_new, U, L,
    count_ref, count_new``), keyframe frame. keep: (V,) bool. Solved by
    :func:`voxbench.scan.solver.solve_scan` with ``keep`` as its voxel filter: a
    preliminary solve on all voxels, then the kept voxels re-solved from it (the paper's
    Experiment II). A frame without voxels gives the identity.
    """
    return frame_solution(voxels, keep)[0]


def frame_solution(voxels: dict, keep: np.ndarray) -> tuple[np.ndarray, str]:
    """:func:`solve_frame` and why it failed -> (T (4, 4) float64, failure: ``""`` or the solver's reason).

    On failure (``keep`` leaves no voxel with a compact axis) T is the keep-all solve."""
    from voxbench.scan.voxels import ScanVoxels
    from voxbench.scan.solver import solve_scan

    keep = np.asarray(keep, dtype=bool)
    if len(keep) == 0:
        return np.eye(4), ""
    scan = ScanVoxels(
        voxels["mean_ref"],
        voxels["cov_ref"],
        voxels["mean_new"],
        voxels["cov_new"],
        voxels["U"],
        voxels["L"],
        count_ref=voxels["count_ref"],
        count_new=voxels["count_new"],
    )
    sol = solve_scan(scan, voxel_filter=lambda _voxels, _preliminary: keep.copy())
    return np.asarray(sol.T, dtype=np.float64), sol.failure or ""


def rotation_angle_rad(R: np.ndarray) -> float:
    """Angle of a rotation matrix (3, 3), rad, in [0, pi]."""
    return float(np.arccos(np.clip((np.trace(R) - 1.0) / 2.0, -1.0, 1.0)))


class ScanRegistrationEnv(gym.Env):
    """One sequence per episode, one scan pair per step; see the module docstring.

    Args:
        dataset: dataset id or path of a scene-family dataset (one with a frames table).
        split: split to serve.
        max_voxels: voxel slots per observation (default: the most voxels of any frame of the split).
        action_type: ``"mask"`` (keep mask) or ``"score"`` (bias score with ``threshold``).
        threshold: score above which a voxel is rejected (``action_type="score"``).
        render_mode: None or ``"rgb_array"``.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 4}

    def __init__(
        self,
        dataset: str,
        split: str = "test",
        max_voxels: int | None = None,
        action_type: str = "mask",
        threshold: float = 0.5,
        render_mode: str | None = None,
    ):
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"ScanRegistration-v0: render_mode {render_mode!r} not in {self.metadata['render_modes']}")
        if action_type not in ("mask", "score"):
            raise ValueError(f"ScanRegistration-v0: action_type must be 'mask' or 'score', got {action_type!r}")
        if not (np.isfinite(threshold) and 0.0 <= threshold <= 1.0):
            raise ValueError(f"ScanRegistration-v0: threshold must be in [0, 1], got {threshold!r}")
        self.render_mode, self.split = render_mode, split
        self.action_type, self.threshold = action_type, float(threshold)
        self.source = DatasetTasks(dataset, split)
        self.frames = self.source.frames()
        n_frames = len(self.frames["T_correction"])
        frame_of_task = self.source.column(["frame"])["frame"].astype(np.int64)
        if frame_of_task.size and (frame_of_task.min() < 0 or frame_of_task.max() >= n_frames):
            raise ValueError(
                f"dataset {dataset} split {split!r}: field 'frame' outside the {n_frames} rows of the frames table"
            )
        self._task_order = np.argsort(frame_of_task, kind="stable")
        counts = np.bincount(frame_of_task, minlength=n_frames)
        self._task_start = np.concatenate([[0], np.cumsum(counts)])
        # sequences: frames grouped by `sequence`, in time order
        seq, time_s = self.frames["sequence"].astype(np.int64), self.frames["time_s"].astype(np.float64)
        rows = np.lexsort((np.arange(n_frames), time_s, seq))
        self.sequences = np.unique(seq)
        cut = np.searchsorted(seq[rows], self.sequences)
        self._sequence_frames = np.split(rows, cut[1:])
        if max_voxels is not None:
            max_voxels = integer_argument("ScanRegistration-v0", "max_voxels", max_voxels)
        self.max_voxels = int(max(1, counts.max(initial=0)) if max_voxels is None else max_voxels)
        if self.max_voxels < 1:
            raise ValueError(f"ScanRegistration-v0: max_voxels must be >= 1, got {max_voxels!r}")
        geo = self.source.geometry_bounds()
        b, R = round_up(geo["extent_m"]), round_up(geo["range_m"])
        self.extent_bound_m, self.range_bound_m = b, R
        V = self.max_voxels
        box = lambda lo, hi, shape: spaces.Box(np.float32(lo), np.float32(hi), shape=shape, dtype=np.float32)  # noqa: E731
        self.observation_space = spaces.Dict(
            {
                "mask": spaces.MultiBinary(V),
                "d2d_full": box(-b, b, (V, 3)),
                "d2d_compact": box(-round_up(np.sqrt(3.0) * b), round_up(np.sqrt(3.0) * b), (V, 3)),
                "eigvals": box(0.0, round_up(2.0 * b * b), (V, 3)),
                "U": box(-1.0, 1.0, (V, 3, 3)),
                "L": spaces.MultiBinary((V, 3)),
                "counts": spaces.Box(0, _INT32_MAX, shape=(V, 2), dtype=np.int32),
                "range_m": box(0.0, R, (V,)),
                "center": box(-R, R, (V, 3)),
            }
        )
        if action_type == "mask":
            self.action_space = spaces.MultiBinary(V)
        else:
            self.action_space = spaces.Box(0.0, 1.0, shape=(V,), dtype=np.float32)
        self._order: np.ndarray | None = None
        self._pos = 0
        self._sequence = -1
        self._frames_left: list = []
        self._shown: tuple | None = None  # (frame row, voxel arrays, n_truncated) of the frame in the observation
        self._last: dict | None = None  # the last solved frame, for render()

    # --- data --------------------------------------------------------------------------
    def _frame_voxels(self, frame: int) -> tuple[dict, int]:
        idx = self._task_order[self._task_start[frame] : self._task_start[frame + 1]]
        n_trunc = max(0, len(idx) - self.max_voxels)
        vox = self.source.read(idx[: self.max_voxels], _VOXEL_FIELDS)
        return vox, n_trunc

    def _observation(self) -> dict:
        obs = {k: np.zeros(s.shape, dtype=s.dtype) for k, s in self.observation_space.spaces.items()}
        if self._shown is None:
            return obs
        _, v, _ = self._shown
        n = len(v["voxel"])
        U, L = np.asarray(v["U"], np.float64), np.asarray(v["L"], bool)
        d = np.asarray(v["d2d_full"], np.float64)
        obs["mask"][:n] = 1
        obs["d2d_full"][:n] = d
        obs["d2d_compact"][:n] = np.where(L, np.einsum("vji,vj->vi", U, d), 0.0)
        obs["eigvals"][:n] = np.maximum(v["eigvals"], 0.0)
        obs["U"][:n] = np.clip(U, -1.0, 1.0)
        obs["L"][:n] = L
        obs["counts"][:n, 0], obs["counts"][:n, 1] = v["count_ref"], v["count_new"]
        obs["range_m"][:n] = np.linalg.norm(v["mean_ref"], axis=1)
        obs["center"][:n] = v["center"]
        return obs

    def _show_next(self) -> None:
        if self._frames_left:
            f = int(self._frames_left.pop(0))
            vox, n_trunc = self._frame_voxels(f)
            self._shown = (f, vox, n_trunc)
            obs = self._observation()
            bad = [k for k, space in self.observation_space.spaces.items() if not space.contains(obs[k])]
            if bad:
                raise ValueError(
                    f"ScanRegistration-v0: frame {f} of split {self.split!r} has {bad} outside the "
                    f"observation bounds (extent {self.extent_bound_m} m, range {self.range_bound_m} m)"
                )
        else:
            self._shown = None

    def _keep(self, action, n: int) -> tuple[np.ndarray, str]:
        """The keep mask of the ``n`` filled slots, and ``""`` or why the action is no decision (a NaN mask)."""
        a = check_action("ScanRegistration-v0", self.action_space, action).astype(np.float64)
        if self.action_type == "mask":
            nan = np.isnan(a[:n])
            if nan.any():
                return np.ones(n, bool), f"the mask is NaN at {int(nan.sum())} of {n} voxels"
            bad = (a != 0) & (a != 1) & ~np.isnan(a)
            if bad.any():
                k = int(np.flatnonzero(bad)[0])
                raise ValueError(f"ScanRegistration-v0: mask entries must be 0 or 1, got {float(a[k])!r} at slot {k}")
            return a[:n] > 0.5, ""
        if not np.all(np.isfinite(a)):
            raise ValueError("ScanRegistration-v0: score action has non-finite entries")
        return a[:n] <= self.threshold, ""

    # --- gymnasium API ---------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        """Start an episode on the next sequence -> (observation of its first scan pair, info)."""
        super().reset(seed=seed)
        if seed is not None:
            self._order = None
        options = reset_options("ScanRegistration-v0", options, ("sequence",))
        if "sequence" in options:
            hit = np.flatnonzero(self.sequences == index_option("ScanRegistration-v0", options, "sequence"))
            if hit.size == 0:
                raise ValueError(
                    f"ScanRegistration-v0: options['sequence']={options['sequence']!r} not in {self.sequences.tolist()}"
                )
            k = int(hit[0])
        else:
            if self._order is None or self._pos >= len(self._order):
                self._order, self._pos = self.np_random.permutation(len(self.sequences)), 0
            k = int(self._order[self._pos])
            self._pos += 1
        self._sequence = int(self.sequences[k])
        self._frames_left = list(self._sequence_frames[k])
        self._last = None
        self._show_next()
        nan4 = np.full((4, 4), np.nan)
        info = {
            "sequence": self._sequence,
            "frame": -1,
            "next_frame": self._shown[0] if self._shown else -1,
            "n_voxels": 0,
            "n_kept": 0,
            "n_rejected": 0,
            "n_truncated": 0,
            "translation_error_m": float("nan"),
            "rotation_error_rad": float("nan"),
            "T_estimate": nan4,
            "T_correction": nan4.copy(),
            "revealed": False,
            "failure": "",
        }
        return self._observation(), info

    def step(self, action):
        """Solve the shown scan pair with the kept voxels -> (obs of the next pair, reward, terminated, False, info)."""
        if self._shown is None:
            raise RuntimeError("ScanRegistration-v0: no scan pair to solve; call reset()")
        frame, vox, n_trunc = self._shown
        n = len(vox["voxel"])
        keep, failure = self._keep(action, n)
        T_est, solve_failure = frame_solution(vox, keep)
        failure = failure or solve_failure
        if failure:  # the penalty is measured from the keep-all solve (solve_scan's T on failure)
            keep = np.zeros(n, bool) if not solve_failure else keep
        T_corr = np.array(self.frames["T_correction"][frame], dtype=np.float64)
        t_err = float(np.linalg.norm(T_est[:3, 3] - T_corr[:3, 3]))
        r_err = rotation_angle_rad(T_est[:3, :3].T @ T_corr[:3, :3])
        self._last = {"frame": frame, "voxels": vox, "keep": keep, "T_estimate": T_est, "T_correction": T_corr}
        self._show_next()
        info = {
            "sequence": self._sequence,
            "frame": int(frame),
            "next_frame": self._shown[0] if self._shown else -1,
            "n_voxels": int(n),
            "n_kept": int(keep.sum()),
            "n_rejected": int(n - keep.sum()),
            "n_truncated": int(n_trunc),
            "translation_error_m": t_err,
            "rotation_error_rad": r_err,
            "T_estimate": T_est.copy(),
            "T_correction": T_corr.copy(),
            "revealed": True,
            "failure": failure,
        }
        reward = -(t_err + FAILED_SOLVE_PENALTY_M) if failure else -t_err
        return self._observation(), reward, self._shown is None, False, info

    def render(self):
        """rgb_array: (320, 320, 3) uint8, the last solved scan pair from above (before a step: the shown one)."""
        if self.render_mode is None:
            gym.logger.warn("ScanRegistration-v0: render() called without a render_mode; pass render_mode='rgb_array'")
            return None
        from voxbench.plots.envs import render_scan

        if self._last is not None:
            last = self._last
            v, keep = last["voxels"], last["keep"]
            err = np.linalg.norm(last["T_estimate"][:3, 3] - last["T_correction"][:3, 3])
            return render_scan(
                v["center"],
                v["d2d_full"],
                keep,
                ~keep,
                last["T_estimate"][:3, 3],
                last["T_correction"][:3, 3],
                f"frame {last['frame']}  error {err:.3f} m",
            )
        if self._shown is None:
            raise RuntimeError("ScanRegistration-v0: call reset() before render()")
        frame, v, _ = self._shown
        n = len(v["voxel"])
        return render_scan(
            v["center"], v["d2d_full"], np.ones(n, bool), np.zeros(n, bool), title=f"frame {frame} (to solve)"
        )

    def close(self):
        """Close the dataset file (closing twice is fine)."""
        if isinstance(getattr(self, "source", None), DatasetTasks):
            self.source.close()
