"""``export-kitti --overwrite`` replaces only an earlier export's folder: nothing else is ever deleted.

Each refusal happens before any scan is simulated, is one error line naming the folder (exit 2 for the
CLI) and leaves what was there byte for byte.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from voxbench import kitti
from voxbench.cli import main

ROOT = Path(__file__).resolve().parents[2]
FOREST_MINI = ROOT / "generators" / "forest-mini.toml"


@pytest.fixture(autouse=True)
def no_dataset(tmp_path, monkeypatch):
    monkeypatch.setenv("VOXBENCH_DATA_DIR", str(tmp_path / "data"))


def _tree(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


def _export(out: Path, *extra: str) -> int:
    return main(["export-kitti", str(FOREST_MINI), "--out", str(out), "--max-frames", "1", *extra])


def _user_folder(tmp_path: Path) -> Path:
    folder = tmp_path / "mine"
    (folder / "notes").mkdir(parents=True)
    (folder / "thesis.tex").write_text("years of work\n")
    (folder / "notes" / "a.txt").write_text("a\n")
    return folder


def test_a_folder_of_the_users_files_is_refused_and_kept(tmp_path, capsys):
    folder = _user_folder(tmp_path)
    before = _tree(folder)
    assert _export(folder, "--overwrite") == 2
    err = capsys.readouterr().err
    assert str(folder) in err and "not an earlier export-kitti folder" in err and len(err.strip().splitlines()) == 1
    assert _tree(folder) == before


def test_a_folder_with_a_voxbench_json_that_is_not_an_exports_is_refused(tmp_path, capsys):
    folder = _user_folder(tmp_path)
    (folder / kitti.VOXBENCH_JSON).write_text(json.dumps({"format": "something else"}))
    before = _tree(folder)
    assert _export(folder, "--overwrite") == 2
    assert "not an earlier export-kitti folder" in capsys.readouterr().err
    assert _tree(folder) == before


def test_a_file_or_a_link_is_refused(tmp_path, capsys):
    target = _user_folder(tmp_path)
    link = tmp_path / "link"
    link.symlink_to(target, target_is_directory=True)
    file = tmp_path / "file.txt"
    file.write_text("keep me\n")
    assert _export(link, "--overwrite") == 2
    assert "is a symbolic link" in capsys.readouterr().err
    assert _export(file, "--overwrite") == 2
    assert "is a file" in capsys.readouterr().err
    assert link.is_symlink() and (target / "thesis.tex").is_file() and file.read_text() == "keep me\n"


def test_an_earlier_export_is_replaced_but_not_when_it_also_holds_other_files(tmp_path, capsys):
    out = tmp_path / "export"
    assert _export(out) == 0
    first = _tree(out)
    assert _export(out, "--overwrite") == 0  # an earlier export, nothing else in it: replaced
    assert _tree(out) == first  # the same call gives byte-identical files
    (out / "my-results.csv").write_text("frame,err\n")
    assert _export(out, "--overwrite") == 2
    err = capsys.readouterr().err
    assert "my-results.csv" in err and "refusing to replace it" in err
    assert (out / "my-results.csv").read_text() == "frame,err\n" and (out / kitti.VOXBENCH_JSON).is_file()
    (out / "my-results.csv").unlink()
    (out / "sequences" / "00" / "my-notes.txt").write_text("kept\n")  # a user's file deeper in the export
    assert _export(out, "--overwrite") == 2
    assert "sequences/00/my-notes.txt" in capsys.readouterr().err
    assert (out / "sequences" / "00" / "my-notes.txt").read_text() == "kept\n"
    (out / "sequences" / "00" / "my-notes.txt").unlink()
    assert _export(out, "--overwrite") == 0 and _tree(out) == first  # only what an export writes: replaced


def test_the_library_call_refuses_before_any_scan_is_simulated(tmp_path, monkeypatch):
    folder = _user_folder(tmp_path)

    def no_simulation(*args, **kwargs):
        raise AssertionError("a scan was simulated before the folder was checked")

    monkeypatch.setattr("voxbench.tasks.sequence_scan", no_simulation)  # what voxbench.kitti imports
    monkeypatch.setattr("voxbench.tasks.scenes.sequence_scan", no_simulation)  # what scan_pair calls
    with pytest.raises(FileExistsError, match="not an earlier export-kitti folder"):
        kitti.export_kitti(FOREST_MINI, folder, overwrite=True, max_frames=1)
