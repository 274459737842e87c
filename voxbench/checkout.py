"""Where voxbench reads its recipes and baselines from, and where its outputs go (one owner; nothing here imports
the rest of voxbench).

Reading: ``generators/`` and ``baselines/`` come from a checkout (the current folder or one above it, or the one an
editable install was made from), else from the copy an installed wheel carries (``voxbench/_shipped/``, made by
``setup.py`` at build time). Writing: the leaderboard's and the submissions' default folders are under the current
folder, never under site-packages or a checkout found above it (``--out`` names another).
"""

from __future__ import annotations

from pathlib import Path

#: The folders a checkout holds, relative to its root.
GENERATORS_DIR, BASELINES_DIR, LEADERBOARD_DIR = "generators", "baselines", "leaderboard"
#: Where a wheel carries its copy of ``generators/`` and ``baselines/``, relative to the ``voxbench`` package.
SHIPPED_DIR = "_shipped"


def is_checkout(folder: Path) -> bool:
    """Whether ``folder`` holds a checkout's ``generators/`` and ``baselines/``."""
    return (folder / GENERATORS_DIR).is_dir() and (folder / BASELINES_DIR).is_dir()


def package_checkout() -> Path:
    """The folder above the imported ``voxbench`` package (the repository, for an editable install)."""
    return Path(__file__).resolve().parents[1]


def shipped_root() -> Path:
    """``voxbench/_shipped``: the recipes and baselines an installed wheel carries (it need not exist)."""
    return Path(__file__).resolve().parent / SHIPPED_DIR


def checkout_root(start: str | Path | None = None) -> Path:
    """Where ``generators/`` and ``baselines/`` are read from: the nearest folder at or above ``start`` (default: the
    current directory) holding both; else the folder above the imported package if it holds them (an editable
    install run from elsewhere); else the wheel's shipped copy (:func:`shipped_root`) if it holds them; else
    ``start`` itself, resolved. Returns an absolute path. Outputs do not go here: see :func:`output_root`.
    """
    here = Path(start if start is not None else Path.cwd()).resolve()
    for folder in (here, *here.parents):
        if is_checkout(folder):
            return folder
    for source in (package_checkout(), shipped_root()):
        if is_checkout(source):
            return source
    return here


def output_root(start: str | Path | None = None) -> Path:
    """Where default outputs go (``leaderboard/``, its ``quick/`` and ``submissions/``): ``start``, default the current
    folder, resolved; never site-packages, never a checkout above it."""
    return Path(start if start is not None else Path.cwd()).resolve()


def recipe_path(name_or_path: str | Path) -> Path:
    """A recipe file: ``name_or_path`` itself when it exists or looks like a path (``.toml``, a ``/``); else the
    recipe of that name in :func:`checkout_root`'s ``generators/`` (``forest-mini`` -> ``generators/forest-mini.toml``),
    so that an installed voxbench finds the recipes it ships. ``FileNotFoundError`` lists the known names."""
    path = Path(name_or_path)
    if path.exists() or path.suffix == ".toml" or len(path.parts) > 1:
        return path
    folder = checkout_root() / GENERATORS_DIR
    found = folder / f"{path.name}.toml"
    if found.is_file():
        return found
    known = sorted(p.stem for p in folder.glob("*.toml")) if folder.is_dir() else []
    raise FileNotFoundError(
        f"recipe {str(name_or_path)!r}: no such file, and no recipe of that name in {folder}"
        + (f" (known: {', '.join(known)})" if known else "")
    )
