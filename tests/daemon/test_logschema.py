"""The log schema against the C records: field lists match the C structs, the C
record bytes are their CDR encoding, a tick and a frame written to MCAP read back
bit-exact through our reader, and an independent ROS 2 CDR decoder
(mcap-ros2-support) and the mcap library's reader agree with it."""
from __future__ import annotations

import math

import numpy as np
import pytest

from gaitsync import logschema as ls
from gaitsync._ffi import ffi, lib
from gaitsync.mcaplog import McapLog, ReadResult, read_records


def test_field_lists_match_the_c_structs():
    assert [n for n, _ in ffi.typeof("gs_tick_t").fields] == \
        [f[0] for f in ls.TICK_FIELDS] + ["joints"]
    assert [n for n, _ in ffi.typeof("gs_tick_joint_t").fields] == [f[0] for f in ls.JOINT_FIELDS]
    assert [n for n, _ in ffi.typeof("gs_event_t").fields] == [f[0] for f in ls.EVENT_FIELDS]
    assert [n for n, _ in ffi.typeof("gs_frame_rec_t").fields] == [f[0] for f in ls.FRAME_FIELDS]


def test_names_match_the_c_constants():
    assert len(ls.STATE_NAMES) == lib.GS_SUP_N_STATES
    assert len(ls.FAULT_NAMES) == lib.GS_N_FAULTS
    assert ls.FAULT_NAMES.index("term") == int(math.log2(lib.GS_FAULT_TERM))
    assert ls.STATE_NAMES[lib.GS_SUP_SAFE_STOP] == "safe_stop"
    assert ls.fault_names(lib.GS_FAULT_STALE | lib.GS_FAULT_FORCE) == ["stale", "force"]


def test_cdr_layout_rejects_a_struct_whose_bytes_are_not_cdr():
    """A field at a C offset CDR would not use must be refused, not logged garbled."""
    _fields, size = ls.cdr_layout("gs_tick_t")
    assert size == ffi.sizeof("gs_tick_t")
    import cffi
    other = cffi.FFI()
    other.cdef("typedef struct { uint8_t a; double b; } bad_t;", packed=True)
    with pytest.raises(RuntimeError, match=r"bad_t.b: C offset 1, CDR offset 8"):
        ls.cdr_layout("bad_t", other)


def _ticks(n: int):
    recs = ffi.new("gs_tick_t[]", n)
    for k in range(n):
        r = recs[k]
        r.tick, r.t_sched_ns, r.n_joints = k, 10**9 + k * 10**6, 2
        r.state, r.dt_s = lib.GS_SUP_ASSIST, 0.001
        for j in range(2):
            r.joints[j].fed_angle_rad = math.sin(0.1 * k + j) / 3.0      # non-round doubles
            r.joints[j].phase_rad = (0.0123456789 * k) % (2 * math.pi)
            r.joints[j].grf_n = math.nan
    return recs


def _frames(n: int):
    fs = ffi.new("gs_frame_rec_t[]", n)
    for k in range(n):
        fs[k].t_ns, fs[k].tick, fs[k].can_id = 10**9 + k * 1000, k // 3, 0x181 + k % 7
        fs[k].dir, fs[k].len = k % 2, 2
        fs[k].data[0:2] = [k & 0xFF, 0x12]
    return fs


def _write(path, ticks, n, frames, m, **kw):
    with McapLog(path, metadata={"tick_layout": ls.tick_layout()}, **kw) as log:
        h = ls.register_channels(log)
        rows = ls.c_rows(ticks, n, "gs_tick_t")
        for a in range(0, n, 37):                         # several batches, like the daemon
            b = min(n, a + 37)
            log.write_records(h[ls.TOPIC_TICK], [ticks[i].t_sched_ns for i in range(a, b)],
                              rows[a:b])
            log.flush()
        fr = ls.c_rows(frames, m, "gs_frame_rec_t")
        d = np.array([frames[i].dir for i in range(m)], bool)
        t = np.array([frames[i].t_ns for i in range(m)], np.uint64)
        log.write_records(h[ls.TOPIC_CAN_RX], t[~d], fr[~d])
        log.write_records(h[ls.TOPIC_CAN_TX], t[d], fr[d])
        log.write(h[ls.TOPIC_EVENTS], 5, {"tick": 1, "kind": "state"})


def test_ticks_and_frames_round_trip_bit_exact(tmp_path):
    path = tmp_path / "run.mcap"
    ticks, frames = _ticks(120), _frames(50)
    _write(path, ticks, 120, frames, 50)
    res = ReadResult()
    recs, others = read_records(path, set(ls.CDR_TOPICS), {ls.TOPIC_EVENTS}, res)
    assert res.complete and res.warning is None
    arr = recs[ls.TOPIC_TICK].view(ls.tick_dtype(res.metadata["tick_layout"]))
    assert arr.shape == (120,)
    assert np.array_equal(arr["tick"], np.arange(120))
    assert np.array_equal(recs[ls.TOPIC_TICK].log_time, arr["t_sched_ns"])
    expected = np.array([ticks[k].joints[1].fed_angle_rad for k in range(120)])
    assert arr["joints.1.fed_angle_rad"].tobytes() == expected.tobytes()
    assert np.isnan(arr["joints.0.grf_n"]).all()
    rx = recs[ls.TOPIC_CAN_RX].view(ls.frame_dtype())
    assert list(rx["can_id"][:3]) == [0x181, 0x183, 0x185]
    assert list(rx["data"][1][:2]) == [2, 0x12]
    assert len(recs[ls.TOPIC_CAN_TX].data) == 25
    assert [m for _, _, m in others] == [{"tick": 1, "kind": "state"}]
    assert res.all_counts == {ls.TOPIC_TICK: 120, ls.TOPIC_CAN_RX: 25, ls.TOPIC_CAN_TX: 25,
                              ls.TOPIC_EVENTS: 1}


def test_an_independent_ros2_decoder_and_the_mcap_reader_agree(tmp_path):
    """mcap's own reader (with the summary and CRCs checked) and mcap-ros2-support's
    CDR decoder read our file: the message definitions and the bytes are what Foxglove
    and ROS 2 tools will see."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    path = tmp_path / "run.mcap"
    ticks, frames = _ticks(60), _frames(20)
    _write(path, ticks, 60, frames, 20)
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()], validate_crcs=True)
        summary = reader.get_summary()
        assert summary.statistics.message_count == 60 + 20 + 1
        assert summary.statistics.channel_message_counts[1] == 60
        assert {c.topic for c in summary.channels.values()} == {
            ls.TOPIC_TICK, ls.TOPIC_CAN_RX, ls.TOPIC_CAN_TX, ls.TOPIC_EVENTS, ls.TOPIC_LOG,
            ls.TOPIC_MARKS, ls.TOPIC_PARAMS, ls.TOPIC_STATUS}
        got = [(ch.topic, msg) for _s, ch, _m, msg in
               reader.iter_decoded_messages(topics=[ls.TOPIC_TICK, ls.TOPIC_CAN_TX])]
        assert [m.name for m in summary.metadata_indexes] == ["tick_layout"]
    tick_msgs = [m for t, m in got if t == ls.TOPIC_TICK]
    assert len(tick_msgs) == 60
    for k, m in enumerate(tick_msgs):
        assert m.tick == k and m.state == lib.GS_SUP_ASSIST and m.n_joints == 2
        assert m.joints[1].fed_angle_rad == ticks[k].joints[1].fed_angle_rad
        assert math.isnan(m.joints[0].grf_n)
    tx = [m for t, m in got if t == ls.TOPIC_CAN_TX]
    assert [m.can_id for m in tx[:2]] == [0x182, 0x184]
    assert list(tx[0].data)[:2] == [1, 0x12] and tx[0].len == 2


def test_event_message():
    e = ffi.new("gs_event_t *")
    e.kind, e.fault, e.reaction = lib.GS_EV_FAULT, lib.GS_FAULT_STALE, lib.GS_REACT_FADE
    e.from_state = e.to_state = lib.GS_SUP_ASSIST
    m = ls.event_message(e)
    assert (m["kind"], m["fault"], m["reaction"], m["to_state"]) == ("fault", "stale", "fade", "assist")
