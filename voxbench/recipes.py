"""Dataset recipes: the TOML files in ``generators/``, parsed and validated before any work.

A recipe is data, not code: it names a task family, the scene or object source, the
sensor, the motion and perturbation distributions, the voxel grid and the split sizes.
Every field has a default, a unit in its name and a valid range; a misspelt or
out-of-range field fails at load time with a message that names it.
"""

from __future__ import annotations

import dataclasses
import difflib
import re
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar

from voxbench.data.files import read_bytes
from voxbench.families import FAMILIES, family

COMPENSATIONS = ("none", "ego", "constant-velocity")  # scene.compensation, see SceneSection
_NAME_RE = re.compile(r"^[a-z0-9][a-z0-9_\-]*$")
MAX_SPLIT_UNITS = 10_000_000  # units per split (object tasks or scan pairs): 100x the largest recipe here
MAX_SHARD_UNITS = 100_000  # units per shard (a shard is built in memory)
MAX_RECIPE_BYTES = 1 << 20  # a recipe is a few kB; a larger file is refused before it is read


class RecipeError(ValueError):
    """A recipe that cannot be used; the message names the file and the field."""


@dataclass(frozen=True)
class Range:
    """The unit and the valid range of a numeric recipe field (each element of a list field):
    ``[low, high]``, either end open (``(low, ...``, ``..., high)``) when ``open_low`` / ``open_high``."""

    unit: str
    low: float
    high: float
    open_low: bool = False
    open_high: bool = False

    def holds(self, v: float) -> bool:
        """Whether ``v`` lies in the range (NaN never does)."""
        above = v > self.low if self.open_low else v >= self.low
        below = v < self.high if self.open_high else v <= self.high
        return above and below

    def __str__(self) -> str:
        show = lambda v: f"{v:,}" if isinstance(v, int) else f"{v:g}"  # noqa: E731
        unit = f" {self.unit}" if self.unit else ""
        return (
            f"{'(' if self.open_low else '['}{show(self.low)}, {show(self.high)}{')' if self.open_high else ']'}{unit}"
        )


M, MPS, S, DEG = "m", "m/s", "s", "degrees"


@dataclass(frozen=True)
class DatasetSection:
    """[dataset]: identity and global settings."""

    name: str = ""
    version: int = 0
    family: str = "modelnet-uniform"
    seed: int = 0
    points_per_voxel: int = 100
    bias_threshold_m: float = 0.05
    description: str = ""

    ranges: ClassVar[dict] = {
        "version": Range("", 0, 1_000_000),
        "seed": Range("", 0, 2**63 - 1),
        "points_per_voxel": Range("", 4, 4096),
        "bias_threshold_m": Range(M, 0.0, 10.0, open_low=True, open_high=True),
    }


@dataclass(frozen=True)
class SplitsSection:
    """[splits]: units per split (an object task, or one scan pair) and units per shard."""

    train: int = 0
    val: int = 0
    test: int = 0
    shard_size: int = 64

    ranges: ClassVar[dict] = {
        "train": Range("units", 0, MAX_SPLIT_UNITS),
        "val": Range("units", 0, MAX_SPLIT_UNITS),
        "test": Range("units", 0, MAX_SPLIT_UNITS),
        "shard_size": Range("", 1, MAX_SHARD_UNITS),
    }


@dataclass(frozen=True)
class ObjectsSection:
    """[objects]: where objects come from and how they are scaled and posed.

    scale = scale_min + scale_range * r, r ~ U(0, 1) per axis (the paper: [0.3+2r, 0.3+2r, 1+5r]).
    With a ModelNet40 folder as the source, voxbench's train and val splits take disjoint sets of
    ModelNet's ``train/`` meshes (a share ``modelnet_val_fraction`` of each class held out for val)
    and its test split takes ModelNet's ``test/`` meshes.
    """

    source: str = "procedural"  # "procedural" or a path to a ModelNet40 root folder
    classes: tuple = ()  # empty: all classes of the source
    modelnet_val_fraction: float = 0.1  # share of each class's ModelNet train/ meshes held out for val, (0, 0.5]
    scale_min: tuple = (0.3, 0.3, 1.0)
    scale_range: tuple = (2.0, 2.0, 5.0)
    random_yaw: bool = True
    random_tilt_deg: float = 0.0  # standard deviation of the roll and pitch

    ranges: ClassVar[dict] = {
        "modelnet_val_fraction": Range("", 0.0, 0.5, open_low=True),
        "scale_min": Range(M, 0.0, 100.0, open_low=True),
        "scale_range": Range(M, 0.0, 100.0),
        "random_tilt_deg": Range(DEG, 0.0, 90.0),
    }

    # Fields that were removed: a recipe that still sets one is told what replaced it.
    replaced_fields: ClassVar[dict] = {
        "modelnet_split": "was removed: voxbench's train and val splits now come from ModelNet40's train/ "
        "meshes (disjoint; set the share held out for val with modelnet_val_fraction, "
        "default 0.1) and its test split from test/; delete this line",
    }


@dataclass(frozen=True)
class MotionSection:
    """[motion]: the object's displacement between the two scans (object families).

    Uniform family: translation ~ N(0, diag(translation_sigma_m^2)).
    LIDAR family: velocity ~ N(0, diag(velocity_sigma_mps^2)) held for dt_s
    (the paper's generator: [10, 10, 0.3] m/s over 0.1 s).
    """

    translation_sigma_m: tuple = (0.3, 0.3, 0.3)
    velocity_sigma_mps: tuple = (10.0, 10.0, 0.3)
    dt_s: float = 0.1
    sensor_moves: bool = False
    sensor_velocity_sigma_mps: tuple = (0.0, 0.0, 0.0)
    min_distance_m: float = 3.5
    max_distance_m: float = 12.0
    surface_noise_m: float = 0.0

    ranges: ClassVar[dict] = {
        "translation_sigma_m": Range(M, 0.0, 10.0),
        "velocity_sigma_mps": Range(MPS, 0.0, 100.0),
        "dt_s": Range(S, 0.0, 10.0, open_low=True),
        "sensor_velocity_sigma_mps": Range(MPS, 0.0, 100.0),
        "min_distance_m": Range(M, 0.0, 1000.0, open_low=True),
        "max_distance_m": Range(M, 0.0, 1000.0, open_low=True),
        "surface_noise_m": Range(M, 0.0, 1.0),
    }


@dataclass(frozen=True)
class SceneSection:
    """[scene]: the synthetic environment and the drive through it (scene family).

    compensation: how each sweep is motion compensated into the sensor frame at the start of its
    sweep (``Scan.t0``, the scan's reference time) before it is voxelised (see ``voxbench.tasks``):
    ``"none"`` the raw sweep as the sensor reports it, ``"ego"`` each return moved by the sensor's
    true motion (KITTI odometry's processing; moving actors stay smeared), ``"constant-velocity"``
    deskewed by the true motion between the previous scan and this one, held as a constant twist
    over the sweep (KISS-ICP's model: it carries the error of a changing speed or yaw rate).
    """

    generator: str = "forest"
    params: dict = field(default_factory=dict)
    speed_mps: tuple = (11.0, 22.0)  # (min, max) of a smooth random profile; equal values: constant
    frames_per_sequence: int = 20  # scan pairs per sequence
    frame_stride: int = 1  # scans between keyframe and new scan
    scan_rate_hz: float = 10.0
    start_s: float = 1.0  # time of the first scan, s; constant-velocity needs one scan interval before it
    compensation: str = "ego"  # one of COMPENSATIONS

    ranges: ClassVar[dict] = {
        "speed_mps": Range(MPS, 0.0, 60.0),
        "frames_per_sequence": Range("", 1, MAX_SPLIT_UNITS),
        "frame_stride": Range("", 1, 1000),
        "scan_rate_hz": Range("Hz", 0.0, 100.0, open_low=True),
        "start_s": Range(S, 0.0, 3600.0),
    }


@dataclass(frozen=True)
class SourceSection:
    """[source]: a folder in the KITTI odometry layout the ``kitti`` family cuts its tasks from.

    path: the folder holding ``sequences/NN/`` (and ``poses/NN.txt``); sequences: the test split's
    sequence ids (``[0, 2]`` or ``["00", "02"]``), train_sequences / val_sequences those of the
    other splits. Unit ``i`` of a split is the pair (scan ``k``, scan ``k + frame_stride``) of the
    split's sequence ``i // frames_per_sequence``, ``k = i % frames_per_sequence``, as the scene
    family numbers its pairs (see :mod:`voxbench.kitti`).
    """

    path: str = ""
    sequences: tuple = ()
    train_sequences: tuple = ()
    val_sequences: tuple = ()
    frames_per_sequence: int = 20  # scan pairs per sequence
    frame_stride: int = 1  # scans between keyframe and new scan

    ranges: ClassVar[dict] = {
        "frames_per_sequence": Range("", 1, MAX_SPLIT_UNITS),
        "frame_stride": Range("", 1, 1000),
    }


@dataclass(frozen=True)
class SensorSection:
    """[sensor]: a preset of :mod:`voxbench.sim.sensors` and overrides of its fields."""

    preset: str = "paper-matlab"
    overrides: dict = field(default_factory=dict)


@dataclass(frozen=True)
class PerturbationSection:
    """[perturbation]: the initial estimates of a scan pair (scene family), both applied in the new
    sensor's frame (``T_init = T_keyframe_new @ T_perturbation``).

    translation_sigma_m, rotation_sigma_deg: the scan-level initial estimate ``T_init``, where a
    scan solve starts (stored in the frames table as ``T_perturbation``).
    residual_translation_sigma_m, residual_rotation_sigma_deg: the residual error of a converged
    solve, the placement the per-voxel tasks are binned at (the voxel filter runs near convergence,
    from ICET's iteration 7): ~2 cm across and along, 1 cm up, 0.02 degrees of roll and pitch and
    0.05 of yaw (2.6 cm at 30 m), the size of a D2D solve's converged error on these scenes
    (0.2-1 cm re-binned, 1-8 cm with biased voxels), well under the 5 cm bias threshold.
    placement_scale: [min, max] of a factor drawn per scan pair, log-uniform over the range, that
    multiplies both residual sigmas: the tasks' placements then span a solver's iterates, from its
    start to convergence (the scene recipes: residual = the scan-level sigmas, scale 0.05-1, so
    1-20 cm across). Equal values: that factor for every pair, nothing drawn. The pair's
    horizontal placement sigma (the factor times ``residual_translation_sigma_m[0]``) is the
    frames table's ``placement_sigma_m``.
    """

    translation_sigma_m: tuple = (0.2, 0.2, 0.05)
    rotation_sigma_deg: tuple = (0.2, 0.2, 1.0)  # roll, pitch, yaw
    residual_translation_sigma_m: tuple = (0.02, 0.02, 0.01)
    residual_rotation_sigma_deg: tuple = (0.02, 0.02, 0.05)  # roll, pitch, yaw
    placement_scale: tuple = (1.0, 1.0)  # (min, max), log-uniform per pair; equal values: constant

    ranges: ClassVar[dict] = {
        "translation_sigma_m": Range(M, 0.0, 10.0),
        "rotation_sigma_deg": Range(DEG, 0.0, 10.0),
        "residual_translation_sigma_m": Range(M, 0.0, 10.0),
        "residual_rotation_sigma_deg": Range(DEG, 0.0, 10.0),
        "placement_scale": Range("", 0.0, 100.0, open_low=True),
    }


@dataclass(frozen=True)
class GridSection:
    """[grid]: how the keyframe is cut into voxels (scene family)."""

    kind: str = "spherical"
    edge_m: float = 2.0  # cartesian
    fid: int = 50  # spherical: azimuth bins; fid // 3 elevation bins
    elevation_min_deg: float = -25.0
    elevation_max_deg: float = 3.0
    min_range_m: float = 3.0
    gap_m: float = 0.5
    pad_m: float = 0.5
    min_points: int = 50  # a voxel needs this many points in each scan

    ranges: ClassVar[dict] = {
        "edge_m": Range(M, 0.0, 100.0, open_low=True),
        "fid": Range("", 3, 3600),
        "elevation_min_deg": Range(DEG, -90.0, 90.0),
        "elevation_max_deg": Range(DEG, -90.0, 90.0),
        "min_range_m": Range(M, 0.0, 1000.0),
        "gap_m": Range(M, 0.0, 100.0),
        "pad_m": Range(M, 0.0, 100.0),
        "min_points": Range("", 3, 1_000_000),
    }


@dataclass(frozen=True)
class Recipe:
    """A validated recipe. ``text`` is the TOML exactly as read (it goes into the metadata)."""

    dataset: DatasetSection
    splits: SplitsSection
    objects: ObjectsSection
    motion: MotionSection
    scene: SceneSection
    sensor: SensorSection
    perturbation: PerturbationSection
    grid: GridSection
    source: SourceSection = field(default_factory=SourceSection)
    text: str = ""
    path: str = ""

    @property
    def dataset_id(self) -> str:
        """``voxbench/<name>-v<version>``."""
        return f"voxbench/{self.dataset.name}-v{self.dataset.version}"

    @property
    def split_sizes(self) -> dict[str, int]:
        """Units per split, only the non-empty splits, in a fixed order."""
        sizes = {"train": self.splits.train, "val": self.splits.val, "test": self.splits.test}
        return {k: v for k, v in sizes.items() if v > 0}

    def as_dict(self, used_only: bool = False) -> dict[str, Any]:
        """Every field with its resolved value (defaults included), JSON-serialisable.

        used_only: only the sections the recipe's family reads (its record's ``sections``,
        :mod:`voxbench.families`), as the
        dataset metadata records them: a default added to another family's section does not
        change what this dataset is, so it must not change its content hash.
        """
        known = FAMILIES.get(self.dataset.family)
        used = known.sections if used_only and known is not None else None
        out = {}
        for f in dataclasses.fields(self):
            if f.name in ("text", "path") or (used is not None and f.name not in used):
                continue
            out[f.name] = dataclasses.asdict(getattr(self, f.name))
        return out


_SECTIONS = {
    "dataset": DatasetSection,
    "splits": SplitsSection,
    "objects": ObjectsSection,
    "motion": MotionSection,
    "scene": SceneSection,
    "sensor": SensorSection,
    "perturbation": PerturbationSection,
    "grid": GridSection,
    "source": SourceSection,
}


def _fail(where: str, msg: str) -> None:
    raise RecipeError(f"{where}: {msg}")


def _coerce(where: str, key: str, default: Any, value: Any) -> Any:
    """Check ``value`` against the type of the field's default and convert it."""
    name = f"{where}.{key}"
    if isinstance(default, bool):
        if not isinstance(value, bool):
            _fail(name, f"expected true or false, got {value!r}")
        return value
    if isinstance(default, int):
        if isinstance(value, bool) or not isinstance(value, int):
            _fail(name, f"expected an integer, got {value!r}")
        return value
    if isinstance(default, float):
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            _fail(name, f"expected a number, got {value!r}")
        return float(value)
    if isinstance(default, str):
        if not isinstance(value, str):
            _fail(name, f"expected a string, got {value!r}")
        return value
    if isinstance(default, tuple):
        if not isinstance(value, (list, tuple)):
            _fail(name, f"expected a list, got {value!r}")
        if default and len(value) != len(default):
            _fail(name, f"expected {len(default)} values, got {len(value)}")
        if default and isinstance(default[0], (int, float)):
            if not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value):
                _fail(name, f"expected numbers, got {value!r}")
            return tuple(float(v) for v in value)
        return tuple(value)
    if isinstance(default, dict):
        if not isinstance(value, dict):
            _fail(name, f"expected a table, got {value!r}")
        return dict(value)
    return value


def _build_section(where: str, cls, table: dict) -> Any:
    defaults = cls()
    names = [f.name for f in dataclasses.fields(cls)]
    kwargs = {}
    for key, value in table.items():
        if key in getattr(cls, "replaced_fields", {}):
            _fail(f"{where}.{key}", cls.replaced_fields[key])
        if key not in names:
            hint = difflib.get_close_matches(key, names, n=1)
            _fail(
                f"{where}.{key}",
                "unknown field" + (f" (did you mean {hint[0]!r}?)" if hint else f"; known: {', '.join(names)}"),
            )
        kwargs[key] = _coerce(where, key, getattr(defaults, key), value)
    return cls(**kwargs)


def _is_numeric(default: Any) -> bool:
    """Whether a field with this default holds a number or a list of numbers (one with a declared :class:`Range`)."""
    is_num = lambda v: isinstance(v, (int, float)) and not isinstance(v, bool)  # noqa: E731
    return bool(default) and all(is_num(v) for v in default) if isinstance(default, tuple) else is_num(default)


def _check_declared_ranges(r: Recipe, where: str) -> None:
    """Every numeric field of every section (each element of a list) against its section's declared ``ranges``."""
    for name in _SECTIONS:
        section = getattr(r, name)
        for f in dataclasses.fields(section):
            if not _is_numeric(f.default):
                continue
            value, valid = getattr(section, f.name), type(section).ranges[f.name]
            if not all(valid.holds(v) for v in (value if isinstance(value, tuple) else (value,))):
                shown = list(value) if isinstance(value, tuple) else value
                _fail(f"{where}: {name}.{f.name}", f"must be in {valid}, got {shown}")


def _check_ranges(r: Recipe, where: str) -> None:
    """The declared ranges, then what no single range says: names, choices and the order of pairs of fields."""

    def need(cond: bool, fld: str, msg: str) -> None:
        if not cond:
            _fail(f"{where}: {fld}", msg)

    s = r.splits
    for name in ("train", "val", "test"):
        need(
            getattr(s, name) <= MAX_SPLIT_UNITS,
            f"splits.{name}",
            f"must be at most {MAX_SPLIT_UNITS:,} units (an object task or a scan pair each), got {getattr(s, name):,}",
        )
    _check_declared_ranges(r, where)
    d = r.dataset
    need(
        bool(_NAME_RE.match(d.name)), "dataset.name", f"must be lower-case letters, digits, '-' or '_', got {d.name!r}"
    )
    need(d.family in FAMILIES, "dataset.family", f"must be one of {tuple(FAMILIES)}, got {d.family!r}")
    need(s.train + s.val + s.test > 0, "splits", "all splits are empty")
    names = r.objects.classes
    need(all(isinstance(c, str) and c for c in names), "objects.classes", f"must be class names, got {list(names)}")
    twice = sorted({c for c in names if names.count(c) > 1})
    need(not twice, "objects.classes", f"names {', '.join(map(repr, twice))} more than once, got {list(names)}")
    m = r.motion
    need(
        m.min_distance_m < m.max_distance_m,
        "motion.min_distance_m",
        f"must be below motion.max_distance_m ({m.max_distance_m:g} m), got {m.min_distance_m:g}",
    )
    sc = r.scene
    from voxbench.scenes.registry import SCENE_FAMILIES

    need(
        sc.generator in SCENE_FAMILIES,
        "scene.generator",
        f"must be one of {tuple(SCENE_FAMILIES)}, got {sc.generator!r}",
    )
    need(
        sc.speed_mps[0] <= sc.speed_mps[1],
        "scene.speed_mps",
        f"must be [min, max] with min <= max, got {list(sc.speed_mps)}",
    )
    p = r.perturbation
    need(
        p.placement_scale[0] <= p.placement_scale[1],
        "perturbation.placement_scale",
        f"must be [min, max] with min <= max, got {list(p.placement_scale)}",
    )
    need(
        sc.compensation in COMPENSATIONS,
        "scene.compensation",
        f"must be one of {COMPENSATIONS}, got {sc.compensation!r}",
    )
    need(
        sc.compensation != "constant-velocity" or sc.start_s >= 1.0 / sc.scan_rate_hz,
        "scene.start_s",
        f"must be >= one scan interval (1 / scene.scan_rate_hz = {1.0 / sc.scan_rate_hz:g} s) with constant-velocity "
        f"compensation, which takes the motion from the scan before, got {sc.start_s}",
    )
    g = r.grid
    need(g.kind in ("spherical", "cartesian"), "grid.kind", f"must be 'spherical' or 'cartesian', got {g.kind!r}")
    need(
        g.elevation_min_deg < g.elevation_max_deg,
        "grid.elevation_min_deg",
        f"must be below grid.elevation_max_deg ({g.elevation_max_deg:g} degrees), got {g.elevation_min_deg:g}",
    )
    if "source" in family(d.family).sections:
        _check_source(r, where)


def _check_source(r: Recipe, where: str) -> None:
    """The [source] section of a ``kitti``-family recipe (the folder itself is read when the tasks are built)."""
    src = r.source
    if not src.path:
        _fail(
            f"{where}: source.path", "a kitti-family recipe needs the folder holding sequences/ (KITTI odometry layout)"
        )
    for split, key in (("test", "sequences"), ("train", "train_sequences"), ("val", "val_sequences")):
        seqs = getattr(src, key)
        for s in seqs:
            if isinstance(s, bool) or not (
                isinstance(s, int) and 0 <= s <= 99 or isinstance(s, str) and s.isdigit() and len(s) <= 2
            ):
                _fail(f"{where}: source.{key}", f'sequence ids are integers 0-99 or strings like "07", got {s!r}')
        n = getattr(r.splits, split)
        if n > len(seqs) * src.frames_per_sequence:
            _fail(
                f"{where}: splits.{split}",
                f"{n} pairs, but source.{key} has {len(seqs)} sequences of "
                f"source.frames_per_sequence = {src.frames_per_sequence} pairs",
            )


def _check_scene_value(name: str, default: Any, spec, value: Any) -> None:
    """A ``[scene] params`` value against its default's type and its declared range; RecipeError naming it."""
    unit = "" if spec.unit in ("1", "count") else f" {spec.unit}"
    is_int = lambda v: isinstance(v, int) and not isinstance(v, bool)  # noqa: E731
    is_num = lambda v: isinstance(v, (int, float)) and not isinstance(v, bool)  # noqa: E731
    if isinstance(default, tuple):
        element = is_int if all(is_int(v) for v in default) else is_num
        kind = "integers" if element is is_int else "numbers"
        if not isinstance(value, (list, tuple)) or len(value) != 2 or not all(element(v) for v in value):
            _fail(name, f"expected [min, max], two {kind}{unit}, got {value!r}")
        if not value[0] <= value[1]:
            _fail(name, f"expected [min, max] with min <= max, got {list(value)}")
        values = value
    else:
        element = is_int if is_int(default) else is_num
        if not element(value):
            _fail(name, f"expected {'an integer' if element is is_int else 'a number'}{unit}, got {value!r}")
        values = (value,)
    for v in values:
        if not (spec.low <= v <= spec.high) or v != v:
            _fail(name, f"must be in [{spec.low:g}, {spec.high:g}]{unit}, got {value!r}")


def _check_scene_params(recipe: Recipe, path: str) -> None:
    from voxbench.scenes.registry import scene_params

    params = scene_params(recipe.scene.generator)
    known = list(params)
    for key, value in recipe.scene.params.items():
        if key not in known:
            hint = difflib.get_close_matches(key, known, n=1)
            _fail(
                f"{path}: scene.params.{key}",
                f"make_{recipe.scene.generator} has no such parameter"
                + (f" (did you mean {hint[0]!r}?)" if hint else f"; known: {', '.join(known)}"),
            )
        _check_scene_value(f"{path}: scene.params.{key}", *params[key], value)


def parse_recipe(text: str, *, path: str = "<recipe>") -> Recipe:
    """Parse and validate recipe TOML text; raises :class:`RecipeError` naming the field."""
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise RecipeError(f"{path}: not valid TOML: {exc}") from None
    unknown = sorted(set(raw) - set(_SECTIONS))
    if unknown:
        hint = difflib.get_close_matches(unknown[0], list(_SECTIONS), n=1)
        _fail(f"{path}: [{unknown[0]}]", "unknown section" + (f" (did you mean [{hint[0]}]?)" if hint else ""))
    sections = {}
    for key, cls in _SECTIONS.items():
        table = raw.get(key, {})
        if not isinstance(table, dict):
            _fail(f"{path}: {key}", "must be a table")
        sections[key] = _build_section(f"{path}: {key}", cls, table)
    recipe = Recipe(**sections, text=text, path=str(path))
    _check_ranges(recipe, path)
    used = family(recipe.dataset.family).sections
    if "scene" in used:
        _check_scene_params(recipe, path)
    if "sensor" in used:
        from voxbench.sim.sensors import LidarModel

        try:
            LidarModel.preset(recipe.sensor.preset, **recipe.sensor.overrides)
        except (KeyError, ValueError, TypeError) as exc:
            _fail(f"{path}: sensor", str(exc))
    return recipe


def load_recipe(path_or_text: str | Path) -> Recipe:
    """Load a recipe from a ``.toml`` file (or from TOML text containing a newline)."""
    if isinstance(path_or_text, str) and "\n" in path_or_text:
        return parse_recipe(path_or_text)
    path = Path(path_or_text)
    try:
        data = read_bytes(path, "recipe file", max_bytes=MAX_RECIPE_BYTES).decode("utf-8")
        text = data.replace("\r\n", "\n").replace("\r", "\n")  # as Path.read_text's universal newlines
    except FileNotFoundError:
        raise RecipeError(f"{path}: recipe file not found") from None
    except UnicodeDecodeError as err:
        raise RecipeError(f"{path}: recipe file is not UTF-8 text ({err.reason} at byte {err.start})") from None
    except ValueError as err:  # a FIFO (reading it would block), a device, a folder, a file too big
        raise RecipeError(str(err)) from None
    return parse_recipe(text, path=str(path))
