"""Checks that keep a damaged MCAP file away from mcap's reader, and one-line errors for what it raises.

mcap-python trusts what a file declares: it allocates a chunk's declared uncompressed size (zstandard
the size its frame header declares) before decompressing, looks channels and schemas up by id
without checking them, treats an unknown compression name as none, and reads the lengths its
records give. These checks read record heads and chunk headers only (nothing is decompressed), so
a damaged file is refused with a message naming the file and the record before anything large is
allocated.
"""

from __future__ import annotations

import io
import struct
import zlib
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import IO, Any

from mcap.data_stream import ReadDataStream
from mcap.exceptions import EndOfFile, McapError
from mcap.records import Channel, Chunk, Schema
from mcap.stream_reader import CRCValidationError

from otas_logs.errors import InputLogError, OtasError, one_line
from otas_logs.storage.ranged import is_ranged
from otas_logs.storage.urls import Location

__all__ = [
    "MAX_CHUNK_BYTES",
    "READ_ERRORS",
    "check_chunk",
    "check_indexed",
    "check_same_channel",
    "check_stream",
    "chunk_data",
    "chunk_record",
    "decompressed_chunk",
    "describe",
    "mcap_errors",
]

# The largest uncompressed size a compressed chunk may declare. Recorders write chunks of 1-8 MB
# (one message more than their threshold); mcap-python holds each chunk whole while reading it.
MAX_CHUNK_BYTES = 1 << 30
# Bounds on how much a compressed byte can expand: a zstd RLE block of 128 KiB takes 4 bytes, an
# lz4 match grows by at most 255 bytes per input byte. A larger declared size is damage.
_MAX_RATIO = {"zstd": 32768, "lz4": 256}
_COMPRESSIONS = ("", "lz4", "zstd")

_MAGIC = b"\x89MCAP0\r\n"
_MAGIC_SIZE = len(_MAGIC)
_HEAD = struct.Struct("<BQ")
_CHUNK_FIELDS = struct.Struct("<QQQII")  # start, end, uncompressed size, crc, compression name length
_FOOTER = struct.Struct("<BQQQI")
_OP_SCHEMA, _OP_CHANNEL, _OP_CHUNK, _OP_DATA_END, _OP_FOOTER = 0x03, 0x04, 0x06, 0x0F, 0x02
_CHUNK_HEAD_BYTES = 160  # the chunk's fields, a sane compression name and the frame header after them

# what mcap raises on damaged data (zstandard and lz4 add their own, see describe)
# OverflowError: a length or offset from the file too large for a read or a seek
READ_ERRORS = (McapError, ValueError, KeyError, struct.error, OverflowError)


def check_chunk(path: Location, offset: int, head: bytes, record_length: int) -> None:
    """Refuse a chunk record (``head``: the first bytes of its body) whose compression is unknown or
    whose declared sizes cannot be true, before it is read whole or decompressed."""
    where = f"{path}: the chunk at byte {offset}"
    try:
        _, _, size, _, name_length = _CHUNK_FIELDS.unpack_from(head, 0)
        if name_length > 32:
            raise InputLogError(f"{where} names a compression of {name_length} bytes (damaged)")
        compression = head[32 : 32 + name_length].decode()
        (data_length,) = struct.unpack_from("<Q", head, 32 + name_length)
    except (struct.error, UnicodeDecodeError) as err:
        raise InputLogError(f"{where} has a damaged header ({err})") from err
    if compression not in _COMPRESSIONS:
        raise InputLogError(f"{where} uses compression {compression!r}; MCAP defines only lz4 and zstd")
    if 40 + name_length + data_length > record_length:
        raise InputLogError(
            f"{where} declares {data_length} data bytes, more than its record holds (damaged)"
        )
    if not compression:
        return
    possible = _MAX_RATIO[compression] * data_length + 65536
    if size > possible:
        raise InputLogError(
            f"{where} declares an uncompressed size of {size} bytes, more than {data_length} {compression} "
            f"bytes can hold (at most {possible}; damaged)"
        )
    if size > MAX_CHUNK_BYTES:
        raise InputLogError(
            f"{where} declares an uncompressed size of {size} bytes, over the limit of {MAX_CHUNK_BYTES} "
            "(otas_logs.sources.mcap_checks.MAX_CHUNK_BYTES)"
        )
    framed = _frame_size(compression, head[40 + name_length :])
    if framed is not None and framed > size:
        raise InputLogError(
            f"{where}: its {compression} frame declares {framed} bytes, the chunk {size} (damaged)"
        )


def _frame_size(compression: str, frame: bytes) -> int | None:
    """The content size a zstd or lz4 frame header declares (None: not declared or not readable
    here; decompression will say what is wrong)."""
    try:
        if compression == "zstd":
            import zstandard  # noqa: PLC0415

            size = zstandard.get_frame_parameters(frame).content_size
            return None if size == zstandard.CONTENTSIZE_UNKNOWN else size
        import lz4.frame  # noqa: PLC0415

        return lz4.frame.get_frame_info(frame)["content_size"] or None
    except Exception:  # a frame header cut short by our read, or not a frame at all
        return None


def check_indexed(path: Location, stream: IO[bytes], summary: Any) -> None:
    """Check what an indexed read trusts: channel ids defined once, schema ids that exist, chunk
    indexes inside the file, and each chunk's header."""
    size = _size(stream)
    _check_summary_definitions(path, stream, size)
    for index in summary.chunk_indexes:
        end = index.chunk_start_offset + index.chunk_length + index.message_index_length
        if index.chunk_start_offset < _MAGIC_SIZE or end > size:
            raise InputLogError(
                f"{path}: a chunk index points at bytes {index.chunk_start_offset}..{end}, "
                f"past the end of the file ({size} bytes; truncated or damaged)"
            )
        if is_ranged(stream):
            continue  # a request per chunk: a remote chunk's head is checked by mcap when it is read
        stream.seek(index.chunk_start_offset)
        head = stream.read(_HEAD.size)
        opcode, length = _HEAD.unpack(head) if len(head) == _HEAD.size else (None, 0)
        if opcode != _OP_CHUNK or _HEAD.size + length > index.chunk_length:
            raise InputLogError(
                f"{path}: the chunk index for byte {index.chunk_start_offset} does not point at a chunk "
                "(damaged)"
            )
        check_chunk(path, index.chunk_start_offset, stream.read(min(length, _CHUNK_HEAD_BYTES)), length)
    _complete_definitions(path, stream, summary)
    for channel in summary.channels.values():
        if channel.schema_id and channel.schema_id not in summary.schemas:
            raise InputLogError(
                f"{path}: channel {channel.id} ({channel.topic!r}) names schema id {channel.schema_id}, "
                "which the file does not define (damaged)"
            )
    for index in summary.chunk_indexes:
        _check_index_channels(path, index, summary.channels)


def _complete_definitions(path: Location, stream: IO[bytes], summary: Any) -> None:
    """Add to ``summary`` (in place: mcap's indexed reader looks every id up there) the schemas
    and channels it leaves out, from the chunks: a writer need not repeat them in the summary
    (the conformance corpus's variants without ``rch``/``rsh``). Chunks are read only when an id
    is missing, and only until none is; an id no chunk defines stays missing, and is refused."""
    channels, schemas = summary.channels, summary.schemas
    named = {cid for index in summary.chunk_indexes for cid in index.message_index_offsets}
    unknown = not channels and any(not index.message_index_offsets for index in summary.chunk_indexes)

    def missing() -> bool:
        wanted = {c.schema_id for c in channels.values() if c.schema_id}
        return unknown or bool(named - channels.keys()) or bool(wanted - schemas.keys())

    if not missing():
        return
    definitions = _Definitions(path)
    for index in sorted(summary.chunk_indexes, key=lambda i: i.chunk_start_offset):
        data = chunk_data(path, stream, index.chunk_start_offset, index.chunk_length)
        for opcode, body, declared in _records(data):
            if len(body) < declared:
                raise InputLogError(
                    f"{path}: a record runs past the end of the chunk at byte {index.chunk_start_offset} "
                    "(damaged)"
                )
            if opcode == _OP_CHANNEL:
                record = definitions.add(opcode, body)
                check_same_channel(path, channels.setdefault(record.id, record), record)
            elif opcode == _OP_SCHEMA:
                record = definitions.add(opcode, body)
                schemas.setdefault(record.id, record)
        if not unknown and not missing():
            return


def _check_index_channels(path: Location, index: Any, channels: dict[int, Any]) -> None:
    for channel_id in index.message_index_offsets:
        if channel_id not in channels:  # mcap looks each one up to filter chunks by topic
            raise InputLogError(
                f"{path}: the chunk index for byte {index.chunk_start_offset} names channel id {channel_id}, "
                "which the file does not define (damaged)"
            )


def check_stream(path: Location, stream: IO[bytes]) -> None:
    """Check the chunks and channel definitions of the data section, record head by record head
    (a truncated tail ends the check; the reader reports it). Leaves the stream at the start."""
    size = _size(stream)
    _check_summary_definitions(path, stream, size)
    definitions = _Definitions(path)
    stream.seek(_MAGIC_SIZE)
    offset = _MAGIC_SIZE
    while offset + _HEAD.size <= size:
        opcode, length = _HEAD.unpack(stream.read(_HEAD.size))
        if opcode in (_OP_DATA_END, _OP_FOOTER) or offset + _HEAD.size + length > size:
            break
        if opcode == _OP_CHUNK:
            check_chunk(path, offset, stream.read(min(length, _CHUNK_HEAD_BYTES)), length)
        elif opcode in (_OP_SCHEMA, _OP_CHANNEL):
            definitions.add(opcode, stream.read(length))
        offset += _HEAD.size + length
        stream.seek(offset)
    stream.seek(0)


class _Definitions:
    """Schema and channel records by id: the same id twice must define the same thing."""

    def __init__(self, path: Location) -> None:
        self._path = path
        self._seen: dict[tuple[int, int], Any] = {}

    def add(self, opcode: int, body: bytes) -> Any:
        """The schema or channel record ``body`` holds, checked against those seen before."""
        record_type = Channel if opcode == _OP_CHANNEL else Schema
        try:
            record = record_type.read(ReadDataStream(io.BytesIO(body)))
        except UnicodeDecodeError as err:
            raise InputLogError(
                f"{self._path}: a {record_type.__name__.lower()} record holds text that is not UTF-8 "
                f"({err.reason} at byte {err.start}); the file is damaged"
            ) from err
        except (McapError, struct.error, ValueError) as err:
            raise InputLogError(
                f"{self._path}: a damaged {record_type.__name__.lower()} record ({err})"
            ) from err
        known = self._seen.setdefault((opcode, record.id), record)
        if known == record:
            return record
        if opcode == _OP_CHANNEL:
            check_same_channel(self._path, known, record)
        raise InputLogError(
            f"{self._path}: schema id {record.id} is defined twice, as {known.name!r} and {record.name!r}"
        )


def check_same_channel(path: Location, known: Any, channel: Any) -> None:
    """Refuse a second channel record with a known id that defines another channel (mcap would keep
    one of the two, and a topic would vanish or take the other's messages)."""
    if known is not channel and known != channel:
        raise InputLogError(
            f"{path}: channel id {channel.id} is defined twice, as {known.topic!r} and "
            f"{channel.topic!r}; the file is damaged or was merged wrongly"
        )


def _check_summary_definitions(path: Location, stream: IO[bytes], size: int) -> None:
    """mcap's summary keeps the last of two channel records with one id: find such conflicts."""
    if size < _MAGIC_SIZE * 2 + _FOOTER.size:
        return
    stream.seek(size - _MAGIC_SIZE - _FOOTER.size)
    opcode, _, summary_start, _, _ = _FOOTER.unpack(stream.read(_FOOTER.size))
    end = size - _MAGIC_SIZE - _FOOTER.size
    complete = stream.read(_MAGIC_SIZE) == _MAGIC  # a truncated file ends in arbitrary bytes
    if not complete or opcode != _OP_FOOTER or not _MAGIC_SIZE <= summary_start <= end:
        return
    stream.seek(summary_start)
    section = stream.read(end - summary_start)
    definitions = _Definitions(path)
    for opcode, body, _ in _records(section):
        if opcode in (_OP_SCHEMA, _OP_CHANNEL):
            definitions.add(opcode, body)


def _records(section: bytes) -> Iterator[tuple[int, bytes, int]]:
    """(opcode, body, declared length) of each record; a body cut by the section's end is shorter."""
    pos = 0
    while pos + _HEAD.size <= len(section):
        opcode, length = _HEAD.unpack_from(section, pos)
        yield opcode, section[pos + _HEAD.size : pos + _HEAD.size + length], length
        pos += _HEAD.size + length


def _size(stream: IO[bytes]) -> int:
    stream.seek(0, io.SEEK_END)
    return stream.tell()


@contextmanager
def mcap_errors(path: Location) -> Iterator[None]:
    """Turn what mcap's reader (and the decompressors under it) raise on damaged data into one
    specific line naming the file; errors of otas-logs itself pass through."""
    try:
        yield
    except OtasError:
        raise
    except Exception as err:  # mapped below; anything else (a bug) is raised unchanged
        mapped = describe(path, err)
        if mapped is None:
            raise
        raise mapped from err


_MESSAGES: tuple[tuple[type[BaseException], Callable[[Any], str]], ...] = (
    (CRCValidationError, lambda e: f"CRC check failed, the file is corrupt ({e})"),
    (
        UnicodeDecodeError,
        lambda e: (
            f"a record holds text that is not UTF-8 ({e.reason} at byte {e.start}); the file is damaged"
        ),
    ),
    (  # mcap looks channels up by id in a dict; check_indexed has vouched for the schema ids
        KeyError,
        lambda e: (
            f"a message names channel id {e.args[0] if e.args else '?'}, "
            "which the file does not define (damaged)"
        ),
    ),
    (EndOfFile, lambda e: "the file ends inside a record (truncated)"),
)


def describe(path: Location, err: BaseException) -> InputLogError | None:
    """The message for a read error; None for an error that is not about the file (a bug)."""
    for kind, text in _MESSAGES:
        if isinstance(err, kind):
            return InputLogError(f"{path}: {text(err)}")
    if _decompression_error(err):
        return InputLogError(f"{path}: a chunk does not decompress ({one_line(err)})")
    if isinstance(err, READ_ERRORS):
        return InputLogError(f"{path}: a damaged record ({type(err).__name__}: {one_line(err)})")
    return None


def _decompression_error(err: BaseException) -> bool:
    try:
        import zstandard  # noqa: PLC0415

        if isinstance(err, zstandard.ZstdError):
            return True
    except ImportError:
        pass
    # lz4 has no error type: "LZ4F_decompress failed ...", "Frame incomplete. LZ4F_decompress returned ..."
    return isinstance(err, RuntimeError) and "LZ4F_" in str(err)


def chunk_record(path: Location, offset: int, body: bytes) -> Chunk:
    """The chunk record ``body`` (at byte ``offset``), its declared sizes checked first; its data
    a view into ``body``."""
    check_chunk(path, offset, body[:160], len(body))  # the sizes it declares, before decompressing
    try:
        start, end, size, crc, name_length = struct.unpack_from("<QQQII", body, 0)
        name = body[32 : 32 + name_length].decode()
        (data_length,) = struct.unpack_from("<Q", body, 32 + name_length)
    except (struct.error, UnicodeDecodeError) as err:
        raise InputLogError(f"{path}: a damaged chunk record ({err})") from err
    data = memoryview(body)[40 + name_length : 40 + name_length + data_length]  # no copy
    return Chunk(
        compression=name,
        data=data,  # type: ignore[arg-type]  # a memoryview into the record, not a copy; read as bytes
        message_start_time=start,
        message_end_time=end,
        uncompressed_crc=crc,
        uncompressed_size=size,
    )


def _decompress(path: Location, chunk: Chunk) -> bytes:
    compression, data = chunk.compression, chunk.data
    try:
        if compression == "lz4":
            import lz4.frame  # noqa: PLC0415

            return lz4.frame.decompress(data)
        if compression == "zstd":
            import zstandard  # noqa: PLC0415

            return zstandard.decompress(data, chunk.uncompressed_size)
    except Exception as err:  # lz4 and zstandard have their own error types for bad data
        raise InputLogError(
            f"{path}: a chunk does not decompress ({type(err).__name__}: {one_line(err)})"
        ) from err
    return data  # check_chunk refused other compressions


def chunk_data(path: Location, stream: IO[bytes], offset: int, length: int) -> bytes:
    """The records of the chunk record at ``offset`` (``length`` bytes, header included; the
    caller has checked both against the file), decompressed and CRC-checked."""
    stream.seek(offset + 9)
    return decompressed_chunk(path, chunk_record(path, offset, stream.read(length - 9)), validate_crc=True)


def decompressed_chunk(path: Location, chunk: Chunk, *, validate_crc: bool) -> bytes:
    """The records of ``chunk``, decompressed (and CRC-checked when ``validate_crc``)."""
    data = _decompress(path, chunk)
    crc = chunk.uncompressed_crc
    if validate_crc and crc and zlib.crc32(data) != crc:
        raise InputLogError(f"{path}: CRC check failed, the file is corrupt (a chunk)")
    return data
