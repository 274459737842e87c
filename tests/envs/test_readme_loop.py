"""The README's environment loop, run verbatim on a small dataset, so that it stays true.

It scores the D2D estimate of the points an estimator sees (``d2d_sampled``) through
voxbench/VoxelRegistration-v0; one seeded pass visits every task once, so its mean error
must equal the dataset's mean ``|err_sampled_compact|``.
"""

import contextlib
import io
import re
from pathlib import Path

import numpy as np
import pytest

from conftest import write_object_dataset

README_LOOP = """\
import gymnasium as gym, numpy as np
import voxbench.envs  # registers voxbench/VoxelRegistration-v0 and voxbench/ScanRegistration-v0

env = gym.make("voxbench/VoxelRegistration-v0", dataset="voxbench/modelnet40-uniform-mini-v2", split="test")
obs, info = env.reset(seed=0)           # the seed fixes the order; one pass visits every task once
errors = []
for _ in range(env.unwrapped.n_tasks):  # one episode = one voxel task = one step
    d2d = obs["points_ref"].mean(axis=0) - obs["points_new"].mean(axis=0)  # D2D of the points shown
    obs, reward, terminated, truncated, info = env.step(np.clip(d2d / env.unwrapped.action_scale, -1, 1))
    errors.append(info["error_m"])      # = -reward = |L U^T (estimate - t_true)|, m
    obs, info = env.reset()
print(f"D2D: mean compact error {np.mean(errors):.4f} m over {len(errors)} tasks")
"""


def test_readme_loop_scores_the_sampled_d2d_error(tmp_path, monkeypatch):
    from voxbench.data import dataset_path, open_dataset

    monkeypatch.setenv("VOXBENCH_DATA_DIR", str(tmp_path))
    path = dataset_path("voxbench/modelnet40-uniform-mini-v2")
    path.parent.mkdir(parents=True, exist_ok=True)
    write_object_dataset(path, name="modelnet40-uniform-mini", n_tasks=12)
    out, scope = io.StringIO(), {}
    with contextlib.redirect_stdout(out):
        exec(compile(README_LOOP, "README.md", "exec"), scope)
    with open_dataset(path) as ds:
        truth = ds["test"].arrays(["err_sampled_compact"])["err_sampled_compact"]
    expected = np.linalg.norm(truth, axis=1)
    assert len(scope["errors"]) == len(expected) == 12
    np.testing.assert_allclose(np.sort(scope["errors"]), np.sort(expected), atol=1e-5)
    assert out.getvalue() == f"D2D: mean compact error {np.mean(scope['errors']):.4f} m over 12 tasks\n"


def test_readme_shows_this_loop():
    readme = Path(__file__).resolve().parents[2] / "README.md"
    text = readme.read_text() if readme.is_file() else ""
    if "VoxelRegistration-v0" not in text:
        pytest.skip("README.md does not show the environment loop yet")
    blocks = re.findall(r"```python\n(.*?)```", text, flags=re.S)
    assert README_LOOP in blocks, "README.md's VoxelRegistration loop differs from tests/envs/test_readme_loop.py"
