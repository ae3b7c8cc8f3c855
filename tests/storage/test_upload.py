"""Outputs written to object storage: the object appears whole on success, and nothing otherwise."""

from __future__ import annotations

import contextlib

import numpy as np
import pytest
import s3fs

from otas_logs.errors import OtasError, OutputError, OutputExistsError, UsageError
from otas_logs.storage.upload import remote_output
from otas_logs.storage.urls import ObjectUrl
from otas_logs.writers.atomic import atomic_output, check_output_path

MIB = 1 << 20


def _content(s3_store, url: ObjectUrl) -> bytes:
    s3_store.fs.invalidate_cache()
    return bytes(s3_store.fs.cat_file(url.fs_path))


def test_the_object_appears_only_when_the_block_succeeds(s3_store):
    bucket = s3_store.bucket()
    url = ObjectUrl(f"s3://{bucket}/out/result.mcap")
    with atomic_output(url) as temporary:
        assert temporary.parent.is_dir()
        assert temporary.name == "result.mcap"  # writers that look at the suffix see the right one
        temporary.write_bytes(b"part one, ")
        assert s3_store.keys(bucket) == []  # nothing while the block runs
        with open(temporary, "ab") as more:
            more.write(b"part two")
    assert s3_store.keys(bucket) == ["out/result.mcap"]
    assert _content(s3_store, url) == b"part one, part two"
    assert not temporary.exists()
    assert not temporary.parent.exists()  # the local temporary folder is removed
    assert s3_store.pending_uploads(bucket) == []


def test_an_error_in_the_block_leaves_no_object_and_no_upload(s3_store):
    bucket = s3_store.bucket()
    url = ObjectUrl(f"s3://{bucket}/out/result.mcap")
    with pytest.raises(RuntimeError, match="the job failed"), atomic_output(url) as temporary:
        temporary.write_bytes(np.random.default_rng(1).bytes(MIB))
        raise RuntimeError("the job failed")
    assert s3_store.keys(bucket) == []
    assert s3_store.pending_uploads(bucket) == []
    assert not temporary.parent.exists()


def test_a_failed_upload_is_aborted(s3_store, monkeypatch):
    """A part is uploaded, then completing the upload fails: the multipart upload is aborted."""
    bucket = s3_store.bucket()
    url = ObjectUrl(f"s3://{bucket}/out/big.bin")
    seen: list[list[dict]] = []

    def failing_commit(self):
        seen.append(s3_store.pending_uploads(bucket))
        raise OSError(5, "connection reset while completing")

    monkeypatch.setattr(s3fs.core.S3File, "commit", failing_commit)
    with pytest.raises(OutputError) as caught, atomic_output(url) as temporary:
        temporary.write_bytes(np.random.default_rng(2).bytes(17 * MIB))  # one part and a bit
    assert str(url) in str(caught.value)
    assert "connection reset" in str(caught.value)
    assert len(seen) == 1 and len(seen[0]) == 1  # the upload was under way when it failed
    assert s3_store.keys(bucket) == []
    assert s3_store.pending_uploads(bucket) == []


def test_an_existing_object_is_refused_before_the_block_runs(s3_store, tmp_path):
    bucket = s3_store.bucket()
    existing = tmp_path / "existing.bin"
    existing.write_bytes(b"the earlier run's output")
    url = ObjectUrl(s3_store.put(existing, f"s3://{bucket}/out/result.mcap"))
    ran = []
    with pytest.raises(OutputExistsError, match="overwrite") as caught, atomic_output(url):
        ran.append(True)
    assert str(url) in str(caught.value)
    assert ran == []
    with pytest.raises(OutputExistsError):
        check_output_path(url, overwrite=False)
    assert _content(s3_store, url) == b"the earlier run's output"


def test_overwrite_replaces_the_object(s3_store, tmp_path):
    bucket = s3_store.bucket()
    existing = tmp_path / "existing.bin"
    existing.write_bytes(b"the earlier run's output")
    url = ObjectUrl(s3_store.put(existing, f"s3://{bucket}/out/result.mcap"))
    with atomic_output(url, overwrite=True) as temporary:
        temporary.write_bytes(b"new")
    assert _content(s3_store, url) == b"new"
    assert s3_store.keys(bucket) == ["out/result.mcap"]


def test_an_error_while_overwriting_keeps_the_old_object(s3_store, tmp_path):
    bucket = s3_store.bucket()
    existing = tmp_path / "existing.bin"
    existing.write_bytes(b"the earlier run's output")
    url = ObjectUrl(s3_store.put(existing, f"s3://{bucket}/out/result.mcap"))
    with pytest.raises(KeyboardInterrupt), remote_output(url, overwrite=True) as temporary:
        temporary.write_bytes(b"half of the new")
        raise KeyboardInterrupt
    assert _content(s3_store, url) == b"the earlier run's output"
    assert s3_store.pending_uploads(bucket) == []


def test_an_object_written_meanwhile_is_not_replaced(s3_store, tmp_path):
    bucket = s3_store.bucket()
    url = ObjectUrl(f"s3://{bucket}/out/result.mcap")
    theirs = tmp_path / "theirs.bin"
    theirs.write_bytes(b"another run's output")
    with pytest.raises(OutputExistsError, match="meanwhile"), atomic_output(url) as temporary:
        temporary.write_bytes(b"ours")
        s3_store.put(theirs, url.url)  # another run finishes first
    assert _content(s3_store, url) == b"another run's output"
    assert s3_store.pending_uploads(bucket) == []


def test_a_file_of_several_parts_arrives_complete(s3_store):
    bucket = s3_store.bucket()
    url = ObjectUrl(f"s3://{bucket}/out/big.bin")
    data = np.random.default_rng(3).bytes(40 * MIB + 123)  # two whole 16 MiB parts and a short one
    with remote_output(url) as temporary:
        temporary.write_bytes(data)
    s3_store.fs.invalidate_cache()
    assert s3_store.fs.info(url.fs_path)["size"] == len(data)
    assert _content(s3_store, url) == data
    assert s3_store.pending_uploads(bucket) == []


def test_an_empty_output_is_uploaded_as_an_empty_object(s3_store):
    bucket = s3_store.bucket()
    url = ObjectUrl(f"s3://{bucket}/out/empty.csv")
    with atomic_output(url) as temporary:
        temporary.write_bytes(b"")
    assert s3_store.keys(bucket) == ["out/empty.csv"]
    assert _content(s3_store, url) == b""


def test_a_prefix_is_refused_as_an_output(s3_store, tmp_path):
    bucket = s3_store.bucket()
    member = tmp_path / "member.bin"
    member.write_bytes(b"x")
    s3_store.put(member, f"s3://{bucket}/run/part_0.mcap")
    ran = []
    for text in (f"s3://{bucket}/run/", f"s3://{bucket}/new/", f"s3://{bucket}", f"s3://{bucket}/run"):
        url = ObjectUrl(text)
        with pytest.raises(UsageError, match="prefix") as caught, atomic_output(url, overwrite=True):
            ran.append(text)
        assert str(url) in str(caught.value)
    assert ran == []
    assert s3_store.keys(bucket) == ["run/part_0.mcap"]


@pytest.mark.parametrize("text", ["https://host.example/out/result.mcap", "http://127.0.0.1:1/out.mcap"])
def test_a_web_server_is_refused_as_an_output(text):
    ran = []
    with pytest.raises(UsageError, match="web server"), atomic_output(ObjectUrl(text), overwrite=True):
        ran.append(True)
    assert ran == []


def test_a_url_given_as_text_is_not_written_to_a_local_folder(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    # refused, or an upload to a bucket that does not exist: an error either way, but no local file
    with (
        contextlib.suppress(OtasError),
        atomic_output("s3://no-such-bucket-for-otas-tests/out.bin") as temporary,
    ):
        temporary.write_bytes(b"x")
    assert list(tmp_path.iterdir()) == []
