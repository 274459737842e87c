"""Every README block marked ``<!-- runnable -->`` runs, in order, on -mini data made here: a stale dataset id, a
renamed flag or a removed function fails CI.

A marker may name the -mini recipes a block needs (``<!-- runnable: needs modelnet40-uniform-mini -->``): they are
generated first. Bash blocks run line by line (comments stripped) in a folder holding a link to ``generators/``,
with ``VOXBENCH_DATA_DIR`` set to a fresh data folder; Python blocks run in a fresh process there.
"""

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
MARKED = re.compile(r"<!-- runnable(?:: needs ([\w\s,-]+))? -->\n```(bash|python)\n(.*?)```", re.S)


def runnable_blocks(text: str) -> list[tuple[str, list[str], str]]:
    """(language, needed -mini recipes, code) of each marked block, in the order they appear."""
    return [
        (lang, [n for n in re.split(r"[\s,]+", (needs or "").strip()) if n], code)
        for needs, lang, code in MARKED.findall(text)
    ]


def test_the_readme_marks_its_runnable_blocks():
    blocks = runnable_blocks((ROOT / "README.md").read_text())
    assert [lang for lang, _, _ in blocks] == ["bash", "python", "bash", "python"]


@pytest.fixture(scope="module")
def workdir(tmp_path_factory):
    folder = tmp_path_factory.mktemp("readme")
    (folder / "generators").symlink_to(ROOT / "generators")
    env = {**os.environ, "VOXBENCH_DATA_DIR": str(folder / "data"), "PYTHONPATH": str(ROOT)}
    return folder, env


def _run(args, folder, env, what):
    done = subprocess.run(args, cwd=folder, env=env, capture_output=True, text=True, timeout=900)
    assert done.returncode == 0, f"README {what} failed:\n{done.stdout[-2000:]}\n{done.stderr[-3000:]}"
    return done.stdout


def test_every_runnable_readme_block_runs(workdir):
    folder, env = workdir
    voxbench = [sys.executable, "-m", "voxbench.cli"]
    for lang, needs, code in runnable_blocks((ROOT / "README.md").read_text()):
        for name in needs:
            _run([*voxbench, "generate", f"generators/{name}.toml", "-q"], folder, env, f"set-up of {name}")
        if lang == "python":
            _run([sys.executable, "-c", code], folder, env, f"python block {code.splitlines()[0]!r}")
            continue
        for line in code.splitlines():
            command = line.split("#", 1)[0].strip()
            if not command:
                continue
            assert command.startswith("voxbench "), f"a runnable bash line runs voxbench: {line!r}"
            _run([*voxbench, *command.split()[1:]], folder, env, f"line {command!r}")
