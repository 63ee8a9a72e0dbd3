"""Foxglove opens our logs: its own MCAP reader (@mcap/core, CRCs checked) and ROS 2
CDR decoder (@foxglove/rosmsg + @foxglove/rosmsg2-serialization), run in Node.js by
read_log.mjs, decode the same ticks and frames as our reader, bit for bit."""
from __future__ import annotations

import json
import math
import pathlib
import subprocess

from envskip import FOXGLOVE_DIR, foxglove_node_or_skip


def _foxglove(node, path, idx):
    r = subprocess.run([node, str(FOXGLOVE_DIR / "read_log.mjs"), str(path),
                        *map(str, idx)], capture_output=True, text=True, timeout=120,
                       cwd=FOXGLOVE_DIR)
    assert r.returncode == 0, r.stderr[-2000:]
    return json.loads(r.stdout)


def test_foxglove_decodes_ticks_and_frames_like_we_do(tmp_path):
    node = foxglove_node_or_skip()
    from gaitsync import logschema as ls
    from gaitsync.tools.logread import open_log
    from gaitsync.tools.synth import write_synthetic
    path = write_synthetic(tmp_path, 4.0, truth=False, chunk_ticks=50)["log"]
    dlog = open_log(path, frames=True)
    n = len(dlog.ticks)
    idx = [0, 1, 777, n - 1]
    fox = _foxglove(node, path, idx)
    encodings = {c["topic"]: (c["schemaEncoding"], c["messageEncoding"], c["schemaName"])
                 for c in fox["channels"]}
    assert encodings[ls.TOPIC_TICK] == ("ros2msg", "cdr", "gaitsync/msg/Tick")
    assert encodings[ls.TOPIC_CAN_RX] == ("ros2msg", "cdr", "gaitsync/msg/CanFrame")
    assert encodings[ls.TOPIC_EVENTS][:2] == ("jsonschema", "json")
    assert fox["counts"][ls.TOPIC_TICK] == n
    assert fox["counts"][ls.TOPIC_CAN_RX] == len(dlog.frames[ls.TOPIC_CAN_RX])
    assert "tick_layout" in fox["metadata"] and "config" in fox["metadata"]
    for i in idx:
        m = fox["picked"][ls.TOPIC_TICK][str(i)]
        t = dlog.ticks[i]
        assert int(m["tick"]) == int(t["tick"]) and int(m["t_sched_ns"]) == int(t["t_sched_ns"])
        assert m["state"] == int(t["state"]) and m["n_joints"] == 2
        for j in range(2):
            for name in ("fed_angle_rad", "phase_rad", "omega_rad_s", "ddtheta_hat_rad_s2"):
                ours = float(t[f"joints.{j}.{name}"])
                theirs = m["joints"][j][name]          # JSON: shortest repr, NaN -> null
                assert (theirs is None and math.isnan(ours)) or theirs == ours, (i, j, name)
    for i in (0, 1):
        m = fox["picked"][ls.TOPIC_CAN_RX][str(i)]
        f = dlog.frames[ls.TOPIC_CAN_RX][i]
        assert m["can_id"] == int(f["can_id"]) and m["len"] == int(f["len"])
        assert m["data"] == [int(x) for x in f["data"]]


def _same(theirs, ours):
    """One decoded value against ours: integers exactly (uint64 arrive as strings),
    doubles exactly (Foxglove's JSON keeps the shortest repr; NaN arrives as null)."""
    if isinstance(ours, float):
        return (theirs is None and math.isnan(ours)) or theirs == ours
    return int(theirs) == ours


def test_foxglove_reads_every_topic_of_a_daemon_written_log(demo_1khz):
    """README: /tick, /can/rx, /can/tx (ROS 2 CDR), /supervisor/events and /daemon/log
    (JSON) "open in Foxglove as they are". The demo's own run.mcap (1 kHz, written by
    gaitsync run): Foxglove's readers list every topic with the documented encodings,
    decode every message of each (CRCs checked), and what they decode is ours: columns
    of every CDR message, CAN payloads, every JSON message, and every field of the
    messages at four indexes per topic."""
    node = foxglove_node_or_skip()
    from gaitsync import logschema as ls
    from gaitsync.mcaplog import read_messages
    from gaitsync.tools.logread import open_log
    path = demo_1khz["log"]
    dlog = open_log(path, frames=True)
    frames = {t: dlog.frames[t] for t in (ls.TOPIC_CAN_RX, ls.TOPIC_CAN_TX)}
    counts = {ls.TOPIC_TICK: len(dlog.ticks), **{t: len(f) for t, f in frames.items()}}
    ours_json = {t: [m for _, _, m in read_messages(path, {t})] for t in ls.json_channels()}
    counts.update({t: len(v) for t, v in ours_json.items()})
    # the run logged every topic (marks and parameter changes need an operator: may be 0)
    optional = {ls.TOPIC_MARKS, ls.TOPIC_PARAMS}
    assert all(n for t, n in counts.items() if t not in optional), counts
    n_min = min(n for t, n in counts.items() if t not in optional)
    idx = sorted({0, 1, n_min // 2, n_min - 1})
    fox = _foxglove(node, path, idx)
    enc = {c["topic"]: (c["schemaEncoding"], c["messageEncoding"], c["schemaName"])
           for c in fox["channels"]}
    assert enc == {ls.TOPIC_TICK: ("ros2msg", "cdr", "gaitsync/msg/Tick"),
                   ls.TOPIC_CAN_RX: ("ros2msg", "cdr", "gaitsync/msg/CanFrame"),
                   ls.TOPIC_CAN_TX: ("ros2msg", "cdr", "gaitsync/msg/CanFrame"),
                   **{t: ("jsonschema", "json", enc[t][2]) for t in ours_json}}
    assert fox["counts"] == {t: n for t, n in counts.items() if n}   # it lists topics read
    assert set(fox["metadata"]) == {"config", "gaitsync", "tick_layout", "clock", "names",
                                    "calibration"}
    # every CDR message: a few columns and the CAN payloads
    cols = fox["columns"]
    for name in ("tick", "t_sched_ns", "state"):
        assert [int(v) for v in cols[ls.TOPIC_TICK][name]] == dlog.ticks[name].tolist(), name
    for topic, f in frames.items():
        for name in ("t_ns", "tick", "can_id", "len"):
            assert [int(v) for v in cols[topic][name]] == f[name].tolist(), (topic, name)
        assert cols[topic]["data"] == [bytes(row).hex() for row in f["data"]], topic
    # every JSON message
    for topic, msgs in ours_json.items():
        assert fox["json"].get(topic, []) == msgs, topic
    # every field of the messages at the indexes
    for i in idx:
        m, t = fox["picked"][ls.TOPIC_TICK][str(i)], dlog.ticks[i]
        for name in dlog.ticks.dtype.names:
            if name.startswith("joints."):
                _, j, field = name.split(".")
                theirs = m["joints"][int(j)][field]
            else:
                theirs = m[name]
            assert _same(theirs, t[name].item()), (i, name)
        for topic, f in frames.items():
            m, r = fox["picked"][topic][str(i)], f[i]
            for name in f.dtype.names:
                want = r[name].tolist()                  # data, pad: uint8 arrays
                assert m[name] == want if isinstance(want, list) else _same(m[name], want), \
                    (topic, i, name)
