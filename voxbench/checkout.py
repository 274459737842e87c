"""Where the checkout is: the folder holding ``generators/`` and ``baselines/`` that the leaderboard, the estimator
loader and the sweeps read (one owner; nothing here imports the rest of voxbench)."""

from __future__ import annotations

from pathlib import Path

#: The folders a checkout holds, relative to its root.
GENERATORS_DIR, BASELINES_DIR, LEADERBOARD_DIR = "generators", "baselines", "leaderboard"


def is_checkout(folder: Path) -> bool:
    """Whether ``folder`` holds a checkout's ``generators/`` and ``baselines/``."""
    return (folder / GENERATORS_DIR).is_dir() and (folder / BASELINES_DIR).is_dir()


def package_checkout() -> Path:
    """The folder above the imported ``voxbench`` package (the repository, for an editable install)."""
    return Path(__file__).resolve().parents[1]


def checkout_root(start: str | Path | None = None) -> Path:
    """The voxbench checkout to read and write: the nearest folder at or above ``start`` (default: the current
    directory) holding ``generators/`` and ``baselines/``.

    When none does, the folder above the imported package if it holds them (an editable install run from
    elsewhere); else ``start`` itself, resolved, so that an installed voxbench run from a checkout reads that
    checkout. Returns an absolute path.
    """
    here = Path(start if start is not None else Path.cwd()).resolve()
    for folder in (here, *here.parents):
        if is_checkout(folder):
            return folder
    source = package_checkout()
    return source if is_checkout(source) else here
