"""voxbench.data.files: a FIFO, a device, a folder or a link to one is refused by name before it is opened."""

from __future__ import annotations

import os

import pytest

from voxbench.data.files import NotARegularFile, read_bytes, regular_file


def test_a_regular_file_and_a_link_to_one_pass(tmp_path):
    f = tmp_path / "a.txt"
    f.write_bytes(b"abc")
    (tmp_path / "link").symlink_to(f)
    assert regular_file(f) == f and regular_file(tmp_path / "link") == tmp_path / "link"
    assert read_bytes(tmp_path / "link", max_bytes=3) == b"abc"
    with pytest.raises(ValueError, match="3 bytes, more than the 2 allowed"):
        read_bytes(f, "scan", max_bytes=2)


@pytest.mark.parametrize("kind", ["fifo", "device", "device link", "folder"])
def test_what_could_hang_or_exhaust_a_reader_is_refused_by_name(tmp_path, kind):
    path = tmp_path / "predictions.npz"
    if kind == "fifo":
        os.mkfifo(path)
        expected = "a FIFO"
    elif kind == "device":
        path = "/dev/zero"
        expected = "a character device"
    elif kind == "device link":
        path.symlink_to("/dev/zero")
        expected = r"a character device \(a link to /dev/zero\)"
    else:
        path.mkdir()
        expected = "a folder"
    with pytest.raises(NotARegularFile, match=f"predictions file is {expected}"):
        read_bytes(path, "predictions file", max_bytes=1 << 20)
    with pytest.raises(FileNotFoundError, match="no such mesh"):
        regular_file(tmp_path / "missing.off", "mesh")


def test_a_recipe_or_a_dataset_that_is_a_fifo_is_refused_not_waited_on(tmp_path):
    from voxbench.data import open_dataset
    from voxbench.recipes import RecipeError, load_recipe

    fifo = tmp_path / "forest.toml"
    os.mkfifo(fifo)
    with pytest.raises(RecipeError, match="recipe file is a FIFO"):
        load_recipe(fifo)
    with pytest.raises(RecipeError, match="recipe file not found"):
        load_recipe(tmp_path / "missing.toml")
    h5 = tmp_path / "forest.h5"
    os.mkfifo(h5)
    with pytest.raises(NotARegularFile, match="dataset file is a FIFO"):
        open_dataset(h5)


def test_a_recipe_with_crlf_lines_reads_as_before(tmp_path):
    """The recipe text (stored in the dataset and in its definition) is read as Path.read_text read it."""
    from pathlib import Path

    from voxbench.recipes import load_recipe

    text = (Path(__file__).parents[2] / "generators" / "forest-mini.toml").read_text()
    crlf = tmp_path / "crlf.toml"
    crlf.write_bytes(text.replace("\n", "\r\n").encode())
    assert load_recipe(crlf).text == crlf.read_text() == text


def test_a_dataset_open_for_writing_elsewhere_is_called_busy_not_damaged(tmp_path):
    """HDF5's file lock (another process writing the file) was reported as a truncated or damaged file."""
    import subprocess
    import sys

    from voxbench.data import DatasetLockedError, open_dataset

    path = tmp_path / "busy.h5"
    code = f"import h5py, time; f = h5py.File({str(path)!r}, 'w'); print('open', flush=True); time.sleep(60)"
    writer = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    try:
        assert writer.stdout.readline().strip() == "open"
        with pytest.raises(DatasetLockedError, match="open for writing in another process"):
            open_dataset(path)
    finally:
        writer.kill()
        writer.wait(timeout=30)


def test_peer_settings_and_checkpoint_cards_that_are_fifos_are_refused_not_waited_on(tmp_path):
    from voxbench.scan import peers
    from voxbench.estimators import EstimatorLoadError
    from voxbench.estimators.loading import _read_card

    settings, card = tmp_path / "peers.toml", tmp_path / "card-small.json"
    os.mkfifo(settings)
    os.mkfifo(card)
    with pytest.raises(NotARegularFile, match="peer settings file is a FIFO"):
        peers.load_settings(settings)
    with pytest.raises(EstimatorLoadError, match="checkpoint card is a FIFO"):
        _read_card(card)
