"""docs/registration.md's worked example (residential test frame 67), run as the page shows it, so that it stays true.

The page's snippet prints the passing car's share of the forward information and its pull at the
truth, then the forward error of the plain solve, of ICET's moving-object test from iteration 0 and
of the 5 cm Geman-McClure kernel; the numbers in its comments are checked here.
"""

from __future__ import annotations

import contextlib
import io
import re
from pathlib import Path

import pytest

DOC = Path(__file__).resolve().parents[1] / "docs" / "registration.md"


def snippet() -> str:
    blocks = re.findall(r"```python\n(.*?)```", DOC.read_text(), flags=re.S)
    assert len(blocks) == 1, "docs/registration.md should show one Python snippet"
    return blocks[0]


def stated(code: str) -> list[list[tuple[float, float]]]:
    """Per print line of the snippet: the numbers its comment states, each with half a unit of its last digit."""
    out = []
    for line in code.splitlines():
        if line.startswith("print(") and "#" in line:
            nums = re.findall(r"-?\d+\.\d+", line.split("#", 1)[1])
            out.append([(float(n), 0.5 * 10 ** -len(n.split(".")[1])) for n in nums])
    return out


@pytest.mark.timeout(120)
def test_the_frame_67_example_prints_what_its_comments_say(monkeypatch):
    monkeypatch.chdir(DOC.parents[1])  # the snippet loads generators/residential.toml
    code = snippet()
    expected = stated(code)
    assert [len(e) for e in expected] == [2, 1, 1, 1], "each print line of the snippet states its result"
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        exec(compile(code, str(DOC), "exec"), {})
    printed = [list(map(float, line.split())) for line in out.getvalue().strip().split("\n")]
    for got, want in zip(printed, expected, strict=True):
        for value, (number, tolerance) in zip(got, want, strict=True):
            assert abs(value - number) <= tolerance, f"docs/registration.md states {number}, the snippet prints {value}"
