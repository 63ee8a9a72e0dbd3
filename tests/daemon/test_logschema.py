"""The log schema against the C records: field lists match gs_tick_t exactly, the
packed layout decodes the struct bytes, and a tick written to MCAP reads back with
its doubles bit-exact and NaN as NaN."""
from __future__ import annotations

import base64
import math

import numpy as np

from gaitsync import logschema as ls
from gaitsync._ffi import ffi, lib
from gaitsync.mcaplog import McapLog, ReadResult, read_messages


def test_field_lists_match_the_c_structs():
    assert [n for n, _ in ffi.typeof("gs_tick_t").fields] == \
        [f[0] for f in ls.TICK_FIELDS] + ["joints"]
    assert [n for n, _ in ffi.typeof("gs_tick_joint_t").fields] == [f[0] for f in ls.JOINT_FIELDS]
    assert [n for n, _ in ffi.typeof("gs_event_t").fields] == [f[0] for f in ls.EVENT_FIELDS]


def test_names_match_the_c_constants():
    assert len(ls.STATE_NAMES) == lib.GS_SUP_N_STATES
    assert len(ls.FAULT_NAMES) == lib.GS_N_FAULTS
    assert ls.FAULT_NAMES.index("term") == int(math.log2(lib.GS_FAULT_TERM))
    assert ls.STATE_NAMES[lib.GS_SUP_SAFE_STOP] == "safe_stop"
    assert ls.fault_names(lib.GS_FAULT_STALE | lib.GS_FAULT_FORCE) == ["stale", "force"]


def _tick(k: int):
    rec = ffi.new("gs_tick_t *")
    rec.tick = k
    rec.t_sched_ns = 10**9 + k * 10**6
    rec.n_joints = 2
    rec.state = lib.GS_SUP_ASSIST
    rec.dt_s = 0.001
    for j in range(2):
        rec.joints[j].fed_angle_rad = math.sin(0.1 * k + j) / 3.0      # non-round doubles
        rec.joints[j].phase_rad = (0.0123456789 * k) % (2 * math.pi)
        rec.joints[j].grf_n = math.nan
    return rec


def test_tick_roundtrip_json_and_packed(tmp_path):
    path = tmp_path / "run.mcap"
    recs = [_tick(k) for k in range(120)]
    with McapLog(path, metadata={"tick_layout": ls.tick_layout()}) as log:
        handles = ls.register_channels(log)
        h, hp = handles[ls.TOPIC_TICK], handles[ls.TOPIC_TICK_PACKED]
        for r in recs:
            log.write(h, r.t_sched_ns, ls.tick_message(r))
        size = ffi.sizeof("gs_tick_t")
        for i in range(0, len(recs), ls.PACKED_BATCH):
            batch = recs[i:i + ls.PACKED_BATCH]
            data = b"".join(ffi.buffer(r, size)[:] for r in batch)
            log.write(hp, batch[0].t_sched_ns, {"first_tick": batch[0].tick,
                                                "count": len(batch), "record_size": size,
                                                "data": base64.b64encode(data).decode()})
    msgs = [m for _, _, m in read_messages(path, {ls.TOPIC_TICK})]
    assert len(msgs) == 120
    for r, m in zip(recs, msgs):
        for j in range(2):
            assert m["joints"][j]["fed_angle_rad"] == r.joints[j].fed_angle_rad   # bit-exact
            assert ls.nan_if_none(m["joints"][j]["grf_n"]) != ls.nan_if_none(m["joints"][j]["grf_n"])
        assert m["state_name"] == "assist"
    res = ReadResult()
    arr = ls.tick_records(str(path), res)
    assert arr.shape == (120,)
    assert np.array_equal(arr["tick"], np.arange(120))
    expected = np.array([r.joints[1].fed_angle_rad for r in recs])
    assert np.array_equal(arr["joints.1.fed_angle_rad"], expected)
    assert np.isnan(arr["joints.0.grf_n"]).all()


def test_frame_and_event_messages():
    f = ffi.new("gs_frame_rec_t *")
    f.can_id, f.len, f.t_ns, f.tick = 0x191, 2, 5, 7
    f.data[0:2] = [0x34, 0x12]
    assert ls.frame_message(f) == {"t_ns": 5, "tick": 7, "id": 0x191, "len": 2, "data": "3412"}
    e = ffi.new("gs_event_t *")
    e.kind, e.fault, e.reaction = lib.GS_EV_FAULT, lib.GS_FAULT_STALE, lib.GS_REACT_FADE
    e.from_state = e.to_state = lib.GS_SUP_ASSIST
    m = ls.event_message(e)
    assert (m["kind"], m["fault"], m["reaction"], m["to_state"]) == ("fault", "stale", "fade", "assist")
