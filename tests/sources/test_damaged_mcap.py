"""Damaged MCAP files: each is refused with one line naming the file and what is wrong, by every
reader (info's scan, the message stream of frames and annotate, annotate's passthrough copy, the
chunk reader of prompt), before anything the file declares is allocated."""

from __future__ import annotations

import struct
from pathlib import Path

import lz4.frame
import pytest
import zstandard
from mcap.reader import make_reader
from mcap.writer import CompressionType, IndexType, Writer

from otas_logs.cli import main
from otas_logs.errors import InputLogError, OtasError, SchemaError
from otas_logs.frames import FrameReader
from otas_logs.sources import inspect_log
from otas_logs.sources.mcap_chunks import iter_chunks
from otas_logs.sources.messages import open_message_stream
from otas_logs.sources.raw_messages import iter_raw_messages
from tests.sources._mcap_bytes import SCHEMA, cdr_string, indexed_file, messages, patched

READERS = {
    "info": inspect_log,
    "messages": lambda p: list(open_message_stream(p, ["/a", "/aa", "/bb"])),
    "passthrough": lambda p: list(iter_raw_messages(p)),
    "chunks": lambda p: [c.open(validate_crc=True) for c in iter_chunks(p)],
}


def _refused(path: Path, match: str, readers=tuple(READERS)) -> None:
    for name in readers:
        with pytest.raises(OtasError, match=match) as caught:
            READERS[name](path)
        assert str(path) in str(caught.value) and "\n" not in str(caught.value), name


def _writer_file(path: Path, *, chunking: bool = True, index: bool = True, compression=CompressionType.NONE):
    """Two channels /aa and /bb, three messages each (mcap's Writer: channels inside the chunks)."""
    with open(path, "wb") as out:
        writer = Writer(
            out,
            compression=compression,
            use_chunking=chunking,
            index_types=IndexType.ALL if index else IndexType.NONE,
            use_summary_offsets=index,
            use_statistics=index,
            enable_crcs=False,  # so that patched bytes read as what they say, not as a CRC failure
        )
        writer.start(profile="ros2", library="test")
        schema = writer.register_schema(SCHEMA.name, "ros2msg", SCHEMA.data)
        for topic in ("/aa", "/bb"):
            channel = writer.register_channel(topic, "cdr", schema)
            for i in range(3):
                writer.add_message(channel, log_time=i, publish_time=i, data=cdr_string(topic))
        writer.finish()
    return path


def _channel_record(channel_id: int, schema_id: int, topic: str) -> bytes:
    return struct.pack("<HHI", channel_id, schema_id, len(topic)) + topic.encode()


@pytest.mark.parametrize(
    ("chunking", "index", "summary"),
    [(True, True, True), (True, False, True), (True, False, False), (False, False, False)],
    ids=["indexed", "chunked", "chunked-no-summary", "flat-no-summary"],
)
def test_a_channel_id_defined_twice_is_refused(tmp_path, chunking, index, summary, capsys):
    good = _writer_file(tmp_path / "good.mcap", chunking=chunking, index=index)
    # /bb's channel record and messages now claim /aa's id 1: mcap keeps one definition, drops a topic
    damaged = patched(
        good, tmp_path / "twice.mcap", _channel_record(2, 1, "/bb"), _channel_record(1, 1, "/bb")
    )
    bb_message = b"\x05" + struct.pack("<QH", 22 + len(cdr_string("/bb")), 2)
    data = damaged.read_bytes().replace(bb_message, bb_message[:-2] + b"\x01\x00")
    if not summary:  # a recording cut after its data section: read by streaming only
        data = data[: data.rindex(b"\x0f" + struct.pack("<QI", 4, 0)) + 13]
    damaged.write_bytes(data)
    _refused(
        damaged, "channel id 1 is defined twice, as '/aa' and '/bb'", ("info", "messages", "passthrough")
    )
    assert main(["info", str(damaged)]) == 1
    (line,) = capsys.readouterr().err.strip().splitlines()
    assert line.startswith(f"error: {damaged}: channel id 1 is defined twice")


def test_a_channel_naming_a_missing_schema_is_refused(tmp_path):
    good = _writer_file(tmp_path / "good.mcap")
    damaged = patched(
        good, tmp_path / "noschema.mcap", _channel_record(2, 1, "/bb"), _channel_record(2, 7, "/bb")
    )
    _refused(
        damaged,
        "channel 2 \\('/bb'\\) names schema id 7, which the file does not define",
        ("info", "messages"),
    )


def test_a_message_on_an_undefined_channel_is_refused(tmp_path):
    good = _writer_file(tmp_path / "good.mcap")
    # drop /bb from the summary (its record keeps its bytes, under an id no message uses)
    damaged = patched(
        good, tmp_path / "nochannel.mcap", _channel_record(2, 1, "/bb"), _channel_record(9, 1, "/bb")
    )
    _refused(damaged, "names channel id 2, which the file does not define", ("messages", "passthrough"))
    records = messages(channel_id=2)  # no message index: only the read meets the unknown id
    unindexed = indexed_file(tmp_path / "plain.mcap", [("", records, len(records))])
    _refused(
        unindexed, "a message names channel id 2, which the file does not define", ("messages", "passthrough")
    )


def _chunk_index_fields(path: Path, which: int = 0) -> tuple[bytes, object]:
    with open(path, "rb") as stream:
        index = make_reader(stream).get_summary().chunk_indexes[which]
    fields = struct.pack(
        "<QQQQ",
        index.message_start_time,
        index.message_end_time,
        index.chunk_start_offset,
        index.chunk_length,
    )
    return fields, index


def test_a_chunk_index_past_the_end_of_the_file_is_refused(tmp_path):
    good = _writer_file(tmp_path / "good.mcap")
    fields, _ = _chunk_index_fields(good)
    moved = fields[:16] + struct.pack("<Q", good.stat().st_size + 1000) + fields[24:]
    damaged = patched(good, tmp_path / "past.mcap", fields, moved)
    _refused(
        damaged,
        "a chunk index points at bytes .* past the end of the file",
        ("info", "messages", "passthrough"),
    )


def test_an_uncompressed_size_of_2_64_is_refused(tmp_path):
    good = _writer_file(tmp_path / "good.mcap", compression=CompressionType.ZSTD)
    _, index = _chunk_index_fields(good)
    data = bytearray(good.read_bytes())
    at = index.chunk_start_offset + 9 + 16  # the chunk record's uncompressed size
    data[at : at + 8] = struct.pack("<Q", 2**64 - 1)
    damaged = tmp_path / "huge.mcap"
    damaged.write_bytes(bytes(data))
    _refused(damaged, "declares an uncompressed size of 18446744073709551615 bytes")


def _zstd_frame_declaring(size: int, content: bytes) -> bytes:
    """A zstd frame whose header declares ``size`` bytes (an 8-byte content size), holding one raw block."""
    block = struct.pack("<I", 1 | len(content) << 3)[:3]  # last block, raw
    return b"\x28\xb5\x2f\xfd" + bytes([0xC0, 0x00]) + struct.pack("<Q", size) + block + content


def test_a_zstd_frame_declaring_a_terabyte_is_refused(tmp_path):
    records = messages()
    damaged = indexed_file(
        tmp_path / "bomb.mcap", [("zstd", _zstd_frame_declaring(1 << 40, records), len(records))]
    )
    _refused(damaged, "its zstd frame declares 1099511627776 bytes, the chunk 1[0-9]+ \\(damaged\\)")


def test_chunks_over_the_size_limit_are_refused(tmp_path, monkeypatch):
    from otas_logs.sources import mcap_checks

    records = messages(50)
    path = indexed_file(tmp_path / "big.mcap", [("zstd", zstandard.compress(records), len(records))])
    assert len(READERS["passthrough"](path)) == 50
    monkeypatch.setattr(mcap_checks, "MAX_CHUNK_BYTES", len(records) - 1)
    _refused(
        path, f"declares an uncompressed size of {len(records)} bytes, over the limit of {len(records) - 1}"
    )


def test_bad_lz4_data_is_a_decompression_error(tmp_path):
    records = messages()
    frame = lz4.frame.compress(records)
    damaged = indexed_file(tmp_path / "lz4.mcap", [("lz4", frame[:7] + bytes(len(frame) - 7), len(records))])
    _refused(damaged, "a chunk does not decompress \\(.*LZ4F_")


def test_an_lz4_frame_cut_short_is_a_decompression_error(tmp_path):
    # found by the fuzz campaign: lz4 says "Frame incomplete. LZ4F_decompress returned: N", which
    # the check for its "LZ4F_..." messages missed (internal error)
    records = messages()
    frame = lz4.frame.compress(records)
    damaged = indexed_file(tmp_path / "cut.mcap", [("lz4", frame[: len(frame) // 2], len(records))])
    _refused(damaged, "a chunk does not decompress \\(.*Frame incomplete")


def test_unknown_chunk_compression_is_named(tmp_path):
    records = messages()
    damaged = indexed_file(tmp_path / "brotli.mcap", [("brotli", records, len(records))])
    _refused(damaged, "the chunk at byte [0-9]+ uses compression 'brotli'; MCAP defines only lz4 and zstd")


def test_good_chunks_still_read(tmp_path):
    records = messages()
    chunks = [("", records, len(records)), ("zstd", zstandard.compress(records), len(records))]
    chunks.append(("lz4", lz4.frame.compress(records, store_size=True), len(records)))
    path = indexed_file(tmp_path / "good.mcap", chunks, crc=True)
    assert inspect_log(path).message_count == 9
    assert [m.decoded().data for m in READERS["messages"](path)] == ["m0"] * 3 + ["m1"] * 3 + ["m2"] * 3
    assert len(READERS["passthrough"](path)) == 9
    assert [len(o.messages) for o in READERS["chunks"](path)] == [3, 3, 3]


def test_a_damaged_message_index_is_named(tmp_path, capsys):
    good = _writer_file(tmp_path / "good.mcap")
    _, index = _chunk_index_fields(good)
    data = bytearray(good.read_bytes())
    at = min(index.message_index_offsets.values())  # its record: opcode, length, channel id, array length
    data[at + 11 : at + 15] = struct.pack("<I", 1000)  # more (time, offset) pairs than the record holds
    damaged = tmp_path / "index.mcap"
    damaged.write_bytes(bytes(data))
    _refused(
        damaged, f"the message index after the chunk at byte {index.chunk_start_offset} is damaged", ("info",)
    )
    assert main(["info", str(damaged)]) == 1
    (line,) = capsys.readouterr().err.strip().splitlines()
    assert line.startswith("error: ") and "message index" in line


@pytest.mark.parametrize("length", [2**63, 2**64 - 1, 10**6])
def test_a_message_index_length_past_its_block_is_named(tmp_path, length, capsys):
    # found by the fuzz campaign on another CPU: a flipped high byte of the record length made
    # info end in "OverflowError: cannot fit 'int' into an index-sized integer"
    good = _writer_file(tmp_path / "good.mcap")
    _, index = _chunk_index_fields(good)
    data = bytearray(good.read_bytes())
    at = min(index.message_index_offsets.values())  # its record: opcode, then the 8-byte length
    data[at + 1 : at + 9] = struct.pack("<Q", length)
    damaged = tmp_path / "index.mcap"
    damaged.write_bytes(bytes(data))
    assert main(["info", str(damaged)]) == 1
    (line,) = capsys.readouterr().err.strip().splitlines()
    assert line.startswith("error: ") and "message index" in line and "internal" not in line


def test_text_that_is_not_utf8_is_not_called_a_crc_failure(tmp_path):
    good = _writer_file(tmp_path / "good.mcap")
    data = good.read_bytes().replace(_channel_record(2, 1, "/bb"), struct.pack("<HHI", 2, 1, 3) + b"/\xffb")
    damaged = tmp_path / "utf8.mcap"
    damaged.write_bytes(data)
    for name in ("info", "messages", "passthrough"):
        with pytest.raises(InputLogError, match="record holds text that is not UTF-8") as caught:
            READERS[name](damaged)
        assert "CRC" not in str(caught.value)


@pytest.mark.parametrize(
    ("encoding", "text"),
    [("ros2msg", b"uint8[ broken"), ("ros2msg", b"\xff\xfe"), ("ros1msg", b"int32 x\nfoo[q] bar")],
)
def test_a_message_definition_that_does_not_parse_is_a_schema_error(tmp_path, encoding, text):
    path = tmp_path / "schema.mcap"
    with open(path, "wb") as out:
        writer = Writer(out, compression=CompressionType.NONE)
        writer.start(profile="ros2", library="test")
        schema = writer.register_schema("pkg/msg/T", encoding, text)
        channel = writer.register_channel("/a", "cdr" if encoding == "ros2msg" else "ros1", schema)
        writer.add_message(channel, log_time=0, publish_time=0, data=bytes(8))
        writer.finish()
    with pytest.raises(
        SchemaError, match=f"{path}: topic '/a': the definition of 'pkg/msg/T' does not parse"
    ):
        READERS["messages"](path)
    if encoding == "ros1msg":  # the passthrough copy converts ROS 1 messages, so it parses them too
        with pytest.raises(SchemaError, match="does not parse"):
            READERS["passthrough"](path)


@pytest.fixture
def huge_chunk_bag(sample_bag, tmp_path) -> tuple[Path, int]:
    """The sample recording with its second chunk declaring 2^64 - 1 uncompressed bytes."""
    _, index = _chunk_index_fields(sample_bag, 1)
    data = bytearray(sample_bag.read_bytes())
    at = index.chunk_start_offset + 9 + 16  # the chunk record's uncompressed size
    data[at : at + 8] = struct.pack("<Q", 2**64 - 1)
    damaged = tmp_path / "huge.mcap"
    damaged.write_bytes(bytes(data))
    return damaged, index.chunk_start_offset


def test_frames_of_a_file_with_a_huge_chunk_size_fail_in_one_line(huge_chunk_bag, capsys):
    damaged, chunk_at = huge_chunk_bag
    assert main(["frames", str(damaged)]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [err[0]] and err[0].startswith(f"error: {damaged}: the chunk at byte {chunk_at} declares")


def test_a_truncated_file_says_so_when_no_frame_is_left(sample_bag, tmp_path, capsys):
    data = sample_bag.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) // 20])
    with pytest.raises(InputLogError, match=r"no frames on .*; cut\.mcap: .*the file is truncated"):
        list(FrameReader(cut))
    assert main(["frames", str(cut)]) == 1
    (line,) = capsys.readouterr().err.strip().splitlines()
    assert "truncated" in line and "0 complete messages recovered" in line


def test_annotate_of_a_damaged_file_fails_in_one_line(huge_chunk_bag, tmp_path, capsys):
    from tests.jobs._mcap import RANDOM

    damaged, chunk_at = huge_chunk_bag
    out = tmp_path / "out.mcap"
    assert main(["annotate", str(damaged), "-o", str(out), *RANDOM, "--prompt", "road"]) == 1
    errors = [line for line in capsys.readouterr().err.splitlines() if "error" in line]
    assert errors == [errors[0]] and errors[0].startswith(f"error: {damaged}: the chunk at byte {chunk_at}")
    assert not out.exists()
