"""Chunks encoded outside HDF5 (voxbench.data.chunks): the checksum by hand, each filter against the
bytes HDF5 itself stores, and files written through RowWriter read back by h5py exactly."""

import zlib
from concurrent.futures import ThreadPoolExecutor

import h5py
import numpy as np
import pytest

from voxbench.data import hdf5
from voxbench.data.chunks import RowWriter, deflate_level, encode_chunk, fletcher32, shuffle


def test_fletcher32_by_hand():
    # big-endian 16-bit words 0x0102, 0x0304: sum1 = 258, 1030; sum2 = 258, 1288
    assert fletcher32(b"\x01\x02\x03\x04") == (1288 << 16) | 1030
    # an odd last byte is a word's high byte: 258, then 258 + 0x0300 = 1026; sum2 = 258 + 1026
    assert fletcher32(b"\x01\x02\x03") == (1284 << 16) | 1026
    assert fletcher32(b"") == 0
    # all 0xff words: each sum folds to 0xffff (ones' complement zero kept as 0xffff, as HDF5 does)
    assert fletcher32(b"\xff" * 4) == 0xFFFF_FFFF


def test_shuffle_by_hand():
    a = np.array([0x04030201, 0x08070605], dtype="<u4")
    assert shuffle(a).tolist() == [1, 5, 2, 6, 3, 7, 4, 8]
    b = np.array([1, 2, 3], dtype=np.uint8)
    assert shuffle(b).tolist() == [1, 2, 3]  # one-byte elements: unchanged


def _h5py_chunks(tmp_path, data, chunks, **filters):
    with h5py.File(tmp_path / "ref.h5", "w") as f:
        d = f.create_dataset("x", data=data, chunks=chunks, **filters)
        out = [d.id.read_direct_chunk(d.id.get_chunk_info(i).chunk_offset) for i in range(d.id.get_num_chunks())]
    return out


@pytest.mark.parametrize("nbytes", [1, 2, 719, 720, 721, 1441, 100_003])
def test_fletcher32_matches_the_checksum_hdf5_appends(tmp_path, nbytes):
    # fletcher32 alone: HDF5 stores the raw chunk and its checksum; lengths around the 360-word fold
    data = np.random.default_rng(nbytes).integers(0, 256, nbytes, dtype=np.uint8)
    [(mask, stored)] = _h5py_chunks(tmp_path, data, (nbytes,), fletcher32=True)
    assert mask == 0 and stored[:-4] == data.tobytes()
    assert fletcher32(stored[:-4]) == int.from_bytes(stored[-4:], "little")


@pytest.mark.parametrize("dtype", ["<f4", "<f8", "<i4", "<i8", "|u1", "?"])
def test_encoded_chunks_hold_what_hdf5s_pipeline_holds(tmp_path, dtype):
    rng = np.random.default_rng(1)
    data = (rng.standard_normal((50, 7, 3)) * 100).astype(dtype)
    chunks = (16, 7, 3)  # the last chunk is an edge chunk (2 of 16 rows)
    stored = _h5py_chunks(tmp_path, data, chunks, compression="gzip", compression_opts=4, shuffle=True, fletcher32=True)
    for (_, theirs), lo in zip(stored, range(0, 50, 16)):
        ours = encode_chunk(data[lo : lo + 16], chunks, 4)
        # the deflate streams may differ with the zlib build; what they hold may not
        assert zlib.decompress(ours[:-4]) == zlib.decompress(theirs[:-4])
        assert fletcher32(ours[:-4]) == int.from_bytes(ours[-4:], "little")


def _write(path, data, chunk_rows, blocks, pool, compression="gzip", block_bytes=16 << 20):
    with h5py.File(path, "w") as f:
        d = hdf5.create_array(
            f,
            "x",
            data.shape,
            data.dtype,
            compression=compression,
            compression_opts=4 if compression == "gzip" else None,
            chunk_tasks=chunk_rows,
        )
        w = RowWriter(d, pool, block_bytes)
        for lo, hi in blocks:
            w.write(data[lo:hi])
        w.close()
        return deflate_level(d)


def test_row_writer_output_reads_back_exactly_through_hdf5(tmp_path):
    rng = np.random.default_rng(2)
    data = rng.standard_normal((1000, 100, 3)).astype(np.float32)
    cuts = [0, 0, 3, 250, 251, 600, 999, 1000]  # empty blocks, blocks across chunk edges, one row
    with ThreadPoolExecutor(2) as pool:
        # 64 kB blocks: the writer flushes many times, carrying part-chunks between flushes
        assert _write(tmp_path / "a.h5", data, 64, zip(cuts[:-1], cuts[1:]), pool, block_bytes=64 << 10) == 4
    with h5py.File(tmp_path / "a.h5") as f:
        d = f["x"]
        assert (d.compression, d.shuffle, d.fletcher32, d.chunks) == ("gzip", True, True, (64, 100, 3))
        np.testing.assert_array_equal(d[()], data)
        assert d.id.get_num_chunks() == 16


def test_a_corrupted_direct_chunk_fails_hdf5s_checksum(tmp_path):
    data = np.arange(4096, dtype=np.float64).reshape(1024, 4)
    with ThreadPoolExecutor(2) as pool:
        _write(tmp_path / "a.h5", data, 256, [(0, 1024)], pool)
    with h5py.File(tmp_path / "a.h5", "r+") as f:
        d = f["x"]
        mask, raw = d.id.read_direct_chunk((256, 0))
        flipped = bytearray(raw)
        flipped[len(raw) // 2] ^= 0x10
        d.id.write_direct_chunk((256, 0), bytes(flipped), filter_mask=mask)
    with h5py.File(tmp_path / "a.h5") as f:
        np.testing.assert_array_equal(f["x"][:256], data[:256])
        with pytest.raises(OSError):
            f["x"][256:512]


def test_other_filters_and_no_pool_go_through_h5py(tmp_path):
    data = np.random.default_rng(3).standard_normal((300, 5)).astype(np.float32)
    with ThreadPoolExecutor(2) as pool:
        assert _write(tmp_path / "lzf.h5", data, 64, [(0, 100), (100, 300)], pool, compression="lzf") is None
        assert _write(tmp_path / "none.h5", data, 64, [(0, 300)], pool, compression=None) is None
    _write(tmp_path / "nopool.h5", data, 64, [(0, 7), (7, 300)], None)
    for name in ("lzf.h5", "none.h5", "nopool.h5"):
        with h5py.File(tmp_path / name) as f:
            np.testing.assert_array_equal(f["x"][()], data)


def test_row_writer_refuses_to_close_a_dataset_with_rows_missing(tmp_path):
    data = np.zeros((100, 3), np.float32)
    with ThreadPoolExecutor(2) as pool, h5py.File(tmp_path / "a.h5", "w") as f:
        d = hdf5.create_array(f, "x", data.shape, data.dtype, compression="gzip", compression_opts=4, chunk_tasks=32)
        w = RowWriter(d, pool)
        w.write(data[:99])
        with pytest.raises(ValueError, match="/x: 99 rows written of 100"):
            w.close()


def test_rows_of_another_dtype_are_stored_as_h5py_would_convert_them(tmp_path):
    # float64 rows into a float32 dataset: the encoded chunks must hold float32 bytes
    data = np.random.default_rng(4).standard_normal((200, 3))
    with ThreadPoolExecutor(2) as pool, h5py.File(tmp_path / "a.h5", "w") as f:
        d = hdf5.create_array(f, "x", data.shape, np.float32, compression="gzip", compression_opts=4, chunk_tasks=64)
        w = RowWriter(d, pool)
        w.write(data)
        w.close()
        with pytest.raises(ValueError, match=r"/y: rows of shape \(4,\), the dataset's are \(3,\)"):
            RowWriter(
                hdf5.create_array(f, "y", (5, 3), np.float32, compression=None, compression_opts=None), pool
            ).write(np.zeros((5, 4), np.float32))
    with h5py.File(tmp_path / "a.h5") as f:
        np.testing.assert_array_equal(f["x"][()], data.astype(np.float32))
