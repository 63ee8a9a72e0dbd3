"""Exports of a daemon log: ticks as CSV, CAN frames in candump log format.

CSV: one row per tick, the columns of ``gs_tick_t`` in log order (tick fields, then
``joints.J.field`` for the joints in use); floats with 17 significant digits (``%.17g``
round-trips every double exactly), NaN as ``nan``; a ``t_s`` column first (seconds since
the first tick).

candump: the ``candump -l`` log format, one frame a line,
``(SECONDS.MICROS) CHANNEL ID#DATA R|T`` (R received, T sent), in time order, with the
CLOCK_MONOTONIC stamps mapped to wall time through the log's ``clock`` metadata (the
monotonic stamps themselves when it is missing). Readable by ``python -m can.player``
(python-can's ``CanutilsLogReader``), ``cantools decode`` and can-utils' ``canplayer``.
"""
from __future__ import annotations

import pathlib
from typing import Any, TextIO

import numpy as np

from gaitsync import logschema as ls

__all__ = ["csv_columns", "write_csv", "write_candump", "candump_lines", "safe_output"]


def csv_columns(dlog: Any) -> list[str]:
    tick_names = [f[0] for f in ls.TICK_FIELDS if f[0] in dlog.ticks.dtype.names]
    joint_names = [f[0] for f in ls.JOINT_FIELDS]
    cols = list(tick_names)
    for j in range(dlog.n_joints):
        cols += [f"joints.{j}.{n}" for n in joint_names if f"joints.{j}.{n}" in dlog.ticks.dtype.names]
    return cols


def write_csv(dlog: Any, f: TextIO) -> int:
    """Write the ticks as CSV; returns the number of rows."""
    cols = csv_columns(dlog)
    f.write(",".join(["t_s"] + cols) + "\n")
    arrays = [dlog.t_s] + [dlog.ticks[c] for c in cols]
    fmts = ["%.17g"] + ["%.17g" if a.dtype.kind == "f" else "%d" for a in arrays[1:]]
    n = len(dlog.ticks)
    block = 20000
    for a in range(0, n, block):
        b = min(a + block, n)
        table = np.empty((b - a, len(arrays)), dtype=object)
        for i, arr in enumerate(arrays):
            table[:, i] = arr[a:b].tolist()
        rowfmt = ",".join(fmts) + "\n"
        f.write("".join(rowfmt % tuple(r) for r in table))
    return n


def candump_lines(dlog: Any, topics: list[str], channel: str = "can0") -> list[str]:
    offset_ns = 0
    clock = dlog.metadata.get("clock")
    if clock and "monotonic_ns" in clock and "realtime_ns" in clock:
        offset_ns = int(clock["realtime_ns"]) - int(clock["monotonic_ns"])
    rows: list[tuple[int, int, str]] = []
    seq = 0
    for topic in topics:
        d = "R" if topic == ls.TOPIC_CAN_RX else "T"
        fr = dlog.frames.get(topic)
        if fr is None:
            continue
        for can_id, n, payload, t_ns in zip(fr["can_id"].tolist(), fr["len"].tolist(),
                                            fr["data"], fr["t_ns"].tolist()):
            eff = can_id & 0x80000000
            ident = can_id & (0x1FFFFFFF if eff else 0x7FF)
            ids = f"{ident:08X}" if eff else f"{ident:03X}"
            data = payload[:min(n, 8)].tobytes().hex().upper()
            t = t_ns + offset_ns
            rows.append((t, seq, f"({t // 1_000_000_000}.{(t % 1_000_000_000) // 1000:06d}) "
                                 f"{channel} {ids}#{data} {d}"))
            seq += 1
    rows.sort()
    return [r[2] for r in rows]


def write_candump(dlog: Any, f: TextIO, topics: list[str], channel: str = "can0") -> int:
    lines = candump_lines(dlog, topics, channel)
    f.write("".join(line + "\n" for line in lines))
    return len(lines)


def safe_output(out: str | pathlib.Path, inputs: list[pathlib.Path]) -> pathlib.Path:
    """The output path, refused (CliError) when it is one of the inputs."""
    from gaitsync.cli import CliError
    o = pathlib.Path(out)
    if any(o.resolve() == pathlib.Path(i).resolve() for i in inputs):
        raise CliError(f"{o}: refusing to write over an input file")
    return o
