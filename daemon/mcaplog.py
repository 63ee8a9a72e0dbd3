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
CDR records of some topics as NumPy arrays, plus the messages of other topics) walk
the file's top-level records through ``mmap``, decompress only the chunks holding a
wanted channel (known from the message-index records after each chunk), and read a
truncated file (no summary/footer, e.g. after SIGKILL) as far as it goes, reporting
what was missing through ``ReadResult.warning``.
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
from collections import deque
from concurrent.futures import Future, ThreadPoolExecutor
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
    pending: list = field(default_factory=list)   # JSON: (t, bytes); CDR: (times, rows)
    pending_bytes: int = 0
    pending_count: int = 0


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
        else:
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
        ch.seq += n
        ch.pending, ch.pending_bytes, ch.pending_count = [], 0, 0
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

    def write_records(self, handle: int, log_times_ns: Any, rows: Any) -> None:
        """Write ``n`` CDR records on ``handle``: ``log_times_ns`` (n,) and ``rows`` an
        (n, record_size) uint8 array (or bytes of n * record_size) in CDR layout."""
        ch = self._chans[handle]
        if not ch.record_size:
            raise ValueError(f"{ch.topic} is a JSON channel: use write")
        rows = np.frombuffer(rows, np.uint8) if isinstance(rows, (bytes, bytearray,
                                                                  memoryview)) else rows
        rows = np.asarray(rows, np.uint8).reshape(-1, ch.record_size)
        times = np.asarray(log_times_ns, "<u8").reshape(-1)
        if len(times) != len(rows):
            raise ValueError(f"{ch.topic}: {len(times)} log times for {len(rows)} records")
        if len(times):
            ch.pending.append((times.copy(), rows.copy()))
            self._queued(ch, len(times), rows.nbytes)

    def _queued(self, ch: _Channel, n: int, nbytes: int) -> None:
        ch.pending_count += n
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
    (n, record_size) uint8, the payload after the CDR header."""

    log_time: np.ndarray
    data: np.ndarray


class _Truncated(Exception):
    pass


class _Reader:
    """Walks one file's top-level records; decodes chunks on demand."""

    def __init__(self, path: pathlib.Path, res: ReadResult):
        self.path, self.res = path, res
        self.schemas: dict[int, tuple[str, bytes]] = {}
        self.channels: dict[int, tuple[str, str]] = {}      # id -> (topic, encoding)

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

    def chunks(self) -> Iterator[tuple[bool, Any, set[int], dict[int, int]]]:
        """Yield (compressed, body, channel ids, message counts per id) for every chunk
        (ids and counts from the message-index records after it; empty if it has
        none) and for every message written outside chunks (compressed False, body =
        the whole record). Top-level definitions are taken as they come. Sets
        ``res.complete`` at the footer; raises _Truncated on a record cut short."""
        with open(self.path, "rb") as f:
            if f.read(len(MAGIC)) != MAGIC:
                raise NotMcapError(f"{self.path}: not an MCAP file (bad magic)")
            size = os.fstat(f.fileno()).st_size
            mm = memoryview(mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ))
        pos, pending = len(MAGIC), None
        while pos + _REC_HEAD <= size:
            op, n = struct.unpack_from("<BQ", mm, pos)
            body_at, pos = pos + _REC_HEAD, pos + _REC_HEAD + n
            if pos > size:
                break
            if op == OP_MESSAGE_INDEX and pending is not None:
                cid, nb = struct.unpack_from("<HI", mm, body_at)
                pending[2].add(cid)
                pending[3][cid] = pending[3].get(cid, 0) + nb // 16
                continue
            if pending is not None:
                yield pending
                pending = None
            if op == OP_CHUNK:
                pending = (True, mm[body_at:pos], set(), {})
            elif op in (OP_SCHEMA, OP_CHANNEL, OP_METADATA):
                self._definition(op, mm[body_at:pos])
            elif op == OP_MESSAGE:
                yield (False, mm[body_at - _REC_HEAD:pos], set(), {})
            elif op == OP_FOOTER:
                if bytes(mm[pos:pos + len(MAGIC)]) == MAGIC:
                    self.res.complete = True
                    return
                break
        if pending is not None:
            yield pending
        raise _Truncated()

    def decompress(self, body: Any) -> Any:
        """Chunk record body -> its uncompressed records (buffer)."""
        if len(body) < 8 * 3 + 4 + 4:
            raise McapFormatError(f"{self.path}: a chunk record of {len(body)} bytes")
        (usize,) = struct.unpack_from("<Q", body, 16)
        comp, p = self._str(body, 28)
        (n,) = struct.unpack_from("<Q", body, p)
        data = body[p + 8:p + 8 + n]
        if comp == "":
            return data
        if comp == "zstd":
            import zstandard
            return zstandard.ZstdDecompressor().decompress(data, max_output_size=usize)
        if comp == "lz4":
            import lz4.frame
            return lz4.frame.decompress(bytes(data))
        raise McapFormatError(f"{self.path}: unsupported chunk compression {comp!r}")

    def records(self, buf: Any) -> Iterator[tuple[int, Any]]:
        """(opcode, body) of each record in a chunk's uncompressed records."""
        pos, size = 0, len(buf)
        while pos + _REC_HEAD <= size:
            op, n = struct.unpack_from("<BQ", buf, pos)
            if pos + _REC_HEAD + n > size:
                raise McapFormatError(f"{self.path}: a record overruns its chunk")
            yield op, buf[pos + _REC_HEAD:pos + _REC_HEAD + n]
            pos += _REC_HEAD + n


class McapFormatError(ValueError):
    """The file is MCAP but a record inside it is malformed."""


def _count(table: dict[str, int], topic: str, n: int) -> None:
    table[topic] = table.get(topic, 0) + n


def _walk(path: pathlib.Path, res: ReadResult, fixed: set[str],
          topics: set[str] | None) -> Iterator[tuple[str, Any, Any]]:
    """The reader behind read_messages and read_records. Yields (topic, times, rows)
    for fixed-size topics (a whole chunk at once) and (topic, log_time, data) for the
    others, in file order."""
    r = _Reader(path, res)

    def wanted(topic: str) -> bool:
        return topic in fixed or topics is None or topic in topics

    try:
        for buf in _buffers(r, wanted):
            yield from _chunk_messages(r, buf, fixed, wanted)
    except _Truncated:
        res.warning = (f"{path}: log is truncated (no footer; crashed or still being "
                       f"written): read up to the last whole chunk")
    except (struct.error, UnicodeDecodeError, McapFormatError) as exc:
        res.warning = f"{path}: log is damaged after the last good chunk ({exc})"
    if res.warning is None and not res.complete:
        res.warning = (f"{path}: log is truncated (no footer; crashed or still being "
                       f"written): read up to the last whole chunk")


def _buffers(r: _Reader, wanted: Any, lookahead: int = 8) -> Iterator[Any]:
    """The uncompressed records of every chunk holding a wanted (or not yet known)
    channel, in file order; chunks are decompressed by two threads ahead of the
    consumer (zstd and lz4 release the GIL). Chunks of unwanted channels are counted
    from their message index and never read."""
    res = r.res
    queue: deque = deque()
    stop: Exception | None = None
    with ThreadPoolExecutor(max_workers=2) as pool:
        try:
            for compressed, body, ids, idx_counts in r.chunks():
                if ids and all(i in r.channels for i in ids) and \
                        not any(wanted(r.channels[i][0]) for i in ids):
                    for i, n in idx_counts.items():
                        _count(res.all_counts, r.channels[i][0], n)
                    continue
                queue.append(pool.submit(r.decompress, body) if compressed else body)
                while len(queue) > lookahead:
                    yield _done(queue.popleft())
        except _Truncated as exc:
            stop = exc
        while queue:
            yield _done(queue.popleft())
    if stop is not None:
        raise stop


def _done(x: Any) -> Any:
    return x.result() if isinstance(x, Future) else x


def _chunk_messages(r: _Reader, buf: Any, fixed: set[str],
                    wanted: Any) -> Iterator[tuple[str, Any, Any]]:
    res = r.res
    view = memoryview(buf)
    # Fast path: the chunk is n Message records of one fixed-size channel.
    if len(view) > _REC_HEAD + _MSG_HEAD and view[0] == OP_MESSAGE:
        n0, cid = struct.unpack_from("<QH", view, 1)
        topic = r.channels.get(cid, ("", ""))[0]
        dt = _msg_dtype(n0 - _MSG_HEAD) if topic in fixed and n0 >= _MSG_HEAD + 4 else None
        if dt is not None and len(view) % dt.itemsize == 0:
            recs = np.frombuffer(view, dt)
            if (np.all(recs["op"] == OP_MESSAGE) and np.all(recs["channel"] == cid)
                    and np.all(recs["len"] == n0)):
                if not np.all(recs["data"][:, :len(CDR_LE)] == np.frombuffer(CDR_LE, np.uint8)):
                    raise McapFormatError(f"{r.path}: {topic}: not little-endian CDR")
                _count(res.all_counts, topic, len(recs))
                _count(res.counts, topic, len(recs))
                yield topic, recs["log_time"], recs["data"][:, len(CDR_LE):]   # views
                return
    for op, body in r.records(view):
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


def read_messages(path: str | os.PathLike, topics: set[str] | None = None,
                  result: ReadResult | None = None) -> Iterator[tuple[str, int, Any]]:
    """Yield ``(topic, log_time_ns, message)`` in file order: JSON decoded, other
    encodings as the raw message bytes (CDR: with its 4-byte header).

    Reads a truncated file as far as it goes; ``result`` (if given) is filled with
    metadata, channels, counts and a warning naming what was missing. Raises
    ``NotMcapError`` for a file that does not start with the MCAP magic.
    """
    res = result if result is not None else ReadResult()
    yield from _walk(pathlib.Path(path), res, set(), topics)


def read_records(path: str | os.PathLike, fixed: set[str],
                 topics: set[str] | None = None, result: ReadResult | None = None
                 ) -> tuple[dict[str, Records], list[tuple[str, int, Any]]]:
    """Read the fixed-size CDR topics ``fixed`` as NumPy arrays in one pass, and the
    messages of ``topics`` (None: all others) as a list like ``read_messages`` yields
    them. A topic of ``fixed`` absent from the file comes back with zero records;
    records of one topic that differ in size raise ``McapFormatError``."""
    res = result if result is not None else ReadResult()
    fixed = set(fixed)
    parts: dict[str, list[tuple[np.ndarray, np.ndarray]]] = {t: [] for t in fixed}
    others: list[tuple[str, int, Any]] = []
    for topic, t, m in _walk(pathlib.Path(path), res, fixed, set(topics or ())
                             if topics is not None else None):
        if topic in fixed:
            parts[topic].append((t, m))
        else:
            others.append((topic, t, m))
    out = {}
    for topic in fixed:
        ps = parts[topic]
        sizes = {p[1].shape[1] for p in ps}
        if len(sizes) > 1:
            raise McapFormatError(f"{path}: {topic}: records of {sorted(sizes)} bytes in "
                                  f"one file")
        out[topic] = Records(np.concatenate([p[0] for p in ps]) if ps else np.empty(0, "<u8"),
                             np.concatenate([p[1] for p in ps]) if ps
                             else np.empty((0, 0), np.uint8))
    return out, others
