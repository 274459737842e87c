"""Table II's validation protocol (voxbench.scan.tuning): the grids, the choice, the per-row peer settings, the stored
tuning, and the test table it fixes."""

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from voxbench.scan import peers, tuning
from voxbench.scan.table import run_scan_table, run_scan_tables
from voxbench.scan.names import COLUMNS, KERNEL_OPTIONS
from voxbench.scan.rows import warmup_row
from voxbench.scan.covariance import pair_errors
from voxbench.scan.names import D2D_DNN, D2D_KERNEL, D2D_SIGMA2, at_iteration
from voxbench.scan.rows import PeerRow
from voxbench.scan.filters import standard_filters

GENERATORS = Path(__file__).resolve().parents[1] / "generators"


def _protocol(**overrides):
    data = {
        "split": "val",
        "frames": 2,
        "criterion": "rms_translation_m",
        "peers": {"small_gicp-gicp": {"small_gicp.max_correspondence_distance_m": [1.0, 0.25]}},
        "d2d": {"D2D 2-sigma": {"filter_iteration": [7, 2]}},
    }
    data.update(overrides)
    return tuning.parse_protocol(data, source="grid.toml")


def test_the_shipped_protocol_loads_and_starts_every_grid_at_the_default():
    protocol = tuning.load_protocol()
    assert protocol.split == "val" and protocol.frames >= 10
    settings = peers.load_settings()
    for row, grid in protocol.peers.items():
        for path, values in grid.items():
            node = settings
            for part in path.split("."):
                node = node[part]
            assert values[0] == node, (row, path)  # a tie keeps peers.toml's value
    assert protocol.d2d["D2D 2-sigma"]["filter_iteration"][0] == 7  # ICET's
    assert protocol.d2d["D2D Geman-McClure"]["kernel_scale_m"][0] == KERNEL_OPTIONS["kernel_scale_m"]


@pytest.mark.parametrize(
    "overrides, message",
    [
        ({"split": "test"}, "nothing is tuned on test"),
        ({"frames": 0}, "frames must be an integer >= 1"),
        ({"criterion": "best"}, "criterion must be one of"),
        ({"peers": {"icp": {"a": [1]}}}, r"\[peers.'icp'\]: not a peer method"),
        ({"peers": {"small_gicp-gicp": {"small_gicp.max_corr": [1.0]}}}, "has no field 'max_corr'"),
        ({"peers": {"small_gicp-gicp": {"small_gicp.num_neighbors": []}}}, "non-empty list"),
        ({"peers": {"small_gicp-gicp": {"small_gicp.num_neighbors": [10, 10]}}}, "lists a value twice"),
        ({"peers": {"small_gicp-gicp": {"small_gicp.num_neighbors": [2.5]}}}, "num_neighbors"),
        ({"d2d": {"D2D oracle": {"filter_iteration": [2]}}}, "not a tunable D2D row"),
        ({"d2d": {"D2D 2-sigma": {"iterations": [2]}}}, "not an option of solve_scan_points"),
        ({"extra": 1}, "unknown field 'extra'"),
    ],
)
def test_a_bad_protocol_is_refused_naming_the_file_and_field(overrides, message):
    with pytest.raises(ValueError, match=message) as err:
        _protocol(**overrides)
    assert "grid.toml" in str(err.value)


def test_candidates_run_the_grid_in_order_with_labels_that_name_the_values():
    protocol = _protocol(
        peers={
            "small_gicp-vgicp": {
                "small_gicp.downsampling_resolution_m": [0.25, 0.1],
                "small_gicp.vgicp.voxel_resolution_m": [1.0, 0.5],
            }
        }
    )
    labels = [label for label, _ in protocol.candidates("small_gicp-vgicp")]
    assert labels == [
        "small_gicp-vgicp [downsampling_resolution_m=0.25, voxel_resolution_m=1.0]",
        "small_gicp-vgicp [downsampling_resolution_m=0.25, voxel_resolution_m=0.5]",
        "small_gicp-vgicp [downsampling_resolution_m=0.1, voxel_resolution_m=1.0]",
        "small_gicp-vgicp [downsampling_resolution_m=0.1, voxel_resolution_m=0.5]",
    ]
    assert protocol.fingerprint() != _protocol().fingerprint()


def test_apply_settings_sets_the_nested_field_on_a_copy():
    base = peers.load_settings()
    tuned = tuning.apply_settings(
        base, {"small_gicp.vgicp.voxel_resolution_m": 0.25, "kiss_icp.mapping.voxel_size": 0.5}
    )
    assert (
        tuned["small_gicp"]["vgicp"]["voxel_resolution_m"] == 0.25 and tuned["kiss_icp"]["mapping"]["voxel_size"] == 0.5
    )
    assert base["small_gicp"]["vgicp"]["voxel_resolution_m"] == 1.0  # the defaults untouched
    with pytest.raises(KeyError, match="no table 'vgcip'"):
        tuning.apply_settings(base, {"small_gicp.vgcip.voxel_resolution_m": 0.25})


def _frames(errors: dict) -> pd.DataFrame:
    """A tuning table by hand: method -> forward errors (m) over frames 0, 1, ...; the rest of the error zero."""
    rows = []
    for method, fwd in errors.items():
        for f, e in enumerate(fwd):
            rows.append(
                {
                    "dataset": "x",
                    "compensation": "ego",
                    "split": "val",
                    "frame": f,
                    "sequence": 0,
                    "method": method,
                    "kind": "peer",
                    "forward_m": e,
                    "lateral_m": 0.0,
                    "vertical_m": 0.0,
                    "translation_m": abs(e),
                    "rotation_rad": 0.0,
                    "ms": 1.0,
                    "failure": False,
                }
            )
    return pd.DataFrame(rows).reindex(columns=list(COLUMNS))


def test_choose_takes_the_lowest_criterion_and_a_tie_keeps_the_first():
    protocol = _protocol()
    (wide, narrow), (at7, at2) = protocol.candidates("small_gicp-gicp"), protocol.candidates("D2D 2-sigma")
    df = _frames({wide[0]: [0.03, -0.04], narrow[0]: [0.01, 0.0], at7[0]: [0.02, 0.02], at2[0]: [0.02, -0.02]})
    t = tuning.choose(df, protocol, scene="s", dataset_id="voxbench/s-v1", content_hash="h")
    assert t.chosen == {
        "small_gicp-gicp": {"small_gicp.max_correspondence_distance_m": 0.25},
        "D2D 2-sigma": {"filter_iteration": 7},
    }
    # RMS of the translation norms by hand: sqrt((0.01^2 + 0^2) / 2)
    row = t.scores[t.scores["candidate"] == narrow[0]].iloc[0]
    assert row["rms_translation_m"] == pytest.approx(np.sqrt(0.01**2 / 2)) and row["chosen"]
    assert t.scores["chosen"].sum() == 2
    assert t.setting_text("small_gicp-gicp") == "max_correspondence_distance_m 0.25"


def test_the_default_stays_when_it_lies_inside_the_winners_interval():
    (default, other), _ = _protocol().candidates("small_gicp-gicp"), None
    # the other candidate is lower (RMS 2.83 cm against 3 cm) but its interval over the 2 frames, [0, 4] cm, holds 3 cm
    df = _frames({default[0]: [0.03, 0.03], other[0]: [0.0, 0.04]})
    kept = tuning.choose(df, _protocol(), scene="s", dataset_id="d", content_hash="h")
    assert kept.chosen["small_gicp-gicp"] == default[1]
    moved = tuning.choose(
        df, _protocol(keep_default_within_interval=False), scene="s", dataset_id="d", content_hash="h"
    )
    assert moved.chosen["small_gicp-gicp"] == other[1]
    with pytest.raises(ValueError, match="keep_default_within_interval must be true or false"):
        _protocol(keep_default_within_interval="yes")


def test_a_candidate_without_a_finite_score_never_wins_and_a_row_without_any_is_not_chosen():
    protocol = _protocol()
    wide, narrow = protocol.candidates("small_gicp-gicp")
    df = _frames({wide[0]: [np.nan, np.nan], narrow[0]: [0.5, 0.5]})
    t = tuning.choose(df, protocol, scene="s", dataset_id="d", content_hash="h")
    assert t.chosen == {"small_gicp-gicp": {"small_gicp.max_correspondence_distance_m": 0.25}}
    assert "D2D 2-sigma" not in t.chosen and "D2D 2-sigma" not in set(t.scores["row"])


def test_a_tuning_round_trips_through_json_and_gives_the_test_rows():
    protocol = _protocol()
    (wide, narrow), (at7, at2) = protocol.candidates("small_gicp-gicp"), protocol.candidates("D2D 2-sigma")
    df = _frames({wide[0]: [0.03, -0.04], narrow[0]: [0.01, 0.0], at7[0]: [0.05, 0.05], at2[0]: [0.02, -0.02]})
    t = tuning.choose(df, protocol, scene="s", dataset_id="d", content_hash="h")
    back = tuning.Tuning.from_json(t.to_json())
    assert back.chosen == t.chosen and back.protocol == protocol.fingerprint() and len(back.scores) == 4
    rows = back.peer_rows(("small_gicp-gicp", "kiss-icp-odometry"))
    assert [r.name for r in rows] == ["small_gicp-gicp", "small_gicp-gicp (defaults)", "kiss-icp-odometry"]
    assert rows[0].settings["small_gicp"]["max_correspondence_distance_m"] == 0.25
    assert rows[1].settings is None and rows[2].settings is None  # the table's peers.toml
    assert back.d2d_options() == {"D2D 2-sigma": {"filter_iteration": 2}}
    control = back.for_control("control-static")
    assert control.borrowed_from == "s" and control.chosen == back.chosen
    with pytest.raises(ValueError, match="broken.json: not a tuning record"):
        tuning.Tuning.from_json("{}", source="broken.json")


def test_standard_filters_run_a_tuned_row_at_its_iteration_and_the_others_beside_it():
    from voxbench import estimators

    dnn = estimators.load("baselines/mean_d2d")
    filters = standard_filters(
        dnn,
        options={
            D2D_SIGMA2: {"filter_iteration": 2},
            D2D_DNN: {"filter_iteration": 4},
            D2D_KERNEL: {"kernel_scale_m": 0.1},
        },
    )
    assert filters[D2D_SIGMA2][1] == {"filter_iteration": 2}
    assert filters[at_iteration(D2D_SIGMA2, 4)][1] == {"filter_iteration": 4}
    assert filters[at_iteration(D2D_SIGMA2, 7)][1] == {"filter_iteration": 7}
    assert at_iteration(D2D_SIGMA2, 2) not in filters  # the tuned row is that iteration
    assert filters[D2D_DNN][1] == {"filter_iteration": 4} and at_iteration(D2D_DNN, 4) not in filters
    assert filters[D2D_KERNEL][1] == {"robust_kernel": "geman-mcclure", "kernel_scale_m": 0.1}
    untuned = standard_filters(dnn)
    assert at_iteration(D2D_SIGMA2, 7) not in untuned and untuned[D2D_KERNEL][1]["kernel_scale_m"] == 0.05
    with pytest.raises(ValueError, match="options for 'D2D oracle'"):
        standard_filters(options={"D2D oracle": {}})


@pytest.fixture(scope="module")
def tiny_val(tmp_path_factory):
    """forest-mini on a small stretch of forest with a val split of 2 pairs and a test split of 2."""
    from tiny_forest import generate_tiny_forest

    return generate_tiny_forest(
        tmp_path_factory.mktemp("tuning"), train=0, val=2, test=2, shard_size=1, frames_per_sequence=2
    )


def test_peer_rows_with_settings_of_their_own_run_as_those_settings_alone(tiny_val):
    from voxbench.tasks import scan_pair

    recipe, path = tiny_val
    tight = tuning.apply_settings(peers.load_settings(), {"small_gicp.max_correspondence_distance_m": 0.25})
    rows = ("small_gicp-gicp", PeerRow("gicp tight", "small_gicp-gicp", tight))
    df = run_scan_table(recipe, filters={}, peers=rows, dataset=path, max_frames=1, progress=False)
    assert list(df["method"]) == ["small_gicp-gicp", "gicp tight"]
    pair = scan_pair(recipe, "test", 0)
    for name, settings in (("small_gicp-gicp", None), ("gicp tight", tight)):
        res = peers.register_pair("small_gicp-gicp", pair.points_ref, pair.points_new, pair.T_init, settings)
        expected = pair_errors(res.T, pair.T_key_new).forward_m
        assert df.loc[df["method"] == name, "forward_m"].item() == pytest.approx(expected, abs=1e-9)
    with pytest.raises(ValueError, match="two peer rows share a name"):
        run_scan_table(
            recipe,
            filters={},
            peers=("small_gicp-gicp", PeerRow("small_gicp-gicp", "small_gicp-vgicp")),
            dataset=path,
            progress=False,
        )
    with pytest.raises(ValueError, match="unknown peer method 'icp'"):
        run_scan_table(recipe, filters={}, peers=(PeerRow("x", "icp"),), dataset=path, progress=False)


def test_an_odometry_reports_its_warmup_frames_as_a_row_of_their_own(tiny_val, monkeypatch):
    recipe, path = tiny_val
    monkeypatch.setattr("voxbench.scan.rows.ODOMETRY_WARMUP_FRAMES", 1)
    df = run_scan_table(recipe, filters={}, peers=("kiss-icp-odometry",), dataset=path, progress=False)
    assert list(df["method"]) == ["kiss-icp-odometry (first 1 frames)", "kiss-icp-odometry"]
    assert warmup_row("kiss-icp-odometry") == "kiss-icp-odometry (first 1 frames)"


def test_tune_scenes_chooses_on_val_writes_the_choice_and_reuses_it(tiny_val, tmp_path, monkeypatch):
    import importlib

    module = importlib.import_module(
        "voxbench.leaderboard.table_ii"
    )  # the module (the package exports a function of that name)
    recipe, path = tiny_val
    protocol = _protocol(frames=1)
    specs = [(recipe, path, None, "", False)]
    calls = []
    real = run_scan_tables
    monkeypatch.setattr(
        "voxbench.scan.table.run_scan_tables", lambda tables, **kw: calls.append(tables) or real(tables, **kw)
    )
    first = module.tune_scenes(specs, tmp_path, progress=False, protocol=protocol)
    (table,) = calls[0]
    assert table["split"] == "val" and table["max_frames"] == 1  # scored on val, never on test
    t = first[recipe.dataset.name]
    assert set(t.chosen) == {"small_gicp-gicp", "D2D 2-sigma"}
    stored = json.loads((tmp_path / f"{recipe.dataset.name}.json").read_text())
    assert stored["chosen"] == t.chosen and stored["split"] == "val"
    again = module.tune_scenes(specs, tmp_path, progress=False, protocol=protocol)
    assert len(calls) == 1 and again[recipe.dataset.name].chosen == t.chosen  # reused, not re-run
    wider = _protocol(
        frames=1, d2d={"D2D 2-sigma": {"filter_iteration": [7, 2]}, "D2D consensus": {"consensus_threshold_m": [0.1]}}
    )
    grown = module.tune_scenes(specs, tmp_path, progress=False, protocol=wider)
    (table,) = calls[1]  # a grid grown by one candidate: only that one is scored, the others' scores reused
    assert table["peers"] == [] and list(table["filters"]) == ["D2D consensus [consensus_threshold_m=0.1]"]
    assert grown[recipe.dataset.name].chosen == {**t.chosen, "D2D consensus": {"consensus_threshold_m": 0.1}}
    module.tune_scenes(specs, tmp_path, progress=False, protocol=_protocol(frames=2))
    assert len(calls) == 3  # other frames: every candidate scored again
    spec = module._table(recipe, path, None, None, t)
    names = [p.name for p in spec["peers"]]
    assert names == ["small_gicp-gicp", "small_gicp-gicp (defaults)", "small_gicp-vgicp", "kiss-icp-odometry"]
    assert spec["split"] == "test"


def test_the_consensus_threshold_is_a_tunable_of_the_consensus_row_and_the_filters_are_not():
    p = _protocol(d2d={"D2D consensus": {"consensus_threshold_m": [0.1, 0.2]}})
    assert [v for _, v in p.candidates("D2D consensus")] == [
        {"consensus_threshold_m": 0.1},
        {"consensus_threshold_m": 0.2},
    ]
    for bad in ("pre_filter", "voxel_filter", "threshold"):
        with pytest.raises(ValueError, match=f"grid.toml: .*{bad!r} is not an option"):
            _protocol(d2d={"D2D consensus": {bad: [0.1]}})


def test_stored_scores_are_reused_only_when_scored_alike_on_the_same_data():
    p = _protocol(frames=1)
    df = _frames({"small_gicp-gicp [max_correspondence_distance_m=1.0]": [0.01, 0.02]})
    t = tuning.choose(df, p, scene="s", dataset_id="d", content_hash="h")
    scores = tuning.stored_scores(tuning.Tuning.from_json(t.to_json()), p, "h")
    assert set(scores) == {"small_gicp-gicp [max_correspondence_distance_m=1.0]"}
    assert tuning.missing_candidates(p, scores) == {
        "small_gicp-gicp [max_correspondence_distance_m=0.25]",
        "D2D 2-sigma [filter_iteration=7]",
        "D2D 2-sigma [filter_iteration=2]",
    }
    assert tuning.stored_scores(t, p, "another hash") == {}
    assert tuning.stored_scores(t, _protocol(frames=2), "h") == {}
    assert tuning.stored_scores(None, p, "h") == {}
