"""Fault injection: fault types, scenario files (TOML) and live commands.

A fault acts on one node (``enc_l`` ... ``insole``, names of the ``[nodes]`` table) or on
the wearer, from ``start_s`` to ``end_s`` in emulator time (seconds of SYNC ticks, or
of the wall clock with --free-run). Types, where they apply and their parameters
(default in brackets):

=============== ============ ==================================================
type            nodes        effect on the bus / model
=============== ============ ==================================================
silence         any          node sends nothing at all (TPDO, heartbeat, EMCY)
heartbeat_loss  any          heartbeats stop; process data continues
stuck           sensors      TPDO repeats the bytes it sent when the fault began
invalid         sensors      value = the DBC's invalid sentinel (enc/load raw
                             -32768, insole force 4095); EMCY 0x5000 at start,
                             EMCY 0x0000 (error reset) at the end
out_of_range    sensors      value = ``value`` (physical) [enc 300 deg, load 3000 N,
                             insole 4094 N] or ``raw`` (integer written as is)
spike           sensors      +``amplitude`` on single samples at ``rate_hz`` [5]
                             (enc 20 deg, load 500 N, insole 1500 N)
noise_burst     sensors      extra white noise ``sigma`` (enc 5 deg, load 50 N,
                             insole 100 N)
chatter         sensors      +``amplitude`` on every other sample (a loose
                             connector flickering a bit: an implausible rate
                             every sample; enc 10 deg, load 300 N, insole 1000 N)
vibration       sensors      + ``amplitude`` sin(2 pi ``freq_hz`` t) [4 Hz]: a
                             loose mount resonating (enc 20 deg, load 200 N,
                             insole 500 N); drags the oscillator's omega out of
                             the gait band
gain            sensors      value x ``scale`` [0.2]: a slipping strap, the
                             sensor sees a fraction of the motion (the
                             oscillator's amplitude collapses)
drop            sensors      ``percent`` [10] of TPDOs not sent
late            sensors      ``percent`` [10] of TPDOs sent only after the
                             ``delay_ticks``-th [1] next SYNC (a stale answer)
wrong_dlc       sensors      TPDO with ``dlc`` [8] data bytes (zero-padded/cut)
babbling        any          ``per_tick`` [8] extra frames each tick on ``can_id``
                             [its TPDO id; valves their EMCY id], random data
slow_valve      valves       spool time constant x ``factor`` [10]
stuck_valve     valves       the spool freezes at ``opening`` [0: closed] in -1..1
                             (> 0 fills, < 0 exhausts); the set-points of valid
                             RPDOs and the valve's own vent are ignored (the
                             RPDOs still feed its watchdog: the electronics
                             hear the controller): the force no longer follows
                             the command
leak            valves       its muscle leaks ``rate_per_s`` [2.0] of its
                             pressure per second
offset          encoders,    + ``value`` [enc 5 deg, load 20 N] on every sample
                load cells   from the start until the fault ends or is cleared
                             (a re-mounted encoder, a load cell that lost its
                             tare); for ``gaitsync ctl tare / zero``
offset_drift    encoders,    offset grows by ``rate_deg_per_s`` [1] deg/s
                load cells   (encoders) or ``rate_n_per_s`` [20] N/s (load cells)
                             from the start, and stays when the fault ends
bus_error       any          error frames on the bus, as a CAN driver sends them
                             when its controller reaches error passive (class
                             CRTL|CNT, data[1] RX|TX passive, error counters
                             ``tec``/``rec`` [128]): one at the start, then one
                             every ``every_ticks`` [0 = only the first] ticks
wearer_stop     wearer       the wearer stops walking (speed 0)
=============== ============ ==================================================

What the daemon's supervisor makes of them (bounds in ticks: csrc/gs_supervisor.h;
each checked end to end in tests/integration/): silence -> stale then hb_lost;
heartbeat_loss -> hb_lost; stuck -> stuck; invalid -> invalid; out_of_range -> range;
chatter -> rate (a lone spike is not: rate needs rate_ticks in a row); gain 0.2 ->
est_amplitude; gain 0 + vibration 0.2 Hz 20 deg (enc_sway) -> est_tracking; stuck_valve
open -> force; bus_error -> bus_error; wearer_stop -> stopped (not stuck). Deadline
overruns and a stalled loop are host faults, not the orthosis': a pinned SCHED_FIFO
busy loop (tests/integration/fifo_hog.py) injects them.

Scenario file (``config/scenarios/NAME.toml``; ``--scenario NAME`` or a path)::

    description = "left encoder freezes for 2 s"
    [wearer]                # optional: overrides of [emulator.wearer]
    profile = "constant"
    speed_kmh = 3.4
    [[fault]]
    node = "enc_l"
    type = "stuck"
    start_s = 3.0
    duration_s = 2.0        # or end_s; neither = until the end

Live command (one line, to the emulator's --control socket)::

    fault enc_l spike duration_s=2 amplitude=30
    clear enc_l            # every live or scenario fault of that node
    clear all
    truth                  # -> "ok t_s=... phase_l=... phase_r=... freq_hz=... stance=..."

Every start and end goes to the truth log topic /truth/faults.
"""
from __future__ import annotations

import math
import pathlib
from gaitsync.paths import shipped
from gaitsync.tomlfile import read_toml
from dataclasses import dataclass, field
from typing import Any

from .config import NODE_NAMES, SCHEMA, ConfigError

__all__ = ["Fault", "FaultError", "FAULT_TYPES", "Scenario", "load_scenario",
           "parse_command", "FaultSchedule", "SCENARIO_DIR", "SENSOR_DEFAULTS", "TYPE_DEFAULTS"]

SCENARIO_DIR = shipped("scenarios")

SENSORS = ("enc_l", "enc_r", "load_l", "load_r", "insole")
VALVES = ("valve_l", "valve_r")
LOADS = ("load_l", "load_r")
ENCODERS = ("enc_l", "enc_r")
DEVICES = tuple(n for n in NODE_NAMES if n != "controller")

# type -> (allowed targets, {param: default}); None default = per-sensor-kind default
FAULT_TYPES: dict[str, tuple[tuple[str, ...], dict[str, Any]]] = {
    "silence": (DEVICES, {}),
    "heartbeat_loss": (DEVICES, {}),
    "stuck": (SENSORS, {}),
    "invalid": (SENSORS, {}),
    "out_of_range": (SENSORS, {"value": None, "raw": None}),
    "spike": (SENSORS, {"amplitude": None, "rate_hz": 5.0}),
    "noise_burst": (SENSORS, {"sigma": None}),
    "drop": (SENSORS, {"percent": 10.0}),
    "late": (SENSORS, {"percent": 10.0, "delay_ticks": 1}),
    "wrong_dlc": (SENSORS, {"dlc": 8}),
    "babbling": (DEVICES, {"per_tick": 8, "can_id": None}),
    "slow_valve": (VALVES, {"factor": 10.0}),
    "leak": (VALVES, {"rate_per_s": 2.0}),
    "offset": (ENCODERS + LOADS, {"value": None}),
    "offset_drift": (ENCODERS + LOADS, {"rate_n_per_s": 20.0, "rate_deg_per_s": 1.0}),
    "chatter": (SENSORS, {"amplitude": None}),
    "vibration": (SENSORS, {"amplitude": None, "freq_hz": 4.0}),
    "gain": (SENSORS, {"scale": 0.2}),
    "stuck_valve": (VALVES, {"opening": 0.0}),
    "bus_error": (DEVICES, {"every_ticks": 0, "tec": 128, "rec": 128}),
    "wearer_stop": (("wearer",), {}),
}
# sensor kind -> param -> default physical value
SENSOR_DEFAULTS = {
    "enc": {"value": 300.0, "amplitude": 20.0, "sigma": 5.0},
    "load": {"value": 3000.0, "amplitude": 500.0, "sigma": 50.0},
    "insole": {"value": 4094.0, "amplitude": 1500.0, "sigma": 100.0},
}
# per-type overrides of the per-kind defaults above
TYPE_DEFAULTS = {
    "chatter": {"enc": 10.0, "load": 300.0, "insole": 1000.0},
    "vibration": {"enc": 20.0, "load": 200.0, "insole": 500.0},
    "offset": {"enc": 5.0, "load": 20.0},
}
# parameters that belong to one kind of target only: (type, key) -> the nodes it is for
_TARGET_PARAMS = {("offset_drift", "rate_n_per_s"): LOADS,
                  ("offset_drift", "rate_deg_per_s"): ENCODERS}
_INT_PARAMS = {"raw", "delay_ticks", "dlc", "per_tick", "can_id", "every_ticks", "tec", "rec"}
_RANGES = {"percent": (0.0, 100.0), "dlc": (0, 8), "delay_ticks": (1, 100),
           "per_tick": (1, 200), "can_id": (0, 0x7FF), "factor": (1.0, 1e4),
           "rate_per_s": (0.0, 1e3), "rate_hz": (0.0, 1e4), "sigma": (0.0, 1e5),
           "amplitude": (-1e5, 1e5), "rate_n_per_s": (-1e4, 1e4),
           "rate_deg_per_s": (-1e3, 1e3), "raw": (-32768, 65535),
           "value": (-1e6, 1e6), "freq_hz": (0.01, 1e3), "scale": (0.0, 10.0),
           "opening": (-1.0, 1.0), "every_ticks": (0, 100000), "tec": (0, 255),
           "rec": (0, 255)}


class FaultError(ConfigError):
    """A bad scenario or fault command; the message names the key."""


@dataclass
class Fault:
    node: str
    type: str
    start_s: float = 0.0
    end_s: float = math.inf
    params: dict[str, Any] = field(default_factory=dict)
    source: str = "scenario"
    id: int = 0

    def record(self) -> dict:
        return {"id": self.id, "node": self.node, "type": self.type, "source": self.source,
                "start_s": self.start_s,
                "end_s": self.end_s if math.isfinite(self.end_s) else None,
                "params": dict(self.params)}


def make_fault(spec: dict, where: str, source: str = "scenario", now: float = 0.0) -> Fault:
    """Validate one fault table (``where`` names it in errors)."""
    spec = dict(spec)
    for key in ("node", "type"):
        if key not in spec:
            raise FaultError(f"{where}: missing key '{key}'")
    node, ftype = spec.pop("node"), spec.pop("type")
    if ftype not in FAULT_TYPES:
        raise FaultError(f"{where}.type: unknown fault type {ftype!r} (known: "
                         f"{', '.join(FAULT_TYPES)})")
    targets, defaults = FAULT_TYPES[ftype]
    if node not in targets:
        raise FaultError(f"{where}.node: fault {ftype!r} applies to {', '.join(targets)}, "
                         f"not {node!r}")
    start = spec.pop("start_s", now if source == "live" else 0.0)
    dur = spec.pop("duration_s", None)
    end = spec.pop("end_s", None)
    for k, v in (("start_s", start), ("duration_s", dur), ("end_s", end)):
        if v is not None and (isinstance(v, bool) or not isinstance(v, (int, float))
                              or not math.isfinite(v) or v < 0):
            raise FaultError(f"{where}.{k}: expected a number >= 0, got {v!r}")
    if dur is not None and end is not None:
        raise FaultError(f"{where}: give duration_s or end_s, not both")
    end_s = (start + dur) if dur is not None else (end if end is not None else math.inf)
    if end_s < start:
        raise FaultError(f"{where}.end_s: {end_s} is before start_s {start}")
    params = {k: v for k, v in defaults.items()
              if node in _TARGET_PARAMS.get((ftype, k), (node,))}
    for k, v in spec.items():
        if k in defaults and k not in params:
            raise FaultError(f"{where}.{k}: fault {ftype!r} on {node!r} takes "
                             f"{', '.join(params)}, not {k}")
        if k not in defaults:
            known = ", ".join(["node", "type", "start_s", "duration_s", "end_s", *params])
            raise FaultError(f"{where}.{k}: unknown key for fault {ftype!r} (known: {known})")
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise FaultError(f"{where}.{k}: expected a number, got {v!r}")
        if k in _INT_PARAMS and not float(v).is_integer():
            raise FaultError(f"{where}.{k}: expected an integer, got {v!r}")
        lo, hi = _RANGES[k]
        if not lo <= v <= hi:
            raise FaultError(f"{where}.{k}: {v} is outside {lo}..{hi}")
        params[k] = int(v) if k in _INT_PARAMS else float(v)
    if ftype == "out_of_range" and params["value"] is not None and params["raw"] is not None:
        raise FaultError(f"{where}: give value or raw, not both")
    return Fault(node, ftype, float(start), float(end_s), params, source)


@dataclass
class Scenario:
    name: str
    description: str = ""
    wearer: dict[str, Any] = field(default_factory=dict)
    faults: list[Fault] = field(default_factory=list)


_WEARER_OVERRIDES = ("profile", "speed_kmh", "time_scale", "hold_s", "ramp_s", "stand_s",
                     "stride_cv", "amplitude_cv")


def scenario_from_doc(doc: dict, name: str) -> Scenario:
    sc = Scenario(name)
    for key, value in doc.items():
        if key == "description":
            if not isinstance(value, str):
                raise FaultError(f"{name}: description: expected a string")
            sc.description = value
        elif key == "wearer":
            if not isinstance(value, dict):
                raise FaultError(f"{name}: wearer: expected a table")
            from .config import _check
            for k, v in value.items():
                if k not in _WEARER_OVERRIDES:
                    raise FaultError(f"{name}: wearer.{k}: unknown key (known: "
                                     f"{', '.join(_WEARER_OVERRIDES)})")
                try:
                    sc.wearer[k] = _check("emulator.wearer", k, v)
                except ConfigError as exc:
                    raise FaultError(f"{name}: {exc}") from None
        elif key == "fault":
            if not isinstance(value, list):
                raise FaultError(f"{name}: fault: expected an array of tables ([[fault]])")
            for i, spec in enumerate(value):
                if not isinstance(spec, dict):
                    raise FaultError(f"{name}: fault[{i}]: expected a table")
                sc.faults.append(make_fault(spec, f"{name}: fault[{i}]"))
        else:
            raise FaultError(f"{name}: {key}: unknown key (known: description, wearer, fault)")
    assert set(_WEARER_OVERRIDES) <= set(SCHEMA["emulator.wearer"])
    return sc


def list_scenarios() -> list[str]:
    return sorted(p.stem for p in SCENARIO_DIR.glob("*.toml"))


def load_scenario(name_or_path: str) -> Scenario:
    """A scenario by name (config/scenarios/NAME.toml) or by file path."""
    p = pathlib.Path(name_or_path)
    if p.suffix != ".toml" and not p.exists():
        p = SCENARIO_DIR / f"{name_or_path}.toml"
        if not p.exists():
            raise FaultError(f"unknown scenario {name_or_path!r} (known: "
                             f"{', '.join(list_scenarios())})")
    return scenario_from_doc(read_toml(p, "scenario", FaultError), p.name)


def parse_command(line: str, now: float) -> tuple[str, Any]:
    """A live command line -> ("fault", Fault) or ("clear", node-or-'all')."""
    words = line.split()
    if not words:
        raise FaultError("empty command")
    if words[0] == "clear":
        if len(words) != 2:
            raise FaultError("usage: clear NODE|all")
        target = words[1]
        if target != "all" and target not in DEVICES + ("wearer",):
            raise FaultError(f"clear: unknown node {target!r}")
        return "clear", target
    if words[0] != "fault" or len(words) < 3:
        raise FaultError(f"unknown command {line.strip()!r} (usage: fault NODE TYPE "
                         "[key=value ...] | clear NODE|all)")
    spec: dict[str, Any] = {"node": words[1], "type": words[2]}
    for w in words[3:]:
        k, sep, v = w.partition("=")
        if not sep:
            raise FaultError(f"fault: expected key=value, got {w!r}")
        try:
            spec[k] = int(v) if v.lstrip("-").isdigit() else float(v)
        except ValueError:
            raise FaultError(f"fault: {k}: expected a number, got {v!r}") from None
    if "start_s" in spec:
        raise FaultError("fault: live faults start now (no start_s)")
    return "fault", make_fault(spec, "fault", source="live", now=now)


class FaultSchedule:
    """Pending and active faults; ``update(t)`` returns what started and ended."""

    def __init__(self, faults: list[Fault] | None = None):
        self.pending: list[Fault] = []
        self.active: list[Fault] = []
        self._next_id = 1
        for f in faults or []:
            self.add(f)

    def add(self, fault: Fault) -> Fault:
        fault.id = self._next_id
        self._next_id += 1
        self.pending.append(fault)
        self.pending.sort(key=lambda f: f.start_s)
        return fault

    def clear(self, target: str, now: float) -> list[Fault]:
        """End now every active (and drop every pending) fault of target ('all')."""
        ended = [f for f in self.active if target in ("all", f.node)]
        for f in ended:
            f.end_s = now
        self.active = [f for f in self.active if f not in ended]
        self.pending = [f for f in self.pending if target not in ("all", f.node)]
        return ended

    def update(self, t: float) -> tuple[list[Fault], list[Fault]]:
        started: list[Fault] = []
        ended: list[Fault] = []
        while self.pending and self.pending[0].start_s <= t:
            f = self.pending.pop(0)
            self.active.append(f)
            started.append(f)
        if self.active:
            still = []
            for f in self.active:
                (ended if f.end_s <= t else still).append(f)
            self.active = still
        return started, ended
