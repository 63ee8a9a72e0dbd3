"""The emulated orthosis on a CAN bus: wearer + pneumatics + 7 nodes + fault injection.

Time: one emulator tick of 1 / ``loop.rate_hz`` per SYNC received (the controller is
the clock; deterministic for a seed: the model sees only the SYNC sequence and the
RPDOs in between). A jump of the SYNC counter by n (lost SYNCs, n <= 10) advances n
ticks. With ``free_run`` the emulator ticks itself on the wall clock and sends no
SYNC. Heartbeats and the valve watchdogs run on the wall clock, like real nodes (so a
controller that stops sending SYNC still sees heartbeats and still gets its valves
vented).

Per tick (at SYNC k): faults starting/ending at t_k are applied; the valves and
muscles advance one tick with the command held since SYNC k-1 and the joint angle at
k-1; the wearer advances with that torque; every sensor node samples at t_k and
answers (TPDO) at once; truth is written.

Truth log (``--truth OUT.mcap``, ``gaitsync.mcaplog.McapLog``, JSON + JSON Schema).
log_time = wall clock (time.time_ns) when the record was made; ``t_s`` = emulator
time [s] = tick * tick_s; ``tick`` counts ticks from 0; ``sync`` = the SYNC counter
that caused the tick (0 in free run). Topics:

- ``/truth/tick`` every ``truth_every`` ticks, one flat record (one message per tick
  keeps the log's cost per tick low):

  - ``t_s, tick, sync``;
  - joints: for joint in hip/knee/ankle, leg in l/r: ``{joint}_{leg}_rad`` (angle,
    flexion / dorsiflexion positive), ``{joint}_{leg}_rad_s`` (velocity),
    ``{joint}_{leg}_rad_s2`` (acceleration) -- the actual joint, i.e. nominal plus
    the orthosis' effect on the actuated joint;
  - phase and contact: ``phase_{l,r}_rad`` true gait phase in [0, 2π), 0 at the
    configured event (``emulator.wearer.phase_event``: heel strike or toe off) of
    that leg; ``stride_{l,r}`` stride index; ``freq_hz`` stride frequency;
    ``speed_mps`` walking speed; ``walking``; ``stance_fraction``; ``grf_{l,r}_n``
    vertical GRF; ``cop_{l,r}_mm`` CoP from the heel (null = no contact);
    ``contact_{l,r}``;
  - actuation per leg l/r: ``cmd_{leg}_mv`` valve command in force (0 when vented),
    ``spool_{leg}`` opening [-1, 1], ``pressure_{leg}_kpa``, ``force_{leg}_n`` muscle
    force (what the load cell measures before its offset and noise),
    ``torque_{leg}_nm`` on the joint, ``dev_{leg}_rad`` deviation of the actuated
    joint from the nominal pattern, ``vented_{leg}`` watchdog latched;
  - sensor offsets in force: ``enc_{leg}_offset_deg`` (added to the true angle:
    ``zero_offset_deg`` + offset_drift + offset fault) and ``load_{leg}_offset_n``
    (added to the true force before noise: ``offset_n`` + drift + offset fault).
- ``/truth/faults`` at each fault start and end: ``event`` ("start" | "end"),
  ``t_s, tick, id, node, type, source`` ("scenario" | "live"), ``start_s, end_s``
  (null = open), ``params``.
- ``/truth/nodes`` events: ``event`` ("nmt" state change with ``from``/``to``,
  "emcy" with ``code``/``register``/``detail``, "watchdog" with ``action`` "vent" /
  "re-enabled" and ``cause``), ``node``, ``t_s``, ``tick``.
Metadata ``emulator``: seed, scenario, profile, tick_s, config JSON.
``gaitsync.devices.truth.read_truth(path)`` reads it all into NumPy arrays.
"""
from __future__ import annotations

import dataclasses
import json
import math
import random
import socket
import time
from typing import Any

import can

from . import frames as fr
from .config import load_config, validate_config
from .faults import Fault, FaultError, FaultSchedule, Scenario, load_scenario, parse_command
from .nodes import EncoderNode, InsoleNode, LoadCellNode, ValveNode
from .pneumatics import Actuator
from .profiles import make_profile
from .wearer import JOINTS, Wearer

__all__ = ["Emulator", "open_bus", "TRUTH_TOPICS"]

TRUTH_TOPICS = ("/truth/tick", "/truth/faults", "/truth/nodes")
_ACT_KEYS = tuple(tuple(k.format(leg) for k in (
    "cmd_{}_mv", "spool_{}", "pressure_{}_kpa", "force_{}_n", "torque_{}_nm", "dev_{}_rad",
    "vented_{}")) for leg in "lr")
MAX_SYNC_GAP = 10
_dumps = json.JSONEncoder(separators=(",", ":")).encode


def open_bus(url: str) -> can.BusABC:
    """A python-can bus from a gaitsync bus URL (``gaitsync.bus.url``)."""
    from gaitsync.bus.url import open_bus as _open
    return _open(url)


def protocol_ids(nodes: dict[str, int]) -> dict[str, dict[str, int]]:
    """node name -> {"hb", "emcy", "tpdo"/"rpdo"} frame ids, from gaitsync.bus.protocol."""
    from gaitsync.bus.protocol import NodeIds, Protocol
    proto = Protocol(NodeIds.from_mapping(nodes))
    out = {}
    for name in nodes:
        role = name.upper()
        ids = {"hb": proto.frame_id(f"HB_{role}")}
        if name != "controller":
            ids["emcy"] = proto.frame_id(f"EMCY_{role}")
            if name.startswith("valve"):
                ids["rpdo"] = proto.frame_id(f"{role}_RPDO")
            else:
                ids["tpdo"] = proto.frame_id(f"{role}_TPDO")
        out[name] = ids
    out["_sync"] = {"sync": proto.frame_id("SYNC"), "nmt": proto.frame_id("NMT")}
    return out


def _schema(title: str, fields: dict[str, str]) -> dict:
    props = {k: ({"type": ["number", "null"]} if t == "number" else {"type": t})
             for k, t in fields.items()}
    return {"title": title, "type": "object", "properties": props}


def open_truth_log(path: str, emu, tick_fields: dict[str, str], compression: str = "zstd"):
    """The truth MCAP (topics and metadata: module docstring) and its channel handles
    {"tick", "faults", "nodes"}; ``tick_fields``: /truth/tick field -> JSON type."""
    from gaitsync.mcaplog import McapLog
    meta = {"seed": str(emu.seed), "tick_s": repr(emu.tick_s),
            "scenario": emu.scenario.name if emu.scenario else "",
            "profile": emu.profile.name, "free_run": str(emu.free_run),
            "config": json.dumps(emu.cfg, default=str)}
    log = McapLog(path, metadata={"emulator": meta}, compression=compression)
    ff = {"event": "string", "t_s": "number", "tick": "integer", "id": "integer",
          "node": "string", "type": "string", "source": "string",
          "start_s": "number", "end_s": "number", "params": "object"}
    nf = {"event": "string", "node": "string", "t_s": "number", "tick": "integer"}
    return log, {
        "tick": log.channel("/truth/tick", "gaitsync.truth.Tick",
                            _schema("truth per tick", tick_fields)),
        "faults": log.channel("/truth/faults", "gaitsync.truth.Fault", _schema("fault", ff)),
        "nodes": log.channel("/truth/nodes", "gaitsync.truth.NodeEvent",
                             _schema("node event", nf)),
    }


class Emulator:
    """All nodes of two legs on one bus. ``run()`` until stopped; ``tick()`` for tests."""

    def __init__(self, config: dict | str | None = None, bus: can.BusABC | None = None, *,
                 scenario: str | Scenario | None = None, seed: int | None = None,
                 truth: str | None = None, free_run: bool = False,
                 clock=time.monotonic):
        if config is None or isinstance(config, str):
            cfg = load_config(config)
        elif "emulator.wearer" in config:
            cfg = config
        else:
            cfg = validate_config(config)
        self.cfg = cfg
        self.bus = bus
        self.clock = clock
        self.free_run = free_run
        emu = cfg["emulator"]
        self.seed = emu["seed"] if seed is None else seed
        self.tick_s = cfg["tick_s"]
        self.truth_every = emu["truth_every"]
        if isinstance(scenario, str):
            scenario = load_scenario(scenario)
        self.scenario = scenario
        wcfg = dict(cfg["emulator.wearer"])
        if scenario is not None:
            wcfg.update(scenario.wearer)
        self.profile = make_profile(wcfg["profile"], speed_kmh=wcfg["speed_kmh"],
                                    time_scale=wcfg["time_scale"], seed=self.seed,
                                    hold_s=wcfg["hold_s"], ramp_s=wcfg["ramp_s"],
                                    stand_s=wcfg["stand_s"])
        joint = cfg["emulator.encoder"]["joint"]
        self.joint_index = JOINTS.index(joint)
        self.wearer = Wearer(wcfg, self.profile, seed=self.seed, actuated_joint=joint,
                             joint_cfg=cfg["emulator.joint"])
        self.actuators = [Actuator(cfg["emulator.pneumatics"]) for _ in range(2)]
        self.outbox: list[tuple[int, bytes]] = []
        self.events: list[tuple[str, dict]] = []
        ids = cfg["nodes"]
        fids = protocol_ids(ids)
        assert fids["_sync"] == {"sync": fr.SYNC_ID, "nmt": fr.NMT_ID}
        hb = cfg["heartbeat_s"]
        autostart = emu["autostart"] or free_run
        rng = random.Random(self.seed ^ 0x5EED)
        common = dict(outbox=self.outbox, events=self.events, rng=rng, hb_period_s=hb,
                      autostart=autostart)
        self.enc = [EncoderNode(n, ids[n], ids=fids[n], leg=i, joint_index=self.joint_index,
                                wearer=self.wearer, cfg=cfg["emulator.encoder"], **common)
                    for i, n in enumerate(("enc_l", "enc_r"))]
        self.load = [LoadCellNode(n, ids[n], ids=fids[n], actuator=self.actuators[i],
                                  cfg=cfg["emulator.load_cell"], **common)
                     for i, n in enumerate(("load_l", "load_r"))]
        self.valves = [ValveNode(n, ids[n], ids=fids[n], actuator=self.actuators[i],
                                 cfg=cfg["emulator.valve"], **common)
                       for i, n in enumerate(("valve_l", "valve_r"))]
        self.insole = InsoleNode("insole", ids["insole"], ids=fids["insole"], wearer=self.wearer,
                                 cfg=cfg["emulator.insole"],
                                 divider=cfg["insole_sync_divider"], **common)
        self.sensors = [*self.enc, *self.load, self.insole]
        self._offset_nodes = (*self.enc, *self.load)
        self._offset_keys = tuple(f"{n.name}_offset_{n.unit}" for n in self._offset_nodes)
        self.nodes = {n.name: n for n in (*self.sensors, *self.valves)}
        self.by_node_id = {n.node_id: n for n in self.nodes.values()}
        self.rpdo_to_valve = {v.rpdo: v for v in self.valves}
        self.ctrl_hb_id = fids["controller"]["hb"]
        # copies: the schedule numbers and ends them, a Scenario may serve several runs
        self.schedule = FaultSchedule([dataclasses.replace(f) for f in scenario.faults]
                                      if scenario else [])
        self.tick_count = 0
        self.t = 0.0
        self.last_sync: int | None = None
        self.stats = {"sync": 0, "sync_gaps": 0, "send_errors": 0, "sent": 0,
                      "rx": 0, "foreign_sync": 0, "bad_commands": 0}
        self.truth = None
        self._truth_pending: tuple | None = None
        self._control: socket.socket | None = None
        if truth:
            self._open_truth(truth)
        now = self.clock()
        nodes = list(self.nodes.values())
        for i, n in enumerate(nodes):
            n.boot(now)
            n.next_hb = now + hb * (i + 1) / len(nodes)  # staggered heartbeats
        self._drain_events()

    # -- truth log -------------------------------------------------------------
    def _open_truth(self, path: str) -> None:
        tf = {"t_s": "number", "tick": "integer", "sync": "integer"}
        tf.update({k: "number" for k in self.wearer.truth_joints()})
        tf.update({k: "number" for k in self.wearer.truth_phase()})
        for k in ("walking", "contact_l", "contact_r"):
            tf[k] = "boolean"
        for k in ("stride_l", "stride_r"):
            tf[k] = "integer"
        for keys in _ACT_KEYS:
            tf.update({k: "number" for k in keys[:-1]})
            tf[keys[-1]] = "boolean"
        tf.update({k: "number" for k in self._offset_keys})
        self.truth, self._ch = open_truth_log(path, self, tf)

    def _snapshot(self) -> dict:
        """The truth record of this tick (built now, encoded and written after flush)."""
        w = self.wearer
        rec = {"t_s": self.t, "tick": self.tick_count}
        rec.update(w.truth_joints())
        rec.update(w.truth_phase())
        for i, keys in enumerate(_ACT_KEYS):
            a = self.actuators[i]
            rec.update(zip(keys, (a.command_mv, a.y, a.p_kpa, a.force_n, a.torque_nm, w.e[i],
                                  self.valves[i].latched is not None)))
        for k, n in zip(self._offset_keys, self._offset_nodes):
            rec[k] = n.offset_in_force()
        return rec

    def _write_truth(self, sync: int, rec: dict) -> None:
        """C-encoded JSON; the sanitizing path only if something is not finite."""
        rec["sync"] = sync
        data = _dumps(rec)
        handle = self._ch["tick"]
        if "NaN" in data or "Infinity" in data:
            self.truth.write(handle, time.time_ns(), rec)
        else:
            self.truth.write_raw(handle, time.time_ns(), data.encode())

    def _flush_truth(self) -> None:
        if self._truth_pending is not None:
            self._write_truth(*self._truth_pending)
            self._truth_pending = None

    def _drain_events(self) -> None:
        if not self.events:
            return
        if self.truth is not None:
            now = time.time_ns()
            for kind, ev in self.events:
                self.truth.write(self._ch["nodes"], now,
                                 {"event": kind, "t_s": self.t, "tick": self.tick_count, **ev})
        self.events.clear()

    def _fault_event(self, f: Fault, event: str) -> None:
        target = self.nodes.get(f.node)
        if event == "start":
            if target is not None:
                target.fault_started(f)
            elif f.type == "wearer_stop":
                self.wearer.set_stopped(True)
        else:
            if target is not None:
                target.fault_ended(f)
            elif f.type == "wearer_stop":
                self.wearer.set_stopped(False)
        if self.truth is not None:
            self.truth.write(self._ch["faults"], time.time_ns(),
                             {"event": event, "t_s": self.t, "tick": self.tick_count,
                              **f.record()})

    # -- faults ----------------------------------------------------------------
    def inject(self, fault: Fault) -> Fault:
        """Add a fault (live or scheduled); it starts at its start_s."""
        return self.schedule.add(fault)

    def command(self, line: str) -> str:
        """A live command (see faults.py). Returns 'ok ...' or 'error: ...'."""
        try:
            kind, arg = parse_command(line, self.t)
        except FaultError as exc:
            self.stats["bad_commands"] += 1
            return f"error: {exc}"
        if kind == "clear":
            for f in self.schedule.clear(arg, self.t):
                self._fault_event(f, "end")
            return f"ok cleared {arg}"
        f = self.inject(arg)
        started, ended = self.schedule.update(self.t)
        for g in started:
            self._fault_event(g, "start")
        for g in ended:
            self._fault_event(g, "end")
        return f"ok fault {f.id}"

    def open_control(self, path: str) -> None:
        """AF_UNIX datagram socket for live commands (one command per datagram)."""
        import os
        try:
            os.unlink(path)
        except FileNotFoundError:
            pass
        s = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
        s.bind(path)
        os.chmod(path, 0o660)
        s.setblocking(False)
        self._control = s

    def _poll_control(self) -> None:
        s = self._control
        while True:
            try:
                data, addr = s.recvfrom(4096)
            except (BlockingIOError, InterruptedError):
                return
            reply = self.command(data.decode("utf-8", "replace"))
            if addr:
                try:
                    s.sendto(reply.encode(), addr)
                except OSError:
                    pass

    # -- the tick ----------------------------------------------------------------
    def tick(self, sync: int = 0) -> None:
        """One tick: advance the model to the next SYNC time, sample, answer."""
        dt = self.tick_s
        self.tick_count += 1
        self.t = self.tick_count * dt
        started, ended = self.schedule.update(self.t)
        for f in started:
            self._fault_event(f, "start")
        for f in ended:
            self._fault_event(f, "end")
        w = self.wearer
        ji = self.joint_index
        a0, a1 = self.actuators
        tl = a0.step(dt, w.q[0][ji])
        tr = a1.step(dt, w.q[1][ji])
        w.step(dt, tl, tr)
        for n in self.sensors:
            n.sync(dt, sync)
            if n.faults:
                n.babble()
        for v in self.valves:
            if v.faults:
                v.babble()
        if self.truth is not None and self.tick_count % self.truth_every == 0:
            if self._truth_pending is not None:
                self._write_truth(*self._truth_pending)
            # written after the answers are sent (flush), not before: latency
            self._truth_pending = (sync, self._snapshot())
        self._drain_events()

    def on_sync(self, counter: int) -> None:
        self.stats["sync"] += 1
        n = 1
        if self.last_sync is not None:
            gap = (counter - self.last_sync) % 240
            if 1 < gap <= MAX_SYNC_GAP:
                n = gap
                self.stats["sync_gaps"] += 1
        self.last_sync = counter
        for _ in range(n):
            self.tick(counter)

    def handle(self, can_id: int, data: bytes, now: float) -> None:
        """Dispatch one received frame."""
        self.stats["rx"] += 1
        if can_id == fr.SYNC_ID:
            if self.free_run:
                self.stats["foreign_sync"] += 1
                return
            self.on_sync(data[0] if data else 0)
        elif can_id in self.rpdo_to_valve:
            self.rpdo_to_valve[can_id].on_rpdo(data, now)
        elif can_id == self.ctrl_hb_id:
            for v in self.valves:
                v.on_controller_hb(now)
        elif can_id == fr.NMT_ID and len(data) == 2:
            cmd, target = data[0], data[1]
            nodes = self.nodes.values() if target == 0 else (
                [self.by_node_id[target]] if target in self.by_node_id else [])
            for nd in nodes:
                nd.nmt(cmd, now)
            self._drain_events()

    def housekeeping(self, now: float) -> None:
        """Heartbeats and valve watchdogs (wall clock)."""
        for v in self.valves:
            v.check(now)
        for n in self.nodes.values():
            if now >= n.next_hb:
                n.heartbeat(now)
        if self.events:
            self._drain_events()

    def flush(self) -> None:
        """Send everything the nodes queued, then write the pending truth."""
        if not self.outbox:
            self._flush_truth()
            return
        send = self.bus.send
        for can_id, data in self.outbox:
            try:   # CAN_ERR_FLAG in the id: an error frame (the bus_error fault)
                send(can.Message(arbitration_id=can_id & 0x1FFFFFFF, data=data,
                                 is_extended_id=False, is_error_frame=bool(can_id & 0x20000000),
                                 check=False))
                self.stats["sent"] += 1
            except can.CanError:
                self.stats["send_errors"] += 1
        self.outbox.clear()
        if self._truth_pending is not None:
            self._flush_truth()

    def run(self, *, duration_s: float | None = None, max_ticks: int | None = None,
            stop=None, poll_s: float = 0.002) -> dict[str, Any]:
        """Serve the bus until ``stop`` is set, ``duration_s`` (wall) or ``max_ticks``."""
        import gc
        gc.freeze()  # start-up objects out of the collector's way (fewer latency spikes)
        bus, clock = self.bus, self.clock
        t_end = clock() + duration_s if duration_s is not None else math.inf
        next_tick = clock() + self.tick_s
        next_ctl = next_hk = 0.0
        self.flush()
        try:
            while True:
                now = clock()
                if now >= t_end or (stop is not None and stop.is_set()):
                    break
                if max_ticks is not None and self.tick_count >= max_ticks:
                    break
                timeout = poll_s
                if self.free_run:
                    timeout = min(poll_s, max(0.0, next_tick - now))
                msg = bus.recv(timeout)
                now = clock()
                if msg is not None and not msg.is_error_frame and not msg.is_remote_frame:
                    self.handle(msg.arbitration_id, bytes(msg.data), now)
                    self.flush()
                if self.free_run and now >= next_tick:
                    self.tick(0)
                    next_tick += self.tick_s
                    if next_tick < now - 0.1:  # far behind (suspended): skip ahead
                        next_tick = now + self.tick_s
                if now >= next_hk:  # heartbeats and watchdogs: 1 ms resolution is enough
                    self.housekeeping(now)
                    self.flush()
                    next_hk = now + 0.001
                if self._control is not None and now >= next_ctl:
                    self._poll_control()
                    next_ctl = now + 0.01
        finally:
            self.flush()
        return dict(self.stats, ticks=self.tick_count, t_s=self.t)

    def close(self) -> None:
        if self.truth is not None:
            self._flush_truth()
            self.truth.close()
            self.truth = None
        if self._control is not None:
            self._control.close()
            self._control = None
