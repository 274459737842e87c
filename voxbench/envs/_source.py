"""Where the environments' tasks come from: one split of a dataset on disk, or a recipe simulated live.

Both sources hand out plain ``dict[str, np.ndarray]`` rows with the fields of
:data:`voxbench.data.schema.TASK_FIELDS` (leading dim = rows). A source is picklable:
an open HDF5 handle is dropped on pickling and reopened on first use.

Observation bounds come from the voxel geometry, not from guesses: every point of a task
(keyframe or new scan) lies inside its voxel, and so does ``mean_ref`` (its convex hull
for a spherical voxel), so each coordinate of a voxel-local point, and of any D2D
estimate, is at most the voxel's *extent* (:func:`voxel_extent_m`) in magnitude.
"""

from __future__ import annotations

import difflib
import math
from collections import OrderedDict
from collections.abc import Mapping
from pathlib import Path

import numpy as np
from gymnasium import spaces

from voxbench.data.schema import TASK_FIELDS

#: Rows read per call when a whole column is scanned at start-up.
CHUNK_ROWS = 1 << 16
ALL_TASK_FIELDS = tuple(f.name for f in TASK_FIELDS)

_BOUNDS_CACHE: dict = {}


def voxel_extent_m(bounds_lo: np.ndarray, bounds_hi: np.ndarray, kind: str) -> np.ndarray:
    """Upper bound on the per-coordinate distance between two points of each voxel.

    bounds_lo, bounds_hi: (B, 3) float64, grid coordinates (cartesian x, y, z m; spherical
    range m, azimuth rad, elevation rad). kind: ``"spherical"``, or anything else for an
    axis-aligned box (``"cartesian"``, ``"object-box"``).
    Returns (B,) float64, m: the largest edge of a box; for a spherical voxel
    ``(r1 - r0) + r1 * ((az1 - az0) + (el1 - el0))``, the length of a path (radial segment
    plus two arcs at the outer range) joining any two of its points.
    """
    lo = np.asarray(bounds_lo, dtype=np.float64)
    hi = np.asarray(bounds_hi, dtype=np.float64)
    if kind == "spherical":
        r1 = np.maximum(hi[:, 0], 0.0)
        return (hi[:, 0] - lo[:, 0]) + r1 * ((hi[:, 1] - lo[:, 1]) + (hi[:, 2] - lo[:, 2]))
    return np.max(hi - lo, axis=1)


def voxel_far_range_m(bounds_lo: np.ndarray, bounds_hi: np.ndarray, kind: str) -> np.ndarray:
    """(B,) float64, m: largest distance from the keyframe sensor origin of any point of each voxel."""
    lo = np.asarray(bounds_lo, dtype=np.float64)
    hi = np.asarray(bounds_hi, dtype=np.float64)
    if kind == "spherical":
        return np.maximum(hi[:, 0], 0.0)
    return np.linalg.norm(np.maximum(np.abs(lo), np.abs(hi)), axis=1)


def check_action(env: str, space, action) -> np.ndarray:
    """``action`` as an array of exactly ``space``'s shape, of a dtype the space holds; ValueError naming both if not.

    A ``Box`` takes real numbers (float or integer dtypes; bool and complex are refused), a
    ``MultiBinary`` takes bool, integers or floats (its values are checked by the env). No
    reshaping: a (1, 3) or (3, 1) action for a (3,) space is refused, not flattened.
    """
    a = np.asarray(action)
    kinds = "fiu" if isinstance(space, spaces.Box) else "biuf"
    if a.dtype.kind not in kinds:
        raise ValueError(f"{env}: action has dtype {a.dtype}, expected {space.dtype} (the action space is {space})")
    if a.shape != space.shape:
        raise ValueError(
            f"{env}: action has shape {a.shape}, expected {space.shape} (the action space is {space}); "
            f"it must have {int(np.prod(space.shape))} entries"
        )
    return a


def reset_options(env: str, options, known: tuple[str, ...]) -> dict:
    """``reset``'s ``options`` as a dict ({} for None); ValueError naming a value that is not a mapping, or a key
    not in ``known`` (with the close match and the known keys)."""
    if options is None:
        return {}
    if not isinstance(options, Mapping):
        raise ValueError(f"{env}: reset options must be a dict, got {options!r} ({type(options).__name__})")
    for key in options:
        if key not in known:
            hint = difflib.get_close_matches(str(key), known, n=1)
            raise ValueError(
                f"{env}: unknown reset option {key!r}"
                + (f" (did you mean {hint[0]!r}?)" if hint else "")
                + f"; known: {', '.join(known)}"
            )
    return dict(options)


def integer_argument(env: str, name: str, value) -> int:
    """``value`` as an int; ValueError naming ``name`` unless it is an integer (``1.5``, ``"3"``, ``True`` are refused,
    where ``int()`` would truncate or convert them without a word)."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)):
        raise ValueError(f"{env}: {name} must be an integer, got {value!r} ({type(value).__name__})")
    return int(value)


def index_option(env: str, options: dict, key: str) -> int:
    """``options[key]`` as an int (:func:`integer_argument`)."""
    return integer_argument(env, f"options[{key!r}]", options[key])


def round_up(value_m: float, step_m: float = 0.1, margin: float = 1.01) -> float:
    """The smallest multiple of ``step_m`` at or above ``margin * value_m`` (at least one step)."""
    return max(step_m, round(math.ceil(margin * float(value_m) / step_m) * step_m, 9))


class DatasetTasks:
    """The tasks (and frames) of one split of a voxbench dataset.

    dataset: a dataset id (``voxbench/<name>-v<N>``) or a path, as for :func:`voxbench.data.open_dataset`.
    split: split name (``"train"``, ``"val"``, ``"test"``).
    """

    def __init__(self, dataset: str | Path, split: str):
        self.dataset = str(dataset)
        self.split = str(split)
        self._ds = None
        ds = self._open()
        splits = list(ds.splits)
        if self.split not in splits:
            raise ValueError(f"dataset {self.dataset}: no split {self.split!r}; it has {splits}")
        self.metadata = dict(ds.metadata)
        self.n_tasks = int(len(ds[self.split]))
        if self.n_tasks == 0:
            raise ValueError(f"dataset {self.dataset}: split {self.split!r} has no tasks")
        self.n_points = int(ds[self.split].n_points)
        grid = self.metadata.get("grid") or {}
        self.grid_kind = str(grid.get("kind", "cartesian")) if isinstance(grid, dict) else "cartesian"

    def _open(self):
        if self._ds is None:
            from voxbench.data import open_dataset

            self._ds = open_dataset(self.dataset)
        return self._ds

    def __getstate__(self) -> dict:
        state = self.__dict__.copy()
        state["_ds"] = None
        return state

    def close(self) -> None:
        """Close the dataset file (it reopens on the next read)."""
        if self._ds is not None and hasattr(self._ds, "close"):
            self._ds.close()
        self._ds = None

    def read(self, index, fields=None) -> dict[str, np.ndarray]:
        """Rows ``index`` ((K,) int, any order) of ``fields`` (default: all) -> field -> (K, ...) array."""
        index = np.asarray(index, dtype=np.int64).reshape(-1)
        if index.size and (index.min() < 0 or index.max() >= self.n_tasks):
            raise IndexError(
                f"dataset {self.dataset} split {self.split!r}: task index out of range [0, {self.n_tasks})"
            )
        fields = list(ALL_TASK_FIELDS if fields is None else fields)
        rows = self._open()[self.split].arrays(fields, index)
        return {k: np.asarray(rows[k]) for k in fields}

    def column(self, fields) -> dict[str, np.ndarray]:
        """Whole columns ``fields`` of the split, read in chunks of :data:`CHUNK_ROWS` rows."""
        parts: dict[str, list] = {k: [] for k in fields}
        for start in range(0, self.n_tasks, CHUNK_ROWS):
            rows = self._open()[self.split].arrays(list(fields), slice(start, min(start + CHUNK_ROWS, self.n_tasks)))
            for k in fields:
                parts[k].append(np.asarray(rows[k]))
        return {k: np.concatenate(v) for k, v in parts.items()}

    def frames(self) -> dict[str, np.ndarray]:
        """The split's frames table: field -> (F, ...) array (``FRAME_FIELDS``)."""
        frames = self._open()[self.split].frames()
        if not frames or "T_correction" not in frames:
            raise ValueError(
                f"dataset {self.dataset} split {self.split!r} has no frames table "
                "(object families have none; use voxbench/VoxelRegistration-v0)"
            )
        return {k: np.asarray(v) for k, v in frames.items()}

    def geometry_bounds(self) -> dict[str, float]:
        """Largest voxel extent and far range over the split, m (cached per file and split).

        Returns ``{"extent_m": ..., "range_m": ...}`` from ``bounds_lo`` / ``bounds_hi`` only.
        """
        from voxbench.data import resolve

        path = Path(resolve(self.dataset))
        stat = path.stat()
        key = (str(path.resolve()), stat.st_mtime_ns, stat.st_size, self.split)
        if key in _BOUNDS_CACHE:
            return dict(_BOUNDS_CACHE[key])
        cols = self.column(["bounds_lo", "bounds_hi"])
        out = {
            "extent_m": float(np.max(voxel_extent_m(cols["bounds_lo"], cols["bounds_hi"], self.grid_kind))),
            "range_m": float(np.max(voxel_far_range_m(cols["bounds_lo"], cols["bounds_hi"], self.grid_kind))),
        }
        _BOUNDS_CACHE[key] = dict(out)
        return out


class RecipeTasks:
    """Tasks simulated live from a recipe, one unit at a time (:func:`voxbench.tasks.build_unit`).

    recipe: path to a recipe TOML file. split: split name; its size in the recipe is the
    number of units. The last ``cache_units`` units built are kept in memory.
    """

    def __init__(self, recipe: str | Path, split: str, cache_units: int = 4):
        from voxbench.recipes import load_recipe

        self.recipe_path = str(recipe)
        self.recipe = load_recipe(recipe)
        self.split = str(split)
        sizes = self.recipe.split_sizes
        if self.split not in sizes:
            raise ValueError(
                f"recipe {self.recipe_path}: split {self.split!r} has no units; non-empty splits: {list(sizes)}"
            )
        self.n_units = int(sizes[self.split])
        self.n_points = int(self.recipe.dataset.points_per_voxel)
        self.cache_units = int(cache_units)
        self._cache: OrderedDict = OrderedDict()

    def __getstate__(self) -> dict:
        state = self.__dict__.copy()
        state["_cache"] = OrderedDict()
        return state

    def unit(self, unit_index: int) -> dict[str, np.ndarray]:
        """The tasks of unit ``unit_index``: field -> (B, ...) array; B may be 0 (all dropped)."""
        if unit_index not in self._cache:
            from voxbench.tasks import build_unit

            self._cache[unit_index] = build_unit(self.recipe, self.split, int(unit_index)).tasks
            while len(self._cache) > self.cache_units:
                self._cache.popitem(last=False)
        return self._cache[unit_index]

    def point_bound_m(self) -> float:
        """Per-coordinate bound on voxel-local points implied by the recipe, m (see the env docs).

        Object families: the voxel is a box around both clouds; an object fits the unit
        sphere scaled by at most ``max(scale_min + scale_range)`` per axis, and the new cloud
        is displaced by the motion, bounded here at 6 sigma. Scene family: a cartesian cell
        (``edge_m``), or a spherical voxel (``fid`` azimuth bins, ``fid // 3`` elevation
        bins) out to the sensor's ``max_range_m`` plus ``pad_m``.
        """
        r = self.recipe
        if r.dataset.family != "scene":
            o, m = r.objects, r.motion
            size = 2.0 * max(a + b for a, b in zip(o.scale_min, o.scale_range))
            if r.dataset.family == "modelnet-uniform":
                sigma = max(m.translation_sigma_m)
            else:
                sigma = (max(m.velocity_sigma_mps) + max(m.sensor_velocity_sigma_mps)) * m.dt_s
            return round_up(size + 6.0 * sigma + 0.1)
        g = r.grid
        if g.kind == "cartesian":
            return round_up(g.edge_m)
        from voxbench.tasks import recipe_sensor

        max_range = float(recipe_sensor(r).max_range_m) + g.pad_m
        d_az = 2.0 * np.pi / g.fid
        d_el = np.deg2rad(g.elevation_max_deg - g.elevation_min_deg) / max(1, g.fid // 3)
        return round_up(max_range * (1.0 + d_az + d_el))
