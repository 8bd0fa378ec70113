"""Canonical recording files: one seeded run, one file, byte for byte (docs/recording.md).

rerun 0.41's writers put process-dependent bytes into every file: time-based row and
chunk ids, a random blueprint store id, wall-clock ``log_time`` on the blueprint's
rows, and a footer whose manifests and schemas come out in per-process hash order.
The SDK has no setting for any of them, so a finished recording is rewritten once, at
the end of the run. The messages stay the same messages (the same entities,
components, timelines and values), with

- the chunks of each store in logging order (their first row id), row ids and chunk
  ids numbered in that order from a fixed epoch;
- the blueprint's store id derived from the recording id, its ``log_time`` set to the
  epoch;
- schema and field metadata in key order; the footer's manifests in store order, each
  manifest's rows in file order, its stream schema's fields by name;
- the stream footer's offsets and checksum recomputed.

What this relies on from the RRD format (rerun 0.41's ``re_log_encoding``): a 12-byte
stream header; messages of a 16-byte header (kind, length; little-endian u64) and a
protobuf payload; an ``End`` message holding the ``RrdFooter`` and then a 32-byte
stream footer (payload offset, payload size, xxh32 of the payload seeded with
7850921, then ``RRF2FOOT`` and a version). A file that does not look like that, or
whose footer does not match its checksum, or whose messages do not decode, is
refused with :class:`RecordingFormatError` and left as it was.

The rewrite needs every chunk's payload decoded, so it costs about as much as reading
the file back; the row-per-chunk batching that makes chunk boundaries reproducible is
the recorder's (mission.recording).
"""

from __future__ import annotations

import os
import struct
import uuid
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.ipc as ipc

__all__ = [
    "EPOCH_NS",
    "RecordingFormatError",
    "canonical_bytes",
    "canonicalise",
    "whole_messages_end",
    "xxh32",
]

#: The time part of every canonical row and chunk id, and the blueprint's log_time:
#: 2026-01-01T00:00:00Z. (Chunk ids use the next nanosecond, so that no chunk id
#: equals a row id.)
EPOCH_NS = 1_767_225_600_000_000_000

_STREAM_HEADER = 12
_MESSAGE_HEADER = 16
_STREAM_FOOTER = 32
_FOOTER_CRC_SEED = 7850921  # rerun's: "RERUN" in base 26
_FOURCC = b"RRF2"

# Message kinds (MessageHeader.kind).
_END, _STORE_INFO, _ARROW, _ACTIVATE = 0, 1, 2, 3
# rerun.common.v1alpha1.Compression
_COMPRESSION_OFF, _COMPRESSION_LZ4 = 1, 2
# rerun.common.v1alpha1.StoreKind
_RECORDING, _BLUEPRINT = 1, 2
_ROW_ID = "rerun.controls.RowId"
_LZ4 = pa.Codec("lz4_raw")  # lz4 block format, as rerun's lz4_flex writes it


class RecordingFormatError(ValueError):
    """The file is not an RRD stream as rerun 0.41 writes it (a crashed run's, or another
    version's); it is left unchanged."""


# --- xxh32 (the stream footer's checksum) ---------------------------------------------

_M32 = 0xFFFFFFFF
_P1, _P2, _P3, _P4, _P5 = 0x9E3779B1, 0x85EBCA77, 0xC2B2AE3D, 0x27D4EB2F, 0x165667B1


def _rotl(x: int, r: int) -> int:
    return ((x << r) | (x >> (32 - r))) & _M32


def _round(acc: int, lane: int) -> int:
    return _rotl((acc + lane * _P2) & _M32, 13) * _P1 & _M32


def xxh32(data: bytes, seed: int = 0) -> int:
    """The 32-bit xxHash of ``data`` (Yann Collet's specification), for the footer's
    checksum; footers are tens of kilobytes, so plain Python is fast enough."""
    n = len(data)
    i = 0
    if n >= 16:
        v = [(seed + _P1 + _P2) & _M32, (seed + _P2) & _M32, seed & _M32, (seed - _P1) & _M32]
        stripes = n // 16
        for a, b, c, d in struct.iter_unpack("<4I", data[: stripes * 16]):
            v[0], v[1], v[2], v[3] = (
                _round(v[0], a),
                _round(v[1], b),
                _round(v[2], c),
                _round(v[3], d),
            )
        i = stripes * 16
        h = (_rotl(v[0], 1) + _rotl(v[1], 7) + _rotl(v[2], 12) + _rotl(v[3], 18)) & _M32
    else:
        h = (seed + _P5) & _M32
    h = (h + n) & _M32
    while i + 4 <= n:
        (lane,) = struct.unpack_from("<I", data, i)
        h = _rotl((h + lane * _P3) & _M32, 17) * _P4 & _M32
        i += 4
    while i < n:
        h = _rotl((h + data[i] * _P5) & _M32, 11) * _P1 & _M32
        i += 1
    h ^= h >> 15
    h = h * _P2 & _M32
    h ^= h >> 13
    h = h * _P3 & _M32
    h ^= h >> 16
    return h


# --- protobuf, the little that the RRD messages need ----------------------------------

_Field = tuple[int, int, "int | bytes"]  # number, wire type, value


def _read_varint(buf: bytes, i: int) -> tuple[int, int]:
    value = shift = 0
    while True:
        if i >= len(buf):
            raise RecordingFormatError("a protobuf varint runs past its message")
        byte = buf[i]
        i += 1
        value |= (byte & 0x7F) << shift
        shift += 7
        if byte < 0x80:
            return value, i


def _varint(value: int) -> bytes:
    out = bytearray()
    while True:
        byte = value & 0x7F
        value >>= 7
        if value:
            out.append(byte | 0x80)
        else:
            out.append(byte)
            return bytes(out)


def _fields(buf: bytes) -> list[_Field]:
    out: list[_Field] = []
    i = 0
    while i < len(buf):
        tag, i = _read_varint(buf, i)
        number, wire = tag >> 3, tag & 7
        value: int | bytes
        if wire == 0:
            value, i = _read_varint(buf, i)
        elif wire == 2:
            size, i = _read_varint(buf, i)
            value = buf[i : i + size]
            i += size
        elif wire == 1:
            value = buf[i : i + 8]
            i += 8
        elif wire == 5:
            value = buf[i : i + 4]
            i += 4
        else:
            raise RecordingFormatError(f"protobuf wire type {wire} is not one rerun writes")
        if i > len(buf):
            raise RecordingFormatError("a protobuf field runs past its message")
        out.append((number, wire, value))
    return out


def _encode(fields: list[_Field]) -> bytes:
    out = bytearray()
    for number, wire, value in fields:
        out += _varint(number << 3 | wire)
        if wire == 0:
            assert isinstance(value, int)
            out += _varint(value)
        else:
            assert isinstance(value, bytes)
            if wire == 2:
                out += _varint(len(value))
            out += value
    return bytes(out)


def _get(fields: list[_Field], number: int) -> int | bytes | None:
    for n, _, value in fields:
        if n == number:
            return value
    return None


def _get_bytes(fields: list[_Field], number: int, what: str) -> bytes:
    value = _get(fields, number)
    if not isinstance(value, bytes):
        raise RecordingFormatError(f"{what} is missing")
    return value


def _set(fields: list[_Field], number: int, value: int | bytes) -> list[_Field]:
    """The message with field ``number`` set (added in number order if it was absent)."""
    wire = 0 if isinstance(value, int) else 2
    if any(n == number for n, _, _ in fields):
        return [(n, w, value if n == number else v) for n, w, v in fields]
    return sorted([*fields, (number, wire, value)], key=lambda f: f[0])


def _tuid_message(time_ns: int, inc: int) -> bytes:
    """rerun.common.v1alpha1.Tuid: two fixed64 fields."""
    return b"\x09" + struct.pack("<Q", time_ns) + b"\x11" + struct.pack("<Q", inc)


# --- ids ---------------------------------------------------------------------------


class _Ids:
    """Row and chunk ids numbered in file order."""

    def __init__(self) -> None:
        self.rows = 0
        self.chunks = 0

    def row_message(self) -> bytes:
        self.rows += 1
        return _tuid_message(EPOCH_NS, self.rows)

    def row_column(self, n: int) -> pa.Array:
        ids = np.empty(n, dtype=[("time", ">u8"), ("inc", ">u8")])
        ids["time"] = EPOCH_NS
        ids["inc"] = np.arange(self.rows + 1, self.rows + 1 + n, dtype=np.uint64)
        self.rows += n
        return pa.FixedSizeBinaryArray.from_buffers(
            pa.binary(16), n, [None, pa.py_buffer(ids.tobytes())]
        )

    def chunk(self) -> tuple[int, int]:
        self.chunks += 1
        return EPOCH_NS + 1, self.chunks


def _chunk_id_bytes(time_ns: int, inc: int) -> bytes:
    """A chunk id as the manifest stores it (big-endian time, then counter)."""
    return struct.pack(">QQ", time_ns, inc)


# --- arrow ------------------------------------------------------------------------


def _sorted_metadata(metadata: dict[bytes, bytes] | None) -> dict[bytes, bytes] | None:
    return None if metadata is None else dict(sorted(metadata.items()))


def _sorted_schema(schema: pa.Schema, *, fields_by_name: bool = False) -> pa.Schema:
    fields = [f.with_metadata(_sorted_metadata(f.metadata)) for f in schema]
    if fields_by_name:
        fields.sort(key=lambda f: f.name)
    return pa.schema(fields, metadata=_sorted_metadata(schema.metadata))


def _ipc_bytes(schema: pa.Schema, batches: list[pa.RecordBatch]) -> bytes:
    sink = pa.BufferOutputStream()
    with ipc.new_stream(sink, schema) as writer:
        for batch in batches:
            writer.write_batch(batch)
    return bytes(sink.getvalue().to_pybytes())


def _read_ipc(raw: bytes) -> tuple[pa.Schema, list[pa.RecordBatch]]:
    try:
        reader = ipc.open_stream(pa.py_buffer(raw))
        return reader.schema, list(reader)
    except pa.ArrowInvalid as exc:
        raise RecordingFormatError(f"a chunk's Arrow data does not decode ({exc})") from exc


def _lz4_decompress(raw: bytes, size: int | bytes | None) -> bytes:
    # LZ4 expands at most 255 times: a larger size is damage, not data to allocate for.
    if not isinstance(size, int) or size > 255 * len(raw) + 64:
        raise RecordingFormatError("a compressed payload's size is missing or impossible")
    return bytes(_LZ4.decompress(raw, decompressed_size=size).to_pybytes())


def _payload(msg: list[_Field]) -> bytes:
    raw = _get_bytes(msg, 5, "a chunk's payload")
    compression = _get(msg, 2)
    if compression == _COMPRESSION_LZ4:
        return _lz4_decompress(raw, _get(msg, 3))
    if compression in (None, 0, _COMPRESSION_OFF):
        return raw
    raise RecordingFormatError(f"chunk compression {compression!r} is not one rerun 0.41 writes")


def _first_row_id(batches: list[pa.RecordBatch]) -> bytes:
    """The chunk's first row id (big-endian, so bytes sort as ids): its logging order."""
    for batch in batches:
        if batch.num_rows:
            column = batch.column(batch.schema.get_field_index(_ROW_ID))
            return bytes(column[0].as_py())
    return b""


@dataclass
class _Chunk:
    """One Arrow message, decoded."""

    fields: list[_Field]
    schema: pa.Schema
    batches: list[pa.RecordBatch]

    @property
    def order(self) -> bytes:
        return _first_row_id(self.batches)


def _rewrite_chunk(
    chunk: _Chunk, ids: _Ids, store_ids: dict[bytes, bytes]
) -> tuple[bytes, bytes, int]:
    """The chunk's message with canonical ids; its chunk id (manifest form) and its
    uncompressed size."""
    schema, batches = chunk.schema, chunk.batches
    time_ns, inc = ids.chunk()
    metadata = dict(schema.metadata or {})
    if b"rerun:id" in metadata:
        metadata[b"rerun:id"] = f"chunk_{time_ns:016X}{inc:016x}".encode()
    schema = _sorted_schema(schema.with_metadata(metadata))
    row_index = schema.get_field_index(_ROW_ID)
    log_time = schema.get_field_index("log_time")
    out: list[pa.RecordBatch] = []
    for batch in batches:
        columns = list(batch.columns)
        columns[row_index] = ids.row_column(batch.num_rows)
        if log_time >= 0:
            columns[log_time] = pa.array(
                np.full(batch.num_rows, EPOCH_NS, dtype=np.int64), type=schema.field(log_time).type
            )
        out.append(pa.RecordBatch.from_arrays(columns, schema=schema))
    raw = _ipc_bytes(schema, out)
    store = _store_id(_get_bytes(chunk.fields, 1, "a chunk's store"), store_ids)
    fields = _set(chunk.fields, 1, store)
    fields = _set(fields, 2, _COMPRESSION_LZ4)
    fields = _set(fields, 3, len(raw))
    fields = _set(fields, 5, bytes(_LZ4.compress(raw).to_pybytes()))
    fields = _set(fields, 6, _tuid_message(time_ns, inc))
    return _encode(fields), _chunk_id_bytes(time_ns, inc), len(raw)


# --- stores ------------------------------------------------------------------------


def _store_id(message: bytes, store_ids: dict[bytes, bytes]) -> bytes:
    """A StoreId message with its recording id mapped (blueprints get derived ids)."""
    fields = _fields(message)
    name = _get(fields, 2)
    if not isinstance(name, bytes):
        raise RecordingFormatError("a store id has no name")
    return _encode(_set(fields, 2, store_ids.get(name, name)))


def _store_of(message: bytes) -> tuple[int, bytes]:
    fields = _fields(message)
    kind, name = _get(fields, 1), _get(fields, 2)
    if not isinstance(name, bytes):
        raise RecordingFormatError("a store id has no name")
    return (kind if isinstance(kind, int) else 0), name


def _canonical_store_ids(infos: list[bytes]) -> dict[bytes, bytes]:
    """Recording ids stay (trackpilot derives them from the run); each blueprint's id is
    derived from the recording's, numbered in file order."""
    stores = []
    for message in infos:
        info = _fields(_get_bytes(_fields(message), 2, "a store info"))
        stores.append(_store_of(_get_bytes(info, 2, "a store id")))
    recordings = sorted({name for kind, name in stores if kind == _RECORDING})
    if not recordings:
        raise RecordingFormatError("the file holds no recording store")
    mapping: dict[bytes, bytes] = {}
    for kind, name in stores:
        if kind == _BLUEPRINT and name not in mapping:
            derived = f"{recordings[0].decode()}/blueprint/{len(mapping)}"
            mapping[name] = str(uuid.uuid5(uuid.NAMESPACE_URL, derived)).encode()
    return mapping


# --- the footer ----------------------------------------------------------------------


def _rewrite_manifest(
    manifest: bytes, store_ids: dict[bytes, bytes], placed: dict[bytes, tuple[bytes, int, int, int]]
) -> tuple[tuple[int, bytes], bytes]:
    """One RrdManifest with the new chunk ids, offsets and sizes; its sort key."""
    fields = _fields(manifest)
    store = _store_id(_get_bytes(fields, 1, "a manifest's store id"), store_ids)
    key = _store_of(store)  # (kind, canonical name): recordings first
    fields = _set(fields, 1, store)
    # The stream's schema: its fields by name (rerun's own hash sorts them first, too).
    schema_msg = _fields(_get_bytes(fields, 2, "a manifest's schema"))
    stream_schema = ipc.read_schema(pa.py_buffer(_get_bytes(schema_msg, 1, "a manifest's schema")))
    schema_msg = _set(
        schema_msg,
        1,
        bytes(_sorted_schema(stream_schema, fields_by_name=True).serialize().to_pybytes()),
    )
    fields = _set(fields, 2, _encode(schema_msg))
    # The manifest proper: a dataframe, one row per chunk.
    part = _fields(_get_bytes(fields, 4, "a manifest's table"))
    raw = _get_bytes(part, 2, "a manifest's table")
    if _get(part, 3) == _COMPRESSION_LZ4:
        raw = _lz4_decompress(raw, _get(part, 4))
    schema, batches = _read_ipc(raw)
    table = pa.Table.from_batches(batches, schema=schema).combine_chunks()
    old_ids = [bytes(v) for v in table.column("chunk_id").to_pylist()]
    try:
        new = [placed[i] for i in old_ids]
    except KeyError as exc:
        raise RecordingFormatError("the footer names a chunk the file does not hold") from exc
    replaced = {
        "chunk_id": pa.array([n[0] for n in new], type=pa.binary(16)),
        "chunk_byte_offset": pa.array([n[1] for n in new], type=pa.uint64()),
        "chunk_byte_size": pa.array([n[2] for n in new], type=pa.uint64()),
        "chunk_byte_size_uncompressed": pa.array([n[3] for n in new], type=pa.uint64()),
    }
    schema = _sorted_schema(schema)
    columns = []
    for index, field in enumerate(schema):
        column = replaced.get(field.name, table.column(index).combine_chunks())
        if field.name.startswith("log_time:") and pa.types.is_timestamp(field.type):
            # The blueprint's wall-clock ranges: the epoch, as its rows now say.
            valid = np.asarray(column.is_valid())
            values = np.where(valid, EPOCH_NS, 0).astype(np.int64)
            column = pa.array(values, type=field.type, mask=~valid)
        if pa.types.is_fixed_size_binary(field.type) and column.type != field.type:
            column = column.cast(field.type)
        columns.append(column)
    order = np.argsort([n[1] for n in new], kind="stable")
    batch = pa.RecordBatch.from_arrays(columns, schema=schema).take(pa.array(order))
    raw = _ipc_bytes(schema, [batch])
    part = _set(part, 2, bytes(_LZ4.compress(raw).to_pybytes()))
    part = _set(part, 3, _COMPRESSION_LZ4)
    part = _set(part, 4, len(raw))
    fields = _set(fields, 4, _encode(part))
    # The schema's sha256 (field 3) stays: rerun hashes the fields sorted by name, so it
    # depends only on which fields there are.
    return key, _encode(fields)


# --- the file ------------------------------------------------------------------------


def _walk(data: bytes) -> Iterator[tuple[int, int, int]]:
    """Each whole message (kind, payload start, payload size) after the stream header,
    up to End; a message cut short (a crashed run's last) ends the walk."""
    off = _STREAM_HEADER
    while off + _MESSAGE_HEADER <= len(data):
        kind, size = struct.unpack_from("<QQ", data, off)
        start = off + _MESSAGE_HEADER
        if start + size > len(data):
            return
        yield kind, start, size
        if kind == _END:
            return
        off = start + size


def whole_messages_end(data: bytes) -> int:
    """Where a recording's last whole message ends (with the stream footer after End):
    a crashed run's file cut there drops only its half-written last message."""
    end = _STREAM_HEADER
    for kind, start, size in _walk(data):
        end = start + size + (_STREAM_FOOTER if kind == _END else 0)
    return min(end, len(data))


def _frames(data: bytes) -> tuple[list[tuple[int, int, int]], bytes]:
    """The messages (kind, payload start, payload size) up to and including End; the
    stream footer. Offsets, not copies: a long mission's file is large."""
    if len(data) < _STREAM_HEADER or data[:4] != _FOURCC:
        raise RecordingFormatError("not an RRD file of rerun 0.23 or later")
    frames = list(_walk(data))
    for kind, _, _ in frames:  # End, if there, is the last: the walk stops at it
        if kind not in (_STORE_INFO, _ARROW, _ACTIVATE, _END):
            raise RecordingFormatError(f"message kind {kind} is not one rerun 0.41 writes")
    if not frames or frames[-1][0] != _END:
        if whole_messages_end(data) < len(data):
            raise RecordingFormatError("the last message is cut short (a crashed run?)")
        raise RecordingFormatError("the file has no footer (a crashed run?)")
    _, start, size = frames[-1]
    footer = data[start + size :]
    if len(footer) != _STREAM_FOOTER or footer[20:28] != b"RRF2FOOT":
        raise RecordingFormatError("the stream footer is not rerun 0.41's")
    # Checked before it is recomputed, so that a damaged footer is not made valid.
    offset, length, crc = struct.unpack_from("<QQI", footer)
    if (offset, length) != (start, size) or crc != xxh32(
        data[start : start + size], _FOOTER_CRC_SEED
    ):
        raise RecordingFormatError("the footer's checksum does not match: the file is damaged")
    return frames, footer


def canonical_bytes(data: bytes) -> bytes:
    """The canonical form of a finished recording's bytes (see the module's docstring)."""
    return bytes(_canonical(data))


def _canonical(data: bytes) -> bytearray:
    # pyarrow's default pool (mimalloc) is ten times slower than malloc at this pattern
    # of one large buffer per chunk on this project's machines (measured: 0.3 s vs
    # 0.03 s for an office-floor run's 11 MB); the pool changes no byte of the output.
    previous = pa.default_memory_pool()
    pa.set_memory_pool(pa.system_memory_pool())
    try:
        return _rewrite(data)
    except RecordingFormatError:
        raise
    except (struct.error, pa.ArrowException, OSError, ValueError, IndexError, KeyError) as exc:
        # Damaged data inside a well-framed file (a payload that does not decode).
        raise RecordingFormatError(
            f"a message does not decode ({type(exc).__name__}: {exc})"
        ) from exc
    finally:
        pa.set_memory_pool(previous)


def _load_chunk(payload: bytes) -> tuple[bytes, _Chunk]:
    """An Arrow message's store and chunk, decoded."""
    fields = _fields(payload)
    _, store = _store_of(_get_bytes(fields, 1, "a chunk's store"))
    schema, batches = _read_ipc(_payload(fields))
    if schema.get_field_index(_ROW_ID) < 0:
        raise RecordingFormatError("a chunk has no row ids")
    return store, _Chunk(fields, schema, batches)


def _rewrite(data: bytes) -> bytearray:
    frames, footer = _frames(data)

    def payload_of(i: int) -> bytes:
        _, start, size = frames[i]
        return data[start : start + size]

    infos = [payload_of(i) for i, (kind, _, _) in enumerate(frames) if kind == _STORE_INFO]
    store_ids = _canonical_store_ids(infos)

    # Each store's chunks in logging order, put back where that store's chunks were.
    # Two passes, so that only one chunk at a time is held decoded: the order first.
    order: dict[bytes, list[tuple[bytes, int]]] = {}
    slots: list[bytes | None] = []
    for i, (kind, _, _) in enumerate(frames):
        store = None
        if kind == _ARROW:
            store, chunk = _load_chunk(payload_of(i))
            order.setdefault(store, []).append((chunk.order, i))
        slots.append(store)
    queues = {store: iter(sorted(items)) for store, items in order.items()}

    ids = _Ids()
    out = bytearray(data[:_STREAM_HEADER])
    placed: dict[bytes, tuple[bytes, int, int, int]] = {}
    end_payload = b""
    for i, (kind, _, _) in enumerate(frames):
        if kind == _ARROW:
            slot = slots[i]
            assert slot is not None
            _, chunk = _load_chunk(payload_of(next(queues[slot])[1]))
            payload, chunk_id, uncompressed = _rewrite_chunk(chunk, ids, store_ids)
            offset = len(out) + _MESSAGE_HEADER  # the manifest's offsets skip the header
            placed[_chunk_id_from(chunk.fields)] = (chunk_id, offset, len(payload), uncompressed)
        elif kind == _STORE_INFO:
            fields = _fields(payload_of(i))
            info = _fields(_get_bytes(fields, 2, "a store info"))
            info = _set(info, 2, _store_id(_get_bytes(info, 2, "a store id"), store_ids))
            fields = _set(fields, 1, ids.row_message())
            payload = _encode(_set(fields, 2, _encode(info)))
        elif kind == _ACTIVATE:
            fields = _fields(payload_of(i))
            payload = _encode(
                _set(fields, 1, _store_id(_get_bytes(fields, 1, "a blueprint id"), store_ids))
            )
        else:  # End: the footer, rewritten once every chunk has its place
            end = _fields(payload_of(i))
            manifests = [
                _rewrite_manifest(v, store_ids, placed)
                for n, _, v in end
                if n == 1 and isinstance(v, bytes)
            ]
            others = [f for f in end if f[0] != 1]
            manifests.sort(key=lambda m: m[0])
            payload = _encode([(1, 2, body) for _, body in manifests] + others)
            end_payload = payload
        out += struct.pack("<QQ", kind, len(payload))
        out += payload
    end_offset = len(out) - len(end_payload)
    out += struct.pack("<QQI", end_offset, len(end_payload), xxh32(end_payload, _FOOTER_CRC_SEED))
    out += footer[20:]
    return out


def _chunk_id_from(fields: list[_Field]) -> bytes:
    """The message's chunk id in the manifest's form."""
    tuid = _fields(_get_bytes(fields, 6, "a chunk's id"))
    time_ns, inc = _get(tuid, 1), _get(tuid, 2)
    if not isinstance(time_ns, bytes) or not isinstance(inc, bytes):
        raise RecordingFormatError("a chunk id is not a Tuid")
    return _chunk_id_bytes(struct.unpack("<Q", time_ns)[0], struct.unpack("<Q", inc)[0])


def canonicalise(path: Path) -> None:
    """Rewrite the finished recording at ``path`` in its canonical form.

    The canonical bytes are made in memory first (a refused file is left untouched),
    then written over the file in one write. Writing a new file and renaming it over
    the old one would be atomic, but costs 0.04-0.18 s for an 11 MB recording on this
    project's machines against 0.003 s in place (measured at the end of runs; probably
    the new file's block allocation behind the run log's fsyncs, not confirmed), a
    third of what recording may cost a run. What is given up: a process killed (SIGKILL, power)
    inside that one write of a few milliseconds leaves a torn file, which replays like
    a crashed run's. A file that grows is given its space before anything is written,
    so a full disk refuses the rewrite instead of tearing the file.
    """
    data = path.read_bytes()
    canonical = _canonical(data)
    if canonical == data:
        return
    with path.open("r+b") as f:
        if len(canonical) > len(data):
            os.posix_fallocate(f.fileno(), 0, len(canonical))
        f.write(canonical)
        f.truncate(len(canonical))
