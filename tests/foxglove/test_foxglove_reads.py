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
