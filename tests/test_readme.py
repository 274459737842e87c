"""The README's set-up commands and its estimator example stay true."""

import re
from pathlib import Path

README = (Path(__file__).resolve().parents[1] / "README.md").read_text()


def test_readme_has_exactly_the_two_setup_commands():
    block = README.split("## Set up", 1)[1].split("```bash", 1)[1].split("```", 1)[0]
    commands = [line for line in block.splitlines() if line.strip() and not line.lstrip().startswith("#")]
    assert commands == ["pip install torch==2.13.0 && pip install -e . && voxbench leaderboard --quick", "bash .ci/run"]


def test_readme_plugin_example_passes_check_estimator():
    code = next(b for b in re.findall(r"```python\n(.*?)```", README, re.S) if "class HalfD2D" in b)
    exec(compile(code, "README.md", "exec"), {})
