"""The committed leaderboard is what this code computes: Table II's rows of a few of its test pairs, regenerated
from the full-size recipes and solved again with the committed validation choices, equal the committed
``leaderboard/scan_table.csv`` (every row but the DNN filter's, whose PointNet the suite does not load here).

A change that is not meant to change the leaderboard (a move, a split, a rename) must leave these equal; one
that is meant to must rebuild the leaderboard. The pairs: each scene's first test pair, and the two residential
pairs docs/registration.md discusses (2: a car that a wide kernel follows; 71: an initial estimate 52 cm off).
"""

from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from voxbench.scan.filters import standard_filters
from voxbench.scan.names import ODOMETRY_METHODS
from voxbench.scan.table import run_scan_table
from voxbench.leaderboard.table_ii import TABLE_PEERS
from voxbench.recipes import load_recipe
from voxbench.scan.tuning import Tuning

ROOT = Path(__file__).resolve().parents[1]
# the pair methods only: an odometry row needs its whole sequence
PAIR_PEERS = tuple(p for p in TABLE_PEERS if p not in ODOMETRY_METHODS)
ERRORS = ["forward_m", "lateral_m", "vertical_m", "rotation_rad"]
# float rounding of another CPU's code path (the committed figures are shown to 0.01 cm)
ATOL = 1e-6


@pytest.fixture(scope="module")
def committed() -> pd.DataFrame:
    return pd.read_csv(ROOT / "leaderboard" / "scan_table.csv")


def _tuning(scene: str) -> Tuning:
    if scene == "control-static":  # the control takes the city's choice
        return _tuning("city").for_control(scene)
    return Tuning.from_json((ROOT / "leaderboard" / "tuning" / f"{scene}.json").read_text())


@pytest.mark.parametrize(
    "scene, frame", [("forest", 0), ("city", 0), ("control-static", 0), ("residential", 2), ("residential", 71)]
)
def test_the_committed_table_ii_rows_of_a_pair_are_what_the_code_computes(committed, scene, frame):
    recipe = load_recipe(ROOT / "generators" / f"{scene}.toml")
    tuning = _tuning(scene)
    filters = standard_filters(
        None, bias_threshold_m=recipe.dataset.bias_threshold_m, options=tuning.d2d_options(), early_iterations=()
    )  # the rows of the committed run (no --ablations)
    df = run_scan_table(
        recipe,
        "test",
        filters=filters,
        peers=tuning.peer_rows(PAIR_PEERS, with_defaults=False),
        frames=[frame],
        check_regeneration=False,
        floor=True,
        progress=False,
    ).set_index("method")
    mine = committed[(committed["dataset"] == scene) & (committed["frame"] == frame)].set_index("method")
    assert len(df) >= 11 and set(df.index) <= set(mine.index), sorted(set(df.index) - set(mine.index))
    diff = (df[ERRORS] - mine.loc[df.index, ERRORS]).abs()
    assert (diff.to_numpy() <= ATOL).all(), diff.max(axis=1)[diff.max(axis=1) > ATOL]
    assert np.isfinite(df.loc["D2D no rejection", ERRORS].to_numpy(dtype=float)).all()
