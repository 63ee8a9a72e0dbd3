"""McapLog.write_raw: pre-encoded JSON round-trips like write()."""
from __future__ import annotations

import json

from gaitsync.mcaplog import McapLog, read_messages


def test_write_raw_round_trip(tmp_path):
    p = tmp_path / "raw.mcap"
    with McapLog(p) as log:
        ch = log.channel("/x", "X", {"type": "object"})
        log.write_raw(ch, 5, json.dumps({"a": 0.1, "b": None}).encode())
        log.write(ch, 6, {"a": float("nan"), "b": 2})
    msgs = list(read_messages(p))
    assert msgs == [("/x", 5, {"a": 0.1, "b": None}), ("/x", 6, {"a": None, "b": 2})]
