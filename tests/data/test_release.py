"""Canonical releases (voxbench/data/release.py): ``publish`` writes a release folder, ``fetch`` installs it from
a real HTTP server on 127.0.0.1 (resuming an interrupted download with a Range request, restarting when the
server ignores Range, refusing corrupted bytes) or from a local folder, and ``canonical_release`` tells a
fetched file from a regenerated one; the ``voxbench publish`` / ``voxbench fetch`` commands."""

from __future__ import annotations

import hashlib
import json
import re
import threading
import urllib.parse
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path

import numpy as np
import pytest

from ._helpers import TRAIN_SIZES, VAL_SIZES, make_metadata, make_shards, write_dataset
from voxbench.cli import main
from voxbench.data import open_dataset
from voxbench.data import release_download
from voxbench.data.release import (
    MANIFEST_NAME,
    ReleaseError,
    canonical_release,
    canonical_release_file,
    fetch,
    publish,
    release_path,
)

DATASET_ID = "voxbench/unit-test-v0"
FILE_NAME = "unit-test-v0.h5"
DIGEST = "0123456789abcdef" * 4


@pytest.fixture(autouse=True)
def isolated(tmp_path, monkeypatch):
    """HOME, the data folder and the cache inside this test's folder; no wait between resumes."""
    monkeypatch.setattr(release_download, "RETRY_WAIT_S", 0.0)
    for name, sub in (("HOME", "home"), ("VOXBENCH_DATA_DIR", "data"), ("VOXBENCH_CACHE_DIR", "cache")):
        (tmp_path / sub).mkdir()
        monkeypatch.setenv(name, str(tmp_path / sub))
    return tmp_path / "data"


def make_source(path: Path, seed: int = 1, **meta) -> Path:
    """A dataset with train, val and test splits (frames tables included)."""
    shards = {
        "train": make_shards(seed, TRAIN_SIZES),
        "val": make_shards(seed + 1, VAL_SIZES),
        "test": make_shards(seed + 2, [(6, 2), (5, 3), (4, 1)]),
    }
    write_dataset(path, shards, metadata=make_metadata(**meta))
    return path


@pytest.fixture
def release(tmp_path) -> Path:
    make_source(tmp_path / "src.h5", definition_digest=DIGEST)
    publish(tmp_path / "src.h5", tmp_path / "release")
    return tmp_path / "release"


def entry_of(folder: Path) -> dict:
    return json.loads((folder / MANIFEST_NAME).read_text())["files"][0]


class Server:
    """A release folder served over HTTP/1.0 on 127.0.0.1, its requests recorded as (name, Range header, status).

    cut_after: the first ``cuts`` responses for the .h5 file stop after that many body bytes (the connection
    closes, the Content-Length announced the whole); honour_range=False answers every Range request with the
    whole file (200); corrupt: one byte of the .h5 file is altered in what is served."""

    def __init__(self, folder: Path, *, cut_after=None, cuts=1, honour_range=True, corrupt=False):
        self.folder, self.cut_after, self.cuts = folder, cut_after, cuts
        self.honour_range, self.corrupt = honour_range, corrupt
        self.requests: list[tuple[str, str | None, int]] = []
        server = self

        class Handler(BaseHTTPRequestHandler):
            def log_message(self, *args):
                pass

            def do_GET(self):
                name = urllib.parse.unquote(self.path.lstrip("/"))
                path = server.folder / name
                if "/" in name or not path.is_file():
                    server.requests.append((name, self.headers.get("Range"), 404))
                    self.send_error(404)
                    return
                data = bytearray(path.read_bytes())
                if server.corrupt and name.endswith(".h5"):
                    data[len(data) // 2] ^= 0xFF
                asked = self.headers.get("Range")
                start, status = 0, 200
                if asked and server.honour_range:
                    start, status = int(re.fullmatch(r"bytes=(\d+)-", asked).group(1)), 206
                    if start >= len(data):
                        server.requests.append((name, asked, 416))
                        self.send_error(416)
                        return
                server.requests.append((name, asked, status))
                body = bytes(data[start:])
                self.send_response(status)
                self.send_header("Content-Length", str(len(body)))
                if status == 206:
                    self.send_header("Content-Range", f"bytes {start}-{len(data) - 1}/{len(data)}")
                self.end_headers()
                if server.cut_after is not None and name.endswith(".h5") and server.cuts > 0:
                    server.cuts -= 1
                    self.wfile.write(body[: server.cut_after])
                    self.wfile.flush()
                    self.close_connection = True
                    return
                self.wfile.write(body)

        self.httpd = ThreadingHTTPServer(("127.0.0.1", 0), Handler)
        self.url = f"http://127.0.0.1:{self.httpd.server_address[1]}"  # the release folder is the root
        self.thread = threading.Thread(target=self.httpd.serve_forever, daemon=True)

    def file_requests(self):
        return [(rng, status) for name, rng, status in self.requests if name.endswith(".h5")]

    def __enter__(self):
        self.thread.start()
        return self

    def __exit__(self, *exc):
        self.httpd.shutdown()
        self.httpd.server_close()
        self.thread.join(5)


serve = Server


def assert_installed(data_dir: Path, release: Path) -> None:
    final = data_dir / "releases" / FILE_NAME
    assert final.read_bytes() == (release / FILE_NAME).read_bytes()
    assert not (data_dir / "releases" / (FILE_NAME + ".part")).exists()
    with open_dataset(final, verify=True) as ds:
        assert ds.splits == ("test", "val")


# --------------------------------------------------------------------------------------
# publish
# --------------------------------------------------------------------------------------


def test_publish_writes_only_the_evaluation_splits_and_a_manifest_describing_the_file(tmp_path, release):
    entry = entry_of(release)
    path = release / FILE_NAME
    assert sorted(p.name for p in release.iterdir()) == [MANIFEST_NAME, FILE_NAME]  # no temporary file left
    assert entry["name"] == FILE_NAME and entry["dataset_id"] == DATASET_ID
    assert entry["size"] == path.stat().st_size
    assert entry["sha256"] == hashlib.sha256(path.read_bytes()).hexdigest()
    assert entry["definition_digest"] == DIGEST
    with open_dataset(tmp_path / "src.h5") as src, open_dataset(path, verify=True) as ds:
        assert entry["content_hash"] == ds.compute_hash() == ds.content_hash != src.content_hash
        assert ds.splits == ("test", "val") and entry["splits"] == {"test": 15, "val": 7}
        assert ds.metadata["counts"] == entry["splits"]
        assert ds.metadata["release_of"] == {"content_hash": src.content_hash, "counts": src.metadata["counts"]}
        assert entry["source_content_hash"] == src.content_hash
        if "fingerprint" in src.metadata:  # per split: only the splits the file holds
            assert ds.metadata["fingerprint"]["splits"] == {
                s: v for s, v in src.metadata["fingerprint"]["splits"].items() if s in ("test", "val")
            }
            assert set(ds.metadata["fingerprint"]["splits"]) == {"test", "val"}
        for key in ("recipe", "seed", "grid", "class_names", "definition_digest", "dropped"):
            assert ds.metadata[key] == src.metadata[key]
        for split in ("test", "val"):
            mine, theirs = ds[split].arrays(), src[split].arrays()
            assert all(np.array_equal(mine[k], theirs[k]) for k in theirs)
            assert all(np.array_equal(ds[split].frames()[k], v) for k, v in src[split].frames().items())


def test_a_second_dataset_published_into_the_folder_is_added_to_its_manifest(tmp_path, release):
    first = entry_of(release)
    make_source(tmp_path / "other.h5", seed=5, dataset_id="voxbench/other-v2")  # no definition_digest
    publish(tmp_path / "other.h5", release, splits=["test"])
    files = json.loads((release / MANIFEST_NAME).read_text())["files"]
    assert [f["name"] for f in files] == ["other-v2.h5", FILE_NAME]
    assert files[0]["definition_digest"] is None and files[0]["splits"] == {"test": 15}
    assert files[1] == first


def test_publish_refuses_a_split_the_dataset_lacks_and_writes_nothing(tmp_path):
    make_source(tmp_path / "src.h5")
    with pytest.raises(ReleaseError, match=r"src\.h5: no split 'calibration' to publish"):
        publish(tmp_path / "src.h5", tmp_path / "release", splits=["test", "calibration"])
    assert not (tmp_path / "release").exists()


def test_publish_never_replaces_its_own_source(tmp_path):
    source = make_source(tmp_path / FILE_NAME)
    before = source.read_bytes()
    with pytest.raises(ReleaseError, match="publishing into its own folder would replace it"):
        publish(source, tmp_path)
    assert source.read_bytes() == before


# --------------------------------------------------------------------------------------
# fetch
# --------------------------------------------------------------------------------------


def test_fetch_over_http_installs_the_release_in_the_data_folder_with_its_record(isolated, release):
    with serve(release) as server:
        rows = fetch(server.url, progress=False)
        again = fetch(server.url + "/", progress=False)
    final = isolated / "releases" / FILE_NAME
    assert rows == [{"dataset_id": DATASET_ID, "path": str(final), "action": "fetched"}]
    assert_installed(isolated, release)
    assert server.file_requests() == [(None, 200)]  # the second fetch found it identical: nothing downloaded
    assert again[0]["action"] == "present"
    assert release_path(DATASET_ID) == final  # from $VOXBENCH_DATA_DIR
    record = canonical_release(DATASET_ID, verify=True)
    assert record["entry"] == entry_of(release) and record["source"] == server.url
    assert record["file"] == f"{server.url}/{FILE_NAME}" and record["path"] == str(final)
    with pytest.raises(FileNotFoundError, match=r"voxbench/unit-test-v0\.h5"):  # the id names the generated dataset
        open_dataset(DATASET_ID)


def test_a_fetched_release_lies_beside_the_dataset_generated_here_and_leaves_it_alone(isolated, release):
    generated = make_source(isolated / "voxbench" / FILE_NAME, seed=1, definition_digest=DIGEST)  # all three splits
    before = generated.read_bytes()
    (row,) = fetch(release, progress=False)
    assert row["path"] == str(isolated / "releases" / FILE_NAME) and row["action"] == "fetched"
    assert generated.read_bytes() == before and not (isolated / "voxbench" / (FILE_NAME + ".release.json")).exists()
    with open_dataset(DATASET_ID) as ds:  # by id: the generated dataset, train split included
        assert ds.path == generated and ds.splits == ("test", "train", "val")
    assert canonical_release_file(generated) is None and canonical_release(DATASET_ID)["path"] == row["path"]
    with open_dataset(row["path"]) as rel:
        assert rel.splits == ("test", "val") and rel.metadata["release_of"]["content_hash"] == ds.content_hash


def test_an_interrupted_download_is_resumed_with_a_range_request(isolated, release):
    size = entry_of(release)["size"]
    with serve(release, cut_after=size // 3) as server:
        fetch(server.url, progress=False)
    assert server.file_requests() == [(None, 200), (f"bytes={size // 3}-", 206)]
    assert_installed(isolated, release)
    assert canonical_release(DATASET_ID) is not None


def test_a_download_interrupted_too_often_keeps_its_part_and_the_next_call_resumes_it(isolated, release):
    size = entry_of(release)["size"]
    part = isolated / "releases" / (FILE_NAME + ".part")
    with serve(release, cut_after=1000, cuts=2) as server:
        with pytest.raises(ReleaseError, match=r"1000 of \d+ bytes kept in .*\.part .*run the same command again"):
            fetch(server.url, progress=False, retries=0)
        assert part.stat().st_size == 1000 and not (isolated / "releases" / FILE_NAME).exists()
        with pytest.raises(ReleaseError, match="2000 of"):  # resumed at 1000, cut again after 1000 more
            fetch(server.url, progress=False, retries=0)
        fetch(server.url, progress=False, retries=0)
    assert server.file_requests() == [(None, 200), ("bytes=1000-", 206), ("bytes=2000-", 206)]
    assert size > 2000
    assert_installed(isolated, release)


def test_a_server_that_ignores_range_is_downloaded_again_from_the_start(isolated, release):
    size = entry_of(release)["size"]
    with serve(release, cut_after=size // 2, honour_range=False) as server:
        fetch(server.url, progress=False)
    # the resume asked for the rest, got the whole file (200), and wrote it from byte 0
    assert server.file_requests() == [(None, 200), (f"bytes={size // 2}-", 200)]
    assert_installed(isolated, release)


def test_a_part_longer_than_the_servers_file_is_deleted_when_the_server_refuses_the_range(isolated, release):
    part = isolated / "releases" / (FILE_NAME + ".part")
    part.parent.mkdir()
    part.write_bytes(b"x" * 100)  # a part of some other, longer file
    manifest = json.loads((release / MANIFEST_NAME).read_text())
    (release / FILE_NAME).write_bytes((release / FILE_NAME).read_bytes()[:50])  # the server's file now ends at 50
    with Server(release) as server:
        with pytest.raises(ReleaseError, match=r"HTTP 416, no byte 100 to resume from"):
            fetch(server.url, progress=False)
    assert manifest["files"][0]["size"] > 100 and not part.exists()


def test_a_corrupted_download_is_deleted_and_refused_naming_the_file_and_both_hashes(isolated, release):
    entry = entry_of(release)
    served = bytearray((release / FILE_NAME).read_bytes())
    served[len(served) // 2] ^= 0xFF
    got = hashlib.sha256(served).hexdigest()
    with serve(release, corrupt=True) as server:
        with pytest.raises(ReleaseError) as info:
            fetch(server.url, progress=False)
    text = str(info.value)
    assert FILE_NAME in text and got in text and entry["sha256"] in text
    assert sorted(p.name for p in isolated.rglob("*")) == ["releases"]  # no file, no part, no record
    assert canonical_release(DATASET_ID) is None


def test_a_manifest_whose_content_hash_is_wrong_is_refused_after_the_file_opens(isolated, release):
    manifest = json.loads((release / MANIFEST_NAME).read_text())
    manifest["files"][0]["content_hash"] = "f" * 64
    (release / MANIFEST_NAME).write_text(json.dumps(manifest))
    with pytest.raises(
        ReleaseError, match=f"content hash of the arrays is [0-9a-f]{{64}}, the manifest says {'f' * 64}"
    ):
        fetch(release, progress=False)
    assert not any(isolated.rglob("*.h5*"))


def test_a_server_sending_another_length_than_the_manifest_is_refused_before_storing_it(isolated, release):
    manifest = json.loads((release / MANIFEST_NAME).read_text())
    size = manifest["files"][0]["size"]
    manifest["files"][0]["size"] = size - 10
    (release / MANIFEST_NAME).write_text(json.dumps(manifest))
    with serve(release) as server:
        with pytest.raises(ReleaseError, match=f"serves {size} bytes, the manifest says {size - 10}"):
            fetch(server.url, progress=False)
    assert not any(isolated.rglob("*.h5*"))


def test_a_local_release_folder_or_its_manifest_is_fetched_the_same_way(tmp_path, release):
    rows = fetch(release, tmp_path / "a", progress=False)
    assert rows[0]["action"] == "fetched"
    assert_installed(tmp_path / "a", release)
    fetch(release / MANIFEST_NAME, tmp_path / "b", progress=False)
    assert_installed(tmp_path / "b", release)
    assert canonical_release(DATASET_ID, tmp_path / "b")["source"] == str(release)


def test_a_different_file_under_the_final_name_is_refused_and_left_untouched(tmp_path, isolated, release):
    final = make_source(isolated / "releases" / FILE_NAME, seed=9)  # another file under the release's name
    before = final.read_bytes()
    with pytest.raises(ReleaseError, match=rf"{re.escape(str(final))} exists and differs from the release"):
        fetch(release, progress=False)
    assert final.read_bytes() == before
    assert sorted(p.name for p in final.parent.iterdir()) == [FILE_NAME]  # nothing downloaded
    assert canonical_release(DATASET_ID) is None


def test_a_missing_manifest_or_a_bad_source_is_one_clear_error(tmp_path, release):
    (tmp_path / "empty").mkdir()
    with pytest.raises(ReleaseError, match=r"empty/manifest\.json: no release manifest there"):
        fetch(tmp_path / "empty", progress=False)
    with pytest.raises(ReleaseError, match="nowhere: no release folder there"):
        fetch(tmp_path / "nowhere", progress=False)
    with pytest.raises(ReleaseError, match="unsupported URL scheme 'ftp'"):
        fetch("ftp://example.org/release", progress=False)
    with serve(release) as server:
        with pytest.raises(ReleaseError, match=rf"{re.escape(server.url)}/missing/manifest\.json: HTTP 404"):
            fetch(server.url + "/missing", progress=False)
        port = server.httpd.server_address[1]
    with pytest.raises(ReleaseError, match=rf"http://127\.0\.0\.1:{port}/manifest\.json: cannot connect"):
        fetch(f"http://127.0.0.1:{port}", progress=False)  # the server is gone


@pytest.mark.parametrize(
    "change, message",
    [
        ({"name": "../../etc/evil.h5"}, "is not the file name of dataset voxbench/unit-test-v0"),
        ({"size": -1}, "key 'size' is -1, expected a non-negative integer"),
        ({"sha256": "abc"}, "key 'sha256' is 'abc', expected 64 lowercase hex digits"),
        ({"dataset_id": "../x"}, "key 'dataset_id' is '../x', expected a dataset id"),
    ],
)
def test_a_manifest_entry_is_checked_before_anything_is_downloaded(tmp_path, release, change, message):
    manifest = json.loads((release / MANIFEST_NAME).read_text())
    manifest["files"][0].update(change)
    (release / MANIFEST_NAME).write_text(json.dumps(manifest))
    with pytest.raises(ReleaseError, match=rf"manifest\.json: files\[0\]: .*{re.escape(message)}"):
        fetch(release, tmp_path / "d", progress=False)
    assert not (tmp_path / "d").exists()


def test_a_file_generated_over_a_fetched_one_is_no_longer_canonical(isolated, release):
    fetch(release, progress=False)
    final = isolated / "releases" / FILE_NAME
    assert canonical_release_file(final) is not None
    final.unlink()
    make_source(final, seed=3)  # regenerated under the same name: the record stays, but describes another file
    assert (final.parent / (FILE_NAME + ".release.json")).exists()
    assert canonical_release_file(final) is None and canonical_release(DATASET_ID) is None


# --------------------------------------------------------------------------------------
# the commands
# --------------------------------------------------------------------------------------


def test_voxbench_publish_and_fetch(tmp_path, isolated, capsys):
    make_source(tmp_path / "src.h5")
    assert main(["publish", str(tmp_path / "src.h5"), "--out", str(tmp_path / "rel"), "--splits", "test"]) == 0
    assert f"rel/{FILE_NAME}" in capsys.readouterr().out
    assert entry_of(tmp_path / "rel")["splits"] == {"test": 15}
    assert main(["fetch", str(tmp_path / "rel"), "--data-dir", str(tmp_path / "d"), "-q"]) == 0
    assert f"{DATASET_ID}: fetched and verified: {tmp_path / 'd' / 'releases' / FILE_NAME}" in capsys.readouterr().out
    assert canonical_release(DATASET_ID, tmp_path / "d") is not None


def test_voxbench_fetch_of_a_bad_source_is_one_error_line_naming_it(tmp_path, capsys):
    assert main(["fetch", str(tmp_path / "nowhere")]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"voxbench fetch: error: {tmp_path / 'nowhere'}: no release folder there")
    assert err.count("\n") == 1 and "Traceback" not in err
    assert main(["publish", str(tmp_path / "missing.h5"), "--out", str(tmp_path / "rel")]) == 2
    assert "voxbench publish: error: dataset file" in capsys.readouterr().err
