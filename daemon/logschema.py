"""The daemon's MCAP log: topics, message definitions, field meanings, metadata.

This module is the contract between the daemon (writer, ``gaitsync run``) and the
tools (``gaitsync log``, replay, metrics). Log times are CLOCK_MONOTONIC nanoseconds
of the controller PC; the metadata record ``clock`` gives one (monotonic, realtime)
pair to map them to wall time. Every encoding is one Foxglove reads natively.

Topics
------
``/tick``               one message per executed RT tick (log time = scheduled
                        wake-up), ``ros2msg`` schema ``gaitsync/msg/Tick`` + ``cdr``.
                        The message is the C record ``gs_tick_t`` itself: its layout
                        is checked to equal the CDR layout of the generated message
                        definition (``cdr_layout``), so the RT loop's bytes are logged
                        as they are, with a 4-byte CDR header. Fields:
                        ``TICK_FIELDS`` and ``joints[2]`` (0 left, 1 right) of
                        ``JOINT_FIELDS``. The estimator inputs are logged exactly as
                        fed (``fed_angle_rad``, ``fed_ev``, ``fed_dt_s``: the three
                        arguments of ``gs_gait_step``), so a replay through the same C
                        estimator reproduces ``theta_hat_rad`` ... ``amplitude_rad``
                        bit for bit; NaN is NaN.
``/can/rx``, ``/can/tx`` every CAN frame received / sent by the RT loop, one message
                        each, ``gaitsync/msg/CanFrame`` + ``cdr`` = ``gs_frame_rec_t``:
                        ``t_ns`` (receive time from the transport / send time),
                        ``tick``, ``can_id`` (11-bit id, SocketCAN flag bits kept),
                        ``dir`` (0 rx, 1 tx), ``len``, ``data[8]``.
``/supervisor/events``  state changes, faults raised / cleared, operator commands
                        taken or refused: ``EVENT_FIELDS``, JSON + JSON Schema.
``/daemon/log``         the daemon's own log lines (``level``, ``message``), JSON, e.g.
                        "SCHED_FIFO not permitted, running SCHED_OTHER".
``/marks``              operator marks (``gaitsync ctl mark TEXT``): ``MARK_FIELDS``, JSON;
                        log time = the mark's CLOCK_MONOTONIC.
``/daemon/params``      every runtime change (``ctl set``, ``ctl tare``, ``ctl zero``): the
                        key, its old and new value, the tick it took effect; JSON.
``/daemon/status``      the ``ctl status`` summary at ``live.status_hz``, JSON.

Metadata records
----------------
``config``      ``toml`` (the config file's text), ``sha256`` (of the file: of that text in
                UTF-8), ``path`` (absolute).
``gaitsync``    ``version``, ``tick_hz``, ``joints`` (comma-separated names).
``tick_layout`` ``itemsize`` (bytes of a /tick record after the CDR header) and
                ``fields`` (JSON list of [name, numpy format, offset]): the NumPy view
                of a record, so tools need no ROS 2 parser.
``clock``       ``monotonic_ns`` and ``realtime_ns`` read together at start.
``names``       ``states`` and ``faults``: comma-separated, index / bit -> name.
``calibration`` the sensor offsets in force at start (``file`` and, per joint,
                ``JOINT.load_offset_n`` / ``JOINT.angle_offset_deg``; gaitsync.calibration).

Why binary ticks
----------------
An hour at 1 kHz is 3.6 M ticks and about 26 M frames. JSON (about 1.3 kB a tick) took
~40 us a tick to write in CPython and minutes to read back. CDR records of a fixed
size are written and read in bulk with NumPy (``McapLog.write_records``,
``mcaplog.read_records``), each channel in chunks of its own, so reading the ticks of
an hour never decompresses a frame, and the doubles are bit-exact by construction.
"""
from __future__ import annotations

import json
from typing import Any

__all__ = [
    "TOPIC_TICK", "TOPIC_CAN_RX", "TOPIC_CAN_TX", "TOPIC_EVENTS", "TOPIC_LOG",
    "CDR_TOPICS", "TICK_FIELDS", "JOINT_FIELDS", "FRAME_FIELDS", "EVENT_FIELDS",
    "STATE_NAMES", "FAULT_NAMES", "EVENT_KINDS", "REACTIONS", "COMMAND_NAMES",
    "fault_names", "event_schema", "log_schema", "cdr_layout", "msgdef", "record_size",
    "tick_layout", "tick_dtype", "frame_dtype", "c_view", "c_rows", "register_channels", "tick_dict",
    "event_message", "TOPIC_MARKS", "TOPIC_PARAMS", "TOPIC_STATUS", "MARK_FIELDS",
    "PARAM_FIELDS", "json_channels",
]

TOPIC_TICK = "/tick"
TOPIC_CAN_RX = "/can/rx"
TOPIC_CAN_TX = "/can/tx"
TOPIC_EVENTS = "/supervisor/events"
TOPIC_LOG = "/daemon/log"
TOPIC_MARKS = "/marks"
TOPIC_PARAMS = "/daemon/params"
TOPIC_STATUS = "/daemon/status"
CDR_TOPICS = (TOPIC_TICK, TOPIC_CAN_RX, TOPIC_CAN_TX)   # fixed-size binary records

# Supervisor states (index = GS_SUP_*), fault bits (bit i = 1 << i of GS_FAULT_*).
STATE_NAMES = ["waiting", "learning", "ramp_in", "assist", "fade_out", "transparent",
               "safe_stop"]
FAULT_NAMES = ["hb_lost", "stale", "invalid", "range", "stuck", "rate", "est_omega",
               "est_amplitude", "stopped", "force", "overrun", "bus_error", "bus_off",
               "op_stop", "term", "emcy", "spoof", "est_tracking"]
EVENT_KINDS = {1: "state", 2: "fault", 3: "cleared", 4: "command", 5: "refused"}
REACTIONS = ["none", "fade", "safe_stop"]
COMMAND_NAMES = {1: "assist_on", 2: "assist_off", 4: "stop", 8: "reset", 16: "term"}

# (name, unit, meaning), in gs_tick_t order (the comments of the message definition).
TICK_FIELDS: list[tuple[str, str, str]] = [
    ("tick", "", "tick index since start (skipped ticks are counted in it)"),
    ("t_sched_ns", "ns", "scheduled wake-up, CLOCK_MONOTONIC"),
    ("t_wake_ns", "ns", "actual wake-up, CLOCK_MONOTONIC"),
    ("latency_ns", "ns", "wake-up latency t_wake - t_sched"),
    ("compute_ns", "ns", "from wake-up to the end of the tick's work"),
    ("overruns", "", "ticks whose work ended after the next deadline, total"),
    ("skipped", "", "ticks skipped after late wake-ups, total"),
    ("ring_dropped", "", "tick records dropped (ring full), total"),
    ("frames_dropped", "", "frame records dropped (ring full), total"),
    ("skipped_now", "", "ticks skipped just before this one"),
    ("overrun_run", "", "consecutive overruns up to this tick"),
    ("dt_s", "s", "time since the previous executed tick"),
    ("sync_counter", "", "SYNC counter sent this tick (1..240)"),
    ("rx_count", "", "frames received since the previous tick"),
    ("tx_count", "", "frames sent this tick"),
    ("missing_mask", "", "bit n: cyclic node n did not answer the previous SYNC"),
    ("bus_err_flags", "", "GS_CAN_ERR_* bits seen this tick"),
    ("state", "", "supervisor state (index into names.states)"),
    ("faults", "", "active fault bits (names.faults)"),
    ("faults_latched", "", "fault bits since the last operator reset"),
    ("scale", "1", "supervisor torque scale (ramp-in / fade-out) in [0, 1]"),
    ("level", "1", "support ratio (kappa / kf) in use, rate-limited"),
    ("assist_requested", "", "operator asked for assistance (0/1)"),
    ("ready", "", "estimators converged by the supervisor's criterion, no fault (0/1)"),
    ("n_joints", "", "joints in use"),
]

JOINT_FIELDS: list[tuple[str, str, str]] = [
    ("meas_angle_rad", "rad", "decoded encoder angle, NaN if invalid/missing"),
    ("force_n", "N", "decoded load-cell force, NaN if invalid/missing"),
    ("grf_n", "N", "insole vertical force of this foot, NaN if invalid"),
    ("fed_angle_rad", "rad", "angle fed to the estimator, as fed (NaN when "
     "the input is bad: the oscillators then run on their memory, Yan 2017 4.3)"),
    ("fed_dt_s", "s", "dt fed to the estimator (as fed)"),
    ("fed_ev", "N", "event signal fed to the estimator (insole force; NaN: none)"),
    ("contact", "", "insole contact of this foot: 1 stance, 0 swing, -1 unknown"),
    ("converged", "", "estimator converged flag"),
    ("theta_hat_rad", "rad", "the estimate of the angle (source per joint: [estimator."
     "derivatives]; the kernel filter handed over from the oscillators, or Kalman)"),
    ("dtheta_hat_rad_s", "rad/s", "the estimate of the angular velocity (same source; the one "
     "assistance uses)"),
    ("ddtheta_hat_rad_s2", "rad/s^2", "the estimate of the angular acceleration (same source)"),
    ("omega_rad_s", "rad/s", "estimated gait frequency"),
    ("phase_rad", "rad", "gait phase in [0, 2pi)"),
    ("amplitude_rad", "rad", "first-harmonic amplitude"),
    ("q_ref_rad", "rad", "the assistance mode's reference (Lintzen eq 11) or predicted angle; "
     "the estimate in modes without one"),
    ("dq_ref_rad_s", "rad/s", "its angular velocity"),
    ("tau_raw_nm", "N m", "assistance torque of the mode at level 1"),
    ("tau_cmd_nm", "N m", "torque commanded after level, scale and slew limit"),
    ("tau_meas_nm", "N m", "torque delivered: pull_sign x load-cell force x lever (NaN: no "
     "sample)"),
    ("force_cmd_n", "N", "muscle force set-point of the force loop"),
    ("valve_mv", "mV", "valve set-point sent (5000 closed)"),
    ("valve_mode", "", "valve mode sent: 0 vent, 1 hold, 2 proportional"),
    ("faults", "", "fault bits active on this joint"),
    ("kernel_weight", "", "hand-over weight of the estimate: 0 oscillators' harmonics, 1 kernel "
     "filter"),
]

EVENT_FIELDS: list[tuple[str, str, str, str]] = [
    ("tick", "integer", "", "tick of the event"),
    ("t_ns", "integer", "ns", "CLOCK_MONOTONIC wake-up of that tick"),
    ("kind", "string", "", "state | fault | cleared | command | refused"),
    ("from_state", "string", "", "state before"),
    ("to_state", "string", "", "state after"),
    ("joint", "integer", "", "joint index, -1 for global"),
    ("fault", "string", "", "fault name (fault/cleared) or command name (command/refused)"),
    ("reaction", "string", "", "none | fade | safe_stop"),
    ("value", "number", "", "the offending value (fault) or the scale (state change)"),
]


MARK_FIELDS: list[tuple[str, str, str, str]] = [
    ("n", "integer", "", "mark number in this run, from 1"),
    ("text", "string", "", "the operator's text (may be empty)"),
    ("tick", "integer", "", "RT tick index reached when the mark was taken"),
    ("monotonic_ns", "integer", "ns", "CLOCK_MONOTONIC of the mark (the log's time base)"),
    ("realtime_ns", "integer", "ns", "CLOCK_REALTIME of the mark (wall clock, e.g. for motion "
     "capture)"),
]

PARAM_FIELDS: list[tuple[str, str, str, str]] = [
    ("key", "string", "", "config key, e.g. assist.mode, calibration.left.load_offset_n"),
    ("old", "any", "", "value before"),
    ("new", "any", "", "value after"),
    ("tick", "integer", "", "first RT tick that used the new value"),
    ("t_ns", "integer", "ns", "CLOCK_MONOTONIC when it was applied"),
    ("source", "string", "", "ctl set | ctl tare | ctl zero | ctl level"),
]


def _props(fields: list[tuple[str, str, str, str]]) -> dict[str, Any]:
    def typ(kind: str) -> Any:
        if kind == "any":
            return ["number", "string", "boolean", "array", "null"]
        return [kind, "null"] if kind == "number" else kind
    return {name: {"type": typ(kind), "description": f"{meaning}" + (f" [{unit}]" if unit else "")}
            for name, kind, unit, meaning in fields}


def event_schema() -> dict[str, Any]:
    return {"title": "gaitsync.SupervisorEvent", "type": "object",
            "properties": _props(EVENT_FIELDS)}


def log_schema() -> dict[str, Any]:
    return {"title": "gaitsync.LogLine", "type": "object", "properties": {
        "level": {"type": "string", "description": "info | warning | error"},
        "message": {"type": "string", "description": "one line"},
    }}


def fault_names(bits: int) -> list[str]:
    """Fault bit mask -> names."""
    return [name for i, name in enumerate(FAULT_NAMES) if bits & (1 << i)]


# -- C records as CDR messages --------------------------------------------------------
# C type -> (ROS 2 type, NumPy format). Only fixed-width types appear in the records.
_CTYPES = {"double": ("float64", "<f8"), "int64_t": ("int64", "<i8"),
           "uint64_t": ("uint64", "<u8"), "int32_t": ("int32", "<i4"),
           "uint32_t": ("uint32", "<u4"), "uint8_t": ("uint8", "u1")}

FRAME_FIELDS: list[tuple[str, str, str]] = [
    ("t_ns", "ns", "receive time (rx) or send time (tx), CLOCK_MONOTONIC"),
    ("tick", "", "tick that handled (rx) or sent (tx) the frame"),
    ("can_id", "", "CAN identifier with SocketCAN flag bits"),
    ("dir", "", "0 received, 1 sent"),
    ("len", "", "data length 0..8"),
    ("data", "", "payload (len bytes are valid)"),
    ("pad", "", "zero"),
]

# message name, C type, field docs, nested (C struct name -> (message name, docs))
_MESSAGES = {
    TOPIC_TICK: ("gaitsync/msg/Tick", "gs_tick_t", "TICK"),
    TOPIC_CAN_RX: ("gaitsync/msg/CanFrame", "gs_frame_rec_t", "FRAME"),
    TOPIC_CAN_TX: ("gaitsync/msg/CanFrame", "gs_frame_rec_t", "FRAME"),
}


def _docs(kind: str) -> dict[str, tuple[str, str]]:
    table = {"TICK": TICK_FIELDS, "JOINT": JOINT_FIELDS, "FRAME": FRAME_FIELDS}[kind]
    return {name: (unit, meaning) for name, unit, meaning in table}


_LAYOUTS: dict[str, tuple[list[list[Any]], int]] = {}


def cdr_layout(ctype_name: str, ffi: Any = None) -> tuple[list[list[Any]], int]:
    """Flattened fields ``[name, numpy format, offset]`` of a C record and the size of
    its CDR encoding. Raises ``RuntimeError`` if any field's C offset differs from its
    offset in plain CDR (every primitive aligned to its size from the end of the
    4-byte header), i.e. if the struct bytes are not the CDR message. ``ffi``: the
    cffi instance declaring the type (default: the C core's)."""
    if ffi is None:
        if ctype_name not in _LAYOUTS:
            from gaitsync._ffi import ffi as core
            _LAYOUTS[ctype_name] = cdr_layout(ctype_name, core)
        return _LAYOUTS[ctype_name]

    out: list[list[Any]] = []
    pos = 0

    def walk(ctype: Any, prefix: str, base: int) -> None:
        nonlocal pos
        for name, fld in ctype.fields:
            t, off = fld.type, base + fld.offset
            if t.kind == "struct":
                walk(t, f"{prefix}{name}.", off)
                continue
            if t.kind == "array" and t.item.kind == "struct":
                for i in range(t.length):
                    walk(t.item, f"{prefix}{name}.{i}.", off + i * ffi.sizeof(t.item))
                continue
            item = t.item if t.kind == "array" else t
            size, count = ffi.sizeof(item), (t.length if t.kind == "array" else 1)
            pos = -(-pos // size) * size
            if pos != off:
                raise RuntimeError(f"{ctype_name}.{prefix}{name}: C offset {off}, CDR offset "
                                   f"{pos}: the record is not its CDR encoding")
            fmt = _CTYPES[item.cname][1]
            out.append([prefix + name, f"{count}{fmt}" if t.kind == "array" else fmt, off])
            pos += size * count

    walk(ffi.typeof(ctype_name), "", 0)
    return out, pos


def msgdef(topic: str) -> str:
    """The ``ros2msg`` definition of a CDR topic, generated from its C struct (field
    order and types) with the units and meanings of this module as comments."""
    from gaitsync._ffi import ffi

    name, ctype_name, kind = _MESSAGES[topic]
    sections: list[tuple[str, str]] = []

    def text(ctype: Any, title: str, docs: dict[str, tuple[str, str]]) -> str:
        lines = [f"# {title}: C record {ctype.cname}, little-endian CDR"]
        for fname, fld in ctype.fields:
            t = fld.type
            unit, meaning = docs.get(fname, ("", ""))
            comment = f"  # {meaning}" + (f" [{unit}]" if unit else "")
            if t.kind == "array" and t.item.kind == "struct":
                sub = "gaitsync/TickJoint"
                sections.append((sub, text(t.item, sub, _docs("JOINT"))))
                lines.append(f"{sub}[{t.length}] {fname}{comment}")
            elif t.kind == "array":
                lines.append(f"{_CTYPES[t.item.cname][0]}[{t.length}] {fname}{comment}")
            else:
                lines.append(f"{_CTYPES[t.cname][0]} {fname}{comment}")
        return "\n".join(lines) + "\n"

    main = text(ffi.typeof(ctype_name), name, _docs(kind))
    rule = "=" * 80
    return main + "".join(f"{rule}\nMSG: {sub}\n{body}" for sub, body in sections)


def record_size(topic: str) -> int:
    """Bytes of one record of a CDR topic after the CDR header."""
    return cdr_layout(_MESSAGES[topic][1])[1]


def tick_layout() -> dict[str, str]:
    """The metadata record ``tick_layout`` of the running build."""
    fields, size = cdr_layout("gs_tick_t")
    return {"itemsize": str(size), "fields": json.dumps(fields)}


def _dtype(fields: list[list[Any]], itemsize: int):
    """NumPy structured dtype of flattened ``[name, numpy format, offset]`` fields."""
    import numpy as np
    return np.dtype({"names": [f[0] for f in fields], "formats": [f[1] for f in fields],
                     "offsets": [f[2] for f in fields], "itemsize": itemsize})


def tick_dtype(layout: dict[str, str]):
    """NumPy structured dtype from a ``tick_layout`` metadata record. Joint fields are
    named ``joints.0.phase_rad`` etc."""
    return _dtype(json.loads(layout["fields"]), int(layout["itemsize"]))


def frame_dtype():
    """NumPy structured dtype of a ``/can/rx`` or ``/can/tx`` record."""
    return _dtype(*cdr_layout("gs_frame_rec_t"))


_C_DTYPES: dict[str, Any] = {}


def c_view(cdata: Any, n: int, ctype_name: str):
    """The first n records of a cffi array of ``ctype_name`` as a NumPy structured
    array (no copy; valid while the cffi buffer is)."""
    import numpy as np

    from gaitsync._ffi import ffi
    if ctype_name not in _C_DTYPES:
        _C_DTYPES[ctype_name] = _dtype(cdr_layout(ctype_name)[0], ffi.sizeof(ctype_name))
    dt = _C_DTYPES[ctype_name]
    return np.frombuffer(ffi.buffer(cdata, n * dt.itemsize), dt)


def c_rows(cdata: Any, n: int, ctype_name: str):
    """The first n records of a cffi array of ``ctype_name`` as an (n, CDR size) uint8
    view, ready for ``McapLog.write_records`` (no copy)."""
    import numpy as np

    from gaitsync._ffi import ffi
    csize = ffi.sizeof(ctype_name)
    raw = np.frombuffer(ffi.buffer(cdata, n * csize), np.uint8).reshape(n, csize)
    return raw[:, :cdr_layout(ctype_name)[1]]


# -- record -> dict (cffi cdata of gs_tick_t / gs_event_t) ------------------------------
_TICK_NAMES = [f[0] for f in TICK_FIELDS]
_JOINT_NAMES = [f[0] for f in JOINT_FIELDS]


def tick_dict(rec: Any) -> dict[str, Any]:
    """One gs_tick_t as a dict (the daemon's status), with ``state_name``."""
    d = {name: getattr(rec, name) for name in _TICK_NAMES}
    d["state_name"] = _state_name(d["state"])
    d["joints"] = [{name: getattr(rec.joints[j], name) for name in _JOINT_NAMES}
                   for j in range(rec.n_joints)]
    return d


def _state_name(s: int) -> str:
    return STATE_NAMES[s] if 0 <= s < len(STATE_NAMES) else str(s)


def event_message(rec: Any) -> dict[str, Any]:
    """The ``/supervisor/events`` JSON object of one gs_event_t."""
    kind = EVENT_KINDS.get(rec.kind, str(rec.kind))
    if kind in ("command", "refused"):
        what = COMMAND_NAMES.get(rec.fault, str(rec.fault))
    else:
        what = ",".join(fault_names(rec.fault))
    return {"tick": rec.tick, "t_ns": rec.t_ns, "kind": kind,
            "from_state": _state_name(rec.from_state), "to_state": _state_name(rec.to_state),
            "joint": rec.joint, "fault": what,
            "reaction": REACTIONS[rec.reaction] if rec.reaction < len(REACTIONS) else "?",
            "value": rec.value}


def status_schema() -> dict[str, Any]:
    return {"title": "gaitsync.Status", "type": "object", "description":
            "the `gaitsync ctl status` summary (state, faults, level, loop timing, live view, "
            "calibration, parameters in force)", "additionalProperties": True}


def json_channels() -> dict[str, tuple[str, dict[str, Any]]]:
    """The JSON topics: topic -> (schema name, JSON Schema)."""
    return {
        TOPIC_EVENTS: ("gaitsync.SupervisorEvent", event_schema()),
        TOPIC_LOG: ("gaitsync.LogLine", log_schema()),
        TOPIC_MARKS: ("gaitsync.Mark", {"title": "gaitsync.Mark", "type": "object",
                                        "properties": _props(MARK_FIELDS)}),
        TOPIC_PARAMS: ("gaitsync.ParamChange", {"title": "gaitsync.ParamChange",
                                                "type": "object",
                                                "properties": _props(PARAM_FIELDS)}),
        TOPIC_STATUS: ("gaitsync.Status", status_schema()),
    }


def register_channels(log: Any) -> dict[str, int]:
    """Register every daemon topic on an McapLog; returns topic -> channel handle."""
    h = {topic: log.cdr_channel(topic, name, msgdef(topic), record_size(topic))
         for topic, (name, _c, _k) in _MESSAGES.items()}
    for topic, (name, schema) in json_channels().items():
        h[topic] = log.channel(topic, name, schema)
    return h
