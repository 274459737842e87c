"""docs/design.md states what the code does: its numbers are the code's constants, every file and function of its
"where is X computed?" table exists, and no module points at a design file outside the repository."""

import re
from pathlib import Path

import numpy as np
import pytest

from voxbench import d2d, evaluation, voxels
from voxbench.scan.settings import DEFAULT_FILTER_ITERATION
from voxbench.data.schema import DEFAULT_POINTS_PER_VOXEL
from voxbench.leaderboard import BOOTSTRAP_SEED, HONEST_NEES
from voxbench.recipes import SceneSection

ROOT = Path(__file__).resolve().parents[1]
DESIGN = (ROOT / "docs" / "design.md").read_text()


def _says(pattern: str) -> re.Match:
    match = re.search(pattern, DESIGN)
    assert match, f"docs/design.md no longer says {pattern!r}"
    return match


def test_the_numbers_it_states_are_the_codes():
    assert float(_says(r"\(strict\), default ([0-9.]+) m")[1]) == d2d.DEFAULT_BIAS_THRESHOLD_M
    assert float(_says(r"`mean ± ([0-9.]+) sqrt\(eigenvalue_k\)")[1]) == voxels.COMPACT_SIGMAS
    assert int(_says(r"after iteration (\d+)")[1]) == DEFAULT_FILTER_ITERATION
    assert int(_says(r"(\d+) points per voxel by default")[1]) == DEFAULT_POINTS_PER_VOXEL
    assert int(_says(r"(\d+) resamples")[1]) == evaluation.DEFAULT_BOOTSTRAP_RESAMPLES
    assert int(_says(r"bootstrap uses seed (\d+)")[1]) == BOOTSTRAP_SEED
    low, high = _says(r"mean\s+NEES lies in (\d+) - (\d+)").groups()
    assert (float(low), float(high)) == HONEST_NEES
    assert _says(r"`(\w+)` by default \(each return")[1] == SceneSection().compensation


def test_the_bias_label_is_the_strict_compact_rule_it_states():
    # one voxel, eigen frame = keyframe frame, the z axis ambiguous: only the x-y error counts
    U, L = np.eye(3), np.array([True, True, False])
    t_true = np.zeros(3)
    cases = {
        (0.05, 0.0, 0.0): False,
        (0.0501, 0.0, 0.0): True,
        (0.03, 0.04, 0.0): False,
        (0.0, 0.0, 9.0): False,
        (0.04, 0.04, 0.0): True,
    }
    for d2d_full, biased in cases.items():
        assert bool(d2d.bias_label(np.array(d2d_full), t_true, U, L)) is biased, d2d_full


TABLE = re.findall(r"^\| (.+?) \| `(voxbench/[\w/]+\.py)` \| `(\w+)` \|$", DESIGN, flags=re.M)


def test_the_table_has_the_questions_the_issue_asks():
    asked = " ".join(q for q, _, _ in TABLE)
    for what in ("bias label", "L (the ICET rule)", "sweep distortion", "content hash", "NEES"):
        assert what in asked


@pytest.mark.parametrize("what, path, name", TABLE)
def test_every_row_of_the_where_table_names_a_real_definition(what, path, name):
    source = (ROOT / path).read_text()
    assert re.search(rf"^(def|class) {name}\b|^{name}\b.*=", source, flags=re.M), f"{what}: no {name} in {path}"


def test_nothing_points_at_a_design_file_outside_the_repository():
    for path in [*(ROOT / "voxbench").rglob("*.py"), *(ROOT / "docs").glob("*.md"), ROOT / "README.md"]:
        assert "DESIGN.md" not in path.read_text(), path
