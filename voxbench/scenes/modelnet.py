"""ModelNet40 loader: a tolerant, strict-where-it-matters OFF reader and a dataset over the official layout.

The official archive unpacks to ``ModelNet40/<class>/{train,test}/<class>_<NNNN>.off``. Nothing is
downloaded here: point :class:`ModelNet40` at an unpacked copy. :func:`benchmark_splits` gives
voxbench's three splits: ``train`` and ``val`` from ModelNet's ``train/`` meshes (disjoint, a fixed
share of each class held out for ``val`` by :func:`holdout_mask`), ``test`` from ``test/``.

:func:`load_off` accepts what the real files contain: the malformed header of many ModelNet files
(``OFF`` fused with the counts, e.g. ``OFF490 518 0``), comments (``#`` to the end of a line),
blank lines, extra per-vertex or per-face values (colours), and polygons with more than three
vertices (triangulated as fans). It refuses, with a :class:`ModelNetError` naming the file and
what is wrong, a missing header, bad counts, truncated data, non-numeric or non-finite values and
vertex indices out of range.
"""

from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np
import trimesh

from voxbench.data.files import read_bytes

from . import geometry as g
from .mesh_cache import cached_arrays

__all__ = [
    "ModelNetError",
    "load_off",
    "normalize",
    "ModelNet40",
    "SPLITS",
    "BENCHMARK_SPLITS",
    "DEFAULT_VAL_FRACTION",
    "holdout_mask",
    "benchmark_splits",
]

SPLITS: tuple[str, ...] = ("train", "test")  # ModelNet40's own folders
BENCHMARK_SPLITS: dict[str, str] = {"train": "train", "val": "train", "test": "test"}  # voxbench split -> folder
MAX_OFF_BYTES = 1 << 31  # 2 GiB: far above any ModelNet40 mesh; a larger "mesh" is refused before it is read
AREA_EPS = 1e-12  # a face smaller than this share of the mesh's extent squared has no area (collinear vertices)
DEFAULT_VAL_FRACTION = 0.1  # share of each class's train/ meshes held out for voxbench's val split


class ModelNetError(ValueError):
    """A ModelNet40 file or folder that cannot be used; the message names it and says why."""


def _data_lines(text: str) -> list[tuple[int, str]]:
    """(1-based line number, content) of the lines that carry data: comments and blanks removed."""
    out = []
    for number, line in enumerate(text.splitlines(), start=1):
        content = line.split("#", 1)[0].strip()
        if content:
            out.append((number, content))
    return out


def _parse_counts(path: Path, tokens: list[str], line_no: int) -> tuple[int, int]:
    if len(tokens) < 2:
        raise ModelNetError(
            f"{path}: bad counts on line {line_no}: expected 'n_vertices n_faces n_edges', got {' '.join(tokens)!r}"
        )
    try:
        counts = [int(t) for t in tokens[:3]]
    except ValueError:
        raise ModelNetError(f"{path}: bad counts on line {line_no}: {' '.join(tokens)!r} are not integers") from None
    nv, nf = counts[0], counts[1]
    if nv <= 0 or nf <= 0 or min(counts) < 0:
        raise ModelNetError(
            f"{path}: bad counts on line {line_no}: {nv} vertices and {nf} faces (both must be positive)"
        )
    return nv, nf


def load_off(path) -> trimesh.Trimesh:
    """Read an OFF mesh file.

    path: str or Path of a ``.off`` file.
    Returns a trimesh.Trimesh (not processed: vertices in file order, polygons fan-triangulated in
    file order), vertices (V, 3) float64 in the file's units and frame.
    Raises :class:`ModelNetError` naming the file for any malformed content, and for a mesh whose
    every face is degenerate (zero area: nothing to sample or ray cast).
    """
    path = Path(path)
    try:
        text = read_bytes(path, "OFF mesh", max_bytes=MAX_OFF_BYTES).decode("utf-8", errors="replace")
    except (FileNotFoundError, ValueError) as e:  # ValueError: a FIFO (it would block the read), a device, too big
        raise ModelNetError(str(e)) from None
    except OSError as e:
        raise ModelNetError(f"{path}: cannot read: {e.strerror or e}") from None
    lines = _data_lines(text)
    if not lines:
        raise ModelNetError(f"{path}: empty file (no OFF header)")
    first_no, first = lines[0]
    if not first.startswith("OFF"):
        raise ModelNetError(f"{path}: missing OFF header on line {first_no}: starts with {first[:20]!r}")
    rest = first[3:].strip()
    if rest:  # the malformed ModelNet header: "OFF490 518 0"
        nv, nf = _parse_counts(path, rest.split(), first_no)
        body = lines[1:]
    else:
        if len(lines) < 2:
            raise ModelNetError(f"{path}: truncated: no counts line after the OFF header")
        nv, nf = _parse_counts(path, lines[1][1].split(), lines[1][0])
        body = lines[2:]
    if len(body) < nv + nf:
        raise ModelNetError(
            f"{path}: truncated: header announces {nv} vertices and {nf} faces ({nv + nf} lines) "
            f"but only {len(body)} data lines follow"
        )
    vertices = _parse_vertices(path, body[:nv])
    faces = _parse_faces(path, body[nv : nv + nf], nv)
    tri = vertices[faces]
    area = np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    if not area.max() > AREA_EPS * max(1.0, float(np.ptp(vertices, axis=0).max())) ** 2:
        raise ModelNetError(
            f"{path}: every one of its {len(faces)} faces is degenerate (zero area: collinear or "
            "repeated vertices); the mesh has no surface to sample or ray cast"
        )
    return g.mesh(vertices, faces)


def _parse_vertices(path: Path, lines: list[tuple[int, str]]) -> np.ndarray:
    tokens = [content.split() for _, content in lines]
    lens = np.fromiter(map(len, tokens), dtype=np.int64, count=len(tokens))
    short = np.flatnonzero(lens < 3)
    if len(short):
        k = int(short[0])
        raise ModelNetError(f"{path}: vertex {k} (line {lines[k][0]}) has {lens[k]} values, expected 3 coordinates")
    try:
        v = np.array([t[:3] for t in tokens], dtype=np.float64)
    except ValueError:
        k = next(i for i, t in enumerate(tokens) if not _all_float(t[:3]))
        raise ModelNetError(f"{path}: non-numeric vertex {k} on line {lines[k][0]}: {lines[k][1]!r}") from None
    bad = np.flatnonzero(~np.isfinite(v).all(axis=1))
    if len(bad):
        k = int(bad[0])
        raise ModelNetError(f"{path}: non-finite vertex {k} on line {lines[k][0]}: {lines[k][1]!r}")
    return v


def _all_float(tokens: list[str]) -> bool:
    try:
        [float(t) for t in tokens]
        return True
    except ValueError:
        return False


def _parse_faces(path: Path, lines: list[tuple[int, str]], n_vertices: int) -> np.ndarray:
    tokens = [content.split() for _, content in lines]
    lens = np.fromiter(map(len, tokens), dtype=np.int64, count=len(tokens))
    try:
        flat = np.array([t for ts in tokens for t in ts], dtype=np.float64)
    except ValueError:
        k = next(i for i, t in enumerate(tokens) if not _all_float(t))
        raise ModelNetError(f"{path}: non-numeric face {k} on line {lines[k][0]}: {lines[k][1]!r}") from None
    offsets = np.concatenate([[0], np.cumsum(lens)[:-1]])
    n = flat[offsets]
    bad = np.flatnonzero((n != np.round(n)) | (n < 3) | (lens < n + 1))
    if len(bad):
        k = int(bad[0])
        raise ModelNetError(
            f"{path}: bad face {k} on line {lines[k][0]}: {lines[k][1]!r} "
            "(expected a vertex count >= 3 followed by that many vertex indices)"
        )
    n = n.astype(np.int64)
    tris, origin = [], []
    for size in np.unique(n):  # one vectorised pass per polygon size (usually just triangles)
        sel = np.flatnonzero(n == size)
        idx_f = flat[offsets[sel][:, None] + 1 + np.arange(size)]
        if np.any(idx_f != np.round(idx_f)):
            k = int(sel[np.flatnonzero((idx_f != np.round(idx_f)).any(axis=1))[0]])
            raise ModelNetError(
                f"{path}: face {k} on line {lines[k][0]} has a non-integer vertex index: {lines[k][1]!r}"
            )
        poly = idx_f.astype(np.int64)
        out = (poly < 0) | (poly >= n_vertices)
        if out.any():
            row = int(np.flatnonzero(out.any(axis=1))[0])
            k = int(sel[row])
            raise ModelNetError(
                f"{path}: face {k} on line {lines[k][0]} references vertex {int(poly[row][out[row]][0])}, "
                f"out of range for {n_vertices} vertices"
            )
        fan = np.stack([np.repeat(poly[:, :1], size - 2, 1), poly[:, 1:-1], poly[:, 2:]], axis=2)  # (m, size-2, 3)
        tris.append(fan.reshape(-1, 3))
        origin.append(np.repeat(sel, size - 2))
    tris_all, origin_all = np.concatenate(tris), np.concatenate(origin)
    return tris_all[np.argsort(origin_all, kind="stable")]


def _off_arrays(path: Path) -> tuple[np.ndarray, np.ndarray]:
    mesh = load_off(path)
    return np.asarray(mesh.vertices), np.asarray(mesh.faces)


def normalize(mesh: trimesh.Trimesh) -> trimesh.Trimesh:
    """Centre the bounding box at the origin and scale the farthest vertex to radius 1 (the unit sphere); z is kept."""
    return g.normalize_to_unit_sphere(mesh)


class ModelNet40:
    """The meshes of one split of an unpacked ModelNet40 (``root/<class>/<split>/*.off``).

    root: the ``ModelNet40`` folder (or a folder that contains one); split: ``"train"`` or ``"test"``;
    classes: the class names to keep (default: every class folder found, i.e. every sub-folder of
    root holding a ``train/`` or a ``test/`` folder).
    ``.classes``: sorted tuple of class names; ``.items``: list of (class name, Path), sorted by class
    then file name; ``.split``: the split's name (``"val"`` for the held-out part made by
    :func:`benchmark_splits`); ``.folder``: the ModelNet folder its files are in (``"train"``/``"test"``);
    ``.load(i) -> (mesh normalised to the unit sphere, class name)``.
    Raises :class:`ModelNetError` naming the root when it is missing or holds no class folders, when
    a requested class is absent, and naming the classes and the folder when a class has no
    ``<split>/`` folder or no ``.off`` files in it.
    """

    def __init__(self, root, split: str = "train", classes=None):
        if split not in SPLITS:
            raise ModelNetError(f"unknown ModelNet40 split {split!r}; known: {', '.join(SPLITS)}")
        root = Path(root).expanduser()
        if not root.is_dir():
            raise ModelNetError(f"ModelNet40 root {root} does not exist or is not a folder")
        if not _class_dirs(root) and (root / "ModelNet40").is_dir():
            root = root / "ModelNet40"
        found = _class_dirs(root)
        if not found:
            if not any(root.iterdir()):
                raise ModelNetError(f"ModelNet40 root {root} is empty: expected {root}/<class>/{split}/*.off")
            raise ModelNetError(
                f"ModelNet40 root {root} has no class folder (a folder holding train/ or test/): "
                f"expected {root}/<class>/{{train,test}}/*.off"
            )
        if classes is not None:
            classes = [classes] if isinstance(classes, str) else list(classes)
            missing = sorted(set(classes) - set(found))
            if missing:
                raise ModelNetError(
                    f"ModelNet40 root {root} has no class {', '.join(missing)}; available: {', '.join(found)}"
                )
            found = sorted(set(classes))
        lacking = [c for c in found if not (root / c / split).is_dir()]
        if lacking:
            which = "no class folder has" if len(lacking) == len(found) else "class folder(s) without"
            raise ModelNetError(
                f"ModelNet40 root {root}: {which} a {split}/ folder: {', '.join(lacking)} "
                f"(expected {root}/<class>/{split}/*.off)"
            )
        self.root = root
        self.split = split
        self.folder = split
        self.classes: tuple[str, ...] = tuple(found)
        self.items: list[tuple[str, Path]] = [
            (c, p) for c in self.classes for p in sorted((root / c / split).glob("*.off"))
        ]
        empty = sorted(set(self.classes) - {c for c, _ in self.items})
        if empty:
            raise ModelNetError(
                f"ModelNet40 root {root}: no .off files in the {split}/ folder of class(es) {', '.join(empty)} "
                f"(expected {root}/<class>/{split}/*.off)"
            )

    def _subset(self, keep: np.ndarray, split: str) -> ModelNet40:
        """The items where ``keep`` ((len(self),) bool) is True, under the split name ``split``; same classes."""
        out = object.__new__(ModelNet40)
        out.root, out.split, out.folder, out.classes = self.root, split, self.folder, self.classes
        out.items = [item for item, k in zip(self.items, keep) if k]
        return out

    def __len__(self) -> int:
        return len(self.items)

    def __repr__(self) -> str:
        folder = "" if self.folder == self.split else f" (from {self.folder}/)"
        return f"ModelNet40(root={str(self.root)!r}, split={self.split!r}{folder}, {len(self.classes)} classes, {len(self)} meshes)"

    def class_index(self, name: str) -> int:
        """Index of a class name in :attr:`classes`."""
        return self.classes.index(name)

    def load(self, i: int) -> tuple[trimesh.Trimesh, str]:
        """Mesh ``i`` normalised to the unit sphere (bbox centred at the origin, z kept up) and its class name."""
        if not -len(self) <= i < len(self):
            raise IndexError(f"ModelNet40 index {i} out of range for {len(self)} meshes")
        cls, path = self.items[i]
        mesh = g.mesh(*cached_arrays(path, _off_arrays))  # parsed once per machine (mesh_cache)
        try:
            return normalize(mesh), cls
        except ValueError as e:
            raise ModelNetError(f"{path}: {e}") from None

    def __getitem__(self, i: int) -> tuple[trimesh.Trimesh, str]:
        return self.load(i)


def holdout_mask(items, fraction: float) -> np.ndarray:
    """Which items of ModelNet's ``train/`` voxbench holds out for its ``val`` split.

    items: list of (class name, Path), as :attr:`ModelNet40.items`; fraction: in (0, 0.5].
    Returns (len(items),) bool, True = held out. Per class of n items, the ``round(fraction * n)``
    (clipped to [1, n - 1]) items whose key ``"<class>/<file name>"`` has the smallest SHA-256 are
    held out: the partition does not depend on where the root is, on the order of ``items`` or on
    any seed, and adding one file to a class moves at most one other between the two splits.
    Raises :class:`ModelNetError` naming the folder and the class when a class has fewer than 2
    items (train and val would not each get one).
    """
    if not 0 < fraction <= 0.5:
        raise ModelNetError(f"val fraction must be in (0, 0.5], got {fraction}")
    if not items:
        return np.zeros(0, dtype=bool)
    names = sorted({c for c, _ in items})
    cls = np.array([names.index(c) for c, _ in items], dtype=np.int64)
    key = np.array(
        [int.from_bytes(hashlib.sha256(f"{c}/{p.name}".encode()).digest()[:8], "big") for c, p in items],
        dtype=np.uint64,
    )
    count = np.bincount(cls, minlength=len(names))
    few = np.flatnonzero(count < 2)
    if len(few):
        c = names[int(few[0])]
        folder = next(p.parent for k, p in items if k == c)
        raise ModelNetError(
            f"{folder}: class {c!r} has only {count[few[0]]} mesh: voxbench's train and val splits "
            "both take theirs from it and need at least 2"
        )
    order = np.lexsort((key, cls))  # by class, then by hash
    start = np.concatenate([[0], np.cumsum(count)[:-1]])
    rank = np.empty(len(items), dtype=np.int64)
    rank[order] = np.arange(len(items)) - start[cls[order]]
    n_val = np.clip(np.floor(fraction * count + 0.5).astype(np.int64), 1, count - 1)
    return rank < n_val[cls]


def benchmark_splits(root, classes=None, val_fraction: float = DEFAULT_VAL_FRACTION) -> dict[str, ModelNet40]:
    """voxbench's ``train``, ``val`` and ``test`` splits of a ModelNet40 folder, as :class:`ModelNet40` objects.

    ``train`` and ``val`` partition ModelNet's ``train/`` meshes (disjoint, :func:`holdout_mask` with
    ``val_fraction``); ``test`` is ModelNet's ``test/``. All three have the same ``.classes`` (every
    class has at least one mesh in each), so a class index means the same in every split.
    Raises :class:`ModelNetError` naming the root, the classes and the missing folder when a class
    lacks ``train/`` or ``test/`` or its ``.off`` files, and naming the class when it has too few
    ``train/`` meshes for both ``train`` and ``val``.
    """
    train = ModelNet40(root, "train", classes)
    test = ModelNet40(root, "test", classes)
    held = holdout_mask(train.items, val_fraction)
    return {"train": train._subset(~held, "train"), "val": train._subset(held, "val"), "test": test}


def _class_dirs(root: Path) -> list[str]:
    """The class folders of a root: its sub-folders that hold a train/ or a test/ folder."""
    return sorted(d.name for d in root.iterdir() if d.is_dir() and any((d / s).is_dir() for s in SPLITS))
