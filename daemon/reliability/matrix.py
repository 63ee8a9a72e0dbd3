"""The fault matrix of ``gaitsync faultcheck``: every fault the emulator can inject
and the host's, what the supervisor must make of each, at three points of the stride.

Rows (``rows()``):

- every fault of every scenario in ``config/scenarios/`` (faults of one scenario that
  start together are one row, e.g. ``enc_sway``), with the scenario's parameters and
  duration (at most MAX_FAULT_S);
- every fault type of ``gaitsync.devices.faults`` on each kind of node it applies to
  (encoder, load cell, insole, valve, wearer) that no scenario covers, with the type's
  defaults (``type@node``);
- the host's: ``operator_stop`` (ctl stop), ``sigterm``, ``sigkill`` (the daemon), ``hub``
  (the hub goes away for HUB_AWAY_S and comes back), ``flood`` (another member of the
  bus babbling 8 frames a ms, the bus's capacity at 1 Mbit/s, on an id nobody uses: the
  nodes go on answering), ``spoof``
  (another member sending SYNC and valve set-points on the controller's ids),
  ``cpu_hog`` (a SCHED_FIFO busy loop above the loop's priority on its CPU, shorter
  than the valves' watchdog) and ``cpu_hog_long`` (longer than it).

What each must raise (``Row.expect``: the first fault detected is one of these), or
nothing (``()``), comes from the fault's effect on the bus (``devices/faults.py``) and
the detectors of ``csrc/gs_supervisor.h``. ``Row.physical``: the fault acts through the
physics (a slow valve, a drifting load cell, a noisy insole) and whether it crosses a
detector's threshold depends on the walk: the judge then requires exactly the faults
whose documented condition the logged inputs show (none if none). The reaction of a
fault and its bound are the header's: ``REACTIONS`` and ``bound_ticks`` (checked
against gs_sup_reaction / gs_sup_bound_ticks by the tests).
"""
from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field
from typing import Any

__all__ = ["Row", "rows", "POINTS", "REACTIONS", "reaction_of", "bound_ticks", "HOST_ROWS",
           "MAX_FAULT_S", "leg_of", "joint_of"]

MAX_FAULT_S = 5.0          # longest fault injected (the estimator faults need ~3-5 s)
HUB_AWAY_S = 1.0
HOG_S = 0.030              # > overrun_ticks (10 ms) and < the valves' 50 ms watchdog
HOG_LONG_S = 0.150         # > the valves' watchdog: they vent themselves (EMCY)
SPOOF_S = 0.100
FLOOD_ID = 0x7F0           # no message of config/orthosis.dbc

# The points of the stride (fraction of the stride from heel strike, the emulator's
# truth phase): early stance (loading response, 0-12 % of the stride), push-off (the
# demo profile's peak at 50 %, before toe off at ~62 %), mid-swing (half way through
# swing: computed from the truth stance fraction at injection).
POINTS = {"early_stance": 0.06, "push_off": 0.50, "mid_swing": None}


def point_fraction(point: str, stance: float) -> float:
    f = POINTS[point]
    return f if f is not None else stance + (1.0 - stance) / 2


# Reactions as gs_supervisor.h lists them (HB_LOST and EMCY: of a valve node or not).
REACTIONS = {
    "range": "safe_stop", "force": "safe_stop", "bus_off": "safe_stop",
    "op_stop": "safe_stop", "spoof": "safe_stop",
    "stale": "fade", "invalid": "fade", "stuck": "fade", "rate": "fade",
    "est_omega": "fade", "est_amplitude": "fade", "est_tracking": "fade", "stopped": "fade",
    "overrun": "fade",
    "bus_error": "fade", "term": "fade",
}


def reaction_of(fault: str, valve: bool) -> str:
    if fault in ("hb_lost", "emcy"):
        return "safe_stop" if valve else "fade"
    return REACTIONS[fault]


def bound_ticks(sup: Any, fault: str) -> int:
    """Detection bound in ticks after the first bad sample, gs_supervisor.h's list."""
    b = {"hb_lost": sup.hb_timeout_ticks + 1,
         "stale": max(sup.stale_ticks, sup.stale_ticks * sup.insole_period_ticks
                      if sup.insole_used else 0),
         "invalid": sup.invalid_ticks, "range": sup.range_ticks,
         "stuck": sup.stuck_ticks + 1, "rate": sup.rate_ticks,
         "est_omega": sup.est_ticks, "est_amplitude": sup.est_ticks,
         "est_tracking": sup.est_ticks,
         "stopped": sup.stop_ticks, "force": sup.force_ticks,
         "overrun": sup.overrun_ticks}
    return b.get(fault, 1)     # bus_error, bus_off, op_stop, term, emcy, spoof: 1 tick


@dataclass(frozen=True)
class Row:
    """One fault to inject at each point of the stride."""

    name: str
    kind: str                          # emulator | operator_stop | sigterm | sigkill | hub |
                                       # spoof | flood | hog
    commands: tuple[str, ...] = ()     # emulator: live fault commands
    node: str = ""                     # faulted node (its leg is the stride's reference)
    expect: tuple[str, ...] = ()       # the first fault detected is one of these; () none
    physical: bool = False             # expected only where the inputs show the condition
    duration_s: float = 0.0            # how long the fault lasts
    source: str = ""                   # where the row comes from
    restore: tuple[str, ...] = ()      # emulator commands that undo a lasting effect
    params: dict[str, Any] = field(default_factory=dict, hash=False, compare=False)

    @property
    def exclusive(self) -> bool:
        """Stalls the whole RT CPU: no other walk may inject meanwhile."""
        return self.kind == "hog"

    @property
    def restarts(self) -> bool:
        return self.kind in ("sigterm", "sigkill")


def leg_of(node: str) -> str:
    return "r" if node.endswith("_r") else "l"


def joint_of(node: str) -> int | None:
    """Assisted joint index of a node (0 left, 1 right); None for the insole / wearer."""
    if node.endswith("_l"):
        return 0
    if node.endswith("_r"):
        return 1
    return None


def _kind(node: str) -> str:
    return {"enc": "enc", "loa": "load", "ins": "insole", "val": "valve",
            "wea": "wearer"}[node[:3]]


# What a fault type on a kind of node must raise first (gs_supervisor.h), or None:
# physical (depends on the walk: the judge checks the documented conditions).
_EXPECT: dict[tuple[str, str], tuple[str, ...] | None] = {
    # a silent sensor: STALE, or its heartbeat first where hb_timeout is the shorter
    # bound (stale_ticks x the insole's period can be longer than it)
    ("silence", "enc"): ("stale", "hb_lost"), ("silence", "load"): ("stale", "hb_lost"),
    ("silence", "insole"): ("stale", "hb_lost"), ("silence", "valve"): ("hb_lost",),
    **{("heartbeat_loss", k): ("hb_lost",) for k in ("enc", "load", "insole", "valve")},
    ("stuck", "enc"): ("stuck",), ("stuck", "load"): None, ("stuck", "insole"): None,
    # the node announces the sentinel by EMCY 0x5000 first
    ("invalid", "enc"): ("emcy", "invalid"), ("invalid", "load"): ("emcy", "invalid"),
    ("invalid", "insole"): ("emcy",),
    ("out_of_range", "enc"): ("range",), ("out_of_range", "load"): ("range",),
    # the insole's force is not range-checked: its heel strikes are lost, as with the
    # insole's other faults, and what that does to the phase is judged from the inputs
    ("out_of_range", "insole"): None,
    # single-sample spikes: nothing, unless two come back to back (rate_ticks in a row)
    ("spike", "enc"): None, ("spike", "load"): None, ("spike", "insole"): None,
    ("noise_burst", "enc"): ("rate",), ("noise_burst", "load"): None,
    ("noise_burst", "insole"): None,
    **{("drop", k): None for k in ("enc", "load", "insole")},
    **{("late", k): None for k in ("enc", "load", "insole")},
    **{("wrong_dlc", k): ("stale",) for k in ("enc", "load", "insole")},
    # random data on its TPDO id: angles and forces out of range, implausible rates
    ("babbling", "enc"): ("range", "rate", "invalid", "stuck"),
    ("babbling", "load"): ("range", "invalid", "force"),
    ("babbling", "insole"): None, ("babbling", "valve"): ("emcy",),
    ("slow_valve", "valve"): None, ("leak", "valve"): None, ("offset_drift", "load"): None,
    # a sensor's offset (a lost tare, a re-mounted encoder): range or force, if at all
    ("offset", "enc"): None, ("offset", "load"): None, ("offset_drift", "enc"): None,
    ("chatter", "enc"): ("rate",), ("chatter", "load"): None, ("chatter", "insole"): None,
    ("vibration", "enc"): None, ("vibration", "load"): None, ("vibration", "insole"): None,
    ("gain", "enc"): ("est_amplitude",), ("gain", "load"): None, ("gain", "insole"): None,
    ("stuck_valve", "valve"): ("emcy", "force"),
    **{("bus_error", k): ("bus_error",) for k in ("enc", "load", "insole", "valve")},
    # STOPPED; or, while the wearer slows down (still moving), the oscillator's amplitude
    # collapsing or the joint no longer following the estimate's phase first (EST_AMPL,
    # EST_TRACK: a fade as well)
    ("wearer_stop", "wearer"): ("stopped", "est_amplitude", "est_tracking"),
}
# the scenarios' own parameter choices that change what is expected
_SCENARIO_EXPECT = {
    # gain 0 + a slow sway (faults.py): the angle no longer follows the estimate; omega
    # dragged out of band or the amplitude collapsing are the estimator's later symptoms
    "enc_sway": ("est_tracking", "est_omega", "est_amplitude"),
    # the spool no longer takes set-points: the valve's own watchdog vents and says so
    # (EMCY 0x8250) within 50 ms, before FORCE (force_ms) would see the muscle fill
    "valve_stuck": ("emcy", "force"),
}
# one node per kind for the type rows (the other leg's twin behaves the same)
_TYPE_NODE = {"enc": "enc_l", "load": "load_l", "insole": "insole", "valve": "valve_r",
              "wearer": "wearer"}

HOST_ROWS = (
    Row("operator_stop", "operator_stop", expect=("op_stop",), source="host: gaitsync ctl stop"),
    Row("sigterm", "sigterm", expect=("term",), source="host: SIGTERM to the daemon"),
    Row("sigkill", "sigkill", source="host: SIGKILL to the daemon (the valves' watchdog)"),
    # the hub's frames stop before the kernel has closed its sockets: the nodes' samples
    # can go missing (STALE, a fade) a few ticks before the daemon reads the end (BUS_OFF)
    Row("hub", "hub", expect=("bus_off", "stale"), duration_s=HUB_AWAY_S,
        source=f"host: the hub goes away for {HUB_AWAY_S:g} s and comes back"),
    Row("flood", "flood", node="insole", expect=(), duration_s=1.0,
        source="host: another member floods the bus (8 frames a ms on an unused id)"),
    Row("spoof", "spoof", expect=("spoof",), duration_s=SPOOF_S,
        source="host: SYNC and valve set-points on the controller's ids"),
    Row("cpu_hog", "hog", expect=("overrun",), duration_s=HOG_S,
        source=f"host: SCHED_FIFO 90 busy loop on the RT CPU for {HOG_S * 1e3:.0f} ms"),
    Row("cpu_hog_long", "hog", expect=("overrun", "emcy"), duration_s=HOG_LONG_S,
        source=f"host: the same for {HOG_LONG_S * 1e3:.0f} ms (> the valves' watchdog)"),
)


def _command(node: str, ftype: str, duration_s: float, params: dict[str, Any]) -> str:
    words = [f"fault {node} {ftype} duration_s={duration_s:g}"]
    words += [f"{k}={v}" for k, v in params.items()]
    return " ".join(words)


# the drift rate parameter of offset_drift, per kind of sensor
_DRIFT_RATE = {"load": "rate_n_per_s", "enc": "rate_deg_per_s"}


def _restore(node: str, ftype: str, duration_s: float, params: dict[str, Any]) -> tuple[str, ...]:
    """A sensor's drifted offset stays when the fault ends (faults.py): the same drift
    backwards, as long, brings it back (the walk's next rows need a true sensor)."""
    if ftype != "offset_drift":
        return ()
    from gaitsync.devices.faults import FAULT_TYPES
    key = _DRIFT_RATE[_kind(node)]
    rate = float(params.get(key, FAULT_TYPES["offset_drift"][1].get(key, 0.0)))
    return (_command(node, ftype, duration_s, {**params, key: -rate}),)


def _scenario_rows() -> list[Row]:
    from gaitsync.devices.faults import SCENARIO_DIR, list_scenarios
    out = []
    for name in list_scenarios():
        doc = tomllib.loads((SCENARIO_DIR / f"{name}.toml").read_text())
        groups: dict[float, list[dict]] = {}
        for f in doc.get("fault", []):
            groups.setdefault(float(f.get("start_s", 0.0)), []).append(f)
        for i, (_start, faults) in enumerate(sorted(groups.items())):
            cmds, kinds, undo = [], set(), []
            for f in faults:
                params = {k: v for k, v in f.items()
                          if k not in ("node", "type", "start_s", "duration_s", "end_s")}
                dur = f.get("duration_s", f.get("end_s", math.inf) - f.get("start_s", 0.0))
                dur = min(float(dur), MAX_FAULT_S)
                cmds.append(_command(f["node"], f["type"], dur, params))
                undo += _restore(f["node"], f["type"], dur, params)
                kinds.add((f["type"], _kind(f["node"])))
            node = faults[0]["node"]
            row_name = name if len(groups) == 1 else f"{name}.{i + 1}-{node}-{faults[0]['type']}"
            expect = _SCENARIO_EXPECT.get(name)
            if expect is None:
                expect = _EXPECT.get((faults[0]["type"], _kind(node)))
            out.append(Row(row_name, "emulator", tuple(cmds), node, expect or (),
                           physical=expect is None, duration_s=dur,
                           source=f"scenario {name}", restore=tuple(undo),
                           params={"kinds": sorted(kinds)}))
    return out


def _type_rows(covered: set[tuple[str, str]]) -> list[Row]:
    from gaitsync.devices.faults import FAULT_TYPES
    out = []
    for ftype, (targets, _defaults) in FAULT_TYPES.items():
        for kind in sorted({_kind(t) for t in targets}):
            if (ftype, kind) in covered:
                continue
            node = _TYPE_NODE[kind]
            if ftype == "bus_error" and kind != "valve":
                continue          # error frames are the bus's, whichever node sends them
            dur = 5.0 if ftype in ("gain", "vibration") else 1.0
            params = {"every_ticks": 100} if ftype == "bus_error" else {}
            expect = _EXPECT.get((ftype, kind))      # not stated: judged as physical
            out.append(Row(f"{ftype}@{node}", "emulator", (_command(node, ftype, dur, params),),
                           node, expect or (), physical=expect is None, duration_s=dur,
                           source="fault type (defaults)",
                           restore=_restore(node, ftype, dur, params)))
    return out


def rows() -> list[Row]:
    """Every row, in a stable order: scenarios, fault types, host."""
    scen = _scenario_rows()
    covered = {k for r in scen for k in r.params.get("kinds", [])}
    return scen + _type_rows(covered) + list(HOST_ROWS)
