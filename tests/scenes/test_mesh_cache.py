"""The disk cache of parsed mesh files (voxbench.scenes.mesh_cache): exact arrays, parsed once,
parsed again when the file changes or the entry is damaged, and never in the way."""

import os

import numpy as np
import pytest

from voxbench.scenes import mesh_cache
from voxbench.scenes.mesh_cache import cache_dir, cache_path, cached_arrays
from voxbench.scenes.modelnet import ModelNet40, ModelNetError, load_off

from .test_modelnet import CUBE_QUADS, TETRA_FUSED, write


class CountingParser:
    """The real OFF parser, counting its calls."""

    def __init__(self):
        self.calls = 0

    def __call__(self, path):
        self.calls += 1
        m = load_off(path)
        return np.asarray(m.vertices), np.asarray(m.faces)


@pytest.fixture
def cache(tmp_path, monkeypatch):
    monkeypatch.setenv("VOXBENCH_CACHE_DIR", str(tmp_path / "cache"))
    return tmp_path / "cache" / "meshes"


def test_a_cached_mesh_is_the_parsed_mesh_bit_for_bit_and_is_parsed_once(tmp_path, cache):
    rng = np.random.default_rng(0)
    v = rng.standard_normal((50, 3))  # digits beyond float32: the cache must keep float64 exactly
    text = "OFF\n50 48 0\n" + "".join(f"{float(a)!r} {float(b)!r} {float(c)!r}\n" for a, b, c in v)
    text += "".join(f"3 {i} {i + 1} {i + 2}\n" for i in range(48))
    path = write(tmp_path, "m.off", text)
    parse = CountingParser()
    first = cached_arrays(path, parse)
    second = cached_arrays(path, parse)
    assert parse.calls == 1 and cache_path(path, cache).is_file()
    direct = load_off(path)
    for got in (first, second):
        assert got[0].dtype == np.float64 and got[1].dtype == np.int64
        np.testing.assert_array_equal(got[0], direct.vertices)
        np.testing.assert_array_equal(got[1], direct.faces)
    np.testing.assert_array_equal(second[0], v)


def test_an_edited_file_is_parsed_again(tmp_path, cache):
    path = write(tmp_path, "m.off", CUBE_QUADS)
    parse = CountingParser()
    assert len(cached_arrays(path, parse)[1]) == 12
    path.write_text(TETRA_FUSED)
    os.utime(path, ns=(path.stat().st_atime_ns, path.stat().st_mtime_ns + 10**9))
    assert len(cached_arrays(path, parse)[1]) == 4 and parse.calls == 2


def test_a_damaged_entry_is_parsed_and_written_again(tmp_path, cache):
    path = write(tmp_path, "m.off", CUBE_QUADS)
    parse = CountingParser()
    cached_arrays(path, parse)
    entry = cache_path(path, cache)
    entry.write_bytes(entry.read_bytes()[:40])  # a truncated zip
    v, f = cached_arrays(path, parse)
    assert parse.calls == 2 and len(f) == 12
    cached_arrays(path, parse)
    assert parse.calls == 2  # rewritten whole
    assert [p.name for p in cache.iterdir()] == [entry.name]  # no temporary file left


def test_an_entry_of_the_wrong_shape_is_parsed_and_written_again(tmp_path, cache):
    path = write(tmp_path, "m.off", CUBE_QUADS)
    parse = CountingParser()
    cached_arrays(path, parse)
    entry = cache_path(path, cache)
    np.savez(entry, vertices=np.zeros((8, 2)), faces=np.zeros((12, 3), np.int64))  # a valid file, wrong arrays
    v, f = cached_arrays(path, parse)
    assert parse.calls == 2 and v.shape == (8, 3) and len(f) == 12
    np.savez(entry, vertices=v, faces=f + 100)  # faces out of range
    assert cached_arrays(path, parse)[1].max() < 8 and parse.calls == 3


def test_a_bad_file_raises_and_caches_nothing(tmp_path, cache):
    path = write(tmp_path, "bad.off", "OFF\n3 1 0\n0 0 0\n1 0 0\n")
    with pytest.raises(ModelNetError, match="truncated"):
        cached_arrays(path, CountingParser())
    assert not cache.exists() or not any(cache.iterdir())


def test_an_empty_variable_turns_the_cache_off(tmp_path, monkeypatch):
    monkeypatch.setenv("VOXBENCH_CACHE_DIR", "")
    assert cache_dir() is None
    path = write(tmp_path, "m.off", CUBE_QUADS)
    parse = CountingParser()
    cached_arrays(path, parse)
    cached_arrays(path, parse)
    assert parse.calls == 2
    monkeypatch.delenv("VOXBENCH_CACHE_DIR")
    assert cache_dir() == cache_dir().home() / ".voxbench" / "cache" / "meshes"


def test_an_unwritable_cache_folder_is_warned_about_once_and_skipped(tmp_path, monkeypatch):
    blocker = tmp_path / "a-file"
    blocker.write_text("")
    monkeypatch.setenv("VOXBENCH_CACHE_DIR", str(blocker / "cache"))  # under a file: mkdir fails
    monkeypatch.setattr(mesh_cache, "_warned", set())
    path = write(tmp_path, "m.off", CUBE_QUADS)
    with pytest.warns(RuntimeWarning, match="cannot be written"):
        v, f = cached_arrays(path, CountingParser())
    assert len(f) == 12
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        cached_arrays(path, CountingParser())  # once only


def test_modelnet40_loads_the_same_meshes_with_and_without_the_cache(tmp_path, monkeypatch, cache):
    for cls, text in (("cube", CUBE_QUADS), ("tetra", TETRA_FUSED)):
        for split in ("train", "test"):
            (tmp_path / "mn" / cls / split).mkdir(parents=True)
            write(tmp_path / "mn" / cls / split, f"{cls}_0001.off", text)
    cached = [ModelNet40(tmp_path / "mn").load(i) for i in range(2)]
    cached_again = [ModelNet40(tmp_path / "mn").load(i) for i in range(2)]
    assert len(list(cache.iterdir())) == 2
    monkeypatch.setenv("VOXBENCH_CACHE_DIR", "")
    plain = [ModelNet40(tmp_path / "mn").load(i) for i in range(2)]
    for (a, ca), (b, cb), (c, cc) in zip(cached, cached_again, plain):
        assert ca == cb == cc
        np.testing.assert_array_equal(a.vertices, c.vertices)
        np.testing.assert_array_equal(b.vertices, c.vertices)
        np.testing.assert_array_equal(a.faces, c.faces)
