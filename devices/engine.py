"""The emulator on the C node engine (csrc/gs_emu*.c): same model, nodes, faults, truth.

``NodeEngine`` is what ``gaitsync emulate`` runs. It takes its parameters from the
Python reference (``devices/emulator.py`` ``Emulator``, built once and thrown away:
config, scenario, speed profile, wearer tables, actuator constants, node ids), copies
the reference's random generators' seeded states, and from then on every tick runs in
C: wearer, muscles, every node and fault, the truth record (the same JSON bytes).
Python keeps the slow paths: the fault schedule's Fault objects and live commands
(``command``), the truth MCAP (records and events drained from C), the control socket.

Frame I/O: on a ``unix:`` or ``socketcan:`` URL ``run`` hands the loop to a C thread
(``gs_emu_serve_start``: it reads every pending frame, handles them, sends every
answer, heartbeats and watchdogs each millisecond, and never waits for Python or the
GIL); Python polls the control socket every ``SLICE_S`` and every ``DRAIN_S`` takes
the events and truth records out (``gs_emu_take``, a copy under the engine's lock; each
event keeps the wall time C stamped it with as its log time) and writes the truth log. Live commands go through C calls that take the lock themselves.
On any other python-can bus
(``can.BusABC``, e.g. the kernel's vcan0 through python-can's own ``socketcan``
interface, or ``virtual:``) the Python loop of the reference receives and sends
through the bus, and each frame is handled in C. The same seed gives the same frames
either way (tests/devices/test_emu_engine.py).

Layouts (``layout=``): the 7-node orthosis of the DBC (``devices.layout.STANDARD``), or
more nodes for ``gaitsync bench emulator --nodes N`` (``devices.layout``).
"""
from __future__ import annotations

import math
import random
import threading
import time
from typing import Any

import can

from . import frames as fr
from .emulator import Emulator, truth_reply
from .faults import FAULT_TYPES, SENSOR_DEFAULTS, TYPE_DEFAULTS, Fault, FaultError, parse_command
from .layout import Layout, standard_layout
from .wearer import _TABLES, JOINTS, ROM_GAIN, STAND_POSE_DEG, WINTER_FOURIER

__all__ = ["NodeEngine", "C_FAULT_TYPES"]

REJOIN_S = 0.1            # the hub went away: try one at the same path this often
SLICE_S = 0.01            # Python polls the control socket this often
DRAIN_S = 0.05            # and takes the truth out this often: each take costs ~80 µs of
                          # Python (bench emulator --rt-priority 60, truth on: 49.5 µs
                          # of CPU per tick at 0.01, 41.6 at 0.05); the buffers hold
                          # 2 s at 7 nodes, 1.2 s at 32

# the C engine's fault numbers (gs_emu.h GS_EMU_F_*), in FAULT_TYPES order
C_FAULT_TYPES = tuple(FAULT_TYPES)
_KIND = {"encoder": 1, "load_cell": 2, "insole": 3, "valve": 4}
_SENSOR = {"encoder": "enc", "load_cell": "load", "insole": "insole"}
_EV_NAMES = {1: "nmt", 2: "emcy", 3: "watchdog", 4: "watchdog", 5: "bus_error"}
_CAUSES = {1: "rpdo_timeout", 2: "controller_heartbeat"}


def _lib():
    from gaitsync._ffi import ffi, lib
    return ffi, lib


def _copy_rng(dst, rng: random.Random) -> None:
    version, state, gauss_next = rng.getstate()
    dst.mt[0:624] = list(state[:624])
    dst.mti = state[624]
    dst.has_gauss = 0 if gauss_next is None else 1
    dst.gauss_next = 0.0 if gauss_next is None else gauss_next


def _params(f: Fault, kind: str, ids: dict[str, int]) -> list[float]:
    """The fault's parameters as gs_emu_fault_t.p, per-kind defaults resolved as the
    Python nodes resolve them when they apply the fault."""
    p = f.params
    sensor = _SENSOR.get(kind)
    d = SENSOR_DEFAULTS.get(sensor, {})

    def dflt(key, value, table=None):
        if value is not None:
            return float(value)
        return float(table[sensor] if table else d[key])
    t = f.type
    if t == "out_of_range":
        if p["raw"] is not None:
            return [0.0, float(p["raw"]), 1.0, 0.0]
        return [dflt("value", p["value"]), 0.0, 0.0, 0.0]
    if t == "spike":
        return [dflt("amplitude", p["amplitude"]), p["rate_hz"], 0.0, 0.0]
    if t == "noise_burst":
        return [dflt("sigma", p["sigma"]), 0.0, 0.0, 0.0]
    if t in ("drop", "late"):
        return [p["percent"], float(p.get("delay_ticks", 0)), 0.0, 0.0]
    if t == "wrong_dlc":
        return [float(p["dlc"]), 0.0, 0.0, 0.0]
    if t == "babbling":
        can_id = p["can_id"]
        if can_id is None:
            can_id = ids["tpdo"] if kind != "valve" else ids["emcy"]
        return [float(p["per_tick"]), float(can_id), 0.0, 0.0]
    if t == "slow_valve":
        return [p["factor"], 0.0, 0.0, 0.0]
    if t == "leak":
        return [p["rate_per_s"], 0.0, 0.0, 0.0]
    if t == "offset":
        return [dflt("value", p["value"], TYPE_DEFAULTS["offset"]), 0.0, 0.0, 0.0]
    if t == "offset_drift":
        return [p.get("rate_deg_per_s", p.get("rate_n_per_s")), 0.0, 0.0, 0.0]
    if t in ("chatter", "vibration"):
        amp = dflt("amplitude", p["amplitude"], TYPE_DEFAULTS[t])
        return [amp, p.get("freq_hz", 0.0), 0.0, 0.0]
    if t == "gain":
        return [p["scale"], 0.0, 0.0, 0.0]
    if t == "stuck_valve":
        return [p["opening"], 0.0, 0.0, 0.0]
    if t == "bus_error":
        return [float(p["every_ticks"]), float(p["tec"]), float(p["rec"]), 0.0]
    return [0.0, 0.0, 0.0, 0.0]


class _Stats(dict):
    """Emulator.stats, read from the engine's counters."""


class NodeEngine:
    """The emulated orthosis on the C node engine; the interface of ``Emulator``."""

    def __init__(self, config: dict | str | None = None, bus: can.BusABC | None = None, *,
                 scenario=None, seed: int | None = None, truth: str | None = None,
                 free_run: bool = False, clock=time.monotonic, layout: Layout | None = None):
        ffi, lib = _lib()
        self._ffi, self._lib = ffi, lib
        ref = Emulator(config, None, scenario=scenario, seed=seed, free_run=free_run,
                       clock=lambda: 0.0)
        self.cfg, self.seed, self.tick_s = ref.cfg, ref.seed, ref.tick_s
        self.scenario, self.profile, self.free_run = ref.scenario, ref.profile, free_run
        self.truth_every = ref.truth_every
        self.bus, self.clock = bus, clock
        self.layout = layout or standard_layout(self.cfg)
        self.layout.check()
        self.joint_index = ref.joint_index
        self._ref_schedule = ref.schedule
        self.c = ffi.new("gs_emu_t *")
        self._out = ffi.new("gs_emu_take_t *")       # gs_emu_take copies into it
        self._drain_lock = threading.Lock()          # _out and the MCAP writer: one user
        self._serving = False                        # the C serve thread runs
        self.rt_priority = 0          # the serve thread's SCHED_FIFO priority (0: none)
        self.rt_note: str | None = None              # why it is not, when refused
        self._keep: list[Any] = []
        self._build(ref)
        self.faults: dict[int, Fault] = {}
        self._next_id = 1
        self.stats_extra = {"bad_commands": 0}
        self.truth = None
        self._control = None
        self._cbus = None
        self.url: str | None = None
        if truth:
            self._open_truth(truth)
        for f in sorted(ref.schedule.pending, key=lambda f: f.id):   # in scenario order,
            self._add(f, f.id)                                       # numbered as before
        lib.gs_emu_boot(self.c, clock())
        self._drain()

    # -- parameters ----------------------------------------------------------------------
    def _build(self, ref: Emulator) -> None:
        ffi, c, lay = self._ffi, self.c, self.layout
        cfg = self.cfg
        c.tick_s = self.tick_s
        c.truth_every = 0
        c.free_run = 1 if self.free_run else 0
        c.ctrl_hb_id = ref.ctrl_hb_id
        c.hb_period_s = cfg["heartbeat_s"]
        c.autostart = 1 if (cfg["emulator"]["autostart"] or self.free_run) else 0
        act = ref.actuators[0]
        c.n_muscles = len(lay.muscles)
        for i, m in enumerate(lay.muscles):
            cm = c.muscle[i]
            cm.ps_kpa, cm.t_fill_s, cm.t_exh_s = act.ps, act.t_fill, act.t_exh
            cm.tau_v_s, cm.deadband_mv, cm.area_m2 = act.tau_v, act.deadband, act.area
            cm.a, cm.b, cm.k, cm.eps_max, cm.eps0 = act.a, act.b, act.k, act.eps_max, act.eps0
            cm.r_m, cm.l0_m = act.r_m, act.l0
            cm.sign = float(m.sign)
            c.muscle_leg[i] = m.leg
            c.muscle_joint[i] = JOINTS.index(m.joint)
            c.muscle_valve[i] = lay.index(m.valve)
        c.n_nodes = len(lay.nodes)
        for i, nd in enumerate(lay.nodes):
            cn = c.nodes[i]
            cn.kind = _KIND[nd.kind]
            cn.node_id = nd.node_id
            cn.hb_id, cn.emcy_id = nd.ids["hb"], nd.ids["emcy"]
            cn.tpdo_id, cn.rpdo_id = nd.ids.get("tpdo", 0), nd.ids.get("rpdo", 0)
            cn.divider = cfg["insole_sync_divider"] if nd.kind == "insole" else 1
            cn.dlc = 6 if nd.kind == "insole" else 2
            cn.muscle = lay.muscle_index(nd.muscle) if nd.muscle else -1
            if nd.kind == "encoder":
                ec = cfg["emulator.encoder"]
                cn.leg, cn.joint = nd.leg, JOINTS.index(nd.joint)
                cn.lsb_deg = 360.0 / (1 << ec["resolution_bits"])
                cn.offset = ec["zero_offset_deg"]
            elif nd.kind == "load_cell":
                lc = cfg["emulator.load_cell"]
                cn.offset, cn.noise = lc["offset_n"], lc["noise_n"]
            elif nd.kind == "insole":
                ic = cfg["emulator.insole"]
                cn.noise, cn.threshold_n = ic["noise_n"], ic["contact_threshold_n"]
            else:
                vc = cfg["emulator.valve"]
                cn.watchdog_s, cn.hb_timeout_s = vc["watchdog_s"], vc["controller_hb_timeout_s"]
        w, rw = c.wearer, ref.wearer
        w.bw_n, w.foot_mm, w.stride_cv, w.amp_cv = rw.bw, rw.foot_mm, rw.stride_cv, rw.amp_cv
        w.toe_off_event = 0 if rw.event == "heel_strike" else 1
        w.J, w.K, w.B = rw.J, rw.K, rw.B
        for j, name in enumerate(JOINTS):
            w.actuated[j] = 1 if name in lay.actuated_joints() else 0
            w.a0[j] = WINTER_FOURIER[name][0]
            w.rom_gain[j] = ROM_GAIN[name]
            w.stand_deg[j] = STAND_POSE_DEG[name]
        table = ffi.new("double[]", [v for name in JOINTS for col in _TABLES[name] for v in col])
        pt = ffi.new("double[]", self.profile.t)
        pv = ffi.new("double[]", self.profile.v)
        self._keep += [table, pt, pv]
        w.table, w.profile_t, w.profile_v, w.n_profile = table, pt, pv, len(self.profile.t)
        _copy_rng(w.rng, random.Random(self.seed))
        _copy_rng(c.rng, random.Random(self.seed ^ 0x5EED))
        fields = self.layout.truth_fields()
        c.n_truth_fields = len(fields)
        for i, (key, src, leg, index) in enumerate(fields):
            tf = c.truth_fields[i]
            tf.src, tf.leg, tf.index = src, leg, index
            tf.key = f'"{key}":'.encode()
        self._truth_keys = [f[0] for f in fields]
        rc = self._lib.gs_emu_init(c)
        if rc != 0:
            raise ValueError(f"gs_emu_init: the engine refused its parameters ({rc})")

    # -- truth log -------------------------------------------------------------------------
    def _open_truth(self, path: str) -> None:
        from .emulator import open_truth_log
        fields = [f for f in self.layout.truth_fields() if f[0] != "sync"]
        tf = {"t_s": "number", "tick": "integer", "sync": "integer"}
        for key, src, _leg, _i in fields[2:]:
            tf[key] = "boolean" if src in (11, 15, 22) else "integer" if src == 8 else "number"
        # lz4: the records are the reference's bytes; zstd (level 3) cost ~10 % of the
        # engine's CPU at 1 kHz (perf, gaitsync bench emulator) for 1.6x smaller chunks
        self.truth, self._ch = open_truth_log(path, self, tf, compression="lz4")
        self.c.truth_every = self.truth_every
        self.c.truth_channel = self.truth.channel_id(self._ch["tick"])
        self._rec_size = self._ffi.sizeof("gs_emu_truth_rec_t")
        import numpy as np
        ffi = self._ffi
        self._rec_dtype = np.dtype({"names": ["offset", "len", "log_time_ns"],
                                    "formats": ["<u4", "<u4", "<i8"],
                                    "offsets": [ffi.offsetof("gs_emu_truth_rec_t", k) for k in
                                                ("offset", "len", "log_time_ns")],
                                    "itemsize": ffi.sizeof("gs_emu_truth_rec_t")})

    def _drain(self) -> None:
        """Write the engine's stamped events and its truth records to the truth log:
        taken out in one C call (a copy under the engine's lock), written without it."""
        c = self.c
        if not self._serving and not (c.n_stamped or c.n_truth):
            return                        # (nothing can come in meanwhile: no thread)
        with self._drain_lock:            # run()'s thread, and command() from another
            self._write_taken()

    def _write_taken(self) -> None:
        ffi, out = self._ffi, self._out
        self._lib.gs_emu_take(self.c, out)
        n = out.n_events
        if n:
            if self.truth is not None:
                names = self.layout.names
                for i in range(n):
                    e = out.events[i]
                    now = e.log_time_ns or time.time_ns()     # when it happened
                    if e.kind in (6, 7):
                        f = self.faults[e.fault]
                        if e.kind == 7:
                            f.end_s = e.x
                        self.truth.write(self._ch["faults"], now,
                                         {"event": "start" if e.kind == 6 else "end",
                                          "t_s": e.t_s, "tick": e.tick, **f.record()})
                        continue
                    ev: dict[str, Any] = {"node": names[e.node]}
                    if e.kind == 1:
                        ev.update({"from": e.a, "to": e.b})
                    elif e.kind == 2:
                        ev.update({"code": e.a, "register": e.b, "detail": e.c})
                    elif e.kind == 3:
                        ev.update({"action": "vent", "cause": _CAUSES[e.a], "silent_s": e.x})
                    elif e.kind == 4:
                        ev.update({"action": "re-enabled", "cause": _CAUSES[e.a]})
                    else:
                        ev["data"] = bytes(ffi.buffer(e.data, 8)).hex()
                    self.truth.write(self._ch["nodes"], now,
                                     {"event": _EV_NAMES[e.kind], "t_s": e.t_s,
                                      "tick": e.tick, **ev})
            else:
                for i in range(n):
                    e = out.events[i]
                    if e.kind == 7:
                        self.faults[e.fault].end_s = e.x
        if out.n_truth and self.truth is not None:
            import numpy as np
            recs = np.frombuffer(ffi.buffer(out.truth, out.n_truth * self._rec_size),
                                 self._rec_dtype)
            self.truth.write_message_records(self._ch["tick"], recs["log_time_ns"],
                                             ffi.buffer(out.truth_buf, out.truth_used)[:],
                                             recs["offset"])

    # -- faults --------------------------------------------------------------------------------
    def _add(self, fault: Fault, fid: int | None = None) -> Fault:
        fault.id = self._next_id if fid is None else fid
        self._next_id = max(self._next_id, fault.id) + 1
        self.faults[fault.id] = fault
        cf = self._ffi.new("gs_emu_fault_t *")
        cf.id = fault.id
        if fault.node == "wearer":
            cf.node, kind, ids = -1, "wearer", {}
        else:
            cf.node = self.layout.index(fault.node)
            nd = self.layout.nodes[cf.node]
            kind, ids = nd.kind, nd.ids
        cf.type = C_FAULT_TYPES.index(fault.type)
        cf.start_s, cf.end_s = fault.start_s, fault.end_s
        cf.p = _params(fault, kind, ids)
        if self._lib.gs_emu_fault_add(self.c, cf) < 0:
            raise FaultError(f"fault {fault.type} on {fault.node}: the engine holds at most "
                             f"{self._lib.GS_EMU_MAX_FAULTS} faults")
        return fault

    def inject(self, fault: Fault) -> Fault:
        """Add a fault (live or scheduled); it starts at its start_s."""
        return self._add(fault)

    def command(self, line: str) -> str:
        """A live command (see faults.py), or ``truth`` (the true gait state now, as
        Emulator.command). Returns 'ok ...' or 'error: ...'."""
        if line.strip() == "truth":
            st = self._status()
            return truth_reply(st.t_s, st.tick, st.phase_rad[0], st.phase_rad[1], st.freq_hz,
                               st.stance, bool(st.walking))
        try:
            kind, arg = parse_command(line, self.t)
            if kind == "fault" and arg.node not in self.layout.names and arg.node != "wearer":
                raise FaultError(f"fault: no node {arg.node!r} in this layout")
        except FaultError as exc:
            self.stats_extra["bad_commands"] += 1
            return f"error: {exc}"
        if kind == "clear":
            node = -2 if arg == "all" else (-1 if arg == "wearer" else
                                            self.layout.index(arg) if arg in self.layout.names
                                            else None)
            if node is not None:
                self._lib.gs_emu_fault_clear(self.c, node)
            self._drain()
            return f"ok cleared {arg}"
        f = self.inject(arg)
        self._lib.gs_emu_fault_update(self.c)
        self._drain()
        return f"ok fault {f.id}"

    open_control = Emulator.open_control
    _poll_control = Emulator._poll_control

    # -- the tick ------------------------------------------------------------------------------
    def _status(self):
        """The engine's counters and state, one consistent copy (under its lock)."""
        st = self._ffi.new("gs_emu_status_t *")
        self._lib.gs_emu_status(self.c, st)
        return st

    @property
    def t(self) -> float:
        return self._status().t_s

    @property
    def tick_count(self) -> int:
        return self._status().tick

    @property
    def stats(self) -> dict[str, int]:
        """Emulator.stats, and what the engine dropped because a buffer was full
        (truth records, events, queued frames: 0 unless Python fell behind by > 1 s),
        and the SYNCs it answered over a tick after they reached its bus socket (C
        frame I/O: the emulator's own part of late answers) with the longest lag."""
        st = self._status()
        return {"sync": st.n_sync, "sync_gaps": st.sync_gaps, "send_errors": st.send_errors,
                "sent": st.sent, "rx": st.rx, "foreign_sync": st.foreign_sync,
                "truth_dropped": st.truth_dropped, "events_dropped": st.events_dropped,
                "out_dropped": st.out_dropped, "sync_late": st.sync_late,
                "sync_lag_max_us": round(st.sync_lag_max_s * 1e6), **self.stats_extra}

    def tick(self, sync: int = 0) -> None:
        self._lib.gs_emu_tick(self.c, sync)
        self._drain()

    def handle(self, can_id: int, data: bytes, now: float) -> None:
        self._lib.gs_emu_handle(self.c, can_id, data, len(data), now)
        if self.c.n_stamped or self.c.n_truth >= 64:
            self._drain()

    def housekeeping(self, now: float) -> None:
        self._lib.gs_emu_housekeeping(self.c, now)
        if self.c.n_stamped:
            self._drain()

    def outbox(self) -> list[tuple[int, bytes]]:
        """The frames queued since the last flush: (can_id with CAN_ERR_FLAG, data)."""
        c, ffi = self.c, self._ffi
        raw = ffi.buffer(c.out, c.n_out * ffi.sizeof("gs_emu_frame_t"))[:]
        size = ffi.sizeof("gs_emu_frame_t")
        out = []
        for i in range(c.n_out):
            rec = raw[i * size:(i + 1) * size]
            can_id = int.from_bytes(rec[0:4], "little")
            n = rec[4]
            out.append((can_id, rec[5:5 + n]))
        return out

    def flush(self) -> None:
        """Send everything the nodes queued (python-can), then write the truth."""
        c = self.c
        if c.n_out:
            send = self.bus.send
            for can_id, data in self.outbox():
                try:   # CAN_ERR_FLAG in the id: an error frame (the bus_error fault)
                    send(can.Message(arbitration_id=can_id & 0x1FFFFFFF, data=data,
                                     is_extended_id=False,
                                     is_error_frame=bool(can_id & 0x20000000), check=False))
                    c.sent += 1
                except can.CanError:
                    c.send_errors += 1
            c.n_out = 0
        self._drain()

    def open_bus(self, url: str) -> None:
        """Do the frame I/O in C from now on, on ``url`` (unix:PATH or socketcan:IFNAME,
        gs_can_open); OSError naming the reason if it cannot be opened."""
        import os

        from gaitsync._ffi import ERROR_NAMES
        ffi, lib = self._ffi, self._lib
        cbus = ffi.new("gs_can_bus_t *")
        rc = lib.gs_can_open(cbus, url.encode(), ffi.NULL, 0, 0)
        if rc != 0:
            err = ffi.errno
            why = os.strerror(err) if rc == lib.GS_E_IO and err else ERROR_NAMES.get(rc, rc)
            raise OSError(err or 0, f"{why}")
        self._cbus, self.url = cbus, url

    def run(self, *, duration_s: float | None = None, max_ticks: int | None = None,
            stop=None, poll_s: float = 0.002) -> dict[str, Any]:
        """Serve until ``stop`` is set, ``duration_s`` (wall) or ``max_ticks``: in C on
        the bus of ``open_bus``, else through the python-can ``self.bus``."""
        if self._cbus is not None:
            return self._run_c(duration_s, max_ticks, stop)
        return self._run_python(duration_s, max_ticks, stop, poll_s)

    # the python-can loop is the reference's, on this class's handle / tick / flush
    def _run_python(self, duration_s, max_ticks, stop, poll_s) -> dict[str, Any]:
        return Emulator.run(self, duration_s=duration_s, max_ticks=max_ticks, stop=stop,
                            poll_s=poll_s)

    def _run_c(self, duration_s, max_ticks, stop) -> dict[str, Any]:
        import gc

        from gaitsync._ffi import ERROR_NAMES
        lib, c, cbus = self._lib, self.c, self._cbus
        gc.freeze()
        now = time.monotonic()
        t_end = now + duration_s if duration_s is not None else math.inf
        c.next_tick_s = now + self.tick_s
        limit = -1 if max_ticks is None else max_ticks
        rejoin = self.url.startswith("unix:")
        away_since = None
        next_drain = now + DRAIN_S
        try:
            while True:
                if away_since is None and not self._serving:
                    if lib.gs_emu_serve_start(c, cbus, limit, self.rt_priority) != 0:
                        raise OSError(self._ffi.errno, "gs_emu_serve_start: no thread")
                    self._serving = True
                    if self.rt_priority and not c.serve_fifo:
                        self.rt_note = (f"SCHED_FIFO {self.rt_priority} not permitted for "
                                        "the serve thread; normal scheduling")
                now = time.monotonic()
                if now >= t_end or (stop is not None and stop.is_set()):
                    break
                if away_since is not None:
                    # the hub went away: the nodes carry on (heartbeats, the valves'
                    # watchdogs on the wall clock; what they send is lost) and join a hub
                    # at the same path again every REJOIN_S, as on a cable unplugged
                    lib.gs_emu_housekeeping(c, now)
                    c.n_out = 0
                    self._drain()
                    if now - away_since >= REJOIN_S and lib.gs_can_rejoin(cbus) == 0:
                        away_since = None
                    elif now - away_since >= REJOIN_S:
                        away_since = now
                    if self._control is not None:
                        self._poll_control()
                    time.sleep(0.001)
                    continue
                # the C thread answers meanwhile; this thread may be late (GIL, GC, the
                # MCAP writer): the truth waits in the engine's buffers (> 1 s of it)
                wait = min(SLICE_S, t_end - now)
                if stop is not None:
                    stop.wait(wait)
                else:
                    time.sleep(wait)
                if time.monotonic() >= next_drain:
                    self._drain()
                    next_drain = time.monotonic() + DRAIN_S
                if self._control is not None:
                    self._poll_control()
                if self._status().serve_state == 1:
                    continue
                rc = lib.gs_emu_serve_stop(c)          # it ended by itself: why?
                self._serving = False
                self._drain()
                if rc == lib.GS_E_CLOSED and rejoin:
                    away_since = time.monotonic()
                    continue
                if rc < 0:
                    what = "the hub went away" if rc == lib.GS_E_CLOSED else ERROR_NAMES.get(rc)
                    raise can.CanOperationError(f"{what} ({ERROR_NAMES.get(rc, rc)})")
                break                                  # max_ticks reached
        finally:
            if self._serving:
                lib.gs_emu_serve_stop(c)
                self._serving = False
            lib.gs_emu_flush(c, cbus)
            self._drain()
        return dict(self.stats, ticks=self.tick_count, t_s=self.t)

    def close(self) -> None:
        if self._cbus is not None:
            self._lib.gs_can_close(self._cbus)
            self._cbus = None
        if self.truth is not None:
            self._drain()
            self.truth.close()
            self.truth = None
        if self._control is not None:
            self._control.close()
            self._control = None
