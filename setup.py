"""The build step pyproject.toml cannot say: a wheel carries the recipes and the baselines.

``generators/`` and ``baselines/`` (their code, configs, weights and cards) stay at the top of the repository, where
the design puts them; a built wheel gets a copy of both under ``voxbench/_shipped/``, which
``voxbench.checkout.checkout_root`` reads when voxbench runs outside a checkout. One distribution rather than a
``voxbench-baselines`` of its own: the weights (18 MB) are trained on the recipes of the same commit and are only
valid with them, so they are versioned, installed and upgraded together.
"""

import shutil
from pathlib import Path

from setuptools import setup
from setuptools.command.build_py import build_py

SHIPPED = ("generators", "baselines")
IGNORED = shutil.ignore_patterns("__pycache__", "*.pyc", ".*")


class BuildWithShipped(build_py):
    """build_py, then the shipped folders copied into the built package."""

    def run(self):
        super().run()
        here = Path(__file__).resolve().parent
        for name in SHIPPED:
            target = Path(self.build_lib) / "voxbench" / "_shipped" / name
            shutil.rmtree(target, ignore_errors=True)
            shutil.copytree(here / name, target, ignore=IGNORED)


setup(cmdclass={"build_py": BuildWithShipped})
