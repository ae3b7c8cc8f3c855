"""Chunk-level reading: channel ids without decompressing, records inside, CRC checks."""

from __future__ import annotations

import pytest
from mcap.writer import CompressionType, IndexType, Writer

from otas_logs.errors import InputLogError
from otas_logs.sources.mcap_chunks import iter_chunks


def _mcap_writer_file(path, *, index_types=IndexType.ALL, compression=CompressionType.LZ4):
    # mcap's own writer puts schema and channel records inside its chunks
    with open(path, "wb") as stream:
        w = Writer(stream, chunk_size=64, compression=compression, index_types=index_types)
        w.start()
        schema = w.register_schema("s", "ros2msg", b"")
        a = w.register_channel("/a", "cdr", schema)
        for t in range(3):
            w.add_message(a, log_time=t, publish_time=t, data=b"payload-%d" % t + bytes(80))
        w.finish()
    return a


def test_chunks_name_their_channels_and_list_their_records(tmp_path):
    path = tmp_path / "a.mcap"
    a = _mcap_writer_file(path)
    chunks = list(iter_chunks(path))
    assert [c.channel_ids for c in chunks] == [frozenset({a})] * 3
    opened = [c.open(validate_crc=True) for c in chunks]
    assert [o.only_messages for o in opened] == [False, True, True]  # records of the schema, channel
    assert [bytes(m.data[:9]) for o in opened for m in o.messages] == [b"payload-%d" % t for t in range(3)]
    assert [o.index() for o in opened][1] == {a: [(1, 0)]}


def test_without_message_indexes_the_channels_are_unknown(tmp_path):
    path = tmp_path / "a.mcap"
    _mcap_writer_file(path, index_types=IndexType.NONE)
    chunks = list(iter_chunks(path))
    assert chunks and all(c.channel_ids is None for c in chunks)


def test_a_damaged_chunk_fails_its_crc_check(tmp_path):
    path = tmp_path / "a.mcap"
    _mcap_writer_file(path, compression=CompressionType.NONE)
    data = bytearray(path.read_bytes())
    at = data.index(b"payload-1")
    data[at] ^= 0xFF
    path.write_bytes(bytes(data))
    chunk = list(iter_chunks(path))[1]
    with pytest.raises(InputLogError, match="CRC"):
        chunk.open(validate_crc=True)
    assert bytes(chunk.open(validate_crc=False).messages[0].data[1:9]) == b"ayload-1"
