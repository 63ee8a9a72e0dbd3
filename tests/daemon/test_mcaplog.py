import math
import os
import re
import signal
import subprocess
import sys
import time

import pytest

from gaitsync.mcaplog import McapLog, NotMcapError, ReadResult, read_messages

SCHEMA = {"type": "object", "properties": {"x": {"type": ["number", "null"]}}}


def test_round_trip_exact_floats_and_nan(tmp_path):
    path = tmp_path / "a.mcap"
    values = [0.1, 1 / 3, -2.5e-300, math.pi, float("nan")]
    with McapLog(path, metadata={"config": {"hash": "abc"}}) as log:
        ch = log.channel("/t", "gs.T", SCHEMA)
        for i, v in enumerate(values):
            log.write(ch, 1000 + i, {"x": v})
    res = ReadResult()
    got = list(read_messages(path, result=res))
    assert res.complete and res.warning is None
    assert res.metadata["config"] == {"hash": "abc"}
    assert [t for _, t, _ in got] == [1000, 1001, 1002, 1003, 1004]
    xs = [m["x"] for _, _, m in got]
    assert xs[:4] == values[:4]
    assert xs[4] is None


def test_not_mcap(tmp_path):
    p = tmp_path / "x.mcap"
    p.write_bytes(b"hello world, not a log")
    with pytest.raises(NotMcapError):
        list(read_messages(p))


def test_rotation_by_size_repeats_channels_and_metadata(tmp_path):
    path = tmp_path / "r.mcap"
    with McapLog(path, chunk_ms=0.001, rotate_bytes=4000, metadata={"m": {"k": "v"}}) as log:
        ch = log.channel("/t", "gs.T", SCHEMA)
        for i in range(2000):
            log.write(ch, i, {"x": float(i)})
    assert len(log.files) > 2
    total = 0
    for f in log.files:
        res = ReadResult()
        n = len(list(read_messages(f, result=res)))
        assert res.complete and res.metadata == {"m": {"k": "v"}}
        total += n
    assert total == 2000


CHUNK_MS = 50
WRITER = r"""
import sys, time
from gaitsync.mcaplog import McapLog
log = McapLog(sys.argv[1], chunk_ms=float(sys.argv[2]))
ch = log.channel("/t", "gs.T", {"type": "object"})
i = 0
while True:
    log.write(ch, time.monotonic_ns(), {"i": i})
    i += 1
    if i == 200:
        print("started", flush=True)
    time.sleep(0.001)
"""
# the writer's drain period: it writes (and so may close a chunk) every 1 ms of sleep plus
# the default 50 us timer slack of a SCHED_OTHER thread
WRITER_PERIOD_NS = 1_050_000
# a 1.8 x chunk_ms writer closes its chunks 90 ms apart: killed 85 ms after one, it loses
# 85 ms, this one at most 50 + 1
KILL_AFTER_MS = CHUNK_MS + 35


def test_sigkill_loses_at_most_chunk_ms_plus_the_drain_period(tmp_path):
    """Killed 35 ms past chunk_ms after a chunk closed, the log reads back to at most
    chunk_ms + the time since the writer last made a pass of its loop: its 1 ms period
    when it runs freely, more when the machine held it up (read from /proc)."""
    from procinfo import sigkill_after_a_chunk
    path = tmp_path / "k.mcap"
    p = subprocess.Popen([sys.executable, "-c", WRITER, str(path), str(CHUNK_MS)],
                         stdout=subprocess.PIPE)
    assert p.stdout.readline().strip() == b"started"
    time.sleep(0.2)
    k = sigkill_after_a_chunk(p, path, delay_s=KILL_AFTER_MS * 1e-3)
    res = ReadResult()
    got = list(read_messages(path, result=res))
    assert not res.complete and "truncated" in res.warning
    assert len(got) > 200 and [m["i"] for _, _, m in got] == list(range(len(got)))
    lost_ns = k["kill_ns"] - got[-1][1]
    late_ns = k["kill_ns"] - k["last_drain_ns"]       # >= the period; more if held up
    bound_ns = CHUNK_MS * 1_000_000 + max(late_ns, WRITER_PERIOD_NS)
    assert lost_ns <= bound_ns, f"lost {lost_ns / 1e6:.1f} ms > {bound_ns / 1e6:.1f} ms " \
                                f"(last pass of the writer {late_ns / 1e6:.1f} ms before the kill)"


def test_all_counts_include_filtered_topics(tmp_path):
    path = tmp_path / "c.mcap"
    with McapLog(path) as log:
        a, b = log.channel("/a", "gs.T", SCHEMA), log.channel("/b", "gs.T", SCHEMA)
        for i in range(5):
            log.write(a, i, {"x": 1.0})
        for i in range(3):
            log.write(b, i, {"x": 2.0})
    res = ReadResult()
    got = list(read_messages(path, {"/b"}, res))
    assert len(got) == 3
    assert res.counts == {"/b": 3}
    assert res.all_counts == {"/a": 5, "/b": 3}


def test_truncated_anywhere_reads_a_prefix_with_a_warning(tmp_path):
    path = tmp_path / "t.mcap"
    with McapLog(path, chunk_ms=1e6, compression="none") as log:
        ch = log.channel("/t", "gs.T", SCHEMA)
        for i in range(300):
            log.write(ch, i, {"x": float(i)})
            if i % 20 == 0:
                log.flush()
    data = path.read_bytes()
    cut = tmp_path / "cut.mcap"
    for n in range(9, len(data) - 1, max(1, len(data) // 97)):
        cut.write_bytes(data[:n])
        res = ReadResult()
        xs = [m["x"] for _, _, m in read_messages(cut, result=res)]
        assert xs == [float(i) for i in range(len(xs))]
        assert not res.complete and "truncated" in res.warning


def _cdr_log(path, n, **kw):
    """n 16-byte CDR records on /r (value i, i*0.5) and n JSON messages on /j."""
    import numpy as np
    rows = np.zeros(n, [("i", "<u8"), ("x", "<f8")])
    rows["i"], rows["x"] = np.arange(n), np.arange(n) * 0.5
    with McapLog(path, **kw) as log:
        r = log.cdr_channel("/r", "t/msg/R", "uint64 i\nfloat64 x\n", 16)
        j = log.channel("/j", "gs.T", SCHEMA)
        for a in range(0, n, 10):
            log.write_records(r, np.arange(a, min(n, a + 10)) * 1000, rows[a:a + 10])
            log.write(j, a * 1000, {"x": float(a)})
            if a % 30 == 0:
                log.flush()
    return rows


def test_cdr_records_read_in_bulk_and_other_channels_skipped(tmp_path):
    import numpy as np

    from gaitsync.mcaplog import CDR_LE, read_records
    path = tmp_path / "r.mcap"
    rows = _cdr_log(path, 95)
    res = ReadResult()
    recs, others = read_records(path, {"/r"}, set(), res)
    assert res.complete and res.warning is None
    got = recs["/r"].view(rows.dtype)
    assert np.array_equal(got, rows)
    assert not recs["/r"].data.flags.owndata       # README: ticks viewed in place, no copy
    assert np.array_equal(recs["/r"].log_time, np.arange(95) * 1000)
    assert others == []
    # /j was not wanted: its chunks were skipped unread but counted from their index
    assert res.counts == {"/r": 95} and res.all_counts == {"/r": 95, "/j": 10}
    # read_messages yields the raw CDR message: header + record
    raw = [m for _, _, m in read_messages(path, {"/r"})]
    assert raw[3] == CDR_LE + rows[3:4].tobytes()


def test_reading_one_channel_never_decompresses_the_others(tmp_path):
    """README: reading the ticks never decompresses the frames. Every chunk of the
    unwanted channel is damaged: reading the wanted one is complete, with no warning
    (it never opened them), while reading the damaged channel stops at its first chunk
    with a warning (its CRC), not a traceback."""
    import numpy as np

    from gaitsync.mcaplog import read_records
    path = tmp_path / "d.mcap"
    rows = _cdr_log(path, 95, compression="none")
    data = bytearray(path.read_bytes())
    hits = [m.start() for m in re.finditer(rb'\{"x":\d', bytes(data))]   # not the schema
    assert len(hits) == 10                              # the 10 JSON messages on /j
    for i in hits:
        data[i] = ord("[")                              # each /j chunk's CRC now fails
    path.write_bytes(bytes(data))
    res = ReadResult()
    recs, _ = read_records(path, {"/r"}, set(), res)
    assert res.complete and res.warning is None
    assert np.array_equal(recs["/r"].view(rows.dtype), rows)
    res = ReadResult()
    assert list(read_messages(path, {"/j"}, res)) == []
    assert res.warning and "fails its CRC" in res.warning


def test_cdr_records_from_a_truncated_file_are_a_prefix(tmp_path):
    import numpy as np

    from gaitsync.mcaplog import read_records
    path = tmp_path / "t.mcap"
    rows = _cdr_log(path, 300, chunk_ms=1e6, compression="none")
    data = path.read_bytes()
    cut = tmp_path / "cut.mcap"
    for n in range(9, len(data) - 1, max(1, len(data) // 61)):
        cut.write_bytes(data[:n])
        res = ReadResult()
        recs, _ = read_records(cut, {"/r"}, None, res)
        got = recs["/r"].view(rows.dtype) if len(recs["/r"].data) else rows[:0]
        assert np.array_equal(got, rows[:len(got)])
        assert not res.complete and "truncated" in res.warning


def test_write_records_refuses_a_wrong_shape(tmp_path):
    with McapLog(tmp_path / "w.mcap") as log:
        r = log.cdr_channel("/r", "t/msg/R", "uint64 i\n", 8)
        with pytest.raises(ValueError, match="2 log times for 3 records"):
            log.write_records(r, [1, 2], bytes(24))
        with pytest.raises(ValueError, match="CDR channel: use write_records"):
            log.write(r, 1, {"x": 1})


def test_a_damaged_chunk_reads_up_to_it_with_a_warning(tmp_path):
    from gaitsync.mcaplog import read_records
    path = tmp_path / "d.mcap"
    rows = _cdr_log(path, 300)
    from gaitsync.mcaplog import _Reader
    r = _Reader(path, ReadResult())
    chunks, (channel, _count), _ = r.chunk_table()
    rid = next(c for c, (t, _e) in r.channels.items() if t == "/r")
    victim = chunks[channel == rid][4]                  # the fifth /r chunk
    data = bytearray(path.read_bytes())
    o = int(victim["data_offset"])
    data[o + 4:o + 40] = bytes(36)                       # garble its zstd frame
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(data))
    res = ReadResult()
    recs, _ = read_records(bad, {"/r"}, None, res)
    got = recs["/r"].view(rows.dtype)
    assert 0 < len(got) < 300 and len(got) % 10 == 0     # whole chunks before the bad one
    assert (got == rows[:len(got)]).all()
    assert "damaged" in res.warning and "offset" in res.warning
