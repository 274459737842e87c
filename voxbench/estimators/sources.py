"""The files an estimator's predictions depend on besides its weights: what the predictions and rows caches key on."""

from __future__ import annotations

import inspect
import sys
import types
from pathlib import Path


def estimator_source_files(est) -> list[Path]:
    """The files an estimator's predictions depend on besides its weights: its folder's ``.py`` and ``.toml``
    files and the voxbench modules its module uses (by name or through what it imports from them)."""
    module = sys.modules.get(type(est).__module__)
    own = Path(inspect.getfile(type(est))).resolve()
    files = {p.resolve() for p in own.parent.iterdir() if p.suffix in (".py", ".toml") and p.is_file()}
    for value in vars(module).values() if module is not None else ():
        used = value if isinstance(value, types.ModuleType) else sys.modules.get(getattr(value, "__module__", ""))
        name = getattr(used, "__name__", "")
        if (name == "voxbench" or name.startswith("voxbench.")) and getattr(used, "__file__", None):
            files.add(Path(used.__file__).resolve())
    return sorted(files)
