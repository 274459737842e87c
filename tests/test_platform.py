"""The same recipe gives the same dataset under other numeric code paths of this machine.

numpy picks SIMD loops by the CPU at run time and OpenBLAS picks its kernels by the CPU, so a
dataset that used either would differ on another machine. ``voxbench.exact`` keeps both out of
what defines a dataset; these tests generate ``-mini`` recipes in fresh processes under three
configurations of this machine, which select other code paths the way another CPU would:

- the default (numpy's AVX2/AVX-512 loops where the CPU has them, OpenBLAS's kernel for the CPU);
- numpy without its X86_V3 (AVX2, FMA) and X86_V4 (AVX-512) dispatch: its baseline SSE loops;
- OpenBLAS's Prescott (SSE3) kernels instead of the CPU's, and two BLAS threads.

The last two also cast rays on 1 and 3 threads instead of one per core.

Each must give the content hash recorded in ``tests/test_hashes.py``. Embree picks its kernels by
the CPU too and offers no switch to test another: its hit distances are recomputed from the
triangle in float64 (``RayCaster.hit_distances``), which the scene recipes exercise.
"""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from tests.test_hashes import CONTENT_HASHES

ROOT = Path(__file__).resolve().parents[1]
RECIPES = ("modelnet40-uniform-mini", "modelnet40-lidar-mini", "forest-mini", "residential-mini")
CONFIGURATIONS = {
    "default": {},
    "numpy-baseline-simd": {"NPY_DISABLE_CPU_FEATURES": "X86_V3 X86_V4", "VOXBENCH_RAY_THREADS": "1"},
    "openblas-prescott": {"OPENBLAS_CORETYPE": "Prescott", "OPENBLAS_NUM_THREADS": "2", "VOXBENCH_RAY_THREADS": "3"},
}
_SCRIPT = """
import json, sys
from pathlib import Path
from voxbench.generate import generate
from voxbench.recipes import load_recipe
out = {}
for name in sys.argv[2:]:
    s = generate(load_recipe(Path(sys.argv[1]) / f"{name}.toml"), Path.cwd() / f"{name}.h5", progress=False)
    out[name] = s.content_hash
print(json.dumps(out))
"""


@pytest.mark.parametrize("configuration", sorted(CONFIGURATIONS))
def test_mini_recipes_give_the_recorded_hashes_under_other_numeric_code_paths(configuration, tmp_path):
    env = {**os.environ, **CONFIGURATIONS[configuration], "PYTHONPATH": str(ROOT)}
    for name in ("NPY_DISABLE_CPU_FEATURES", "OPENBLAS_CORETYPE", "VOXBENCH_RAY_THREADS"):
        if name not in CONFIGURATIONS[configuration]:
            env.pop(name, None)  # the default configuration is this machine's own
    done = subprocess.run(
        [sys.executable, "-c", _SCRIPT, str(ROOT / "generators"), *RECIPES],
        cwd=tmp_path,
        env=env,
        capture_output=True,
        text=True,
        timeout=900,
    )
    assert done.returncode == 0, done.stderr[-3000:]
    hashes = json.loads(done.stdout.strip().splitlines()[-1])
    for name in RECIPES:
        assert hashes[name] == CONTENT_HASHES[name], f"{name} under {configuration}: the dataset changed"
