"""A network's translations on a split, computed once and kept between leaderboard runs.

The PointNet's test and val translations are most of Table I's time (half a million residential
test tasks). :func:`cached_translations` keeps them as an ``.npy`` under
``$VOXBENCH_CACHE_DIR/predictions`` (default ``~/.voxbench/cache/predictions``; an empty variable
turns every cache off), keyed by everything they depend on (:func:`prediction_key`): the weights
file's bytes, the source of the estimator's folder and of the voxbench modules it uses, the
versions of voxbench, numpy and torch, and the content hash and name of the split scored. An
unchanged row is read back bit for bit; anything changed is a new key, computed again.
"""

from __future__ import annotations

import hashlib
import sys
from pathlib import Path

import numpy as np

from voxbench.estimators.sources import estimator_source_files as _source_files
from voxbench.scenes.mesh_cache import cache_root, store_atomically

_FORMAT = b"voxbench predictions 1\0"


def predictions_dir() -> Path | None:
    """The predictions cache folder, or None when ``$VOXBENCH_CACHE_DIR`` is set to an empty string."""
    root = cache_root()
    return None if root is None else root / "predictions"


def prediction_key(est, split_name: str, content_hash: str) -> str | None:
    """The cache key of ``est``'s translations on split ``split_name`` of the dataset file whose content hash is
    ``content_hash``; None (not cached) for an estimator without a trained weights file (``weights_path``)."""
    weights = getattr(est, "weights_path", None)
    if weights is None or not getattr(est, "trained", False) or not Path(weights).is_file():
        return None
    import voxbench

    h = hashlib.sha256(_FORMAT)
    h.update(Path(weights).read_bytes())
    for path in _source_files(est):
        h.update(f"\0{path.name}\0".encode() + path.read_bytes())
    torch = sys.modules.get("torch")
    versions = (voxbench.__version__, np.__version__, getattr(torch, "__version__", ""))
    h.update("\0".join((*versions, type(est).__qualname__, split_name, content_hash)).encode())
    return h.hexdigest()[:32]


def cached_translations(est, split, *, split_name: str, content_hash: str, progress: bool = False) -> np.ndarray:
    """(B, 3) float64: ``predict_split(est, split).translation``, read from the cache when it holds this key, else
    computed and stored (an entry that cannot be read is computed again; a folder that cannot be written is
    warned about once and skipped)."""
    from voxbench.estimators import predict_split

    folder = predictions_dir()
    key = None if folder is None else prediction_key(est, split_name, content_hash)
    where = None if key is None else folder / f"{key}.npy"
    if where is not None:
        try:
            x = np.load(where, allow_pickle=False)
            if x.dtype == np.float64 and x.shape == (len(split), 3):
                return x
        except (OSError, EOFError, ValueError):  # EOFError: an empty (truncated) entry
            pass  # not cached yet, or an unreadable entry
    x = np.ascontiguousarray(predict_split(est, split, progress=progress).translation, dtype=np.float64)
    if where is not None:
        store_atomically(where, lambda tmp: np.save(tmp, x), what="predictions cache")
    return x
