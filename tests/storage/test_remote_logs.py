"""Logs in object storage read as local ones are: MCAPs by range (a --start/--end selection
fetching only the chunks near it), split recordings under a prefix, ROS bags from a staged copy."""

from __future__ import annotations

import traceback
from pathlib import Path

import numpy as np
import pytest
import s3fs
from mcap.reader import make_reader
from mcap.writer import Writer

from otas_logs.errors import InputLogError, InputNotFoundError, OtasError
from otas_logs.frames.options import ReaderOptions
from otas_logs.frames.reader import FrameReader
from otas_logs.sample import SampleOptions, write_sample_bag
from otas_logs.sources.detect import LogFormat, detect_log_format
from otas_logs.sources.inspect import inspect_log
from otas_logs.sources.log_input import as_log_input
from otas_logs.storage import ranged, staging
from otas_logs.storage.filesystems import _filesystem
from otas_logs.storage.urls import ObjectUrl, as_location
from tests._s3 import ENV
from tests._split import write_split_mcaps

SECRET = ENV["AWS_SECRET_ACCESS_KEY"]
WINDOW = ReaderOptions(start_s=3.0, end_s=3.5)  # five frames in the middle of a 6 s log


def _rechunked(source: Path, out: Path, chunk_bytes: int) -> Path:
    """``source`` with its messages copied into small chunks: a log whose chunks matter."""
    with open(source, "rb") as stream, open(out, "wb") as sink:
        writer = Writer(sink, chunk_size=chunk_bytes)
        writer.start(profile="ros2", library="tests rechunk")
        ids: dict[int, int] = {}
        for schema, channel, message in make_reader(stream).iter_messages(log_time_order=True):
            if channel.id not in ids:
                schema_id = writer.register_schema(schema.name, schema.encoding, schema.data)
                ids[channel.id] = writer.register_channel(
                    channel.topic, channel.message_encoding, schema_id, dict(channel.metadata)
                )
            writer.add_message(ids[channel.id], message.log_time, message.data, message.publish_time)
        writer.finish()
    return out


def _chunk_count(path: Path) -> int:
    with open(path, "rb") as stream:
        summary = make_reader(stream).get_summary()
    assert summary is not None
    return len(summary.chunk_indexes)


@pytest.fixture(scope="module")
def long_log(s3_store, tmp_path_factory) -> tuple[Path, ObjectUrl]:
    """A 60-frame 160x120 sample (about 6 s, 4 MB) in some 40 chunks, locally and in the store."""
    folder = tmp_path_factory.mktemp("remote_logs")
    written = folder / "written.mcap"
    write_sample_bag(written, SampleOptions(frames=60, width=160, height=120, seed=4))
    local = _rechunked(written, folder / "long.mcap", 128 * 1024)
    assert _chunk_count(local) >= 30
    url = s3_store.put(local, f"s3://{s3_store.bucket()}/drives/long.mcap")
    return local, ObjectUrl(url)


@pytest.fixture(scope="module")
def bucket(s3_store) -> str:
    return s3_store.bucket()


def _frames(log, options: ReaderOptions | None = None) -> list:
    return list(FrameReader(log, options))


def _assert_same_frames(remote: list, local: list) -> None:
    assert len(remote) == len(local)
    assert [f.stamp_ns for f in remote] == [f.stamp_ns for f in local]
    for a, b in zip(remote, local, strict=True):
        assert a.rgb.dtype == np.uint8
        assert np.array_equal(a.rgb, b.rgb)  # the same decoded bytes


def test_inspect_of_an_mcap_in_the_store(s3_store, sample_bag, bucket):
    url = s3_store.put(sample_bag, f"s3://{bucket}/logs/sample.mcap")
    remote = inspect_log(as_location(url))
    local = inspect_log(sample_bag)
    assert same_topics(remote.topics, local.topics)
    assert (remote.message_count, remote.start_ns, remote.end_ns) == (
        local.message_count,
        local.start_ns,
        local.end_ns,
    )
    assert remote.path == url
    assert same_topics(inspect_log(url).topics, local.topics)  # the URL as text too


def same_topics(remote, local) -> bool:
    """The summary alone: a remote topic's times are those of its chunks, which hold the local
    (message) times; everything else is the same."""
    for a, b in zip(remote, local, strict=True):
        if (a.topic, a.type, a.count, a.message_encoding) != (b.topic, b.type, b.count, b.message_encoding):
            return False
        if not (a.first_ns <= b.first_ns and a.last_ns >= b.last_ns):
            return False
    return True


def test_inspect_reads_the_summary_only(s3_store, long_log):
    from otas_logs.storage.ranged import TOTALS

    local, url = long_log
    before = TOTALS.bytes_fetched, TOTALS.requests
    inspect_log(url)
    fetched, requests = TOTALS.bytes_fetched - before[0], TOTALS.requests - before[1]
    assert requests == 2  # the two ends: header, and footer with the summary
    assert fetched <= 2 * 256 * 1024 < local.stat().st_size


def test_frames_of_a_remote_mcap_equal_the_local_ones(long_log):
    local, url = long_log
    remote = _frames(url)
    assert len(remote) == 60
    _assert_same_frames(remote, _frames(local))


def test_a_selection_reads_the_same_frames_and_only_the_chunks_near_it(long_log):
    local, url = long_log
    size = local.stat().st_size
    everything = _frames(local)
    expected = _frames(local, WINDOW)
    assert 0 < len(expected) < len(everything) // 4

    ranged.forget_fetched()  # cold: the summary, the probe of the selection's first images, the read
    before = ranged.TOTALS.bytes_fetched
    selected = list(FrameReader(url, WINDOW))
    windowed = ranged.TOTALS.bytes_fetched - before
    _assert_same_frames(selected, expected)
    by_stamp = {f.stamp_ns: f for f in everything}
    for frame in selected:  # and the frames of the whole log, not frames made differently
        assert np.array_equal(frame.rgb, by_stamp[frame.stamp_ns].rgb)

    ranged.forget_fetched()
    before = ranged.TOTALS.bytes_fetched
    assert len(list(FrameReader(url))) == len(everything)
    whole = ranged.TOTALS.bytes_fetched - before
    assert whole > 0.9 * size  # the measure sees a whole read as one
    assert windowed < 0.6 * size, f"{windowed} of {size} bytes fetched for {len(selected)} frames"


def test_a_split_recording_under_a_prefix_is_one_log(s3_store, sample_bag, tmp_path, bucket):
    parts = write_split_mcaps(sample_bag, tmp_path / "split")
    for part in reversed(parts):  # the upload order is no part order
        s3_store.put(part, f"s3://{bucket}/run/{part.name}")
    notes = tmp_path / "notes.txt"
    notes.write_text("not a log")
    s3_store.put(notes, f"s3://{bucket}/run/notes.txt")

    log = as_log_input(f"s3://{bucket}/run/")
    assert log.format is LogFormat.MCAP
    assert log.is_split
    assert [str(p) for p in log.parts] == [f"s3://{bucket}/run/{p.name}" for p in parts]
    assert all(isinstance(p, ObjectUrl) for p in log.parts)

    remote = _frames(f"s3://{bucket}/run/")
    _assert_same_frames(remote, _frames(parts))
    assert len(remote) == len(_frames(sample_bag))
    assert inspect_log(f"s3://{bucket}/run/").message_count == inspect_log(parts).message_count


def test_a_prefix_without_logs_is_refused(s3_store, tmp_path, bucket):
    notes = tmp_path / "notes.txt"
    notes.write_text("not a log")
    s3_store.put(notes, f"s3://{bucket}/nolog/notes.txt")
    with pytest.raises(InputLogError, match="no log files") as caught:
        as_log_input(f"s3://{bucket}/nolog/")
    assert f"s3://{bucket}/nolog/" in str(caught.value)


@pytest.fixture
def released():
    """Every test that stages starts and ends with nothing staged."""
    staging.release_staged()
    yield
    staging.release_staged()


def test_a_ros1_bag_is_staged_read_and_released(s3_store, sample_ros1_bag, bucket, released):
    url = s3_store.put(sample_ros1_bag, f"s3://{bucket}/bags/sample.bag")
    log = as_log_input(url)
    assert log.format is LogFormat.ROSBAG1
    (local,) = log.parts
    assert isinstance(local, Path)
    assert local.name == "sample.bag"
    assert local.read_bytes() == sample_ros1_bag.read_bytes()
    root = next(p for p in local.parents if p.name.startswith("otas-logs-staged-"))
    assert as_log_input(url).parts == (local,)  # copied once per process

    _assert_same_frames(_frames(log), _frames(sample_ros1_bag))
    assert len(_frames(url)) == len(_frames(sample_ros1_bag))

    staging.release_staged()
    assert not local.exists()
    assert not root.exists()
    again = as_log_input(url).parts[0]  # staged afresh when asked again
    assert again != local and isinstance(again, Path) and again.is_file()


def test_a_rosbag2_folder_under_a_prefix_is_staged_whole(s3_store, sample_db3_folder, bucket, released):
    for member in sorted(sample_db3_folder.iterdir()):
        s3_store.put(member, f"s3://{bucket}/ros2/sample_db3/{member.name}")
    url = f"s3://{bucket}/ros2/sample_db3/"
    assert detect_log_format(ObjectUrl(url)) is LogFormat.ROSBAG2_FOLDER
    log = as_log_input(url)
    assert log.format is LogFormat.ROSBAG2_FOLDER
    (local,) = log.parts
    assert isinstance(local, Path) and local.is_dir()
    assert sorted(p.name for p in local.iterdir()) == sorted(p.name for p in sample_db3_folder.iterdir())
    _assert_same_frames(_frames(log), _frames(sample_db3_folder))


def test_formats_are_told_from_the_first_bytes(s3_store, sample_bag, sample_ros1_bag, tmp_path, bucket):
    assert (
        detect_log_format(ObjectUrl(s3_store.put(sample_bag, f"s3://{bucket}/fmt/a.bag"))) is LogFormat.MCAP
    )
    named = ObjectUrl(s3_store.put(sample_ros1_bag, f"s3://{bucket}/fmt/b.mcap"))
    assert detect_log_format(named) is LogFormat.ROSBAG1
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(np.random.default_rng(0).bytes(4096))
    with pytest.raises(InputLogError, match="not an MCAP file or ROS bag"):
        detect_log_format(ObjectUrl(s3_store.put(junk, f"s3://{bucket}/fmt/junk.mcap")))
    truncated = tmp_path / "truncated.mcap"
    truncated.write_bytes(sample_bag.read_bytes()[:5])
    with pytest.raises(InputLogError, match="truncated MCAP"):
        detect_log_format(ObjectUrl(s3_store.put(truncated, f"s3://{bucket}/fmt/truncated.mcap")))
    with pytest.raises(InputLogError, match="not a rosbag2 bag"):
        detect_log_format(ObjectUrl(f"s3://{bucket}/fmt/"))


def test_an_empty_object_is_an_empty_file(s3_store, tmp_path, bucket):
    empty = tmp_path / "empty.mcap"
    empty.write_bytes(b"")
    with pytest.raises(InputLogError, match="empty file"):
        as_log_input(s3_store.put(empty, f"s3://{bucket}/fmt/empty.mcap"))


def test_a_missing_object_is_input_not_found_naming_the_url(bucket):
    url = f"s3://{bucket}/missing.mcap"
    for attempt in (lambda: as_log_input(url), lambda: FrameReader(url), lambda: inspect_log(url)):
        with pytest.raises(InputNotFoundError) as caught:
            attempt()
        assert url in str(caught.value)
        assert SECRET not in "".join(traceback.format_exception(caught.value))
    with pytest.raises(InputNotFoundError, match="no such bucket") as caught:
        as_log_input("s3://no-such-bucket-for-otas-tests/missing.mcap")
    assert "s3://no-such-bucket-for-otas-tests/missing.mcap" in str(caught.value)


@pytest.fixture
def fresh_filesystems():
    """No file system made with other credentials: ours (by protocol and endpoint) and fsspec's
    own instances (by arguments) are made anew, before and after."""
    _filesystem.cache_clear()
    s3fs.S3FileSystem.clear_instance_cache()
    yield
    _filesystem.cache_clear()
    s3fs.S3FileSystem.clear_instance_cache()


@pytest.mark.usefixtures("fresh_filesystems")
def test_without_credentials_the_error_names_the_url(s3_store, sample_bag, bucket, tmp_path, monkeypatch):
    url = s3_store.put(sample_bag, f"s3://{bucket}/nocreds/sample.mcap")
    assert as_log_input(url).format is LogFormat.MCAP  # readable with them
    _filesystem.cache_clear()
    s3fs.S3FileSystem.clear_instance_cache()
    for name in (
        "AWS_ACCESS_KEY_ID",
        "AWS_SECRET_ACCESS_KEY",
        "AWS_SESSION_TOKEN",
        "AWS_PROFILE",
        "AWS_DEFAULT_PROFILE",
        "AWS_ROLE_ARN",
        "AWS_WEB_IDENTITY_TOKEN_FILE",
        "AWS_CONTAINER_CREDENTIALS_RELATIVE_URI",
        "AWS_CONTAINER_CREDENTIALS_FULL_URI",
    ):
        monkeypatch.delenv(name, raising=False)
    monkeypatch.setenv("AWS_SHARED_CREDENTIALS_FILE", str(tmp_path / "no-credentials"))
    monkeypatch.setenv("AWS_CONFIG_FILE", str(tmp_path / "no-config"))
    monkeypatch.setenv("AWS_EC2_METADATA_DISABLED", "true")  # no instance role to fall back on

    for attempt in (lambda: as_log_input(url), lambda: FrameReader(url), lambda: inspect_log(url)):
        with pytest.raises(OtasError, match="credentials") as caught:
            attempt()
        assert url in str(caught.value)
        assert SECRET not in "".join(traceback.format_exception(caught.value))
