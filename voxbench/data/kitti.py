"""The KITTI odometry layout, read and written: what every odometry tool (KISS-ICP, evo, LIO pipelines) reads.

A folder in the layout holds, per sequence ``NN`` (two digits)::

    sequences/NN/velodyne/%06d.bin    float32 x y z intensity per point (16 bytes), sensor frame, m
    sequences/NN/times.txt            one scan reference time a line, s
    sequences/NN/calib.txt            P0: .. P3: (3x4 camera projections), Tr: (3x4 velodyne -> camera 0)
    sequences/NN/labels/%06d.label    optional, SemanticKITTI: uint32 per point, semantic | instance << 16
    poses/NN.txt                      12 numbers a line: row-major 3x4 pose of camera 0 in the world

Frames. KITTI's ground-truth poses are camera-0 poses, ``P_k = T_world_cam0(k)`` (world = camera 0
of scan 0); a velodyne scan is in the velodyne frame. With ``Tr = T_cam0_velo`` from ``calib.txt``
the velodyne pose is ``T_world_velo(k) = Tr^-1 P_k Tr`` (in the velodyne frame of scan 0), which
is what KISS-ICP's KITTI loader computes; the relative pose of scan ``j`` in scan ``k``'s frame is
``T_world_velo(k)^-1 T_world_velo(j)``. voxbench writes an identity ``Tr`` (its sensor is the
velodyne and there is no camera), so its poses are the sensor poses and ``P_k`` and
``T_world_velo(k)`` coincide; ``P0``..``P3`` are placeholders (``[I | 0]``).

Readers: :func:`read_scan`, :func:`read_poses`, :func:`read_calib`, :func:`read_times`,
:func:`read_labels`, and :func:`open_sequence` (a :class:`KittiSequence`); the label spaces
(:class:`LabelSpace`: SemanticKITTI's, voxbench's). Every error is a :class:`KittiFormatError`
naming the file and, where it is one line, the line. Writers of the files: :func:`write_scan`,
:func:`pose_text`, :func:`calib_text`. The export of a recipe's split into the layout is
:func:`voxbench.kitti.export_kitti` (above the task builder; this module is the file format only).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np

from voxbench.data.classes import FOLIAGE_CLASS_IDS, SEMANTIC_CLASSES
from voxbench.data.files import NotARegularFile, regular_file

#: Bytes of one point in a velodyne .bin: float32 x, y, z, intensity.
POINT_BYTES = 16
#: Largest |R R^T - I| entry of a pose read as rigid (KITTI's poses carry 7 significant digits).
RIGID_ATOL = 1e-4
#: Largest |translation| entry of a pose or of ``Tr``, m (KITTI's drives span a few km).
MAX_TRANSLATION_M = 1e6
VOXBENCH_JSON = "voxbench.json"
#: SemanticKITTI's raw label ids and names (semantic-kitti.yaml); moving classes are 252 and above.
SEMANTIC_KITTI_LABELS: dict[int, str] = {
    0: "unlabeled",
    1: "outlier",
    10: "car",
    11: "bicycle",
    13: "bus",
    15: "motorcycle",
    16: "on-rails",
    18: "truck",
    20: "other-vehicle",
    30: "person",
    31: "bicyclist",
    32: "motorcyclist",
    40: "road",
    44: "parking",
    48: "sidewalk",
    49: "other-ground",
    50: "building",
    51: "fence",
    52: "other-structure",
    60: "lane-marking",
    70: "vegetation",
    71: "trunk",
    72: "terrain",
    80: "pole",
    81: "traffic-sign",
    99: "other-object",
    252: "moving-car",
    253: "moving-bicyclist",
    254: "moving-person",
    255: "moving-motorcyclist",
    256: "moving-on-rails",
    257: "moving-bus",
    258: "moving-truck",
    259: "moving-other-vehicle",
}
SEMANTIC_KITTI_FOLIAGE = (70,)  # vegetation: crowns, bushes, hedges
SEMANTIC_KITTI_MOVING_MIN = 252


class KittiFormatError(ValueError):
    """A file that is not in the KITTI odometry layout; the message names the file and the line."""


def sequence_id(sequence) -> str:
    """A sequence id as KITTI names its folders: ``7``, ``"7"`` or ``"07"`` -> ``"07"``."""
    text = str(sequence)
    if not text.isdigit() or int(text) > 99:
        raise KittiFormatError(f"sequence id {sequence!r}: expected an integer 0-99 or a string like '07'")
    return f"{int(text):02d}"


# --------------------------------------------------------------------------------------
# reading
# --------------------------------------------------------------------------------------


def _regular(path: Path, what: str) -> Path:
    """``path`` when it is a regular file (:func:`~voxbench.data.files.regular_file`), else
    :class:`KittiFormatError` naming it: missing, a folder, a FIFO or a device."""
    try:
        return regular_file(path, what)
    except (FileNotFoundError, NotARegularFile) as e:
        raise KittiFormatError(str(e)) from None


def _check_scan_file(path: Path) -> None:
    """A velodyne ``.bin``: a regular file of a whole, non-zero number of 16-byte points."""
    size = _regular(path, "velodyne scan").stat().st_size
    if size == 0:
        raise KittiFormatError(f"{path}: 0 bytes: an empty velodyne scan (no points)")
    if size % POINT_BYTES:
        raise KittiFormatError(
            f"{path}: {size} bytes is not a multiple of {POINT_BYTES} (float32 x y z intensity "
            f"per point): the file is truncated or not a velodyne scan"
        )


def read_scan(path) -> np.ndarray:
    """One velodyne scan -> (P, 4) float32 ``x y z intensity`` (sensor frame, m).

    Raises :class:`KittiFormatError` for a file that is not regular, empty, or not a multiple of 16
    bytes, and for a point whose x, y or z is not finite (naming the first and how many).
    """
    path = Path(path)
    _check_scan_file(path)
    scan = np.fromfile(path, dtype="<f4").reshape(-1, 4)
    bad = np.flatnonzero(~np.isfinite(scan[:, :3]).all(axis=1))
    if len(bad):
        raise KittiFormatError(
            f"{path}: point {bad[0]} is {scan[bad[0], :3].tolist()}: {len(bad)} of its {len(scan)} points "
            "have a non-finite x, y or z"
        )
    return scan


def _number_lines(path: Path, width: int, what: str, kind: str) -> np.ndarray:
    """The lines of a text file of numbers -> (K, width) float64, each finite; errors name the file (a ``kind``
    file) and line (1-based)."""
    lines = _regular(path, kind).read_text().splitlines()
    while lines and not lines[-1].strip():  # a trailing newline or blank last line
        lines.pop()
    rows = []
    for i, line in enumerate(lines, start=1):
        tokens = line.split()
        if len(tokens) != width:
            raise KittiFormatError(f"{path}, line {i}: {len(tokens)} numbers, expected {width} ({what})")
        try:
            rows.append([float(t) for t in tokens])
        except ValueError:
            bad = next(t for t in tokens if not _is_float(t))
            raise KittiFormatError(f"{path}, line {i}: {bad!r} is not a number ({what})") from None
        if not np.isfinite(rows[-1]).all():
            bad = next(t for t in tokens if not np.isfinite(float(t)))
            raise KittiFormatError(f"{path}, line {i}: {bad!r} is not a finite number ({what})")
    return np.array(rows, dtype=np.float64).reshape(len(rows), width)


def _is_float(token: str) -> bool:
    try:
        float(token)
    except ValueError:
        return False
    return True


def _rigid_error(R: np.ndarray) -> np.ndarray:
    """(K, 3, 3) rotation blocks -> (K,) largest |R R^T - I| entry (inf where det(R) <= 0)."""
    err = np.abs(R @ np.swapaxes(R, 1, 2) - np.eye(3)).max(axis=(1, 2))
    return np.where(np.linalg.det(R) > 0, err, np.inf)


def _as_poses(rows: np.ndarray) -> np.ndarray:
    """(K, 12) row-major 3x4 -> (K, 4, 4) float64."""
    poses = np.tile(np.eye(4), (len(rows), 1, 1))
    poses[:, :3, :] = rows.reshape(-1, 3, 4)
    return poses


def read_poses(path, n_scans: int | None = None) -> np.ndarray:
    """A KITTI poses file -> (K, 4, 4) float64 poses, one a line (row-major 3x4, as KITTI writes camera 0's).

    n_scans: the number of scans of the sequence; a file with another number of lines is an error.
    Raises :class:`KittiFormatError` naming the line with the wrong count of numbers, a word that is
    not a number, or a pose that is not rigid (rotation block not orthonormal to ``RIGID_ATOL``).
    """
    path = Path(path)
    poses = _as_poses(_number_lines(path, 12, "a pose is 12 numbers, row-major 3x4", "poses file"))
    err = _rigid_error(poses[:, :3, :3])
    bad = np.flatnonzero(~(err <= RIGID_ATOL))
    if len(bad):
        raise KittiFormatError(
            f"{path}, line {bad[0] + 1}: not a rigid pose: its rotation block is not orthonormal "
            f"with determinant +1 (|R R^T - I| up to {err[bad[0]]:.3g}, tolerance {RIGID_ATOL:g})"
        )
    far = np.flatnonzero(np.abs(poses[:, :3, 3]).max(axis=1) > MAX_TRANSLATION_M)
    if len(far):
        raise KittiFormatError(
            f"{path}, line {far[0] + 1}: translation {poses[far[0], :3, 3].tolist()} m is beyond "
            f"±{MAX_TRANSLATION_M:g} m"
        )
    if n_scans is not None and len(poses) != n_scans:
        raise KittiFormatError(
            f"{path}: {len(poses)} poses (lines), but the sequence has {n_scans} scans: one pose a scan"
        )
    return poses


def read_times(path, n_scans: int | None = None) -> np.ndarray:
    """A ``times.txt`` -> (K,) float64 scan reference times, s, strictly increasing; with ``n_scans``, one a scan."""
    path = Path(path)
    times = _number_lines(path, 1, "one time a line, s", "times file")[:, 0]
    back = np.flatnonzero(np.diff(times) <= 0)
    if len(back):
        raise KittiFormatError(
            f"{path}, line {back[0] + 2}: time {float(times[back[0] + 1])!r} s is not after the previous line's "
            f"{float(times[back[0]])!r} s (scan times increase)"
        )
    if n_scans is not None and len(times) != n_scans:
        raise KittiFormatError(f"{path}: {len(times)} times (lines), but the sequence has {n_scans} scans")
    return times


def read_calib(path) -> dict[str, np.ndarray]:
    """A ``calib.txt`` -> ``{"P0": (3, 4), ..., "Tr": (4, 4) T_cam0_velo}`` float64.

    Lines are ``KEY: 12 numbers``, all finite; ``Tr`` (velodyne to camera 0) is required and must be rigid,
    its translation within ``MAX_TRANSLATION_M``. Raises :class:`KittiFormatError` naming the file and line.
    """
    path = Path(path)
    if not path.exists():
        raise KittiFormatError(
            f"{path}: missing (KITTI's calib.txt, with the line 'Tr: <12 numbers>', the velodyne-to-camera-0 transform)"
        )
    lines = _regular(path, "calib file").read_text().splitlines()
    out = {}
    for i, line in enumerate(lines, start=1):
        if not line.strip():
            continue
        key, sep, rest = line.partition(":")
        tokens = rest.split()
        if not sep or len(tokens) != 12:
            raise KittiFormatError(f"{path}, line {i}: expected 'KEY: <12 numbers>', got {line[:60]!r}")
        try:
            values = np.array([float(t) for t in tokens]).reshape(3, 4)
        except ValueError:
            raise KittiFormatError(f"{path}, line {i}: a value of {key.strip()} is not a number") from None
        if not np.isfinite(values).all():
            raise KittiFormatError(
                f"{path}, line {i}: a value of {key.strip()} is not finite: {values.ravel().tolist()}"
            )
        out[key.strip()] = _as_poses(values.reshape(1, 12))[0] if key.strip() == "Tr" else values
        if key.strip() == "Tr" and not _rigid_error(out["Tr"][None, :3, :3])[0] <= RIGID_ATOL:
            raise KittiFormatError(f"{path}, line {i}: Tr is not a rigid transform")
        if key.strip() == "Tr" and np.abs(values[:, 3]).max() > MAX_TRANSLATION_M:
            raise KittiFormatError(f"{path}, line {i}: Tr's translation is beyond ±{MAX_TRANSLATION_M:g} m")
    if "Tr" not in out:
        raise KittiFormatError(f"{path}: no 'Tr:' line (the velodyne-to-camera-0 transform the poses need)")
    return out


def read_labels(path, n_points: int) -> np.ndarray:
    """A SemanticKITTI ``.label`` -> (P,) uint32 (semantic id in the low 16 bits, instance in the high)."""
    path = Path(path)
    size = _regular(path, "label file").stat().st_size
    if size != 4 * n_points:
        raise KittiFormatError(
            f"{path}: {size} bytes, expected {4 * n_points} (one uint32 per point of its {n_points}-point scan)"
        )
    return np.fromfile(path, dtype="<u4")


@dataclass
class LabelSpace:
    """How a folder's ``labels/`` are read: class names, the compact class of each raw semantic id,
    and which returns are on foliage or moving.

    names: class names, index = ``class_id``. compact: (65536,) int64, raw semantic id -> class
    index (0 for an unknown id). foliage: raw semantic ids on foliage. moving: ``"semantic"`` (raw
    ids >= ``moving_min`` are moving, SemanticKITTI) or ``"instance"`` (a non-zero instance is a
    moving actor, voxbench's export).
    """

    name: str
    names: tuple
    compact: np.ndarray
    foliage: tuple
    moving: str
    moving_min: int = SEMANTIC_KITTI_MOVING_MIN

    def classes(self, labels: np.ndarray) -> np.ndarray:
        """(P,) uint32 labels -> (P,) int64 class index."""
        return self.compact[labels & 0xFFFF]

    def foliage_mask(self, labels: np.ndarray) -> np.ndarray:
        """(P,) uint32 labels -> (P,) bool, the returns on foliage."""
        return np.isin(labels & 0xFFFF, self.foliage)

    def moving_mask(self, labels: np.ndarray) -> np.ndarray:
        """(P,) uint32 labels -> (P,) bool, the returns on moving objects."""
        return (labels >> 16) > 0 if self.moving == "instance" else (labels & 0xFFFF) >= self.moving_min


def semantic_kitti_space() -> LabelSpace:
    """SemanticKITTI's label space (its raw ids, compacted in id order)."""
    ids = sorted(SEMANTIC_KITTI_LABELS)
    compact = np.zeros(1 << 16, dtype=np.int64)
    compact[ids] = np.arange(len(ids))
    return LabelSpace(
        "semantic-kitti", tuple(SEMANTIC_KITTI_LABELS[i] for i in ids), compact, SEMANTIC_KITTI_FOLIAGE, "semantic"
    )


def voxbench_space() -> LabelSpace:
    """voxbench's own label space (:data:`voxbench.data.classes.SEMANTIC_CLASSES`; instance = moving actor + 1)."""
    compact = np.zeros(1 << 16, dtype=np.int64)
    compact[: len(SEMANTIC_CLASSES)] = np.arange(len(SEMANTIC_CLASSES))
    return LabelSpace("voxbench", tuple(SEMANTIC_CLASSES), compact, tuple(sorted(FOLIAGE_CLASS_IDS)), "instance")


def label_space(root) -> LabelSpace:
    """The label space of a folder: voxbench's when its ``voxbench.json`` says so, else SemanticKITTI's."""
    meta = Path(root) / VOXBENCH_JSON
    if meta.is_file() and json.loads(meta.read_text()).get("labels", {}).get("space") == "voxbench":
        return voxbench_space()
    return semantic_kitti_space()


@dataclass
class KittiSequence:
    """One sequence of a folder in the KITTI odometry layout.

    root: the folder holding ``sequences/``; sequence: its id (``"07"``); scan_paths: its K
    velodyne files in order; Tr: (4, 4) ``T_cam0_velo`` from ``calib.txt``; poses: (K, 4, 4)
    ``T_world_velo`` (``Tr^-1 P_k Tr``, world = the velodyne frame of scan 0 for KITTI's own poses),
    or None when ``poses/NN.txt`` is missing (``missing_poses`` says why); times: (K,) s or None;
    label_paths: K ``.label`` files or None; timestamp_paths: K ``.npy`` firing-time files or None.
    """

    root: Path
    sequence: str
    scan_paths: list
    Tr: np.ndarray
    poses: np.ndarray | None
    times: np.ndarray | None
    label_paths: list | None = None
    timestamp_paths: list | None = None
    missing_poses: str = ""

    def __len__(self) -> int:
        return len(self.scan_paths)

    def scan(self, k: int) -> np.ndarray:
        """Scan ``k`` -> (P, 4) float32 ``x y z intensity``, velodyne frame."""
        return read_scan(self.scan_paths[k])

    def points(self, k: int) -> np.ndarray:
        """Scan ``k``'s points -> (P, 3) float64, velodyne frame, m (the float32 values, widened)."""
        return self.scan(k)[:, :3].astype(np.float64)

    def labels(self, k: int, n_points: int) -> np.ndarray | None:
        """Scan ``k``'s labels (P,) uint32, or None without ``labels/``."""
        return None if self.label_paths is None else read_labels(self.label_paths[k], n_points)

    def need_poses(self) -> np.ndarray:
        """The poses, or :class:`KittiFormatError` saying why there are none (tasks need them for ``t_true``)."""
        if self.poses is None:
            raise KittiFormatError(self.missing_poses)
        return self.poses


def _numbered(folder: Path, suffix: str) -> list[Path]:
    """The ``%06d<suffix>`` files of a folder, checked to be numbered 0, 1, 2, ... in order."""
    paths = sorted(folder.glob(f"*{suffix}"))
    names = [p.name for p in paths]
    want = [f"{k:06d}{suffix}" for k in range(len(paths))]
    if names != want:
        first = next(i for i, (a, b) in enumerate(zip(names, want)) if a != b)
        raise KittiFormatError(
            f"{folder / names[first]}: expected {want[first]} (scans are numbered %06d from 0 without gaps)"
        )
    return paths


def open_sequence(root, sequence) -> KittiSequence:
    """Open sequence ``sequence`` of the KITTI-layout folder ``root`` (poses read as velodyne poses).

    Raises :class:`KittiFormatError` naming what is wrong: no ``sequences/`` folder, no such
    sequence (the present ones listed), no velodyne scans, a scan file that is empty, truncated or not
    a regular file (a FIFO, a device), a missing ``calib.txt``, or a bad line of ``calib.txt``,
    ``times.txt`` or the poses file (any of them not a regular file). A missing poses file is not raised here
    (``poses`` is None and :meth:`KittiSequence.need_poses` raises): KITTI's sequences 11-21 have none.
    """
    root = Path(root)
    seq = sequence_id(sequence)
    seqs = root / "sequences"
    if not seqs.is_dir():
        raise KittiFormatError(
            f"{root}: no sequences/ folder: not a KITTI odometry layout "
            "(sequences/NN/velodyne/%06d.bin, sequences/NN/calib.txt, poses/NN.txt)"
        )
    folder = seqs / seq
    if not folder.is_dir():
        present = sorted(p.name for p in seqs.iterdir() if p.is_dir())
        raise KittiFormatError(f"{folder}: no sequence {seq} in {seqs}; present: {', '.join(present) or 'none'}")
    scans = _numbered(folder / "velodyne", ".bin")
    if not scans:
        raise KittiFormatError(f"{folder / 'velodyne'}: no .bin scans")
    for path in scans:
        _check_scan_file(path)
    Tr = read_calib(folder / "calib.txt")["Tr"]
    times = read_times(folder / "times.txt", len(scans)) if (folder / "times.txt").exists() else None
    pose_path = root / "poses" / f"{seq}.txt"
    poses, missing = None, ""
    if pose_path.exists():
        cam = read_poses(pose_path, len(scans))
        poses = np.linalg.inv(Tr) @ cam @ Tr  # camera-0 poses -> velodyne poses
    else:
        missing = (
            f"{pose_path}: missing, so the tasks of sequence {seq} cannot be labelled (t_true needs ground-"
            "truth poses)"
            + (
                "; KITTI's sequences 11-21 are its test set, published without poses: use 00-10"
                if 11 <= int(seq) <= 21
                else ""
            )
        )
    labels = folder / "labels"
    label_paths = _numbered(labels, ".label") if labels.is_dir() else None
    if label_paths is not None and len(label_paths) != len(scans):
        raise KittiFormatError(f"{labels}: {len(label_paths)} .label files for {len(scans)} scans")
    stamps = folder / "timestamps"
    stamp_paths = _numbered(stamps, ".npy") if stamps.is_dir() else None
    return KittiSequence(root, seq, scans, Tr, poses, times, label_paths, stamp_paths, missing)


@lru_cache(maxsize=8)
def _cached_sequence(root: str, seq: str, mtime: float) -> KittiSequence:
    return open_sequence(root, seq)


def cached_sequence(root, sequence) -> KittiSequence:
    """:func:`open_sequence`, cached per process (re-read when the sequence folder changes)."""
    folder = Path(root) / "sequences" / sequence_id(sequence)
    mtime = folder.stat().st_mtime if folder.is_dir() else -1.0
    return _cached_sequence(str(root), sequence_id(sequence), mtime)


# --------------------------------------------------------------------------------------
# writing
# --------------------------------------------------------------------------------------


def write_scan(path, points: np.ndarray, intensity: np.ndarray) -> None:
    """Write (P, 3) points (m) and (P,) intensity as a velodyne ``.bin`` (float32 little endian)."""
    np.column_stack([points, intensity]).astype("<f4").tofile(path)


def pose_text(poses: np.ndarray) -> str:
    """(K, 4, 4) poses -> the text of a KITTI poses file (12 numbers a line, exact float64 round trip)."""
    rows = np.asarray(poses, dtype=np.float64)[:, :3, :].reshape(len(poses), 12)
    return "".join(" ".join(f"{v:.17e}" for v in row) + "\n" for row in rows)


def calib_text() -> str:
    """voxbench's ``calib.txt``: placeholder projections ``[I | 0]`` (no camera) and an identity ``Tr``."""
    eye = " ".join(f"{v:.12e}" for v in np.eye(3, 4).ravel())
    return "".join(f"{key}: {eye}\n" for key in ("P0", "P1", "P2", "P3", "Tr"))
