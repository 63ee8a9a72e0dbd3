"""Read an emulator truth log (see emulator.py for the topics) into NumPy arrays.

    from gaitsync.devices.truth import read_truth
    tr = read_truth("truth.mcap")
    tr.tick["phase_l_rad"], tr.tick["t_s"]     # one array per field, one entry per tick
    tr.faults                                  # [{"event": "start", "node": ..., ...}]
    tr.fault_windows()                         # [(node, type, start_s, end_s or None)]
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from gaitsync.mcaplog import ReadResult, read_messages

__all__ = ["Truth", "read_truth"]


@dataclass
class Truth:
    tick: dict[str, np.ndarray] = field(default_factory=dict)
    log_time_ns: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    faults: list[dict[str, Any]] = field(default_factory=list)
    nodes: list[dict[str, Any]] = field(default_factory=list)
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    warning: str | None = None

    def fault_windows(self) -> list[tuple[str, str, float, float | None]]:
        """(node, type, start t_s, end t_s or None while still active) per fault."""
        out: dict[int, list] = {}
        for f in self.faults:
            if f["event"] == "start":
                out[f["id"]] = [f["node"], f["type"], f["t_s"], None]
            elif f["id"] in out:
                out[f["id"]][3] = f["t_s"]
        return [tuple(v) for v in out.values()]


def read_truth(path) -> Truth:
    """All of a truth log; a truncated file is read as far as it goes (see .warning)."""
    res = ReadResult()
    rows: list[dict] = []
    times: list[int] = []
    tr = Truth()
    for topic, t_ns, msg in read_messages(path, result=res):
        if topic == "/truth/tick":
            rows.append(msg)
            times.append(t_ns)
        elif topic == "/truth/faults":
            tr.faults.append(msg)
        elif topic == "/truth/nodes":
            tr.nodes.append(msg)
    if rows:
        for k in rows[0]:
            col = [r.get(k) for r in rows]
            if isinstance(col[0], bool):
                tr.tick[k] = np.array(col, dtype=bool)
            else:
                tr.tick[k] = np.array([math.nan if v is None else v for v in col], dtype=float)
    tr.log_time_ns = np.array(times, dtype=np.int64)
    tr.metadata = res.metadata
    tr.warning = res.warning
    return tr
