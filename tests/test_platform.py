"""The same recipe gives the same dataset under other numeric code paths of this machine.

numpy picks SIMD loops by the CPU at run time and OpenBLAS picks its kernels by the CPU, so a
dataset that used either would differ on another machine. ``voxbench.exact`` keeps both out of
what defines a dataset; these tests generate ``-mini`` recipes in fresh processes under three
configurations of this machine, which select other code paths the way another CPU would:

- the default (numpy's AVX2/AVX-512 loops where the CPU has them, OpenBLAS's kernel for the CPU);
- numpy without its X86_V3 (AVX2, FMA) and X86_V4 (AVX-512) dispatch: its baseline SSE loops;
- OpenBLAS's Prescott (SSE3) kernels instead of the CPU's, and two BLAS threads.

- Embree's SSE2 and its AVX kernels instead of the CPU's widest (AVX2 or AVX-512), through its device
  configuration ``max_isa`` (``tests/_embree_isa.py``): other BVH widths, traversal orders and float32 rounding,
  which report another of two coincident faces, another side of an edge, or a graze as a miss. The ray caster
  decides every hit again in float64 by one rule (``voxbench.kernels.hit_choice``).

Some also cast rays on 1 and 3 threads instead of one per core. Under numpy's and OpenBLAS's switches each recipe must
give the recorded content hash of ``tests/recorded/`` where this CPU is of the recorded kind; under Embree's other
kernels, and on a CPU of another kind, what ``tests/test_hashes.py`` promises for another CPU (a few rays that the
hit rule leaves undecided: ``forest-mini`` 3 of 6,513 tasks, ``modelnet40-lidar-mini`` 1 of 350 under SSE2).
"""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from tests.test_hashes import check_against_record

ROOT = Path(__file__).resolve().parents[1]
RECIPES = ("modelnet40-uniform-mini", "modelnet40-lidar-mini", "forest-mini", "residential-mini")
CONFIGURATIONS = {
    "default": {},
    "numpy-baseline-simd": {"NPY_DISABLE_CPU_FEATURES": "X86_V3 X86_V4", "VOXBENCH_RAY_THREADS": "1"},
    "openblas-prescott": {"OPENBLAS_CORETYPE": "Prescott", "OPENBLAS_NUM_THREADS": "2", "VOXBENCH_RAY_THREADS": "3"},
    "embree-sse2": {"VOXBENCH_TEST_EMBREE_ISA": "sse2", "VOXBENCH_RAY_THREADS": "1"},
    "embree-avx": {"VOXBENCH_TEST_EMBREE_ISA": "avx"},
}
# the configurations that stand for another CPU's Embree: the promise for another CPU kind, not the bits
OTHER_CPU = {"embree-sse2", "embree-avx"}
_SCRIPT = """
import json, os, sys
from pathlib import Path
from voxbench.generate import generate
from voxbench.recipes import load_recipe
isa = os.environ.get("VOXBENCH_TEST_EMBREE_ISA")
if isa:
    from tests._embree_isa import use_embree_isa
    use_embree_isa(isa)
out = {}
for name in sys.argv[2:]:
    # one process: an Embree device configured here is not made again in worker processes
    s = generate(load_recipe(Path(sys.argv[1]) / f"{name}.toml"), Path.cwd() / f"{name}.h5", progress=False, workers=1)
    out[name] = s.content_hash
print(json.dumps(out))
"""


@pytest.mark.parametrize("configuration", sorted(CONFIGURATIONS))
def test_mini_recipes_give_the_recorded_hashes_under_other_numeric_code_paths(configuration, tmp_path):
    env = {**os.environ, **CONFIGURATIONS[configuration], "PYTHONPATH": str(ROOT)}
    for name in ("NPY_DISABLE_CPU_FEATURES", "OPENBLAS_CORETYPE", "VOXBENCH_RAY_THREADS", "VOXBENCH_TEST_EMBREE_ISA"):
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
        # the hash too, on the recorded CPU kind, unless the configuration stands for another CPU
        check_against_record(name, tmp_path / f"{name}.h5", hashes[name], exact=configuration not in OTHER_CPU)
