"""The package root is light: ``import voxbench.data`` (and the recipes, the evaluation) works in an interpreter
without gymnasium or torch, and the environments register on ``import voxbench.envs``."""

import subprocess
import sys

BLOCK = """
import importlib.abc, sys

class Block(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] in ("gymnasium", "torch"):
            raise ImportError(f"{name} is not installed here")
        return None

sys.meta_path.insert(0, Block())
"""


def _run(code: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", BLOCK + code], capture_output=True, text=True, timeout=300)


def test_the_data_layer_imports_without_gymnasium_or_torch():
    done = _run(
        "import voxbench.data, voxbench.recipes, voxbench.evaluation, voxbench.d2d\n"
        "assert not any(m.split('.')[0] in ('gymnasium', 'torch') for m in sys.modules)\n"
        "print('ok')"
    )
    assert done.returncode == 0 and done.stdout.strip() == "ok", done.stderr


def test_without_gymnasium_the_envs_say_so():
    done = _run("import voxbench.envs")
    assert done.returncode != 0 and "gymnasium is not installed here" in done.stderr


def test_the_environments_register_on_import_of_voxbench_envs():
    done = subprocess.run(
        [
            sys.executable,
            "-c",
            "import gymnasium as gym\n"
            "import voxbench\n"
            "assert 'voxbench/VoxelRegistration-v0' not in gym.registry\n"
            "import voxbench.envs\n"
            "assert {'voxbench/VoxelRegistration-v0', 'voxbench/ScanRegistration-v0'} <= set(gym.registry)\n"
            "print('ok')",
        ],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert done.returncode == 0 and done.stdout.strip() == "ok", done.stderr
