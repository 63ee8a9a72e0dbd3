"""The one module that owns MCAP writing and reading in gaitsync.

Writing: ``McapLog`` registers JSON channels with a JSON Schema (Foxglove reads
``json`` + ``jsonschema`` natively), stamps messages with integer nanoseconds and
closes a chunk at least every ``chunk_ms`` milliseconds, so that a process killed
with SIGKILL loses at most that much data (plus what the OS had not written: the
chunk is written and the stream flushed, not fsynced). Files rotate at a size or a
duration: ``run.mcap`` becomes ``run.mcap``, ``run.0001.mcap``, ``run.0002.mcap``...
each with the same schemas, channels and metadata.

Reading: ``read_messages`` yields decoded messages from a complete file or from a
truncated one (no summary/footer, e.g. after SIGKILL) as far as it goes, and
reports what was missing through ``ReadResult.warning``.

Floats: JSON has no NaN or infinity, so they are written as ``null`` and read back
as NaN. Finite doubles round-trip exactly (Python writes the shortest repr).
"""
from __future__ import annotations

import json
import math
import os
import pathlib
import struct
import time
from dataclasses import dataclass, field
from typing import Any, Iterator

from mcap.exceptions import McapError
from mcap.stream_reader import StreamReader
from mcap.records import Channel, Message, Metadata, Schema
from mcap.well_known import MessageEncoding, SchemaEncoding
from mcap.writer import CompressionType, Writer

__all__ = ["McapLog", "read_messages", "ReadResult", "NotMcapError", "sanitize"]

MAGIC = b"\x89MCAP0\r\n"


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


@dataclass
class _ChannelSpec:
    topic: str
    schema_name: str
    schema: dict


class McapLog:
    """An MCAP writer with JSON channels, time-bounded chunks and rotation."""

    def __init__(self, path: str | os.PathLike, *, chunk_ms: float = 50.0,
                 rotate_bytes: int = 0, rotate_seconds: float = 0.0,
                 metadata: dict[str, dict[str, str]] | None = None,
                 compression: str = "zstd"):
        if chunk_ms <= 0:
            raise ValueError("chunk_ms must be > 0")
        self.base = pathlib.Path(path)
        self.chunk_ns = int(chunk_ms * 1e6)
        self.rotate_bytes = int(rotate_bytes)
        self.rotate_ns = int(rotate_seconds * 1e9)
        self.compression = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4,
                            "none": CompressionType.NONE}[compression]
        self.metadata = dict(metadata or {})
        self.files: list[pathlib.Path] = []
        self.messages = 0
        self._specs: list[_ChannelSpec] = []
        self._ids: list[int] = []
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
        self._writer = Writer(self._stream, compression=self.compression)
        self._writer.start(profile="", library="gaitsync")
        self.files.append(path)
        self._opened_ns = time.monotonic_ns()
        self._last_flush_ns = self._opened_ns
        for name, data in self.metadata.items():
            self._writer.add_metadata(name, data)
        self._ids = [self._register(spec) for spec in self._specs]

    def _register(self, spec: _ChannelSpec) -> int:
        sid = self._writer.register_schema(
            name=spec.schema_name, encoding=SchemaEncoding.JSONSchema,
            data=json.dumps(spec.schema).encode())
        return self._writer.register_channel(
            topic=spec.topic, message_encoding=MessageEncoding.JSON, schema_id=sid)

    def _maybe_rotate(self) -> None:
        now = time.monotonic_ns()
        too_big = self.rotate_bytes and self._stream.tell() >= self.rotate_bytes
        too_old = self.rotate_ns and now - self._opened_ns >= self.rotate_ns
        if too_big or too_old:
            self._finish_file()
            self._open_file()

    def _finish_file(self) -> None:
        self._writer.finish()
        self._stream.close()

    # -- public API ----------------------------------------------------------
    def channel(self, topic: str, schema_name: str, schema: dict) -> int:
        """Register a JSON channel; returns its handle for ``write``."""
        spec = _ChannelSpec(topic, schema_name, schema)
        self._specs.append(spec)
        self._ids.append(self._register(spec))
        return len(self._specs) - 1

    def add_metadata(self, name: str, data: dict[str, str]) -> None:
        """Metadata record, repeated in every rotated file."""
        self.metadata[name] = dict(data)
        self._writer.add_metadata(name, dict(data))

    def write(self, handle: int, log_time_ns: int, obj: Any,
              publish_time_ns: int | None = None) -> None:
        """Write one message (a JSON-able object) on the channel ``handle``."""
        data = json.dumps(sanitize(obj), separators=(",", ":"), allow_nan=False).encode()
        self.write_raw(handle, log_time_ns, data, publish_time_ns)

    def write_raw(self, handle: int, log_time_ns: int, data: bytes,
                  publish_time_ns: int | None = None) -> None:
        """Write one message already encoded as JSON by the caller (fast path).

        The caller guarantees valid JSON matching the channel's schema (no NaN or
        Infinity tokens: use ``write`` for objects that may hold non-finite floats)."""
        self._writer.add_message(
            channel_id=self._ids[handle], log_time=int(log_time_ns), data=data,
            publish_time=int(publish_time_ns if publish_time_ns is not None else log_time_ns),
            sequence=self.messages & 0xFFFFFFFF)
        self.messages += 1
        self.tick()

    def tick(self) -> None:
        """Close the chunk if it is older than chunk_ms; rotate if due. Cheap."""
        now = time.monotonic_ns()
        if now - self._last_flush_ns >= self.chunk_ns:
            self._writer.flush()
            self._last_flush_ns = now
            self._maybe_rotate()

    def flush(self) -> None:
        self._writer.flush()
        self._last_flush_ns = time.monotonic_ns()

    def close(self) -> None:
        if self._stream.closed:
            return
        self._finish_file()

    def __enter__(self) -> "McapLog":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


@dataclass
class ReadResult:
    """What ``read_messages`` found besides the messages themselves."""

    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    topics: dict[str, str] = field(default_factory=dict)  # topic -> schema name
    counts: dict[str, int] = field(default_factory=dict)       # messages yielded, per topic
    all_counts: dict[str, int] = field(default_factory=dict)   # every message read, per topic
    complete: bool = False
    warning: str | None = None


def read_messages(path: str | os.PathLike, topics: set[str] | None = None,
                  result: ReadResult | None = None) -> Iterator[tuple[str, int, Any]]:
    """Yield ``(topic, log_time_ns, decoded_json)`` in file order.

    Reads a truncated file as far as it goes; ``result`` (if given) is filled with
    metadata, channels, counts and a warning naming what was missing. Raises
    ``NotMcapError`` for a file that does not start with the MCAP magic.
    """
    res = result if result is not None else ReadResult()
    path = pathlib.Path(path)
    with open(path, "rb") as f:
        if f.read(len(MAGIC)) != MAGIC:
            raise NotMcapError(f"{path}: not an MCAP file (bad magic)")
        f.seek(0)
        schemas: dict[int, Schema] = {}
        channels: dict[int, Channel] = {}
        reader = StreamReader(f, skip_magic=False, emit_chunks=False)
        try:
            for rec in reader.records:
                if isinstance(rec, Schema):
                    schemas[rec.id] = rec
                elif isinstance(rec, Channel):
                    channels[rec.id] = rec
                    schema = schemas.get(rec.schema_id)
                    res.topics[rec.topic] = schema.name if schema else ""
                elif isinstance(rec, Metadata):
                    res.metadata[rec.name] = dict(rec.metadata)
                elif isinstance(rec, Message):
                    ch = channels.get(rec.channel_id)
                    if ch is None:
                        continue
                    res.all_counts[ch.topic] = res.all_counts.get(ch.topic, 0) + 1
                    if topics is not None and ch.topic not in topics:
                        continue
                    res.counts[ch.topic] = res.counts.get(ch.topic, 0) + 1
                    if ch.message_encoding == MessageEncoding.JSON:
                        yield ch.topic, rec.log_time, json.loads(rec.data)
                    else:
                        yield ch.topic, rec.log_time, rec.data
            res.complete = True
        except (McapError, EOFError, ValueError, OSError, struct.error) as exc:
            # StreamReader raises on a record cut short: the file was not finished.
            res.warning = (f"{path}: log is truncated (no footer; crashed or still being "
                           f"written): read up to the last whole chunk ({type(exc).__name__})")
