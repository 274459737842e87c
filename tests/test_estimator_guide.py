"""docs/estimators.md stays true: its field table is the schema's, and its example estimator keeps the contract."""

import re
from pathlib import Path

import numpy as np

from voxbench.data.schema import TASK_FIELDS, VISIBLE_FIELDS
from voxbench.estimators import check_estimator, load

GUIDE = Path(__file__).resolve().parents[1] / "docs" / "estimators.md"


def _shape(field) -> str:
    return "(B, " + ", ".join(str(s) for s in field.shape) + ")" if field.shape else "(B,)"


def test_the_guide_lists_every_visible_field_with_the_schemas_shape_and_dtype():
    rows = re.findall(r"^\| `(\w+)` \| (\([^|]*\)) \| (\w+) \|", GUIDE.read_text(), flags=re.M)
    by_name = {f.name: f for f in TASK_FIELDS}
    assert [name for name, _, _ in rows] == list(VISIBLE_FIELDS)
    for name, shape, dtype in rows:
        assert (shape, dtype) == (_shape(by_name[name]), by_name[name].dtype), name


def test_the_guides_example_estimator_keeps_the_contract_and_does_what_it_says(tmp_path):
    code = re.search(r"cat > compact_d2d/estimator.py <<'EOF'\n(.*?)\nEOF\n", GUIDE.read_text(), flags=re.S).group(1)
    (tmp_path / "compact_d2d").mkdir()
    (tmp_path / "compact_d2d" / "estimator.py").write_text(code)
    est = load(tmp_path / "compact_d2d")
    lines = check_estimator(est)
    assert est.name == "compact-d2d" and len(lines) == 5
    # by hand: U the identity, L = (1, 1, 0): the third component of the D2D estimate is dropped
    from voxbench.estimators import TaskBatch
    from voxbench.estimators.checks import check_tasks

    arrays = {k: np.array(v[:2]) for k, v in check_tasks(0).items() if k in VISIBLE_FIELDS}
    arrays["U"] = np.repeat(np.eye(3)[None], 2, axis=0)
    arrays["L"] = np.array([[True, True, False]] * 2)
    arrays["d2d_full"] = np.array([[0.1, 0.2, 0.3], [-0.1, 0.0, 0.5]])
    arrays["d2d_sampled"] = arrays["d2d_full"] + [[0.0, 0.0, 0.04], [0.03, 0.0, 0.0]]
    pred = est.predict(TaskBatch.from_arrays(arrays))
    np.testing.assert_allclose(pred.translation, [[0.1, 0.2, 0.0], [-0.1, 0.0, 0.0]])
    np.testing.assert_allclose(pred.bias_score, [0.04, 0.03])
