"""The log tools' MCAP input, fuzzed (hypothesis): a real daemon-format log (written
by gaitsync.mcaplog with the daemon's channels, several chunks per channel) cut
anywhere, bit-flipped, or with a record's length, a chunk's sizes or a message index
set to huge values. Reading it -- open_log (ticks, frames, events: the path of every
log tool), read_messages, and `gaitsync log info` -- either works (with a warning for
what was cut) or fails with one clear error; never another exception, never a
runaway allocation or a hang (each example has a deadline)."""
from __future__ import annotations

import pathlib
import struct
import subprocess
import sys

import numpy as np
import pytest
from budget import fuzz_settings
from hypothesis import example, given
from hypothesis import strategies as st

from gaitsync import logschema as ls
from gaitsync.mcaplog import McapFormatError, McapLog, NotMcapError, read_messages
from gaitsync.tools.logread import LogError, open_log

HUGE = [2**63 - 1, 2**64 - 1, 2**32, 2**32 - 1, 2**40, 1 << 31]


def _make_log(path: pathlib.Path) -> bytes:
    with McapLog(path, chunk_ms=1e6, chunk_bytes=3000,
                 metadata={"tick_layout": ls.tick_layout(),
                           "gaitsync": {"tick_hz": "1000", "joints": "left,right"},
                           "config": {"toml": "[loop]\nrate_hz = 1000\n"}}) as log:
        ch = ls.register_channels(log)
        tick = np.zeros(60, ls.tick_dtype(ls.tick_layout()))
        tick["tick"] = np.arange(60)
        tick["n_joints"] = 2
        tick["t_wake_ns"] = tick["t_sched_ns"] = np.arange(60) * 1_000_000
        for k in range(0, 60, 20):
            log.write_records(ch[ls.TOPIC_TICK], tick["t_sched_ns"][k:k + 20], tick[k:k + 20])
            log.write_records(ch[ls.TOPIC_CAN_RX], np.arange(10) + k * 1_000_000,
                              np.zeros(10, ls.frame_dtype()))
            log.write(ch[ls.TOPIC_EVENTS], k * 1_000_000,
                      {"tick": k, "t_ns": k, "kind": "state", "from_state": "waiting",
                       "to_state": "learning", "joint": -1, "fault": "", "reaction": "none",
                       "value": 0.0})
            log.write(ch[ls.TOPIC_LOG], k * 1_000_000, {"level": "info", "message": "x"})
            log.flush()
    return path.read_bytes()


def _records(data: bytes) -> list[int]:
    offs, pos = [], 8
    while pos + 9 <= len(data):
        offs.append(pos)
        pos += 9 + struct.unpack_from("<Q", data, pos + 1)[0]
    return offs


def _tick_chunks(data: bytes, offs: list[int]) -> list[tuple[int, int]]:
    """(end of the chunk's message index, ticks in it) for every tick chunk."""
    tick_ch = None
    for o in offs:
        if data[o] == 0x04:                                   # Channel: id, schema, topic
            cid, _sid, n = struct.unpack_from("<HHI", data, o + 9)
            if data[o + 17:o + 17 + n].decode() == ls.TOPIC_TICK:
                tick_ch = cid
    out = []
    for k, o in enumerate(offs[:-1]):
        mi = offs[k + 1]
        if data[o] == 0x06 and data[mi] == 0x07 and \
                struct.unpack_from("<H", data, mi + 9)[0] == tick_ch:
            n_idx = struct.unpack_from("<I", data, mi + 11)[0] // 16
            out.append((mi + 9 + struct.unpack_from("<Q", data, mi + 1)[0], n_idx))
    return out


@pytest.fixture(scope="module")
def log_bytes(tmp_path_factory) -> tuple[bytes, list[int]]:
    """The log's bytes and the offsets of its top-level records."""
    data = _make_log(tmp_path_factory.mktemp("mcap") / "seed.mcap")
    return data, _records(data)


@st.composite
def mutations(draw, n_records: int, size: int):
    kind = draw(st.sampled_from(["cut", "flip", "length", "chunk_sizes", "index", "mix"]))
    return kind, draw(st.integers(0, n_records - 1)), draw(st.integers(0, size)), \
        draw(st.sampled_from(HUGE + [0, 1, 9, size])), draw(st.lists(
            st.tuples(st.integers(0, size - 1), st.integers(0, 7)), max_size=8))


def _first_change(data: bytes, offs: list[int], m) -> int:
    """Offset of the first byte a mutation changes (or cuts)."""
    kind, rec, cut, _value, flips = m
    firsts = [len(data)]
    if kind in ("cut", "mix"):
        firsts.append(cut)
    if kind in ("flip", "mix"):
        firsts += [pos for pos, _b in flips]
    if kind in ("length", "chunk_sizes", "index"):
        firsts.append(offs[rec])
    return min(firsts)


def _mutate(data: bytes, offs: list[int], m) -> bytes:
    kind, rec, cut, value, flips = m
    b = bytearray(data)
    o = offs[rec]
    if kind in ("cut", "mix"):
        b = b[:cut]
    if kind in ("flip", "mix"):
        for pos, bit in flips:
            if pos < len(b):
                b[pos] ^= 1 << bit
    if kind == "length" and o + 9 <= len(b):
        b[o + 1:o + 9] = struct.pack("<Q", value)                   # the record length
    if kind == "chunk_sizes" and b[o] == 0x06 and o + 9 + 32 <= len(b):
        b[o + 9 + 16:o + 9 + 24] = struct.pack("<Q", value)         # uncompressed size
    if kind == "index" and b[o] == 0x07 and o + 9 + 6 <= len(b):
        b[o + 9 + 2:o + 9 + 6] = struct.pack("<I", value & 0xFFFFFFFF)  # index bytes
    return bytes(b)


def _read_everything(path: pathlib.Path, must_read: int = 0) -> None:
    """Read it all; ``must_read``: ticks in the chunks before the first damaged byte,
    which a read must not lose."""
    try:
        lg = open_log(path, frames=True)
        assert must_read <= len(lg.ticks) <= 60, (len(lg.ticks), must_read)
    except LogError as exc:
        assert str(exc) and "\n" not in str(exc)
        assert must_read == 0 or "no tick" in str(exc) and must_read == 0, str(exc)
    try:
        for _ in read_messages(path):
            pass
    except (NotMcapError, McapFormatError) as exc:
        assert str(exc)


def _examples(f):
    # regression examples (found or worth keeping): a record claiming 2^63-1 bytes, a
    # chunk claiming an exabyte uncompressed, a message index claiming 4 GB
    f = example(("length", 3, 0, 2**63 - 1, []))(f)
    f = example(("chunk_sizes", 3, 0, 2**60, []))(f)
    f = example(("chunk_sizes", 5, 0, 2**60, []))(f)
    f = example(("index", 4, 0, 2**32 - 1, []))(f)
    # found: a schema or channel record of the summary (after the data) cut to length 0
    # made the whole log unreadable
    f = example(("length", 39, 0, 0, []))(f)
    f = example(("length", 44, 0, 0, []))(f)
    # found: a bit flipped in the tick_layout metadata ("<f8" -> "<f8,") raised numpy's
    # SyntaxError out of open_log
    f = example(("flip", 0, 0, 2**63 - 1, [(156, 4)]))(f)
    return example(("cut", 0, 9, 0, []))(f)


def test_mutated_logs_read_or_fail_cleanly(log_bytes, tmp_path):
    data, offs = log_bytes

    @fuzz_settings(250)
    @given(mutations(len(offs), len(data)))
    @_examples
    def run(m):
        p = tmp_path / "m.mcap"
        p.write_bytes(_mutate(data, offs, m))
        first = _first_change(data, offs, m)
        # the ticks of whole chunks (and their indexes) before the damage are not lost
        # (unless it is in the file's head, before the first chunk: nothing to lose)
        must = sum(n for end, n in _tick_chunks(data, offs) if end <= first)
        _read_everything(p, must)
    run()


@pytest.mark.timeout(120)
def test_log_info_on_mutated_logs(log_bytes, tmp_path):
    """The CLI: exit 0 (perhaps with a warning) or 2 with one line."""
    data, offs = log_bytes
    for i, m in enumerate([("cut", 0, len(data) // 3, 0, []), ("length", 2, 0, 2**63 - 1, []),
                           ("chunk_sizes", 3, 0, 2**60, []), ("flip", 0, 0, 0, [(9, 3), (40, 1)])]):
        p = tmp_path / f"m{i}.mcap"
        p.write_bytes(_mutate(data, offs, m))
        r = subprocess.run([sys.executable, "-m", "gaitsync.cli", "log", "info", str(p)],
                           capture_output=True, text=True, timeout=60)
        assert r.returncode in (0, 2), (m, r.stderr[-2000:])
        if r.returncode == 2:
            errs = [ln for ln in r.stderr.splitlines() if ln.startswith("gaitsync: error")]
            assert len(errs) == 1 and "Traceback" not in r.stderr, r.stderr[-2000:]


def test_regression_a_chunk_claiming_an_impossible_size_is_damage(log_bytes, tmp_path):
    """Found by this harness: a tick chunk whose uncompressed size field says 2^60 made
    the whole log unreadable (ENOMEM mapping the buffer for every chunk). It is one
    damaged chunk: the ticks before it are read, with a warning naming it."""
    data, offs = log_bytes
    tick_chunks = [k for k, o in enumerate(offs) if data[o] == 0x06 and
                   data[offs[k + 1]] == 0x07 and
                   struct.unpack_from("<H", data, offs[k + 1] + 9)[0] == 1 + 0]
    chunks = [k for k, o in enumerate(offs) if data[o] == 0x06]
    assert len(chunks) >= 6 and tick_chunks is not None
    for value in (2**60, 2**40):
        p = tmp_path / "big.mcap"
        p.write_bytes(_mutate(data, offs, ("chunk_sizes", chunks[4], 0, value, [])))
        lg = open_log(p, frames=True)
        assert len(lg.ticks) == 20 and "the chunk at offset" in lg.warning
