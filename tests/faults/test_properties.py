"""Property-based tests (hypothesis) of the three parsers of outside input: OFF meshes, recipes, submissions.

Each property: whatever the input, the parser returns a valid object or raises its own named
error (ModelNetError, RecipeError, SubmissionError) whose message starts with the input's name,
never another exception. Bounded (derandomised, tens of examples each) so the module runs in seconds.
"""

from __future__ import annotations

import json
import string
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from voxbench.leaderboard import SubmissionError, parse_submission_record, read_submission_arrays
from voxbench.recipes import RecipeError, parse_recipe
from voxbench.scenes.registry import scene_params
from voxbench.scenes.modelnet import ModelNetError, load_off

BOUNDED = settings(
    max_examples=60,
    deadline=2000,
    derandomize=True,
    database=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)


@pytest.fixture(scope="module")
def scratch(tmp_path_factory):
    return tmp_path_factory.mktemp("properties")


# --- OFF ------------------------------------------------------------------------------


def _off_text(vertices: np.ndarray, faces: list[list[int]], header_on_one_line: bool) -> str:
    counts = f"{len(vertices)} {len(faces)} 0"
    head = f"OFF{counts}\n" if header_on_one_line else f"OFF\n{counts}\n"
    body = "".join(" ".join(repr(float(c)) for c in v) + "\n" for v in vertices)
    return head + body + "".join(f"{len(f)} " + " ".join(map(str, f)) + "\n" for f in faces)


@st.composite
def meshes(draw):
    n = draw(st.integers(3, 12))
    coords = st.floats(-100, 100, allow_nan=False, allow_infinity=False, width=32)
    vertices = np.array(draw(st.lists(st.tuples(coords, coords, coords), min_size=n, max_size=n)), dtype=np.float64)
    faces = draw(st.lists(st.lists(st.integers(0, n - 1), min_size=3, max_size=5), min_size=1, max_size=10))
    return vertices, faces


@BOUNDED
@given(mesh=meshes(), one_line=st.booleans())
def test_a_well_formed_off_file_reads_back_its_vertices_and_fan_triangles(scratch, mesh, one_line):
    vertices, faces = mesh
    path = scratch / "mesh.off"
    path.write_text(_off_text(vertices, faces, one_line))
    fans = [[f[0], f[k], f[k + 1]] for f in faces for k in range(1, len(f) - 1)]
    tri = vertices[np.array(fans)]
    area = np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    try:
        m = load_off(path)
    except ModelNetError as exc:  # only a mesh without area is refused
        assert (
            str(exc).startswith(f"{path}: every one of its")
            and area.max() <= 1e-12 * max(1.0, np.ptp(vertices, 0).max()) ** 2
        )
        return
    np.testing.assert_array_equal(m.vertices, vertices)
    np.testing.assert_array_equal(m.faces, fans)


@BOUNDED
@given(
    mesh=meshes(),
    cut=st.integers(0, 10_000),
    junk=st.text(string.printable, max_size=12),
    mode=st.sampled_from(["truncate", "replace-token", "insert-line", "drop-line"]),
)
def test_a_damaged_off_file_is_a_mesh_or_a_modelnet_error_naming_it(scratch, mesh, cut, junk, mode):
    text = _off_text(*mesh, header_on_one_line=False)
    lines = text.splitlines(keepends=True)
    i = cut % len(lines)
    if mode == "truncate":
        text = text[: cut % (len(text) + 1)]
    elif mode == "replace-token":
        tokens = lines[i].split()
        tokens[cut % len(tokens)] = junk
        lines[i] = " ".join(tokens) + "\n"
        text = "".join(lines)
    elif mode == "insert-line":
        text = "".join(lines[:i] + [junk + "\n"] + lines[i:])
    else:
        text = "".join(lines[:i] + lines[i + 1 :])
    path = scratch / "damaged.off"
    path.write_text(text)
    try:
        m = load_off(path)
    except ModelNetError as exc:
        assert str(exc).startswith(f"{path}: ")
        return
    assert np.isfinite(m.vertices).all() and (m.faces >= 0).all() and (m.faces < len(m.vertices)).all()


@BOUNDED
@given(data=st.binary(max_size=300))
def test_any_bytes_are_a_mesh_or_a_modelnet_error(scratch, data):
    path = scratch / "bytes.off"
    path.write_bytes(data)
    try:
        load_off(path)
    except ModelNetError as exc:
        assert str(exc).startswith(f"{path}: ")


# --- recipes --------------------------------------------------------------------------

FIELDS = {
    "dataset": ["name", "version", "family", "seed", "points_per_voxel", "bias_threshold_m"],
    "splits": ["train", "val", "test", "shard_size"],
    "objects": ["source", "classes", "scale_min", "scale_range", "random_yaw", "modelnet_val_fraction"],
    "motion": ["translation_sigma_m", "dt_s", "min_distance_m", "max_distance_m"],
    "scene": ["generator", "speed_mps", "frames_per_sequence", "scan_rate_hz", "compensation", "params"],
    "sensor": ["preset", "overrides"],
    "grid": ["kind", "edge_m", "fid", "min_points", "elevation_min_deg", "elevation_max_deg"],
}
scalars = st.one_of(
    st.integers(-(10**13), 10**13),
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from(["scene", "forest", "hdl64e", "x", "", "spherical", "ego", "modelnet-lidar"]),
    st.booleans(),
)


def _toml(value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return (
            "nan"
            if value != value
            else ("inf" if value == float("inf") else "-inf" if value == float("-inf") else repr(value))
        )
    if isinstance(value, str):
        return json.dumps(value)
    if isinstance(value, dict):
        return "{ " + ", ".join(f"{k} = {_toml(v)}" for k, v in value.items()) + " }"
    if isinstance(value, list):
        return "[" + ", ".join(_toml(v) for v in value) + "]"
    return str(value)


@st.composite
def recipes(draw):
    lines = []
    for section in draw(st.lists(st.sampled_from([*FIELDS, "extra"]), unique=True, max_size=5)):
        lines.append(f"[{section}]")
        keys = FIELDS.get(section, ["anything"]) + ["unknown_key"]
        for key in draw(st.lists(st.sampled_from(keys), unique=True, max_size=5)):
            value = draw(
                st.one_of(
                    scalars,
                    st.lists(scalars, max_size=4),
                    st.dictionaries(
                        st.sampled_from(["length_m", "n_logs", "columns_per_turn", "z"]), scalars, max_size=2
                    ),
                )
            )
            lines.append(f"{key} = {_toml(value)}")
    return "\n".join(lines) + "\n"


@BOUNDED
@given(text=recipes())
def test_any_recipe_is_a_valid_recipe_or_a_recipe_error_naming_the_file(text):
    try:
        recipe = parse_recipe(text, path="fuzz.toml")
    except RecipeError as exc:
        assert str(exc).startswith("fuzz.toml: ")
        return
    assert recipe.split_sizes and all(0 < n <= 10_000_000 for n in recipe.split_sizes.values())


GENERATORS = Path(__file__).resolve().parents[2] / "generators"
BASE_RECIPES = [
    (GENERATORS / f"{name}.toml").read_text()
    for name in ("forest-mini", "modelnet40-lidar-mini", "modelnet40-uniform-mini", "control-static-mini")
]


@BOUNDED
@given(
    base=st.sampled_from(BASE_RECIPES),
    line=st.integers(0, 200),
    value=st.one_of(
        scalars,
        st.lists(scalars, max_size=3),
        st.dictionaries(
            st.sampled_from(["length_m", "n_logs", "leaf_size_m", "columns_per_turn", "rotation_hz"]),
            scalars,
            max_size=2,
        ),
    ),
)
def test_a_real_recipe_with_one_value_replaced_is_a_recipe_or_a_recipe_error(base, line, value):
    lines = base.splitlines()
    fields = [i for i, text in enumerate(lines) if " = " in text and not text.lstrip().startswith("#")]
    i = fields[line % len(fields)]
    lines[i] = lines[i].split(" = ", 1)[0] + " = " + _toml(value)
    try:
        recipe = parse_recipe("\n".join(lines) + "\n", path="one.toml")
    except RecipeError as exc:
        assert str(exc).startswith("one.toml: ")
        return
    if recipe.dataset.family == "scene":  # a recipe that loads only holds scene parameters in their declared ranges
        declared = scene_params(recipe.scene.generator)
        for key, v in recipe.scene.params.items():
            values = v if isinstance(v, list) else [v]
            spec = declared[key][1]
            assert all(
                isinstance(x, (int, float)) and not isinstance(x, bool) and spec.low <= x <= spec.high for x in values
            ), (key, v)


@BOUNDED
@given(text=st.text(max_size=200))
def test_any_text_is_a_recipe_or_a_recipe_error(text):
    try:
        parse_recipe(text, path="text.toml")
    except RecipeError as exc:
        assert str(exc).startswith("text.toml: ")


# --- submissions ----------------------------------------------------------------------

json_values = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats() | st.text(max_size=20),
    lambda inner: (
        st.lists(inner, max_size=4)
        | st.dictionaries(
            st.sampled_from(["name", "dataset_id", "content_hash", "split", "metrics", "x"]), inner, max_size=6
        )
    ),
    max_leaves=12,
)


@BOUNDED
@given(value=json_values)
def test_any_record_json_is_a_record_or_a_submission_error(value):
    try:
        record = parse_submission_record(json.dumps(value), "fuzz")
    except SubmissionError as exc:
        assert str(exc).startswith("fuzz: ")
        return
    assert all(isinstance(record[k], str) for k in ("name", "dataset_id", "content_hash", "split"))


dtypes = st.sampled_from(["<f8", "<f4", "<i4", "|b1", "<c16", "<U3", "|u1"])
shapes = st.lists(st.integers(0, 5), max_size=3).map(tuple)


@BOUNDED
@given(
    arrays=st.dictionaries(
        st.sampled_from(["translation", "bias_score", "note", "bias_score_v2"]),
        st.tuples(dtypes, shapes, st.floats(-1e308, 1e308) | st.just(float("inf"))),
        max_size=3,
    ),
    n=st.integers(0, 5),
)
def test_any_predictions_npz_is_checked_arrays_or_a_submission_error(scratch, arrays, n):
    path = scratch / "predictions.npz"
    with np.errstate(over="ignore", invalid="ignore"):
        np.savez(
            path,
            **{
                k: np.full(shape, fill if dtype[1] in "fc" else 1, dtype=dtype)
                for k, (dtype, shape, fill) in arrays.items()
            },
        )
    try:
        out = read_submission_arrays(path, n, "fuzz")
    except SubmissionError as exc:
        assert str(exc).startswith("fuzz: ")
        return
    assert set(out) <= {"translation", "bias_score"} and out
    for key, a in out.items():
        assert a.dtype == np.float64 and a.shape == ((n, 3) if key == "translation" else (n,))
        assert np.isfinite(a).all() and (key != "translation" or (np.abs(a) <= 1e3).all())


@BOUNDED
@given(data=st.binary(max_size=400))
def test_any_bytes_as_predictions_npz_are_a_submission_error(scratch, data):
    path = scratch / "garbage.npz"
    path.write_bytes(data)
    with pytest.raises(SubmissionError, match="^garbage: "):
        read_submission_arrays(path, 3, "garbage")
