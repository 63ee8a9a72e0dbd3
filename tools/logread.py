"""Opening a daemon log (``gaitsync.logschema``) and an emulator truth log for the tools.

``open_log(path)`` reads the file once (``gaitsync.mcaplog.read_messages``) and returns a
``DaemonLog`` with the tick records as one NumPy structured array (from
``/tick/packed``; from ``/tick`` JSON when a log has no packed channel or the JSON
channel goes further, e.g. a crash cut the last packed batch), the supervisor events,
optionally the CAN frames, the metadata and the message counts of every channel.

Bad input is a ``LogError`` (one line, naming the file and what is wrong): not an
MCAP file, no tick channel, a missing metadata record, an unknown topic asked for.
A truncated log (no footer) is read as far as it goes; ``warning`` says so and the
tools print it on stderr.
"""
from __future__ import annotations

import base64
import json
import pathlib
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from gaitsync import logschema as ls

__all__ = ["LogError", "DaemonLog", "TruthLog", "open_log", "open_truth", "FRAME_TOPICS",
           "DAEMON_TOPICS", "joint_field"]

FRAME_TOPICS = (ls.TOPIC_CAN_RX, ls.TOPIC_CAN_TX)
DAEMON_TOPICS = tuple(ls.SCHEMAS)


class LogError(ValueError):
    """A log the tools cannot use (message names the file and the problem)."""


def joint_field(j: int, name: str) -> str:
    """Structured-array field name of a joint field, e.g. ``joints.0.phase_rad``."""
    return f"joints.{j}.{name}"


@dataclass
class DaemonLog:
    path: pathlib.Path
    ticks: np.ndarray
    metadata: dict[str, dict[str, str]]
    counts: dict[str, int]
    topics: dict[str, str]
    events: list[dict[str, Any]] = field(default_factory=list)
    frames: dict[str, list[dict[str, Any]]] = field(default_factory=dict)
    daemon_log: list[dict[str, Any]] = field(default_factory=list)
    warning: str | None = None
    complete: bool = True
    tick_source: str = ls.TOPIC_TICK_PACKED

    @property
    def n_joints(self) -> int:
        return int(self.ticks["n_joints"][0]) if len(self.ticks) else 0

    @property
    def tick_hz(self) -> float:
        g = self.metadata.get("gaitsync", {})
        if "tick_hz" in g:
            return float(g["tick_hz"])
        dt = np.median(self.ticks["dt_s"]) if len(self.ticks) else 1e-3
        return 1.0 / dt

    @property
    def joint_names(self) -> list[str]:
        names = self.metadata.get("gaitsync", {}).get("joints", "")
        out = [n.strip() for n in names.split(",") if n.strip()]
        return out if len(out) >= self.n_joints else [f"joint{j}" for j in range(self.n_joints)]

    @property
    def t_s(self) -> np.ndarray:
        """Seconds since the first tick (scheduled wake-ups)."""
        t = self.ticks["t_sched_ns"].astype(np.int64)
        return (t - t[0]) * 1e-9 if len(t) else np.zeros(0)

    def joint(self, j: int, name: str) -> np.ndarray:
        return self.ticks[joint_field(j, name)]

    def estimator_table(self) -> dict[str, Any]:
        """The ``[estimator]`` table of the logged config (gaitsync.params tables)."""
        import tomllib
        text = self.metadata.get("config", {}).get("toml")
        if text is None:
            raise LogError(f"{self.path}: no 'config' metadata record: cannot know the "
                           "estimator parameters")
        try:
            doc = tomllib.loads(text)
        except tomllib.TOMLDecodeError as exc:
            raise LogError(f"{self.path}: config metadata is not valid TOML: {exc}") from None
        return dict(doc.get("estimator", {}))

    def estimator_params(self) -> Any:
        from gaitsync.config import ConfigError
        from gaitsync.tools.estim import params_from_table
        try:
            return params_from_table(self.estimator_table())
        except ConfigError as exc:
            raise LogError(f"{self.path}: logged estimator config refused: {exc}") from None


def _check_file(path: pathlib.Path) -> None:
    if not path.exists():
        raise LogError(f"{path}: no such file")
    if path.is_dir():
        raise LogError(f"{path}: is a directory, not a log file")


def _ticks_from_json(msgs: list[dict[str, Any]], dtype: np.dtype | None) -> np.ndarray:
    """/tick JSON objects -> the packed structured array (null -> NaN)."""
    if dtype is None:
        dtype = ls.tick_dtype(ls.tick_layout())
    arr = np.zeros(len(msgs), dtype=dtype)
    tick_names = [f[0] for f in ls.TICK_FIELDS]
    joint_names = [f[0] for f in ls.JOINT_FIELDS]
    cols: dict[str, list[Any]] = {n: [] for n in tick_names}
    nj = max((len(m.get("joints", [])) for m in msgs), default=0)
    jcols = {(j, n): [] for j in range(nj) for n in joint_names}
    for m in msgs:
        for n in tick_names:
            cols[n].append(m.get(n))
        js = m.get("joints", [])
        for j in range(nj):
            jm = js[j] if j < len(js) else {}
            for n in joint_names:
                jcols[(j, n)].append(jm.get(n))
    for n, vals in cols.items():
        if n in arr.dtype.names:
            arr[n] = [np.nan if v is None else v for v in vals]
    for (j, n), vals in jcols.items():
        key = joint_field(j, n)
        if key in arr.dtype.names:
            arr[key] = [np.nan if v is None else v for v in vals]
    return arr


def open_log(path: str | pathlib.Path, *, frames: bool = False, topics: set[str] | None = None,
             need_ticks: bool = True) -> DaemonLog:
    """Read a daemon log. ``frames``: also load /can/rx and /can/tx."""
    from gaitsync.mcaplog import NotMcapError, ReadResult, read_messages
    path = pathlib.Path(path)
    _check_file(path)
    want = {ls.TOPIC_TICK_PACKED, ls.TOPIC_EVENTS, ls.TOPIC_LOG}
    if frames:
        want |= set(FRAME_TOPICS)
    if topics:
        want |= topics
    res = ReadResult()
    packed: list[tuple[int, bytes]] = []
    json_ticks: list[dict[str, Any]] = []
    events, dlog = [], []
    frame_lists: dict[str, list[dict[str, Any]]] = {t: [] for t in FRAME_TOPICS}
    # /tick JSON is decoded only when there is no packed channel (decided after the pass)
    try:
        for topic, _t, msg in read_messages(path, want, res):
            if topic == ls.TOPIC_TICK_PACKED:
                packed.append((int(msg["first_tick"]), base64.b64decode(msg["data"])))
            elif topic == ls.TOPIC_EVENTS:
                events.append(msg)
            elif topic == ls.TOPIC_LOG:
                dlog.append(msg)
            elif topic in frame_lists:
                frame_lists[topic].append(msg)
    except NotMcapError:
        raise LogError(f"{path}: not an MCAP file (bad magic)") from None
    except (OSError, ValueError, KeyError, json.JSONDecodeError) as exc:
        raise LogError(f"{path}: unreadable log: {exc}") from None
    counts = dict(res.all_counts)
    if topics:
        unknown = sorted(t for t in topics if t not in res.topics)
        if unknown:
            raise LogError(f"{path}: unknown topic {unknown[0]!r} (this log has: "
                           f"{', '.join(sorted(res.topics))})")
    dtype = None
    if "tick_layout" in res.metadata:
        try:
            dtype = ls.tick_dtype(res.metadata["tick_layout"])
        except (KeyError, ValueError, TypeError) as exc:
            raise LogError(f"{path}: bad tick_layout metadata: {exc}") from None
    ticks = np.zeros(0, dtype=dtype or ls.tick_dtype(ls.tick_layout()))
    source = ls.TOPIC_TICK_PACKED
    if packed:
        if dtype is None:
            raise LogError(f"{path}: /tick/packed present but no tick_layout metadata record")
        ticks = np.frombuffer(b"".join(d for _, d in packed), dtype=dtype)
    n_json = counts.get(ls.TOPIC_TICK, 0)
    if ls.TOPIC_TICK in res.topics and n_json > len(ticks):
        # no packed channel, or the crash cut packed batches the JSON channel still has
        for topic, _t, msg in read_messages(path, {ls.TOPIC_TICK}):
            json_ticks.append(msg)
        jt = _ticks_from_json(json_ticks, dtype)
        if len(ticks) and len(jt):
            last = ticks["tick"][-1]
            jt = jt[jt["tick"] > last]
            both = np.zeros(len(ticks) + len(jt), dtype=ticks.dtype)  # (concatenate would
            both[:len(ticks)] = ticks                                  # repack the padding)
            both[len(ticks):] = jt
            ticks = both
        else:
            ticks = jt
            source = ls.TOPIC_TICK
    if need_ticks and not len(ticks):
        if ls.TOPIC_TICK_PACKED not in res.topics and ls.TOPIC_TICK not in res.topics:
            raise LogError(f"{path}: not a gaitsync daemon log: no {ls.TOPIC_TICK_PACKED} or "
                           f"{ls.TOPIC_TICK} channel (channels: "
                           f"{', '.join(sorted(res.topics)) or 'none'})")
        raise LogError(f"{path}: the log has no tick records")
    return DaemonLog(path=path, ticks=ticks, metadata=res.metadata, counts=counts,
                     topics=res.topics, events=events, frames=frame_lists if frames else {},
                     daemon_log=dlog, warning=res.warning, complete=res.complete,
                     tick_source=source)


# -- the emulator's truth log (devices/emulator.py) ------------------------------------------
@dataclass
class TruthLog:
    path: pathlib.Path
    tick: np.ndarray                  # emulator tick of each record
    t_s: np.ndarray                   # emulator time
    joints: dict[str, np.ndarray]     # /truth/joints columns
    phase: dict[str, np.ndarray]      # /truth/phase columns
    faults: list[dict[str, Any]]
    metadata: dict[str, dict[str, str]]
    warning: str | None = None


def _columns(msgs: list[dict[str, Any]]) -> dict[str, np.ndarray]:
    if not msgs:
        return {}
    out = {}
    for k in msgs[0]:
        vals = [m.get(k) for m in msgs]
        try:
            out[k] = np.array([np.nan if v is None else float(v) for v in vals])
        except (TypeError, ValueError):
            continue
    return out


TRUTH_TICK = "/truth/tick"
TRUTH_LEGACY = ("/truth/joints", "/truth/phase")


def open_truth(path: str | pathlib.Path) -> TruthLog:
    """Read an emulator truth log: ``/truth/tick`` (one flat record per truth tick: joints,
    phase, speed, actuation; devices/emulator.py) or the older split ``/truth/joints`` +
    ``/truth/phase``; plus ``/truth/faults``."""
    from gaitsync.mcaplog import NotMcapError, ReadResult, read_messages
    path = pathlib.Path(path)
    _check_file(path)
    res = ReadResult()
    recs: dict[str, list[dict[str, Any]]] = {TRUTH_TICK: [], **{t: [] for t in TRUTH_LEGACY}}
    faults = []
    try:
        for topic, _t, m in read_messages(path, {TRUTH_TICK, *TRUTH_LEGACY, "/truth/faults"},
                                          res):
            if topic == "/truth/faults":
                faults.append(m)
            else:
                recs[topic].append(m)
    except NotMcapError:
        raise LogError(f"{path}: not an MCAP file (bad magic)") from None
    if recs[TRUTH_TICK]:
        jc = pc = _columns(recs[TRUTH_TICK])
    elif all(recs[t] for t in TRUTH_LEGACY):
        n = min(len(recs[t]) for t in TRUTH_LEGACY)
        jc, pc = (_columns(recs[t][:n]) for t in TRUTH_LEGACY)
    else:
        raise LogError(f"{path}: not an emulator truth log: needs {TRUTH_TICK} (channels: "
                       f"{', '.join(sorted(res.topics)) or 'none'})")
    return TruthLog(path=path, tick=jc["tick"].astype(np.int64), t_s=jc["t_s"], joints=jc,
                    phase=pc, faults=faults, metadata=res.metadata, warning=res.warning)
