"""Opening a daemon log (``gaitsync.logschema``) and an emulator truth log for the tools.

``open_log(path)`` reads the file once (``gaitsync.mcaplog.read_records``) and returns a
``DaemonLog`` with the ``/tick`` records as one NumPy structured array (a view of the
logged bytes, ``logschema.tick_dtype``), the supervisor events, optionally the CAN
frames (structured arrays), the metadata and the message counts of every channel.

Bad input is a ``LogError`` (one line, naming the file and what is wrong): not an
MCAP file, no tick channel, a missing metadata record, an unknown topic asked for.
A truncated log (no footer) is read as far as it goes; ``warning`` says so and the
tools print it on stderr.
"""
from __future__ import annotations

import pathlib
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from gaitsync import logschema as ls

__all__ = ["LogError", "DaemonLog", "TruthLog", "open_log", "open_truth", "FRAME_TOPICS",
           "joint_field"]

FRAME_TOPICS = (ls.TOPIC_CAN_RX, ls.TOPIC_CAN_TX)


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
    frames: dict[str, np.ndarray] = field(default_factory=dict)   # logschema.frame_dtype()
    daemon_log: list[dict[str, Any]] = field(default_factory=list)
    marks: list[dict[str, Any]] = field(default_factory=list)      # /marks, in order
    params: list[dict[str, Any]] = field(default_factory=list)     # /daemon/params
    warning: str | None = None
    complete: bool = True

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

    def estimator_changes(self, joint: int | None = None) -> list[tuple[int, Any]]:
        """The estimator gains changed while running (``/daemon/params``), as
        (record index of the tick it took effect, ``gs_gait_params_t *`` with every
        change so far; of joint index ``joint``: its [estimator.JOINT] overlay applied) in
        order; [] when there were none."""
        changes = [p for p in self.params if str(p.get("key", "")).startswith("estimator.")]
        if not changes:
            return []
        from gaitsync.config import ConfigError, joint_estimator
        from gaitsync.tools.estim import params_from_table
        # the loop applies a change to every joint over its own tables
        table = joint_estimator(self.estimator_table(),
                                self.joint_names[joint] if joint is not None else None)
        out = []
        for p in changes:
            _, sec, key = p["key"].split(".")
            table.setdefault(sec, {})[key] = p["new"]
            try:
                cdata = params_from_table(table)
            except ConfigError as exc:
                raise LogError(f"{self.path}: logged change {p['key']} refused: {exc}") from None
            idx = int(np.searchsorted(self.ticks["tick"], int(p["tick"])))
            out.append((idx, cdata))
        return out

    def mark(self, which: str) -> dict[str, Any]:
        """A mark by number (``2``) or by its text; LogError naming the marks there are."""
        for m in self.marks:
            if str(m.get("n")) == which:
                return m
        found = [m for m in self.marks if m.get("text") == which]
        if len(found) == 1:
            return found[0]
        have = ", ".join(f"{m.get('n')} {m.get('text')!r}" for m in self.marks) or "none"
        why = "more than one mark has that text: use its number" if found else "no such mark"
        raise LogError(f"{self.path}: mark {which!r}: {why} (marks: {have})")

    def estimator_params(self, joint: int | None = None) -> Any:
        """``gs_gait_params_t *`` of the logged config: of joint index ``joint`` (its
        [estimator.JOINT] overlay applied, as the daemon ran it), else the common tables."""
        from gaitsync.config import ConfigError
        from gaitsync.tools.estim import params_from_table
        name = self.joint_names[joint] if joint is not None else None
        try:
            return params_from_table(self.estimator_table(), name)
        except ConfigError as exc:
            raise LogError(f"{self.path}: logged estimator config refused: {exc}") from None

    def joint_params(self) -> list[Any]:
        """``estimator_params`` of every joint, in joint order."""
        return [self.estimator_params(j) for j in range(self.n_joints)]


def _check_file(path: pathlib.Path) -> None:
    if not path.exists():
        raise LogError(f"{path}: no such file")
    if path.is_dir():
        raise LogError(f"{path}: is a directory, not a log file")


def open_log(path: str | pathlib.Path, *, frames: bool = False, topics: set[str] | None = None,
             need_ticks: bool = True) -> DaemonLog:
    """Read a daemon log in one pass. ``frames``: also load /can/rx and /can/tx (as
    structured arrays of ``logschema.frame_dtype()``); ``topics``: topics that must
    exist (an unknown one is a LogError)."""
    from gaitsync.mcaplog import NotMcapError, ReadResult, read_records
    path = pathlib.Path(path)
    _check_file(path)
    fixed = {ls.TOPIC_TICK, *(FRAME_TOPICS if frames else ())}
    res = ReadResult()
    try:
        recs, msgs = read_records(path, fixed, {ls.TOPIC_EVENTS, ls.TOPIC_LOG, ls.TOPIC_MARKS,
                                                ls.TOPIC_PARAMS}, res)
    except NotMcapError:
        raise LogError(f"{path}: not an MCAP file (bad magic)") from None
    except (OSError, ValueError, KeyError) as exc:
        raise LogError(f"{path}: unreadable log: {exc}") from None
    if topics:
        unknown = sorted(t for t in topics if t not in res.topics)
        if unknown:
            raise LogError(f"{path}: unknown topic {unknown[0]!r} (this log has: "
                           f"{', '.join(sorted(res.topics))})")
    if ls.TOPIC_TICK not in res.topics:
        if need_ticks:
            raise LogError(f"{path}: not a gaitsync daemon log: no {ls.TOPIC_TICK} channel "
                           f"(channels: {', '.join(sorted(res.topics)) or 'none'})")
        ticks = np.zeros(0, ls.tick_dtype(ls.tick_layout()))
    else:
        if res.encodings.get(ls.TOPIC_TICK) != "cdr":
            raise LogError(f"{path}: {ls.TOPIC_TICK} is {res.encodings.get(ls.TOPIC_TICK)!r}, "
                           f"not cdr: a log from an older gaitsync (before binary ticks)")
        if "tick_layout" not in res.metadata:
            raise LogError(f"{path}: no tick_layout metadata record: cannot decode {ls.TOPIC_TICK}")
        try:
            dtype = ls.tick_dtype(res.metadata["tick_layout"])
        except (KeyError, ValueError, TypeError, IndexError, SyntaxError) as exc:
            # SyntaxError: numpy parses a damaged format string such as "<f8," with ast
            raise LogError(f"{path}: bad tick_layout metadata: "
                           f"{str(exc).splitlines()[0] if str(exc) else type(exc).__name__}"
                           ) from None
        try:
            ticks = recs[ls.TOPIC_TICK].view(dtype)
        except ValueError as exc:
            raise LogError(f"{path}: {ls.TOPIC_TICK}: {exc}") from None
        if need_ticks and not len(ticks):
            raise LogError(f"{path}: the log has no tick records")
    frame_arrays = {}
    for topic in (FRAME_TOPICS if frames else ()):
        try:
            frame_arrays[topic] = recs[topic].view(ls.frame_dtype())
        except ValueError as exc:
            raise LogError(f"{path}: {topic}: {exc}") from None
    events = [m for t, _, m in msgs if t == ls.TOPIC_EVENTS]
    dlog = [m for t, _, m in msgs if t == ls.TOPIC_LOG]
    marks = [m for t, _, m in msgs if t == ls.TOPIC_MARKS]
    params = [m for t, _, m in msgs if t == ls.TOPIC_PARAMS]
    return DaemonLog(path=path, ticks=ticks, metadata=res.metadata, counts=dict(res.all_counts),
                     topics=res.topics, events=events, frames=frame_arrays, daemon_log=dlog,
                     marks=marks, params=params, warning=res.warning, complete=res.complete)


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
