"""The ``voxbench`` command on bad input: one error line, exit 2, never a traceback (unless VOXBENCH_DEBUG=1)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

import voxbench
from voxbench.cli import main

ROOT = Path(voxbench.__file__).resolve().parents[1]


def _bad_inputs(tmp: Path) -> dict[str, list[str]]:
    (tmp / "broken.toml").write_text("[dataset\nname = 1\n")
    (tmp / "typo.toml").write_text('[dataset]\nname = "x"\nfamly = "scene"\n[splits]\ntest = 1\n')
    (tmp / "not.h5").write_bytes(b"not an hdf5 file at all")
    forest = (ROOT / "generators" / "forest-mini.toml").read_text()
    (tmp / "param.toml").write_text(forest.replace("params = { length_m = 80.0 }", 'params = { length_m = "long" }'))
    (tmp / "estimator").mkdir()
    (tmp / "estimator" / "estimator.py").write_text("raise RuntimeError('import-time failure')\n")
    return {
        "missing recipe": ["generate", str(tmp / "nope.toml")],
        "broken toml": ["generate", str(tmp / "broken.toml")],
        "misspelt field": ["generate", str(tmp / "typo.toml")],
        "a string scene parameter": ["generate", str(tmp / "param.toml"), "-o", str(tmp / "p.h5")],
        "info of a non-dataset": ["info", str(tmp / "not.h5")],
        "info of an unknown id": ["info", "voxbench/does-not-exist-v0"],
        "evaluate a failing import": ["evaluate", "--estimator", str(tmp / "estimator"), "--data", str(tmp / "not.h5")],
        "evaluate a bad module": ["evaluate", "--estimator", "no_such_module:thing", "--data", str(tmp / "not.h5")],
        "render an unknown sensor": [
            "render-scan",
            "--sensor",
            "no-such-lidar",
            "--scene",
            "forest",
            "-o",
            str(tmp / "o"),
        ],
        "train a missing baseline": ["train", str(tmp / "nothing"), "--data", str(tmp / "not.h5")],
    }


def test_bad_input_gives_one_error_line_and_no_traceback(tmp_path, capsys, monkeypatch):
    monkeypatch.delenv("VOXBENCH_DEBUG", raising=False)
    for what, argv in _bad_inputs(tmp_path).items():
        code = main(argv)
        err = capsys.readouterr().err
        lines = [line for line in err.splitlines() if line.strip()]
        assert code == 2, (what, err)
        assert "Traceback (most recent call last)" not in err, (what, err)
        assert len(lines) == 1 and lines[0].startswith(f"voxbench {argv[0]}: error: "), (what, err)


def test_an_unexpected_error_names_its_type_and_where_it_was_raised(capsys, monkeypatch):
    monkeypatch.delenv("VOXBENCH_DEBUG", raising=False)

    def boom(args):
        raise TypeError("unsupported operand")

    monkeypatch.setattr("voxbench.cli.parser._cmd_ls", boom)
    assert main(["ls"]) == 2
    err = capsys.readouterr().err
    assert (
        err.startswith("voxbench ls: error: TypeError: unsupported operand (in test_cli.boom)")
        and "Traceback" not in err
    )


def test_voxbench_debug_shows_the_traceback(tmp_path, monkeypatch):
    monkeypatch.setenv("VOXBENCH_DEBUG", "1")
    with pytest.raises(Exception):
        main(["generate", str(tmp_path / "nope.toml")])


def test_the_console_script_prints_no_traceback_for_a_bad_recipe(tmp_path):
    env = {"PYTHONPATH": str(ROOT), "PATH": "/usr/bin:/bin", "HOME": str(tmp_path)}
    run = subprocess.run(
        [
            sys.executable,
            "-c",
            "import sys; from voxbench.cli import main; sys.exit(main())",
            "generate",
            str(tmp_path / "nope.toml"),
        ],
        capture_output=True,
        text=True,
        env=env,
        timeout=120,
    )
    assert run.returncode == 2 and "Traceback" not in run.stderr and "recipe file not found" in run.stderr
