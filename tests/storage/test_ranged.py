"""RangedObject: a remote object read by range requests, against a real S3 server (moto)."""

from __future__ import annotations

import io
import time
import uuid
from collections.abc import Callable

import numpy as np
import pytest

from otas_logs.errors import InputNotFoundError
from otas_logs.storage import ranged
from otas_logs.storage.objects import open_bytes, size_of
from otas_logs.storage.ranged import RangedObject, is_ranged, plan_reads
from otas_logs.storage.urls import ObjectUrl

KIB, MIB = 1 << 10, 1 << 20
SIZE = 3 * MIB + 12_345  # not a round number: the last block is short
EDGE = 64 * KIB
SPAN = 96 * KIB


@pytest.fixture(autouse=True)
def _cold():
    """Each test counts its own requests: nothing kept from another test's opens."""
    ranged.forget_fetched()
    yield
    ranged.forget_fetched()


@pytest.fixture(scope="module")
def blob(s3_store, tmp_path_factory) -> tuple[ObjectUrl, bytes]:
    """A random object in the store, and its bytes."""
    data = np.random.default_rng(20240611).bytes(SIZE)
    path = tmp_path_factory.mktemp("ranged") / "blob.bin"
    path.write_bytes(data)
    bucket = s3_store.bucket()
    return ObjectUrl(s3_store.put(path, f"s3://{bucket}/objects/blob.bin")), data


def _spans(count: int, *, first: int = 400 * KIB, gap: int = 80 * KIB) -> list[tuple[int, int]]:
    """``count`` spans of SPAN bytes between the edges, with gaps between them (by default too
    wide to be merged into one request)."""
    spans = [(first + i * (SPAN + gap), first + i * (SPAN + gap) + SPAN) for i in range(count)]
    assert spans[-1][1] < SIZE - EDGE
    return spans


def _read_in_pieces(stream: RangedObject, start: int, end: int, piece: int = 4 * KIB) -> bytes:
    """As mcap reads a chunk: seek, then many small reads."""
    stream.seek(start)
    out = bytearray()
    while stream.tell() < end:
        out += stream.read(min(piece, end - stream.tell()))
    return bytes(out)


def _wait_for(condition: Callable[[], bool], timeout: float = 15.0) -> None:
    deadline = time.monotonic() + timeout
    while not condition():
        assert time.monotonic() < deadline, "the background fetches did not arrive"
        time.sleep(0.01)


def test_reads_at_arbitrary_offsets_equal_the_local_bytes(blob):
    url, data = blob
    rng = np.random.default_rng(5)
    offsets = [0, 1, EDGE - 1, EDGE, SIZE - EDGE - 1, SIZE - EDGE, SIZE - 1]
    offsets += [int(o) for o in rng.integers(0, SIZE, 40)]
    with RangedObject(url, SIZE, edge_bytes=EDGE, block_bytes=32 * KIB) as stream:
        for offset in offsets:
            length = int(rng.integers(0, 300 * KIB))  # often more than one block
            assert stream.seek(offset) == offset
            got = stream.read(length)
            assert got == data[offset : offset + length], (offset, length)
            assert stream.tell() == offset + len(got)


def test_the_whole_object_read_from_the_start(blob):
    url, data = blob
    with open_bytes(url) as stream:
        assert is_ranged(stream)
        assert stream.read() == data
        assert stream.read() == b""
    with RangedObject(url, SIZE, edge_bytes=EDGE, block_bytes=16 * KIB) as stream:
        buffer = bytearray(10 * KIB)
        out = bytearray()
        while n := stream.readinto(memoryview(buffer)):
            out += buffer[:n]
        assert bytes(out) == data
        # unplanned reads that run on in sequence fetch ever larger blocks: few requests
        assert stream.stats.requests <= 14
        assert stream.stats.bytes_fetched < 2 * SIZE


def test_seek_tell_and_reading_past_the_end(blob):
    url, data = blob
    with RangedObject(url, SIZE, edge_bytes=EDGE) as stream:
        assert stream.seekable() and stream.readable()
        assert stream.tell() == 0
        assert stream.seek(1000) == 1000
        assert stream.seek(500, io.SEEK_CUR) == 1500
        assert stream.read(10) == data[1500:1510]
        assert stream.seek(-100, io.SEEK_END) == SIZE - 100
        assert stream.read(1000) == data[-100:]  # cut at the end
        assert stream.tell() == SIZE
        assert stream.read(10) == b""
        assert stream.read() == b""
        assert stream.seek(0, io.SEEK_END) == SIZE
        assert stream.seek(SIZE + 5000) == SIZE + 5000  # like a file: past the end is allowed
        assert stream.read(10) == b""
        assert stream.seek(-3, io.SEEK_CUR) == SIZE + 4997
        with pytest.raises(ValueError, match="before the start"):
            stream.seek(-1)
        with pytest.raises(ValueError, match="before the start"):
            stream.seek(-SIZE - 1, io.SEEK_END)
        stream.seek(7)
        assert stream.read(0) == b""
        assert stream.read(3) == data[7:10]


def test_the_edges_are_fetched_at_open_and_a_small_object_whole(blob, s3_store, tmp_path):
    url, data = blob
    before = ranged.TOTALS.requests
    with RangedObject(url, SIZE, edge_bytes=EDGE) as stream:
        assert (stream.stats.requests, stream.stats.bytes_fetched) == (2, 2 * EDGE)
        stream.seek(10)
        assert stream.read(EDGE - 20) == data[10 : EDGE - 10]
        stream.seek(-EDGE, io.SEEK_END)
        assert stream.read() == data[-EDGE:]
        assert stream.stats.requests == 2  # the header and the footer cost nothing more
    assert ranged.TOTALS.requests - before == 2

    small = tmp_path / "small.bin"
    small.write_bytes(data[:1000])
    small_url = ObjectUrl(s3_store.put(small, f"s3://{url.fs_path.split('/')[0]}/objects/small.bin"))
    with RangedObject(small_url, 1000, edge_bytes=EDGE) as stream:
        assert stream.stats.requests == 1
        stream.seek(990)
        assert stream.read() == data[990:1000]
        stream.seek(0)
        assert stream.read(500) == data[:500]
        assert stream.stats.requests == 1


def test_planned_spans_are_fetched_whole(blob):
    url, data = blob
    spans = _spans(8)
    with RangedObject(url, SIZE, edge_bytes=EDGE, block_bytes=16 * KIB, ahead_bytes=0) as stream:
        plan_reads(stream, spans)
        for start, end in spans:
            assert _read_in_pieces(stream, start, end) == data[start:end]
        # the two edges, then one request per span, however many small reads it took
        assert stream.stats.requests == 2 + len(spans)
        assert stream.stats.bytes_fetched == 2 * EDGE + len(spans) * SPAN

    # the same reads without a plan (and nothing kept from the first): a request every block
    ranged.forget_fetched()
    with RangedObject(url, SIZE, edge_bytes=EDGE, block_bytes=16 * KIB, ahead_bytes=0) as stream:
        for start, end in spans:
            assert _read_in_pieces(stream, start, end) == data[start:end]
        assert stream.stats.requests > 2 + 2 * len(spans)


def test_a_read_from_inside_a_planned_span_fetches_it_whole(blob):
    url, data = blob
    (start, end), *_ = spans = _spans(3)
    with RangedObject(url, SIZE, edge_bytes=EDGE, ahead_bytes=0) as stream:
        stream.plan(spans)
        stream.seek(start + 17)  # mcap reads a chunk from a few bytes into its record
        assert stream.read(100) == data[start + 17 : start + 117]
        assert stream.stats.requests == 3
        assert _read_in_pieces(stream, start, end) == data[start:end]
        assert stream.stats.requests == 3


def test_read_ahead_fetches_the_next_planned_spans_in_the_background(blob):
    url, data = blob
    spans = _spans(8)
    with RangedObject(url, SIZE, edge_bytes=EDGE, ahead_bytes=3 * SPAN) as stream:
        stream.plan(spans)
        # slow start: one span ahead of the first read, doubling while the reader goes on
        assert _read_in_pieces(stream, *spans[0]) == data[slice(*spans[0])]
        _wait_for(lambda: stream.stats.requests == 2 + 1 + 1)
        time.sleep(0.2)
        assert stream.stats.requests == 4
        assert _read_in_pieces(stream, *spans[1]) == data[slice(*spans[1])]  # fetched ahead
        _wait_for(lambda: stream.stats.requests == 4 + 2)  # spans 2 and 3
        time.sleep(0.2)
        assert stream.stats.requests == 6
        assert _read_in_pieces(stream, *spans[2]) == data[slice(*spans[2])]
        # four ahead now, but ahead_bytes allows three (3, held already, then 4 and 5)
        _wait_for(lambda: stream.stats.requests == 6 + 2)
        time.sleep(0.2)
        assert stream.stats.requests == 8
        for s, e in spans[3:]:
            assert _read_in_pieces(stream, s, e) == data[s:e]
        assert stream.stats.requests == 2 + len(spans)
        assert stream.stats.bytes_fetched == 2 * EDGE + len(spans) * SPAN


def test_a_short_read_leaves_little_fetched_ahead(blob):
    """The image probe reads a chunk or two: the read-ahead must not fetch many more."""
    url, data = blob
    spans = _spans(8)
    with RangedObject(url, SIZE, edge_bytes=EDGE, ahead_bytes=64 * MIB) as stream:
        stream.plan(spans)
        assert _read_in_pieces(stream, *spans[0]) == data[slice(*spans[0])]
        time.sleep(0.5)
        assert stream.stats.requests == 2 + 1 + 1


def test_planned_spans_close_together_are_fetched_in_one_request(blob):
    url, data = blob
    spans = _spans(8, gap=20 * KIB)  # an MCAP's chunks, their message indexes between them
    with RangedObject(url, SIZE, edge_bytes=EDGE, ahead_bytes=0) as stream:
        plan_reads(stream, spans)
        for start, end in spans:
            assert _read_in_pieces(stream, start, end) == data[start:end]
        assert stream.stats.requests == 2 + 1
        assert stream.stats.bytes_fetched == 2 * EDGE + spans[-1][1] - spans[0][0]


def _held_bytes(stream: RangedObject) -> int:
    return sum(len(d) for d in stream._spans.values())


def test_spans_behind_the_reader_are_dropped(blob):
    url, data = blob
    spans = _spans(8)
    with RangedObject(url, SIZE, edge_bytes=EDGE, ahead_bytes=0) as stream:
        stream.plan(spans)
        for s, e in spans:
            assert _read_in_pieces(stream, s, e) == data[s:e]
            # memory: the edges and about one span, not everything read so far
            assert _held_bytes(stream) <= 2 * EDGE + 2 * SPAN
        assert stream.stats.requests == 2 + len(spans)
        last_start, last_end = spans[-1]
        assert _read_in_pieces(stream, last_start, last_end) == data[last_start:last_end]
        assert stream.stats.requests == 2 + len(spans)  # the span in hand is kept
        first_start, first_end = spans[0]
        ranged.forget_fetched()  # not kept across opens either
        assert _read_in_pieces(stream, first_start, first_end) == data[first_start:first_end]
        assert stream.stats.requests == 2 + len(spans) + 1  # one behind was dropped: fetched again


def test_totals_count_every_objects_fetches(blob):
    url, data = blob
    before = ranged.TOTALS.requests, ranged.TOTALS.bytes_fetched
    with RangedObject(url, SIZE, edge_bytes=EDGE) as one, RangedObject(url, SIZE, edge_bytes=EDGE) as two:
        one.seek(SIZE // 2)
        assert one.read(1000) == data[SIZE // 2 : SIZE // 2 + 1000]
        requests = one.stats.requests + two.stats.requests
        fetched = one.stats.bytes_fetched + two.stats.bytes_fetched
    assert (one.stats.requests, two.stats.requests) == (3, 0)  # two's edges: kept from one's open
    assert (ranged.TOTALS.requests - before[0], ranged.TOTALS.bytes_fetched - before[1]) == (
        requests,
        fetched,
    )


def test_what_one_open_fetched_serves_the_next_open(blob):
    url, data = blob
    spans = _spans(3)
    with RangedObject(url, SIZE, edge_bytes=EDGE, ahead_bytes=0) as first:
        first.plan(spans)
        assert _read_in_pieces(first, *spans[1]) == data[slice(*spans[1])]
    with RangedObject(url, SIZE, edge_bytes=EDGE, ahead_bytes=0) as second:
        second.plan(spans)
        start, end = spans[1]
        second.seek(start + 10)  # inside the span the first open fetched
        assert second.read(end - start - 10) == data[start + 10 : end]
        assert second.stats.requests == 0
        assert _read_in_pieces(second, *spans[0]) == data[slice(*spans[0])]
        assert second.stats.requests == 1


def test_plan_reads_leaves_a_local_file_alone(tmp_path):
    path = tmp_path / "local.bin"
    path.write_bytes(b"0123456789")
    with open_bytes(path) as stream:
        assert not is_ranged(stream)
        plan_reads(stream, [(0, 5)])
        assert stream.read() == b"0123456789"


def test_a_missing_key_is_input_not_found_naming_the_url(s3_store, blob):
    bucket = blob[0].fs_path.split("/")[0]
    url = ObjectUrl(f"s3://{bucket}/objects/missing.bin")
    for attempt in (lambda: open_bytes(url), lambda: size_of(url), lambda: RangedObject(url, 1000)):
        with pytest.raises(InputNotFoundError, match="no such object") as caught:
            attempt()
        assert str(url) in str(caught.value)


def test_a_missing_bucket_is_input_not_found_naming_the_url(s3_store):
    url = ObjectUrl("s3://no-such-bucket-for-otas-tests/objects/blob.bin")
    for attempt in (lambda: open_bytes(url), lambda: RangedObject(url, 1000)):
        with pytest.raises(InputNotFoundError, match="no such bucket") as caught:
            attempt()
        assert str(url) in str(caught.value)


def test_a_missing_key_of_a_known_size_is_input_not_found(s3_store, blob):
    bucket = blob[0].fs_path.split("/")[0]
    url = ObjectUrl(f"s3://{bucket}/objects/gone.bin")  # e.g. deleted after it was listed
    with pytest.raises(InputNotFoundError, match="no such object"):
        RangedObject(url, SIZE)  # big enough that the two edges are fetched apart


def test_a_missing_key_in_a_bucket_named_bucket_is_no_such_object(s3_store):
    bucket = f"logs-bucket-{uuid.uuid4().hex[:8]}"
    s3_store.fs.mkdir(bucket)
    with pytest.raises(InputNotFoundError, match="no such object"):
        size_of(ObjectUrl(f"s3://{bucket}/missing.mcap"))
