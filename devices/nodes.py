"""The emulated CAN nodes: encoders, load cells, valves and the insole gateway.

Every node has a CANopen-style NMT state machine (boot-up -> PRE-OPERATIONAL;
START -> OPERATIONAL; STOP -> STOPPED; PRE-OP; RESET NODE / RESET COMMUNICATION ->
boot-up again), a heartbeat with its state every ``bus.heartbeat_ms`` on its own
(wall) clock, and EMCY frames for its own faults. Sensor nodes answer each SYNC with
one synchronous TPDO holding the value sampled at that SYNC (only when OPERATIONAL);
the insole gateway answers every ``insole_sync_divider``-th SYNC. Valves consume
their RPDO and own a watchdog.

Valve watchdog: armed by the first valid RPDO (DLC 3, counter different from the
previous one, setpoint <= 10000 mV, mode <= 2) in OPERATIONAL, and by the first
controller heartbeat. No valid RPDO for ``valve.watchdog_s`` or no controller
heartbeat for ``valve.controller_hb_timeout_s`` -> vent (muscle exhausted), EMCY
(0x8250 RPDO timeout / 0x8130 heartbeat error), and stay vented, ignoring RPDOs,
until re-enabled by NMT (START, RESET NODE or RESET COMMUNICATION), which sends EMCY
0x0000 (error reset) and disarms the watchdog until the next valid RPDO. A valve
that leaves OPERATIONAL vents too.

Nodes do not touch the bus: they append ``(can_id, data)`` to the emulator's outbox,
which sends them (see emulator.py). Faults (faults.py) are applied here.
"""
from __future__ import annotations

import math
import random

from . import frames as fr
from .faults import SENSOR_DEFAULTS, TYPE_DEFAULTS, Fault
from .pneumatics import CLOSED_MV, MODE_PROPORTIONAL, MODE_VENT, Actuator

__all__ = ["Node", "EncoderNode", "LoadCellNode", "InsoleNode", "ValveNode",
           "EMCY_RESET", "EMCY_HARDWARE", "EMCY_RPDO_TIMEOUT", "EMCY_HEARTBEAT",
           "EMCY_PDO_LENGTH"]

EMCY_RESET = 0x0000  # error reset / no error
EMCY_HARDWARE = 0x5000  # device hardware (sensor reports an invalid sample)
EMCY_RPDO_TIMEOUT = 0x8250  # CiA 301: RPDO timeout
EMCY_HEARTBEAT = 0x8130  # CiA 301: life guard / heartbeat error
EMCY_PDO_LENGTH = 0x8210  # CiA 301: PDO not processed due to length error
ERR_GENERIC, ERR_COMM, ERR_DEVICE = 0x01, 0x10, 0x80
# linux/can/error.h: what a SocketCAN driver sends when its controller goes error passive
CAN_ERR_FLAG, CAN_ERR_CRTL, CAN_ERR_CNT = 0x20000000, 0x00000004, 0x00000200
CAN_ERR_CRTL_RX_PASSIVE, CAN_ERR_CRTL_TX_PASSIVE = 0x10, 0x20


def fault_offset(f: Fault, sensor: str) -> float:
    """The ``offset`` fault's value in the sensor's unit (its default when not given)."""
    v = f.params["value"]
    return TYPE_DEFAULTS["offset"][sensor] if v is None else v


class Node:
    kind = "node"
    has_tpdo = False

    def __init__(self, name: str, node_id: int, outbox: list, events: list,
                 rng: random.Random, hb_period_s: float, autostart: bool = False,
                 ids: dict[str, int] | None = None):
        self.name = name
        self.node_id = node_id
        # frame ids by function ("hb", "emcy", "tpdo", "rpdo"), from gaitsync.bus.protocol
        self.ids = ids or {"hb": fr.hb_id(node_id), "emcy": fr.emcy_id(node_id),
                           "tpdo": fr.tpdo_id(node_id), "rpdo": fr.rpdo_id(node_id)}
        self.out = outbox
        self.events = events  # (kind, dict) for the truth log, drained by the emulator
        self.rng = rng
        self.hb_period = hb_period_s
        self.hb_id = self.ids["hb"]
        self.emcy_id = self.ids["emcy"]
        self.faults: dict[str, Fault] = {}
        self.autostart = autostart
        self.state = fr.HB_BOOTUP
        self.next_hb = 0.0
        self.emcy_sent = 0
        self.sent_tpdo = 0

    # -- output, with the faults that silence a node --------------------------
    def emit(self, can_id: int, data: bytes) -> None:
        if "silence" in self.faults:
            return
        self.out.append((can_id, data))

    def emcy(self, code: int, register: int, detail: int = 0) -> None:
        if self.state == fr.HB_STOPPED:
            return
        self.emit(self.emcy_id, fr.pack_emcy(code, register, detail))
        self.emcy_sent += 1
        self.events.append(("emcy", {"node": self.name, "code": code,
                                     "register": register, "detail": detail}))

    def _set_state(self, state: int) -> None:
        if state != self.state:
            self.events.append(("nmt", {"node": self.name, "from": self.state,
                                        "to": state}))
        self.state = state

    def boot(self, now: float) -> None:
        """Power-on / reset: boot-up heartbeat, then PRE-OPERATIONAL (or START)."""
        self._set_state(fr.HB_BOOTUP)
        self.on_reset()
        if "silence" not in self.faults and "heartbeat_loss" not in self.faults:
            self.out.append((self.hb_id, bytes((fr.HB_BOOTUP,))))
        self._set_state(fr.HB_OPERATIONAL if self.autostart else fr.HB_PREOP)
        self.next_hb = now + self.hb_period

    def on_reset(self) -> None:
        pass

    def nmt(self, command: int, now: float) -> None:
        if command == fr.NMT_START:
            self._set_state(fr.HB_OPERATIONAL)
        elif command == fr.NMT_STOP:
            self._set_state(fr.HB_STOPPED)
        elif command == fr.NMT_PREOP:
            self._set_state(fr.HB_PREOP)
        elif command in (fr.NMT_RESET_NODE, fr.NMT_RESET_COMM):
            self.boot(now)

    def heartbeat(self, now: float) -> None:
        """Send the heartbeat if due (own clock; the schedule is kept)."""
        if now < self.next_hb:
            return
        self.next_hb += self.hb_period
        if self.next_hb <= now:  # fell far behind (e.g. suspended): resync
            self.next_hb = now + self.hb_period
        if "heartbeat_loss" not in self.faults:
            self.emit(self.hb_id, bytes((self.state,)))

    def babble(self) -> None:
        """Per-tick extra traffic of the faults: babbling frames, bus error frames."""
        if "bus_error" in self.faults:
            self._bus_error(self.faults["bus_error"])
        f = self.faults.get("babbling")
        if f is None or "silence" in self.faults:
            return
        can_id = f.params["can_id"]
        if can_id is None:
            can_id = self.ids["tpdo"] if self.has_tpdo else self.emcy_id
        rb = self.rng.getrandbits
        for _ in range(f.params["per_tick"]):
            self.out.append((can_id, rb(64).to_bytes(8, "little")[: self.babble_dlc]))

    babble_dlc = 8

    def _bus_error(self, f: Fault) -> None:
        """An error frame (``CAN_ERR_FLAG`` in the id: the emulator sends it as one) on the
        fault's first tick, then every ``every_ticks`` ticks."""
        n = self._bus_error_ticks
        self._bus_error_ticks += 1
        every = f.params["every_ticks"]
        if n and not (every and n % every == 0):
            return
        data = bytes((0, CAN_ERR_CRTL_RX_PASSIVE | CAN_ERR_CRTL_TX_PASSIVE, 0, 0, 0, 0,
                      f.params["tec"], f.params["rec"]))
        self.out.append((CAN_ERR_FLAG | CAN_ERR_CRTL | CAN_ERR_CNT, data))
        self.events.append(("bus_error", {"node": self.name, "data": data.hex()}))

    _bus_error_ticks = 0

    def fault_started(self, f: Fault) -> None:
        self.faults[f.type] = f
        if f.type == "bus_error":
            self._bus_error_ticks = 0

    def fault_ended(self, f: Fault) -> None:
        if self.faults.get(f.type) is f:
            del self.faults[f.type]


class SensorNode(Node):
    """A node with one synchronous TPDO. Subclasses define measure() and encode()."""

    has_tpdo = True
    sensor = "enc"
    dlc = 2

    def __init__(self, *args, divider: int = 1, **kw):
        super().__init__(*args, **kw)
        self.tpdo = self.ids["tpdo"]
        self.divider = divider
        self.babble_dlc = self.dlc
        self.last_data = b""
        self.stuck_data: bytes | None = None
        self.late_q: list[tuple[int, bytes]] = []  # (SYNCs still to wait, data)
        self.sync_count = 0
        self._spike_next = 0.0
        self._samples = 0            # samples taken (chatter: every other one)
        self._vib_t = 0.0            # vibration time, s

    def _value_faults(self, v: float, dt: float) -> float:
        """Apply invalid / out-of-range / spike / noise faults to a physical value."""
        fs = self.faults
        if not fs:
            return v
        d = SENSOR_DEFAULTS[self.sensor]
        if "invalid" in fs:
            return math.nan
        f = fs.get("gain")
        if f is not None:
            v *= f.params["scale"]
        f = fs.get("vibration")
        if f is not None:
            amp = f.params["amplitude"]
            amp = TYPE_DEFAULTS["vibration"][self.sensor] if amp is None else amp
            self._vib_t += dt
            v += amp * math.sin(2.0 * math.pi * f.params["freq_hz"] * self._vib_t)
        f = fs.get("chatter")
        if f is not None:
            self._samples += 1
            if self._samples % 2:
                amp = f.params["amplitude"]
                v += TYPE_DEFAULTS["chatter"][self.sensor] if amp is None else amp
        f = fs.get("out_of_range")
        if f is not None and f.params["raw"] is None:
            return f.params["value"] if f.params["value"] is not None else d["value"]
        f = fs.get("noise_burst")
        if f is not None:
            sig = f.params["sigma"] if f.params["sigma"] is not None else d["sigma"]
            v += self.rng.gauss(0.0, sig)
        f = fs.get("spike")
        if f is not None:
            rate = f.params["rate_hz"]
            if self.rng.random() < rate * dt:
                amp = f.params["amplitude"] if f.params["amplitude"] is not None \
                    else d["amplitude"]
                v += amp
        return v

    def sync(self, dt: float, counter: int = 0) -> None:
        """Called at every SYNC (tick): sample and answer if due and OPERATIONAL.

        With a divider, the node answers the SYNCs whose counter is a multiple of it
        (when the divider divides 240, so the controller knows which), else every
        divider-th tick it sees (free run: counter 0)."""
        self.sync_count += 1
        if self.late_q:
            keep = []
            for n, data in self.late_q:
                if n <= 1:
                    self.emit(self.tpdo, data)
                else:
                    keep.append((n - 1, data))
            self.late_q = keep
        if self.state != fr.HB_OPERATIONAL:
            return
        if self.divider > 1:
            n = counter if (counter and 240 % self.divider == 0) else self.sync_count
            if n % self.divider:
                return
        data = self.encode(dt * self.divider)
        fs = self.faults
        if fs:
            f = fs.get("out_of_range")
            if f is not None and f.params["raw"] is not None:
                data = self.raw_data(f.params["raw"])
            if "stuck" in fs:
                if self.stuck_data is None:
                    self.stuck_data = self.last_data or data
                data = self.stuck_data
            f = fs.get("wrong_dlc")
            if f is not None:
                data = (data + bytes(8))[: f.params["dlc"]]
            f = fs.get("drop")
            if f is not None and self.rng.random() * 100.0 < f.params["percent"]:
                self.last_data = data
                return
            f = fs.get("late")
            if f is not None and self.rng.random() * 100.0 < f.params["percent"]:
                self.late_q.append((f.params["delay_ticks"], data))
                self.last_data = data
                return
        self.last_data = data
        self.sent_tpdo += 1
        self.emit(self.tpdo, data)

    def fault_started(self, f: Fault) -> None:
        super().fault_started(f)
        if f.type == "stuck":
            self.stuck_data = self.last_data or None
        elif f.type == "invalid" and self.state != fr.HB_BOOTUP:
            self.emcy(EMCY_HARDWARE, ERR_GENERIC | ERR_DEVICE, 1)

    def fault_ended(self, f: Fault) -> None:
        super().fault_ended(f)
        if f.type == "stuck":
            self.stuck_data = None
        elif f.type == "invalid":
            self.emcy(EMCY_RESET, 0, 0)

    def raw_data(self, raw: int) -> bytes:
        return fr.pack_i16_raw(max(-32768, min(32767, raw)))

    def encode(self, dt: float) -> bytes:
        raise NotImplementedError


class EncoderNode(SensorNode):
    """Absolute joint encoder: angle [deg] + offset (zero_offset_deg, offset and
    offset_drift faults), quantised to 2**bits counts per turn."""

    kind = "encoder"
    sensor = "enc"
    unit = "deg"

    def __init__(self, *args, leg: int, joint_index: int, wearer, cfg: dict, **kw):
        super().__init__(*args, **kw)
        self.leg, self.j, self.wearer = leg, joint_index, wearer
        self.lsb_deg = 360.0 / (1 << cfg["resolution_bits"])
        self.offset_deg = cfg["zero_offset_deg"]
        self.drift = 0.0             # offset_drift fault, deg (stays after the fault)

    def measure(self, dt: float = 0.0) -> float:
        f = self.faults.get("offset_drift")
        if f is not None:
            self.drift += f.params["rate_deg_per_s"] * dt
        deg = math.degrees(self.wearer.q[self.leg][self.j]) + self.offset_deg + self.drift
        f = self.faults.get("offset")
        if f is not None:
            deg += fault_offset(f, self.sensor)
        return round(deg / self.lsb_deg) * self.lsb_deg

    def offset_in_force(self) -> float:
        """What is added to the true angle now [deg]: mounting + drift + offset fault."""
        f = self.faults.get("offset")
        return self.offset_deg + self.drift + (fault_offset(f, self.sensor) if f else 0.0)

    def encode(self, dt: float) -> bytes:
        return fr.pack_i16(self._value_faults(self.measure(dt), dt), 0.01)


class LoadCellNode(SensorNode):
    """Tendon load cell: muscle force + offset (offset_n, offset and offset_drift
    faults) + white noise [N]."""

    kind = "load_cell"
    sensor = "load"
    unit = "n"

    def __init__(self, *args, actuator: Actuator, cfg: dict, **kw):
        super().__init__(*args, **kw)
        self.act = actuator
        self.noise = cfg["noise_n"]
        self.offset = cfg["offset_n"]
        self.drift = 0.0

    def measure(self, dt: float) -> float:
        f = self.faults.get("offset_drift")
        if f is not None:
            self.drift += f.params["rate_n_per_s"] * dt
        v = self.act.force_n + self.offset + self.drift
        f = self.faults.get("offset")
        if f is not None:
            v += fault_offset(f, self.sensor)
        if self.noise:
            v += self.rng.gauss(0.0, self.noise)
        return v

    def offset_in_force(self) -> float:
        """What is added to the true force now [N] (before noise): offset_n + drift +
        offset fault."""
        f = self.faults.get("offset")
        return self.offset + self.drift + (fault_offset(f, self.sensor) if f else 0.0)

    def encode(self, dt: float) -> bytes:
        return fr.pack_i16(self._value_faults(self.measure(dt), dt), 0.1)


class InsoleNode(SensorNode):
    """Insole gateway: vertical force, CoP and contact of both feet in one frame."""

    kind = "insole"
    sensor = "insole"
    dlc = 6

    def __init__(self, *args, wearer, cfg: dict, **kw):
        super().__init__(*args, **kw)
        self.wearer = wearer
        self.noise = cfg["noise_n"]
        self.threshold = cfg["contact_threshold_n"]

    def measure(self) -> tuple[float, float, float, float]:
        w = self.wearer
        fl, fr_ = w.grf
        if self.noise:
            g = self.rng.gauss
            fl = max(0.0, fl + g(0.0, self.noise)) if fl > 0 else 0.0
            fr_ = max(0.0, fr_ + g(0.0, self.noise)) if fr_ > 0 else 0.0
        return fl, fr_, w.cop[0], w.cop[1]

    def encode(self, dt: float) -> bytes:
        fl, frr, cl, cr = self.measure()
        if self.faults:
            fl = self._value_faults(fl, dt)
            frr = self._value_faults(frr, dt)
        kl = 1 if fl == fl and fl > self.threshold else 0
        kr = 1 if frr == frr and frr > self.threshold else 0
        rfl, rcl = fr.insole_raw(fl, cl if kl else math.nan)
        rfr, rcr = fr.insole_raw(frr, cr if kr else math.nan)
        return fr.pack_insole(rfl, rfr, rcl, rcr, kl, kr)

    def raw_data(self, raw: int) -> bytes:
        raw &= 0xFFF
        return fr.pack_insole(raw, raw, fr.INSOLE_COP_NO_CONTACT, fr.INSOLE_COP_NO_CONTACT,
                              0, 0)


class ValveNode(Node):
    """Proportional valve node: RPDO consumer with its own watchdog."""

    kind = "valve"

    def __init__(self, *args, actuator: Actuator, cfg: dict, **kw):
        super().__init__(*args, **kw)
        self.act = actuator
        self.watchdog_s = cfg["watchdog_s"]
        self.hb_timeout_s = cfg["controller_hb_timeout_s"]
        self.rpdo = self.ids["rpdo"]
        self.on_reset()
        self.last_ctrl_hb: float | None = None
        self.rpdo_ok = 0
        self.rpdo_bad = 0

    def on_reset(self) -> None:
        self.latched: str | None = None
        self.last_counter: int | None = None
        self.last_valid: float | None = None
        self.act.set_command(MODE_VENT, 0)

    def _set_state(self, state: int) -> None:
        if self.state == fr.HB_OPERATIONAL and state != fr.HB_OPERATIONAL:
            self.act.set_command(MODE_VENT, 0)
            self.last_valid = None
        super()._set_state(state)

    def nmt(self, command: int, now: float) -> None:
        if self.latched and command in (fr.NMT_START, fr.NMT_RESET_NODE, fr.NMT_RESET_COMM):
            self.events.append(("watchdog", {"node": self.name, "action": "re-enabled",
                                             "cause": self.latched}))
            self.latched = None
            self.last_valid = None
            self.last_counter = None
            if self.last_ctrl_hb is not None:
                self.last_ctrl_hb = now
            self.emcy(EMCY_RESET, 0, 0)
        super().nmt(command, now)

    def on_rpdo(self, data: bytes, now: float) -> None:
        if self.state != fr.HB_OPERATIONAL:
            return
        if len(data) != 3:
            self.rpdo_bad += 1
            self.emcy(EMCY_PDO_LENGTH, ERR_GENERIC | ERR_COMM, len(data))
            return
        sp, mode, counter = fr.unpack_valve(data)
        if counter == self.last_counter or sp > 10000 or mode > 2:
            self.rpdo_bad += 1
            return
        self.last_counter = counter
        if self.latched:
            return
        # a valid set-point feeds the watchdog even while the spool is stuck: the
        # node's electronics still hear the controller, only the spool ignores them
        self.rpdo_ok += 1
        self.last_valid = now
        if "stuck_valve" not in self.faults:
            self.act.set_command(mode, sp)

    def on_controller_hb(self, now: float) -> None:
        self.last_ctrl_hb = now

    def check(self, now: float) -> None:
        """Watchdog: call often (every received frame / poll timeout)."""
        if self.latched or self.state != fr.HB_OPERATIONAL:
            return
        if self.last_valid is not None and now - self.last_valid > self.watchdog_s:
            self._trip("rpdo_timeout", EMCY_RPDO_TIMEOUT, now - self.last_valid)
        elif self.last_ctrl_hb is not None and now - self.last_ctrl_hb > self.hb_timeout_s:
            self._trip("controller_heartbeat", EMCY_HEARTBEAT, now - self.last_ctrl_hb)

    def _trip(self, cause: str, code: int, silent_s: float) -> None:
        self.latched = cause
        if "stuck_valve" not in self.faults:      # a stuck spool cannot vent either
            self.act.set_command(MODE_VENT, 0)
        self.events.append(("watchdog", {"node": self.name, "action": "vent", "cause": cause,
                                         "silent_s": silent_s}))
        self.emcy(code, ERR_GENERIC | ERR_COMM, int(silent_s * 1e6))

    def fault_started(self, f: Fault) -> None:
        super().fault_started(f)
        if f.type == "slow_valve":
            self.act.slow_factor = f.params["factor"]
        elif f.type == "leak":
            self.act.leak = f.params["rate_per_s"]
        elif f.type == "stuck_valve":   # the spool held at the fault's opening
            mv = CLOSED_MV + f.params["opening"] * (CLOSED_MV - self.act.deadband)
            mv += math.copysign(self.act.deadband, f.params["opening"]) if f.params["opening"] else 0
            self.act.set_command(MODE_PROPORTIONAL, mv)

    def fault_ended(self, f: Fault) -> None:
        super().fault_ended(f)
        if f.type == "slow_valve":
            self.act.slow_factor = 1.0
        elif f.type == "leak":
            self.act.leak = 0.0
