"""The walking-trial commands of the running daemon (``gaitsync.run.Daemon``):
``ctl mark``, ``ctl tare``, ``ctl zero``, ``ctl set`` / ``ctl level``, ``ctl get``, the
trial part of ``ctl status`` and the periodic ``/daemon/status`` message.

Each function takes the daemon and answers one request (a dict, or a ``ctl.Pending``
for the commands that answer once the RT loop has done them); a refusal is a
``CtlError`` with the reason, and changes nothing.
"""
from __future__ import annotations

import math
import time
from typing import Any

from gaitsync import logschema as ls
from gaitsync.ctl import CtlError, Pending

__all__ = ["mark", "calibrate", "set_params", "get", "status", "periodic"]


def _param(d: Any, key: str, old: Any, new: Any, tick: int, source: str) -> None:
    d.publish(ls.TOPIC_PARAMS, time.monotonic_ns(),
              {"key": key, "old": old, "new": new, "tick": tick, "t_ns": time.monotonic_ns(),
               "source": source})
    d.say("info", f"{source}: {key} {old!r} -> {new!r} (from tick {tick})")


# -- marks ------------------------------------------------------------------------------
def mark(d: Any, text: str) -> dict[str, Any]:
    """A mark at the tick reached now, with CLOCK_MONOTONIC and CLOCK_REALTIME."""
    tick = int(d.loop.status().ticks)
    mono = time.monotonic_ns()
    real = time.time_ns()
    d.marks += 1
    m = {"n": d.marks, "text": text, "tick": tick, "monotonic_ns": mono, "realtime_ns": real}
    d.publish(ls.TOPIC_MARKS, mono, m)
    d.say("info", f"mark {d.marks} at tick {tick}" + (f": {text}" if text else ""))
    return m


# -- tare and zero -----------------------------------------------------------------------
def calibrate(d: Any, kind: str, arg: Any) -> Pending:
    from gaitsync import calibration as cal
    c = d.conf["calibration"]
    if d.proc is not None:
        raise CtlError(f"{kind} refused: a {d.proc.kind} is still running")
    if kind == "tare":
        names = d.joints if arg in (None, "all") else [arg]
        angle = 0.0
    else:
        names, angle = [arg["joint"]], float(arg.get("angle_deg", 0.0))
    missing = [n for n in names if n not in d.joints]
    if missing:
        raise CtlError(f"{kind} refused: joint {missing[0]} is not in assist.joints "
                       f"({', '.join(d.joints)})")
    state = d.last_tick.get("state_name", "starting")
    if state not in cal.NON_ASSISTING:
        why = "assisting: `gaitsync ctl assist off` and wait for transparent" \
            if state in ("ramp_in", "assist", "fade_out") else "the sensors must be up: wait for learning"
        raise CtlError(f"{kind} refused: the supervisor is {state} ({why})")
    joints = [d.joints.index(n) for n in names]
    key = "load_offset_n" if kind == "tare" else "angle_offset_deg"
    proc = cal.Procedure(kind=kind, joints=joints, names=names, limits=c,
                         old={n: getattr(d.offsets[n], key) for n in names},
                         tick_hz=float(d.conf["loop"]["rate_hz"]), angle_deg=angle,
                         settle_s=c["tare_settle_s"] if kind == "tare" else 0.0,
                         window_s=c["window_s"])
    d.proc = proc
    if kind == "tare":
        d.loop.set_vent(sum(1 << j for j in joints))
    span = proc.settle_s + cal.MAX_WINDOWS * proc.window_s
    deadline = time.monotonic() + span + 5.0

    def poll() -> dict[str, Any] | None:
        if proc.result is None and time.monotonic() > deadline:
            proc.result = ("refused", f"{kind} refused: no tick records for "
                                      f"{span + 5.0:g} s")
        if proc.result is None:
            return None
        d.proc = None
        if kind == "tare":
            d.loop.set_vent(0)
        status, value = proc.result
        if status != "ok":
            d.say("warning", value)
            raise CtlError(value)
        return _apply(d, kind, key, value)
    return Pending(poll)


def _apply(d: Any, kind: str, key: str, new: dict[str, tuple]) -> dict[str, Any]:
    from gaitsync import calibration as cal
    stamp = cal.now_utc()
    offsets = {n: cal.Offsets(**vars(o)) for n, o in d.offsets.items()}
    for name, (_old, value, _sd, _n) in new.items():
        setattr(offsets[name], key, value)
        setattr(offsets[name], "load_tared" if kind == "tare" else "angle_zeroed", stamp)
    try:
        cal.save(d.cal_path, offsets)          # first the file: if it fails, nothing changed
    except OSError as exc:
        raise CtlError(f"{kind} refused: calibration.path {d.cal_path}: cannot write: "
                       f"{exc.strerror or exc}") from None
    d.offsets = offsets
    for name in new:
        j = d.joints.index(name)
        o = offsets[name]
        d.loop.set_offsets(j, math.radians(o.angle_offset_deg), o.load_offset_n)
    tick = int(d.loop.status().ticks) + 1
    reply: dict[str, Any] = {}
    for name, (old, value, sd, n) in new.items():
        _param(d, f"calibration.{name}.{key}", old, value, tick, f"ctl {kind}")
        reply[name] = {key: value, "old": old, "sd": sd, "samples": n}
    reply["file"] = str(d.cal_path)
    return reply


# -- parameter changes ---------------------------------------------------------------------
def set_params(d: Any, changes: dict[str, Any], source: str) -> Any:
    from gaitsync._ffi import ERROR_NAMES, lib
    from gaitsync.settings import SettingsError
    try:
        new, diffs = d.settings.prepare(changes)
    except SettingsError as exc:
        raise CtlError(str(exc)) from None
    level, mask, assist, gait = d.settings.loop_change(new)
    before = d.loop.status().param_changes
    posted = bool(mask) or gait is not None
    if posted:
        rc = d.loop.set_params(mask, assist, gait)
        if rc == lib.GS_E_STATE:
            raise CtlError(f"{next(iter(changes))}: the previous change is still fading in "
                           f"(supervisor.fade_s = {d.conf['supervisor']['fade_s']:g} s): retry")
        if rc != lib.GS_OK:
            raise CtlError(f"{next(iter(changes))}: refused by the C core "
                           f"({ERROR_NAMES.get(rc, rc)})")
    if level is not None:
        d.level = level
        d.loop.set_level(level)
    d.settings.commit(new)
    deadline = time.monotonic() + 2.0

    def poll() -> dict[str, Any] | None:
        st = d.loop.status()
        if posted and st.param_changes == before and time.monotonic() < deadline:
            return None
        tick = int(st.param_tick) if posted and st.param_changes != before else int(st.ticks) + 1
        reply: dict[str, Any] = {}
        for key, old, value in diffs:
            if old != value:
                _param(d, key, old, value, tick, source)
            reply[key] = [old, value]
        reply["tick"] = tick
        if mask:
            reply["fade_s"] = d.conf["supervisor"]["fade_s"]
        if source == "ctl level":
            return {"level": d.level}
        return reply
    return Pending(poll)


def get(d: Any, key: str | None) -> dict[str, Any]:
    from gaitsync.settings import SettingsError
    try:
        return d.settings.values() if key is None else {key: d.settings.get(key)}
    except SettingsError as exc:
        raise CtlError(str(exc)) from None


# -- status ----------------------------------------------------------------------------------
def status(d: Any, s: Any) -> dict[str, Any]:
    out: dict[str, Any] = {
        "modes": ", ".join(f"{j} {d.settings.conf.joint_assist(j)['mode']}" for j in d.joints),
        "param_changes": int(s.param_changes),
        "fading": ",".join(j for i, j in enumerate(d.joints) if (s.fading_mask >> i) & 1) or "-",
        "calibration": "; ".join(f"{j} load {o.load_offset_n:+.3f} N, angle "
                                 f"{o.angle_offset_deg:+.3f} deg" for j, o in d.offsets.items()),
        "marks": d.marks,
    }
    if d.proc is not None:
        out["calibrating"] = f"{d.proc.kind} {','.join(d.proc.names)}"
    if d.live is not None:
        st = d.live.stats()
        out.update({"live": st["url"], "live_clients": st["clients"], "live_sent": st["sent"],
                    "live_dropped": st["dropped"], "live_client_overflows": st["client_overflows"]})
    else:
        out["live"] = f"off ({d.live_error})" if d.live_error else "off"
    return out


def periodic(d: Any) -> None:
    """Every 1 / live.status_hz: the status message, and a log line for new live drops."""
    d.publish(ls.TOPIC_STATUS, time.monotonic_ns(), d.status())
    if d.live is not None:
        dropped = d.live.stats()["dropped"]
        if dropped > d.live_reported:
            d.say("warning", f"live view: {dropped - d.live_reported} messages dropped "
                             f"(queue of {d.live.maxlen} full), {dropped} in all")
            d.live_reported = dropped
