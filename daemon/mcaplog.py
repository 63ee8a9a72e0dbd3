"""The one module that owns MCAP writing and reading in gaitsync.

Two kinds of channel, both read natively by Foxglove:

- JSON channels (``json`` + ``jsonschema``) for low-rate, human-shaped messages
  (supervisor events, log lines, the emulator's truth). JSON has no NaN or infinity:
  non-finite floats are written as ``null`` and read back as ``None``; finite doubles
  round-trip exactly (Python writes the shortest repr).
- CDR channels (``ros2msg`` + ``cdr``) for fixed-size binary records at the loop rate
  (ticks, CAN frames). The caller gives the ROS 2 message definition and the record
  bytes in CDR layout; each message is the 4-byte little-endian CDR encapsulation
  header followed by the record. They are written and read in bulk with NumPy, so an
  hour at 1 kHz (3.6 M ticks) is written for a few per cent of a core and read back in
  seconds, bit-exact by construction.

Chunks: messages are buffered per channel and every ``chunk_ms`` milliseconds each
channel with pending messages becomes one chunk (also when a channel's buffer
exceeds ``chunk_bytes``). A chunk therefore holds a single channel: a reader that
wants the ticks never decompresses the CAN frames, and vice versa. A process killed
with SIGKILL loses at most ``chunk_ms`` of data (plus what the OS had not written:
chunks are written and the stream flushed, not fsynced). Messages within a channel
are in log-time order; across channels the file order is by chunk, not by time.
Schemas, channels and metadata are written at the start of the data section, outside
chunks, and again in the summary; files rotate at a size or a duration
(``run.mcap``, ``run.0001.mcap``, ...), each with the same schemas, channels and
metadata.

Reading: ``read_messages`` (a generator, any channel) and ``read_records`` (fixed-size
CDR records of some topics as NumPy arrays, plus the messages of other topics) map the
file (``mmap``), list its top-level records in C (``gs_mcap_scan``: an hour of daemon
log has ~430 k of them), decompress only the chunks holding a wanted channel (known
from the message-index records after each chunk; a fixed-size topic's chunks by two
threads straight into one huge-page buffer) and view the records in place. A truncated file (no summary/footer, e.g. after SIGKILL) is read as far as it
goes and a damaged chunk ends the read there (the CRC of every chunk decoded one by
one is checked; the bulk path checks every record's structure); ``ReadResult.warning``
says which.
"""
from __future__ import annotations

import json
import math
import mmap
import os
import pathlib
import struct
import time
import zlib
from dataclasses import dataclass, field
from typing import Any, Iterator

import numpy as np

__all__ = ["McapLog", "read_messages", "read_records", "ReadResult", "Records",
           "NotMcapError", "sanitize", "CDR_LE"]

MAGIC = b"\x89MCAP0\r\n"
CDR_LE = b"\x00\x01\x00\x00"   # CDR encapsulation header: little-endian plain CDR

# MCAP opcodes (https://mcap.dev/spec)
OP_HEADER, OP_FOOTER, OP_SCHEMA, OP_CHANNEL, OP_MESSAGE = 0x01, 0x02, 0x03, 0x04, 0x05
OP_CHUNK, OP_MESSAGE_INDEX, OP_CHUNK_INDEX, OP_STATISTICS = 0x06, 0x07, 0x08, 0x0B
OP_METADATA, OP_METADATA_INDEX, OP_SUMMARY_OFFSET, OP_DATA_END = 0x0C, 0x0D, 0x0E, 0x0F

_MSG_HEAD = 2 + 4 + 8 + 8          # channel id, sequence, log time, publish time
_REC_HEAD = 1 + 8                  # opcode, record length


class NotMcapError(ValueError):
    """The file is not an MCAP file (wrong magic)."""


def sanitize(obj: Any) -> Any:
    """Replace non-finite floats by None, recursively (JSON has no NaN)."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: sanitize(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [sanitize(v) for v in obj]
    return obj


# -- record encoding --------------------------------------------------------------------
def _rec(op: int, body: bytes) -> bytes:
    return struct.pack("<BQ", op, len(body)) + body


def _s(text: str) -> bytes:
    b = text.encode()
    return struct.pack("<I", len(b)) + b


def _b(data: bytes) -> bytes:
    return struct.pack("<I", len(data)) + data


def _map(d: dict[str, str]) -> bytes:
    body = b"".join(_s(k) + _s(v) for k, v in d.items())
    return struct.pack("<I", len(body)) + body


def _msg_dtype(size: int) -> np.dtype:
    """One Message record with a ``size``-byte payload, packed (no alignment)."""
    return np.dtype([("op", "u1"), ("len", "<u8"), ("channel", "<u2"), ("seq", "<u4"),
                     ("log_time", "<u8"), ("publish_time", "<u8"), ("data", "u1", (size,))])


@dataclass
class _Channel:
    id: int
    topic: str
    schema_id: int
    schema_name: str
    schema_encoding: str
    schema_data: bytes
    message_encoding: str
    record_size: int = 0                      # CDR channels: payload bytes after CDR_LE
    seq: int = 0
    pending: list = field(default_factory=list)   # JSON: (t, bytes) or (times, records,
                                                  # offsets); CDR: (times, rows)
    pending_bytes: int = 0


class McapLog:
    """An MCAP writer: JSON and CDR channels, one channel per chunk, time-bounded
    chunks, rotation by size or duration."""

    def __init__(self, path: str | os.PathLike, *, chunk_ms: float = 50.0,
                 rotate_bytes: int = 0, rotate_seconds: float = 0.0,
                 metadata: dict[str, dict[str, str]] | None = None,
                 compression: str = "zstd", chunk_bytes: int = 1 << 20):
        if chunk_ms <= 0:
            raise ValueError("chunk_ms must be > 0")
        if compression not in ("zstd", "lz4", "none"):
            raise ValueError(f"compression {compression!r}: expected zstd, lz4 or none")
        self.base = pathlib.Path(path)
        self.chunk_ns = int(chunk_ms * 1e6)
        self.chunk_bytes = int(chunk_bytes)
        self.rotate_bytes = int(rotate_bytes)
        self.rotate_ns = int(rotate_seconds * 1e9)
        self.compression = "" if compression == "none" else compression
        if compression == "zstd":
            import zstandard
            self._compress = zstandard.ZstdCompressor(level=3).compress
        elif compression == "lz4":
            import lz4.frame
            self._compress = lz4.frame.compress
        else:
            self._compress = bytes
        self.metadata = dict(metadata or {})
        self.files: list[pathlib.Path] = []
        self.messages = 0
        self._chans: list[_Channel] = []
        self._open_file()

    # -- file management ---------------------------------------------------
    def _next_path(self) -> pathlib.Path:
        n = len(self.files)
        if n == 0:
            return self.base
        return self.base.with_name(f"{self.base.stem}.{n:04d}{self.base.suffix}")

    def _open_file(self) -> None:
        path = self._next_path()
        self._stream = open(path, "wb")
        self.files.append(path)
        self._opened_ns = time.monotonic_ns()
        self._last_flush_ns = self._opened_ns
        self._chunk_index: list[bytes] = []
        self._meta_index: list[bytes] = []
        self._counts: dict[int, int] = {}
        self._t_range = [0, 0]
        self._n_messages = 0
        self._n_chunks = 0
        self._out(MAGIC + _rec(OP_HEADER, _s("") + _s("gaitsync")))
        for name, data in self.metadata.items():
            self._write_metadata(name, data)
        for ch in self._chans:
            self._out(self._schema_rec(ch) + self._channel_rec(ch))

    def _out(self, data: bytes) -> int:
        pos = self._stream.tell()
        self._stream.write(data)
        return pos

    def _write_metadata(self, name: str, data: dict[str, str]) -> None:
        rec = _rec(OP_METADATA, _s(name) + _map(data))
        pos = self._out(rec)
        self._meta_index.append(_rec(OP_METADATA_INDEX,
                                     struct.pack("<QQ", pos, len(rec)) + _s(name)))

    @staticmethod
    def _schema_rec(ch: _Channel) -> bytes:
        return _rec(OP_SCHEMA, struct.pack("<H", ch.schema_id) + _s(ch.schema_name)
                    + _s(ch.schema_encoding) + _b(ch.schema_data))

    @staticmethod
    def _channel_rec(ch: _Channel) -> bytes:
        return _rec(OP_CHANNEL, struct.pack("<HH", ch.id, ch.schema_id) + _s(ch.topic)
                    + _s(ch.message_encoding) + _map({}))

    def _maybe_rotate(self) -> None:
        now = time.monotonic_ns()
        too_big = self.rotate_bytes and self._stream.tell() >= self.rotate_bytes
        too_old = self.rotate_ns and now - self._opened_ns >= self.rotate_ns
        if too_big or too_old:
            self._finish_file()
            self._open_file()

    def _finish_file(self) -> None:
        self._close_chunks()
        out = self._out
        out(_rec(OP_DATA_END, struct.pack("<I", 0)))
        summary_start = self._stream.tell()
        groups: list[tuple[int, int, int]] = []

        def group(op: int, records: list[bytes]) -> None:
            if records:
                start = out(b"".join(records))
                groups.append((op, start, self._stream.tell() - start))

        group(OP_SCHEMA, [self._schema_rec(ch) for ch in self._chans])
        group(OP_CHANNEL, [self._channel_rec(ch) for ch in self._chans])
        counts = b"".join(struct.pack("<HQ", cid, n) for cid, n in sorted(self._counts.items()))
        group(OP_STATISTICS, [_rec(OP_STATISTICS, struct.pack(
            "<QHIIIIQQ", self._n_messages, len(self._chans), len(self._chans), 0,
            len(self._meta_index), self._n_chunks, *self._t_range)
            + struct.pack("<I", len(counts)) + counts)])
        group(OP_CHUNK_INDEX, self._chunk_index)
        group(OP_METADATA_INDEX, self._meta_index)
        offsets_start = self._stream.tell()
        out(b"".join(_rec(OP_SUMMARY_OFFSET, struct.pack("<BQQ", *g)) for g in groups))
        self._out(_rec(OP_FOOTER, struct.pack("<QQI", summary_start, offsets_start, 0)) + MAGIC)
        self._stream.close()

    # -- chunks --------------------------------------------------------------
    def _close_chunks(self) -> None:
        for ch in self._chans:
            if ch.pending:
                self._write_chunk(ch)
        self._stream.flush()

    def _write_chunk(self, ch: _Channel) -> None:
        if ch.record_size:
            times = np.concatenate([t for t, _ in ch.pending])
            rows = np.concatenate([r for _, r in ch.pending])
            n = len(times)
            recs = np.empty(n, _msg_dtype(len(CDR_LE) + ch.record_size))
            recs["op"] = OP_MESSAGE
            recs["len"] = _MSG_HEAD + len(CDR_LE) + ch.record_size
            recs["channel"] = ch.id
            recs["seq"] = (np.arange(ch.seq, ch.seq + n) & 0xFFFFFFFF).astype("<u4")
            recs["log_time"] = times
            recs["publish_time"] = times
            recs["data"][:, :len(CDR_LE)] = np.frombuffer(CDR_LE, np.uint8)
            recs["data"][:, len(CDR_LE):] = rows
            data = recs.tobytes()
            offsets = np.arange(n, dtype="<u8") * recs.dtype.itemsize
        elif all(len(p) == 2 for p in ch.pending):
            times = np.fromiter((t for t, _ in ch.pending), "<u8", len(ch.pending))
            n = len(times)
            parts, offsets, pos = [], np.empty(n, "<u8"), 0
            for i, (t, d) in enumerate(ch.pending):
                r = struct.pack("<BQHIQQ", OP_MESSAGE, _MSG_HEAD + len(d), ch.id,
                                (ch.seq + i) & 0xFFFFFFFF, t, t) + d
                offsets[i] = pos
                pos += len(r)
                parts.append(r)
            data = b"".join(parts)
        else:                                   # records of write_message_records
            times = np.concatenate([p[0] for p in ch.pending])
            ends = np.cumsum([len(p[1]) for p in ch.pending])
            offsets = np.concatenate([p[2] + np.uint64(e - len(p[1]))
                                      for p, e in zip(ch.pending, ends)])
            data = b"".join(p[1] for p in ch.pending)
            n = len(times)
        ch.seq += n
        ch.pending, ch.pending_bytes = [], 0
        t0, t1 = int(times.min()), int(times.max())
        packed = self._compress(data)
        chunk = _rec(OP_CHUNK, struct.pack("<QQQI", t0, t1, len(data), zlib.crc32(data))
                     + _s(self.compression) + struct.pack("<Q", len(packed)) + packed)
        start = self._out(chunk)
        index = np.empty(n, [("t", "<u8"), ("off", "<u8")])
        index["t"], index["off"] = times, offsets
        mi = _rec(OP_MESSAGE_INDEX, struct.pack("<HI", ch.id, index.nbytes) + index.tobytes())
        mi_start = self._out(mi)
        self._chunk_index.append(_rec(OP_CHUNK_INDEX, struct.pack(
            "<QQQQ", t0, t1, start, len(chunk)) + _map_u16_u64({ch.id: mi_start})
            + struct.pack("<Q", len(mi)) + _s(self.compression)
            + struct.pack("<QQ", len(packed), len(data))))
        self._n_chunks += 1
        self._counts[ch.id] = self._counts.get(ch.id, 0) + n
        self._t_range = [t0 if not self._n_messages else min(self._t_range[0], t0),
                         max(self._t_range[1], t1)]
        self._n_messages += n

    # -- public API ----------------------------------------------------------
    def _add(self, ch: _Channel) -> int:
        self._chans.append(ch)
        self._out(self._schema_rec(ch) + self._channel_rec(ch))
        return len(self._chans) - 1

    def channel(self, topic: str, schema_name: str, schema: dict) -> int:
        """Register a JSON channel (``jsonschema``); returns its handle for ``write``."""
        n = len(self._chans) + 1
        return self._add(_Channel(n, topic, n, schema_name, "jsonschema",
                                  json.dumps(schema).encode(), "json"))

    def cdr_channel(self, topic: str, schema_name: str, msgdef: str, record_size: int) -> int:
        """Register a CDR channel with a ROS 2 message definition (``ros2msg``) whose
        CDR encoding is exactly ``record_size`` bytes; returns its handle for
        ``write_records``."""
        n = len(self._chans) + 1
        return self._add(_Channel(n, topic, n, schema_name, "ros2msg", msgdef.encode(),
                                  "cdr", record_size=int(record_size)))

    def add_metadata(self, name: str, data: dict[str, str]) -> None:
        """Metadata record, repeated in every rotated file."""
        self.metadata[name] = dict(data)
        self._write_metadata(name, dict(data))

    def write(self, handle: int, log_time_ns: int, obj: Any) -> None:
        """Write one message (a JSON-able object) on the JSON channel ``handle``."""
        data = json.dumps(sanitize(obj), separators=(",", ":"), allow_nan=False).encode()
        self.write_raw(handle, log_time_ns, data)

    def write_raw(self, handle: int, log_time_ns: int, data: bytes) -> None:
        """Write one message already encoded by the caller (for a JSON channel: valid
        JSON matching its schema, no NaN or Infinity tokens)."""
        ch = self._chans[handle]
        if ch.record_size:
            raise ValueError(f"{ch.topic} is a CDR channel: use write_records")
        ch.pending.append((int(log_time_ns), bytes(data)))
        self._queued(ch, 1, len(data))

    def channel_id(self, handle: int) -> int:
        """The MCAP channel id of ``handle`` (for records built by the caller)."""
        return self._chans[handle].id

    def write_message_records(self, handle: int, log_times_ns: Any, data: bytes,
                              offsets: Any) -> None:
        """Write ``n`` complete MCAP Message records built by the caller on the JSON
        channel ``handle``: ``data`` holds them back to back (opcode, length, this
        channel's id, the caller's sequence numbers, log and publish time, JSON), record
        i starting at ``offsets[i]``, logged at ``log_times_ns[i]``. For a producer
        that encodes in C at the loop rate (the emulator's truth ticks); the channel
        must get no ``write`` / ``write_raw`` messages in the same chunk."""
        ch = self._chans[handle]
        if ch.record_size:
            raise ValueError(f"{ch.topic} is a CDR channel: use write_records")
        times = np.array(log_times_ns, "<u8").reshape(-1)
        offs = np.array(offsets, "<u8").reshape(-1)
        if len(times) != len(offs):
            raise ValueError(f"{ch.topic}: {len(times)} log times for {len(offs)} records")
        if len(times):
            ch.pending.append((times, bytes(data), offs))
            self._queued(ch, len(times), len(data))

    def write_records(self, handle: int, log_times_ns: Any, rows: Any) -> None:
        """Write ``n`` CDR records on ``handle``: ``log_times_ns`` (n,) and ``rows`` in
        CDR layout: an (n, record_size) uint8 array, a structured array whose itemsize
        is record_size, or bytes of n * record_size."""
        ch = self._chans[handle]
        if not ch.record_size:
            raise ValueError(f"{ch.topic} is a JSON channel: use write")
        if isinstance(rows, (bytes, bytearray, memoryview)):
            rows = np.frombuffer(rows, np.uint8)
        elif isinstance(rows, np.ndarray) and rows.dtype.names:
            if rows.dtype.itemsize != ch.record_size:
                raise ValueError(f"{ch.topic}: records of {rows.dtype.itemsize} bytes, the "
                                 f"channel's are {ch.record_size}")
            rows = np.ascontiguousarray(rows).view(np.uint8)
        rows = np.asarray(rows, np.uint8).reshape(-1, ch.record_size)
        times = np.asarray(log_times_ns, "<u8").reshape(-1)
        if len(times) != len(rows):
            raise ValueError(f"{ch.topic}: {len(times)} log times for {len(rows)} records")
        if len(times):
            ch.pending.append((times.copy(), rows.copy()))
            self._queued(ch, len(times), rows.nbytes)

    def _queued(self, ch: _Channel, n: int, nbytes: int) -> None:
        ch.pending_bytes += nbytes
        self.messages += n
        if ch.pending_bytes >= self.chunk_bytes:
            self._write_chunk(ch)
        self.tick()

    def tick(self) -> None:
        """Close the chunks if they are older than chunk_ms; rotate if due. Cheap."""
        now = time.monotonic_ns()
        if now - self._last_flush_ns >= self.chunk_ns:
            self.flush()
            self._maybe_rotate()

    def flush(self) -> None:
        """Close every channel's pending chunk and flush the stream (no fsync)."""
        self._close_chunks()
        self._last_flush_ns = time.monotonic_ns()

    def close(self) -> None:
        if self._stream.closed:
            return
        self._finish_file()

    def __enter__(self) -> "McapLog":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _map_u16_u64(d: dict[int, int]) -> bytes:
    body = b"".join(struct.pack("<HQ", k, v) for k, v in d.items())
    return struct.pack("<I", len(body)) + body


# -- reading ------------------------------------------------------------------------------
@dataclass
class ReadResult:
    """What a read found besides the messages themselves."""

    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    topics: dict[str, str] = field(default_factory=dict)  # topic -> schema name
    encodings: dict[str, str] = field(default_factory=dict)  # topic -> message encoding
    schemas: dict[str, bytes] = field(default_factory=dict)  # topic -> schema data
    counts: dict[str, int] = field(default_factory=dict)       # messages read, per topic
    all_counts: dict[str, int] = field(default_factory=dict)   # every message, per topic
    complete: bool = False
    warning: str | None = None


@dataclass
class Records:
    """Fixed-size CDR records of one topic: ``log_time`` (n,) uint64 and ``data``
    (n, record_size) uint8, the payload after the CDR header (rows may be a strided
    view into the decompressed chunks: use ``view`` for a structured array)."""

    log_time: np.ndarray
    data: np.ndarray

    def view(self, dtype: Any) -> np.ndarray:
        """The records as a structured array of ``dtype`` (its itemsize = the record
        size), without a copy."""
        dtype = np.dtype(dtype)
        if len(self.data) == 0:
            return np.zeros(0, dtype)
        if self.data.shape[1] != dtype.itemsize:
            raise McapFormatError(f"records of {self.data.shape[1]} bytes, the layout "
                                  f"says {dtype.itemsize}")
        return self.data.view(dtype)[:, 0]


class McapFormatError(ValueError):
    """The file is MCAP but a record inside it is malformed."""


# one row of gs_mcap_scan (csrc/gs_mcap.h)
_SCAN_DTYPE = np.dtype([("offset", "<u8"), ("length", "<u8"), ("data_offset", "<u8"),
                        ("data_length", "<u8"), ("usize", "<u8"), ("opcode", "<u4"),
                        ("channel", "<u4"), ("compression", "<u4"), ("bad", "<u4")])
_COMP_NONE, _COMP_ZSTD, _COMP_LZ4 = 0, 1, 2
_SCAN_BATCH = 1 << 16


class _Reader:
    """One file: its top-level records scanned in C (``gs_mcap_scan``), definitions
    parsed, chunks decoded on demand."""

    def __init__(self, path: pathlib.Path, res: ReadResult):
        self.path, self.res = path, res
        self.schemas: dict[int, tuple[str, bytes]] = {}
        self.channels: dict[int, tuple[str, str]] = {}      # id -> (topic, encoding)
        with open(path, "rb") as f:
            if f.read(len(MAGIC)) != MAGIC:
                raise NotMcapError(f"{path}: not an MCAP file (bad magic)")
            size = os.fstat(f.fileno()).st_size
            self.buf = memoryview(mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ))
        self.rows, end = self._scan(size)
        footer = self.rows[self.rows["opcode"] == OP_FOOTER]
        self.complete = bool(len(footer)) and bytes(self.buf[end:end + len(MAGIC)]) == MAGIC
        self.damaged = bool(np.any(self.rows["bad"]))
        for i in np.flatnonzero(np.isin(self.rows["opcode"], (OP_SCHEMA, OP_CHANNEL,
                                                                 OP_METADATA))):
            self._definition(int(self.rows["opcode"][i]), self._body(self.rows[i]))

    def _scan(self, size: int) -> tuple[np.ndarray, int]:
        from gaitsync._ffi import ffi, lib
        assert ffi.sizeof("gs_mcap_rec_t") == _SCAN_DTYPE.itemsize
        src = ffi.from_buffer("uint8_t[]", self.buf)
        out = np.empty(_SCAN_BATCH, _SCAN_DTYPE)
        nxt = ffi.new("uint64_t *")
        parts, pos = [], len(MAGIC)
        while True:
            n = lib.gs_mcap_scan(src, size, pos, ffi.from_buffer("gs_mcap_rec_t[]", out),
                                 _SCAN_BATCH, nxt)
            parts.append(out[:n].copy())
            pos = nxt[0]
            if n < _SCAN_BATCH or (n and out["opcode"][n - 1] == OP_FOOTER):
                break
        return np.concatenate(parts), pos

    def _body(self, row: Any) -> memoryview:
        o = int(row["offset"]) + _REC_HEAD
        return self.buf[o:o + int(row["length"])]

    # small parsers over a buffer ------------------------------------------------
    @staticmethod
    def _str(buf: Any, pos: int) -> tuple[str, int]:
        (n,) = struct.unpack_from("<I", buf, pos)
        return bytes(buf[pos + 4:pos + 4 + n]).decode(), pos + 4 + n

    def _strmap(self, buf: Any, pos: int) -> tuple[dict[str, str], int]:
        (n,) = struct.unpack_from("<I", buf, pos)
        end, out, p = pos + 4 + n, {}, pos + 4
        while p < end:
            k, p = self._str(buf, p)
            v, p = self._str(buf, p)
            out[k] = v
        return out, end

    def _definition(self, op: int, body: Any) -> None:
        """Schema, Channel or Metadata record (top level or inside a chunk)."""
        try:
            if op == OP_SCHEMA:
                (sid,) = struct.unpack_from("<H", body, 0)
                name, p = self._str(body, 2)
                _enc, p = self._str(body, p)
                (n,) = struct.unpack_from("<I", body, p)
                self.schemas[sid] = (name, bytes(body[p + 4:p + 4 + n]))
            elif op == OP_CHANNEL:
                cid, sid = struct.unpack_from("<HH", body, 0)
                topic, p = self._str(body, 4)
                enc, _ = self._str(body, p)
                self.channels[cid] = (topic, enc)
                name, data = self.schemas.get(sid, ("", b""))
                self.res.topics[topic] = name
                self.res.encodings[topic] = enc
                self.res.schemas[topic] = data
            elif op == OP_METADATA:
                name, p = self._str(body, 0)
                self.res.metadata[name], _ = self._strmap(body, p)
        except (struct.error, UnicodeDecodeError) as exc:
            raise McapFormatError(f"{self.path}: a malformed definition record "
                                  f"(opcode {op}): {exc}") from None

    def chunk_table(self) -> tuple[np.ndarray, np.ndarray, list[tuple[int, dict[int, int]]]]:
        """Chunk rows; for each, its only channel (-1: none or several) and message
        count per its message indexes; and (row, {channel: count}) of the chunks with
        several channels."""
        rows = self.rows
        is_chunk = rows["opcode"] == OP_CHUNK
        chunks = rows[is_chunk]
        mi = rows[rows["opcode"] == OP_MESSAGE_INDEX]
        owner = np.searchsorted(chunks["offset"], mi["offset"], side="right") - 1
        ok = owner >= 0
        mi, owner = mi[ok], owner[ok]
        n_mi = np.bincount(owner, minlength=len(chunks))
        channel = np.full(len(chunks), -1, np.int64)
        count = np.zeros(len(chunks), np.int64)
        one = n_mi[owner] == 1
        channel[owner[one]] = mi["channel"][one]
        count[owner[one]] = mi["usize"][one]
        several: dict[int, dict[int, int]] = {}
        for k in np.flatnonzero(~one):
            several.setdefault(int(owner[k]), {})[int(mi["channel"][k])] = int(mi["usize"][k])
        return chunks, np.stack([channel, count]), sorted(several.items())

    def decompress_one(self, row: Any) -> Any:
        """One chunk's records, its CRC checked (the bulk path checks each record's
        structure in C instead: a CRC pass over an hour of ticks costs ~1 s)."""
        rec_off = int(row["offset"])
        out = self._inflate(rec_off, int(row["data_offset"]), int(row["data_length"]),
                            int(row["usize"]), int(row["compression"]))
        crc = struct.unpack_from("<I", self.buf, rec_off + _REC_HEAD + 24)[0]   # 0: none
        if crc and zlib.crc32(out) != crc:
            raise McapFormatError(f"{self.path}: the chunk at offset {rec_off} fails its CRC")
        return out

    def _inflate(self, rec_off: int, o: int, n: int, usize: int, comp: int) -> Any:
        """A chunk's records, decompressed (a view of the file when stored plain)."""
        data = self.buf[o:o + n]
        if comp == _COMP_NONE:
            return data
        if comp not in (_COMP_ZSTD, _COMP_LZ4):
            raise McapFormatError(f"{self.path}: the chunk at offset {rec_off} "
                                  f"has an unsupported compression")
        try:
            if comp == _COMP_ZSTD:
                import zstandard
                out = zstandard.ZstdDecompressor().decompress(data, max_output_size=usize)
            else:
                import lz4.frame
                out = lz4.frame.decompress(data)
        except Exception as exc:    # zstandard.ZstdError, lz4's RuntimeError
            raise McapFormatError(f"{self.path}: the chunk at offset {rec_off} "
                                  f"does not decompress ({exc})") from None
        if len(out) != usize:
            raise McapFormatError(f"{self.path}: the chunk at offset {rec_off} "
                                  f"decompresses to {len(out)} bytes, not {usize}")
        return out

    def decompress_many(self, chunks: np.ndarray) -> np.ndarray:
        """The uncompressed records of many chunks, concatenated in file order, as one
        uint8 array on huge pages (gaitsync.hugemem). Two threads, each with its own
        zstd context, decompress halves of the chunks straight into their places
        (libzstd releases the GIL). Measured on the hour's ticks: 1.45 s, against 1.95 s
        for libzstd's batch API plus a copy into place."""
        from concurrent.futures import ThreadPoolExecutor

        from gaitsync import hugemem
        sizes = chunks["usize"].astype(np.int64)
        ends = np.cumsum(sizes)
        out = hugemem.empty(int(ends[-1]) if len(ends) else 0, np.uint8)
        view = memoryview(out)
        rows = list(zip(chunks["offset"].tolist(), chunks["data_offset"].tolist(),
                        chunks["data_length"].tolist(), sizes.tolist(), ends.tolist(),
                        chunks["compression"].tolist()))

        def work(lo: int, hi: int) -> None:
            import zstandard
            dctx = zstandard.ZstdDecompressor()
            for rec_off, o, n, usize, end, comp in rows[lo:hi]:
                dst = view[end - usize:end]
                if comp != _COMP_ZSTD:
                    dst[:] = memoryview(self._inflate(rec_off, o, n, usize, comp))
                    continue
                got = 0
                try:
                    with dctx.stream_reader(self.buf[o:o + n], read_size=n + 16) as src:
                        while got < usize:
                            k = src.readinto(dst[got:])
                            if k == 0:
                                break
                            got += k
                except zstandard.ZstdError as exc:
                    raise McapFormatError(f"{self.path}: the chunk at offset {rec_off} "
                                          f"does not decompress ({exc})") from None
                if got != usize:
                    raise McapFormatError(f"{self.path}: the chunk at offset {rec_off} "
                                          f"decompresses to {got} bytes, not {usize}")

        half = len(rows) // 2
        if half < 32:
            work(0, len(rows))
        else:
            with ThreadPoolExecutor(max_workers=2) as pool:
                for f in [pool.submit(work, 0, half), pool.submit(work, half, len(rows))]:
                    f.result()          # re-raises a damaged chunk's McapFormatError
        return out

    def records(self, buf: Any) -> Iterator[tuple[int, Any]]:
        """(opcode, body) of each record in a chunk's uncompressed records."""
        pos, size = 0, len(buf)
        while pos + _REC_HEAD <= size:
            op, n = struct.unpack_from("<BQ", buf, pos)
            if pos + _REC_HEAD + n > size:
                raise McapFormatError(f"{self.path}: a record overruns its chunk")
            yield op, buf[pos + _REC_HEAD:pos + _REC_HEAD + n]
            pos += _REC_HEAD + n


def _count(table: dict[str, int], topic: str, n: int) -> None:
    table[topic] = table.get(topic, 0) + n


def _truncation_warning(r: _Reader) -> None:
    if r.res.warning is None and not r.complete:
        r.res.warning = (f"{r.path}: log is truncated (no footer; crashed or still being "
                         f"written): read up to the last whole chunk")


def _plan(r: _Reader, fixed: set[str], topics: set[str] | None
          ) -> tuple[dict[str, np.ndarray], list[Any]]:
    """Split the file's chunks: per fixed topic, its single-channel chunks (decoded in
    bulk); every other chunk holding a wanted or unknown channel, and every message
    outside chunks, in file order (decoded one by one); the rest skipped, their
    messages counted from the index."""
    res = r.res
    chunks, (channel, count), several = r.chunk_table()
    wanted_ids = {cid for cid, (t, _e) in r.channels.items()
                  if t in fixed or topics is None or t in topics}
    known = np.zeros(65536 + 1, bool)
    want = np.zeros(65536 + 1, bool)
    known[list(r.channels)] = True
    want[list(wanted_ids)] = True
    single = channel >= 0
    ch = np.where(single, channel, 65536)
    skip = single & known[ch] & ~want[ch]
    for cid in np.unique(channel[skip]):
        _count(res.all_counts, r.channels[int(cid)][0], int(count[skip & (channel == cid)].sum()))
    bulk: dict[str, np.ndarray] = {}
    fixed_ids = {cid: t for cid, (t, _e) in r.channels.items() if t in fixed}
    generic_mask = ~skip
    for cid, topic in fixed_ids.items():
        sel = single & (channel == cid)
        bulk[topic] = chunks[sel]
        generic_mask &= ~sel
    for i, counts in several:
        if all(c in r.channels and c not in wanted_ids for c in counts):
            generic_mask[i] = False
            for c, n in counts.items():
                _count(res.all_counts, r.channels[c][0], n)
    generic = list(chunks[generic_mask])
    generic += list(r.rows[r.rows["opcode"] == OP_MESSAGE])
    generic.sort(key=lambda row: int(row["offset"]))
    return bulk, generic


def _bulk_records(r: _Reader, topic: str, chunks: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
    """All records of a fixed-size topic's chunks as (log times, payload rows), or
    None when they are not all Message records of one size (then decoded one by one)."""
    if not len(chunks):
        return np.empty(0, "<u8"), np.empty((0, 0), np.uint8)
    from gaitsync._ffi import ffi, lib
    buf = r.decompress_many(chunks)
    if len(buf) < _REC_HEAD + _MSG_HEAD:
        return None
    n0 = int(np.frombuffer(buf[1:9], "<u8")[0])
    size = _REC_HEAD + n0
    if n0 < _MSG_HEAD + len(CDR_LE) or len(buf) % size:
        return None
    recs = buf.view(_msg_dtype(n0 - _MSG_HEAD))
    cid = int(recs["channel"][0])
    # one pass in C over every record: opcode, length, channel, CDR header
    first_bad = lib.gs_mcap_check_messages(ffi.from_buffer("uint8_t[]", buf), len(buf), size,
                                           cid, CDR_LE)
    if first_bad != len(recs):
        bad = recs[first_bad]
        if bad["op"] == OP_MESSAGE and bad["len"] == n0 and bad["channel"] == cid:
            raise McapFormatError(f"{r.path}: {topic}: not little-endian CDR")
        return None
    _count(r.res.all_counts, topic, len(recs))
    _count(r.res.counts, topic, len(recs))
    return recs["log_time"].copy(), recs["data"][:, len(CDR_LE):]   # a view: no copy


def _generic(r: _Reader, items: list[Any], fixed: set[str], topics: set[str] | None
             ) -> Iterator[tuple[str, Any, Any]]:
    def wanted(topic: str) -> bool:
        return topic in fixed or topics is None or topic in topics

    for row in items:
        if int(row["opcode"]) == OP_MESSAGE:
            o = int(row["offset"])
            buf = r.buf[o:o + _REC_HEAD + int(row["length"])]
        else:
            if row["bad"]:
                raise McapFormatError(f"{r.path}: a chunk record at offset "
                                      f"{int(row['offset'])} is malformed")
            buf = r.decompress_one(row)
        yield from _chunk_messages(r, buf, fixed, wanted)


def _chunk_messages(r: _Reader, buf: Any, fixed: set[str],
                    wanted: Any) -> Iterator[tuple[str, Any, Any]]:
    res = r.res
    for op, body in r.records(memoryview(buf)):
        if op != OP_MESSAGE:
            r._definition(op, body)
            continue
        cid, _seq, t = struct.unpack_from("<HIQ", body, 0)
        if cid not in r.channels:
            continue
        topic, enc = r.channels[cid]
        _count(res.all_counts, topic, 1)
        if not wanted(topic):
            continue
        _count(res.counts, topic, 1)
        data = bytes(body[_MSG_HEAD:])
        if topic in fixed:
            if data[:len(CDR_LE)] != CDR_LE:
                raise McapFormatError(f"{r.path}: {topic}: not little-endian CDR")
            yield topic, np.array([t], "<u8"), np.frombuffer(data, np.uint8)[None,
                                                                            len(CDR_LE):]
        elif enc == "json":
            yield topic, t, json.loads(data)
        else:
            yield topic, t, data


def _open(path: str | os.PathLike, res: ReadResult) -> _Reader:
    r = _Reader(pathlib.Path(path), res)
    res.complete = r.complete
    return r


def read_messages(path: str | os.PathLike, topics: set[str] | None = None,
                  result: ReadResult | None = None) -> Iterator[tuple[str, int, Any]]:
    """Yield ``(topic, log_time_ns, message)`` in file order: JSON decoded, other
    encodings as the raw message bytes (CDR: with its 4-byte header).

    Reads a truncated file as far as it goes; ``result`` (if given) is filled with
    metadata, channels, counts and a warning naming what was missing. Raises
    ``NotMcapError`` for a file that does not start with the MCAP magic.
    """
    res = result if result is not None else ReadResult()
    r = _open(path, res)
    _bulk, items = _plan(r, set(), topics)
    try:
        yield from _generic(r, items, set(), topics)
    except (struct.error, UnicodeDecodeError, json.JSONDecodeError, McapFormatError) as exc:
        res.warning = f"{r.path}: log is damaged after the last good chunk ({exc})"
    _truncation_warning(r)


def read_records(path: str | os.PathLike, fixed: set[str],
                 topics: set[str] | None = None, result: ReadResult | None = None
                 ) -> tuple[dict[str, Records], list[tuple[str, int, Any]]]:
    """Read the fixed-size CDR topics ``fixed`` as NumPy arrays, and the messages of
    ``topics`` (None: all others) as a list like ``read_messages`` yields them. A
    topic of ``fixed`` absent from the file comes back with zero records; records of
    one topic that differ in size raise ``McapFormatError``."""
    res = result if result is not None else ReadResult()
    fixed = set(fixed)
    topics = set(topics) if topics is not None else None
    r = _open(path, res)
    bulk, items = _plan(r, fixed, topics)
    parts: dict[str, list[tuple[np.ndarray, np.ndarray]]] = {t: [] for t in fixed}
    for topic, chunks in bulk.items():
        try:
            got = _bulk_records(r, topic, chunks)
        except McapFormatError:
            got = None             # a damaged chunk: read one by one up to it
        if got is None:            # or not uniform: decode those chunks one by one
            items = sorted(items + list(chunks), key=lambda row: int(row["offset"]))
        elif len(got[0]):
            parts[topic].append(got)
    others: list[tuple[str, int, Any]] = []
    try:
        for topic, t, m in _generic(r, items, fixed, topics):
            if topic in fixed:
                parts[topic].append((t, m))
            else:
                others.append((topic, t, m))
    except (struct.error, UnicodeDecodeError, json.JSONDecodeError, McapFormatError) as exc:
        res.warning = f"{r.path}: log is damaged after the last good chunk ({exc})"
    _truncation_warning(r)
    out = {}
    for topic in fixed:
        ps = parts[topic]
        sizes = {p[1].shape[1] for p in ps}
        if len(sizes) > 1:
            raise McapFormatError(f"{path}: {topic}: records of {sorted(sizes)} bytes in "
                                  f"one file")
        if not ps:
            out[topic] = Records(np.empty(0, "<u8"), np.empty((0, 0), np.uint8))
            continue
        times = ps[0][0] if len(ps) == 1 else np.concatenate([p[0] for p in ps])
        data = ps[0][1] if len(ps) == 1 else np.concatenate([p[1] for p in ps])
        if len(ps) > 1 and np.any(np.diff(times.astype(np.int64)) < 0):
            order = np.argsort(times, kind="stable")
            times, data = times[order], data[order]
        out[topic] = Records(times, data)
    return out, others
