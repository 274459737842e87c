"""ModelNet40 loader: a tolerant, strict-where-it-matters OFF reader and a dataset over the official layout.

The official archive unpacks to ``ModelNet40/<class>/{train,test}/<class>_<NNNN>.off``. Nothing is
downloaded here: point :class:`ModelNet40` at an unpacked copy.

:func:`load_off` accepts what the real files contain: the malformed header of many ModelNet files
(``OFF`` fused with the counts, e.g. ``OFF490 518 0``), comments (``#`` to the end of a line),
blank lines, extra per-vertex or per-face values (colours), and polygons with more than three
vertices (triangulated as fans). It refuses, with a :class:`ModelNetError` naming the file and
what is wrong, a missing header, bad counts, truncated data, non-numeric or non-finite values and
vertex indices out of range.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import trimesh

from . import _geometry as g

__all__ = ["ModelNetError", "load_off", "normalize", "ModelNet40", "SPLITS"]

SPLITS: tuple[str, ...] = ("train", "test")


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
        raise ModelNetError(f"{path}: bad counts on line {line_no}: expected 'n_vertices n_faces n_edges', got {' '.join(tokens)!r}")
    try:
        counts = [int(t) for t in tokens[:3]]
    except ValueError:
        raise ModelNetError(f"{path}: bad counts on line {line_no}: {' '.join(tokens)!r} are not integers") from None
    nv, nf = counts[0], counts[1]
    if nv <= 0 or nf <= 0 or min(counts) < 0:
        raise ModelNetError(f"{path}: bad counts on line {line_no}: {nv} vertices and {nf} faces (both must be positive)")
    return nv, nf


def load_off(path) -> trimesh.Trimesh:
    """Read an OFF mesh file.

    path: str or Path of a ``.off`` file.
    Returns a trimesh.Trimesh (not processed: vertices in file order, polygons fan-triangulated in
    file order), vertices (V, 3) float64 in the file's units and frame.
    Raises :class:`ModelNetError` naming the file for any malformed content.
    """
    path = Path(path)
    try:
        text = path.read_bytes().decode("utf-8", errors="replace")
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
            raise ModelNetError(f"{path}: face {k} on line {lines[k][0]} has a non-integer vertex index: {lines[k][1]!r}")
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


def normalize(mesh: trimesh.Trimesh) -> trimesh.Trimesh:
    """Centre the bounding box at the origin and scale the farthest vertex to radius 1 (the unit sphere); z is kept."""
    return g.normalize_to_unit_sphere(mesh)


class ModelNet40:
    """The meshes of one split of an unpacked ModelNet40 (``root/<class>/<split>/*.off``).

    root: the ``ModelNet40`` folder (or a folder that contains one); split: ``"train"`` or ``"test"``;
    classes: the class names to keep (default: every class found).
    ``.classes``: sorted tuple of class names; ``.items``: list of (class name, Path), sorted by class
    then file name; ``.load(i) -> (mesh normalised to the unit sphere, class name)``.
    Raises :class:`ModelNetError` when the root is missing, holds no classes or no ``.off`` files,
    or a requested class is absent.
    """

    def __init__(self, root, split: str = "train", classes=None):
        if split not in SPLITS:
            raise ModelNetError(f"unknown ModelNet40 split {split!r}; known: {', '.join(SPLITS)}")
        root = Path(root).expanduser()
        if not root.is_dir():
            raise ModelNetError(f"ModelNet40 root {root} does not exist or is not a folder")
        if not _class_dirs(root, split) and (root / "ModelNet40").is_dir():
            root = root / "ModelNet40"
        found = _class_dirs(root, split)
        if not found:
            raise ModelNetError(f"ModelNet40 root {root} is empty: expected {root}/<class>/{split}/*.off")
        if classes is not None:
            classes = [classes] if isinstance(classes, str) else list(classes)
            missing = sorted(set(classes) - set(found))
            if missing:
                raise ModelNetError(f"ModelNet40 root {root} has no class {', '.join(missing)} in split {split!r}; available: {', '.join(found)}")
            found = sorted(set(classes))
        self.root = root
        self.split = split
        self.classes: tuple[str, ...] = tuple(found)
        self.items: list[tuple[str, Path]] = [(c, p) for c in self.classes for p in sorted((root / c / split).glob("*.off"))]
        if not self.items:
            raise ModelNetError(f"ModelNet40 root {root}: no .off files in {root}/<class>/{split}/ for classes {', '.join(self.classes)}")

    def __len__(self) -> int:
        return len(self.items)

    def __repr__(self) -> str:
        return f"ModelNet40(root={str(self.root)!r}, split={self.split!r}, {len(self.classes)} classes, {len(self)} meshes)"

    def class_index(self, name: str) -> int:
        """Index of a class name in :attr:`classes`."""
        return self.classes.index(name)

    def load(self, i: int) -> tuple[trimesh.Trimesh, str]:
        """Mesh ``i`` normalised to the unit sphere (bbox centred at the origin, z kept up) and its class name."""
        if not -len(self) <= i < len(self):
            raise IndexError(f"ModelNet40 index {i} out of range for {len(self)} meshes")
        cls, path = self.items[i]
        mesh = load_off(path)
        try:
            return normalize(mesh), cls
        except ValueError as e:
            raise ModelNetError(f"{path}: {e}") from None

    def __getitem__(self, i: int) -> tuple[trimesh.Trimesh, str]:
        return self.load(i)


def _class_dirs(root: Path, split: str) -> list[str]:
    return sorted(d.name for d in root.iterdir() if d.is_dir() and (d / split).is_dir())
