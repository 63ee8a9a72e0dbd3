"""The daemon's MCAP log: topics, JSON Schemas, field meanings, metadata.

This module is the contract between the daemon (writer, ``gaitsync run``) and the
tools (``gaitsync log``, replay, metrics). Every topic is JSON with a JSON Schema
(``json`` + ``jsonschema``, which Foxglove reads natively). Log times are
CLOCK_MONOTONIC nanoseconds of the controller PC; the metadata record ``clock``
gives one (monotonic, realtime) pair to map them to wall time.

Topics
------
``/tick``               one message per executed RT tick (log time = scheduled
                        wake-up). Fields: ``TICK_FIELDS`` plus ``state_name`` and
                        ``joints``: a list (0 left, 1 right) of objects with
                        ``JOINT_FIELDS``. Estimator inputs are logged exactly as fed
                        (``fed_angle_rad``, ``fed_ev``, ``fed_dt_s``: the three
                        arguments of ``gs_gait_step``): finite
                        doubles round-trip exactly through JSON (shortest repr),
                        NaN is written as ``null`` and read back as NaN, so a replay
                        through the same C estimator reproduces ``theta_hat_rad`` ...
                        ``amplitude_rad`` bit for bit.
``/tick/packed``        the same tick records, in batches, as the C struct bytes
                        (``gs_tick_t``, little-endian, layout in the metadata record
                        ``tick_layout``), base64 in a JSON message: ``first_tick``,
                        ``count``, ``record_size``, ``data``. See "Why two tick
                        channels" below. ``tick_records(log)`` decodes them to a
                        NumPy structured array.
``/can/rx``, ``/can/tx`` every CAN frame received / sent by the RT loop: ``t_ns``
                        (receive time from the transport / send time), ``tick``,
                        ``id`` (11-bit id, SocketCAN flag bits kept), ``len``,
                        ``data`` (hex string, 2 digits per byte).
``/supervisor/events``  state changes, faults raised / cleared, operator commands
                        taken or refused: ``EVENT_FIELDS``.
``/daemon/log``         the daemon's own log lines (``level``, ``message``), e.g.
                        "SCHED_FIFO not permitted, running SCHED_OTHER".

Metadata records
----------------
``config``      ``toml`` (the config file's text), ``sha256`` (of that text), ``path``.
``gaitsync``    ``version``, ``tick_hz``, ``joints`` (comma-separated names).
``tick_layout`` ``itemsize`` and ``fields`` (JSON list of [name, numpy format, offset])
                of ``gs_tick_t``.
``clock``       ``monotonic_ns`` and ``realtime_ns`` read together at start.
``names``       ``states`` and ``faults``: JSON lists, index / bit -> name.

Why two tick channels
---------------------
An hour at 1 kHz is 3.6 M ticks. ``/tick`` (about 1.3 kB of JSON per tick) is what
Foxglove plots and what a person reads, but decoding 3.6 M JSON objects in CPython
takes minutes (about 40 us each: ~2.5 min) before any replay starts. ``/tick/packed``
carries the same records as raw struct bytes in batches of up to 50 ticks (72 k
messages an hour): base64 + ``numpy.frombuffer`` decode an hour in about a second,
with the doubles bit-exact by construction. The price is log size (the struct is
464 bytes a tick before zstd; both channels compress well because consecutive
ticks are similar) and the CPU to write both (measured in ``gaitsync bench loop``
with the daemon running). Both are written from the same ring records, so they
cannot disagree; replay tools should prefer ``/tick/packed`` and fall back to
``/tick`` (e.g. for a log cut by a crash mid-batch, the JSON channel has every
tick up to the last closed chunk).
"""
from __future__ import annotations

import base64
import json
import math
from typing import Any

__all__ = [
    "TOPIC_TICK", "TOPIC_TICK_PACKED", "TOPIC_CAN_RX", "TOPIC_CAN_TX", "TOPIC_EVENTS",
    "TOPIC_LOG", "TICK_FIELDS", "JOINT_FIELDS", "EVENT_FIELDS", "STATE_NAMES",
    "FAULT_NAMES", "EVENT_KINDS", "REACTIONS", "COMMAND_NAMES", "SCHEMAS", "fault_names",
    "tick_schema", "packed_schema", "frame_schema", "event_schema", "log_schema",
    "tick_layout", "tick_dtype", "tick_records", "PACKED_BATCH", "register_channels",
    "tick_message", "frame_message", "event_message", "nan_if_none",
]

TOPIC_TICK = "/tick"
TOPIC_TICK_PACKED = "/tick/packed"
TOPIC_CAN_RX = "/can/rx"
TOPIC_CAN_TX = "/can/tx"
TOPIC_EVENTS = "/supervisor/events"
TOPIC_LOG = "/daemon/log"

PACKED_BATCH = 50   # ticks per /tick/packed message at most

# Supervisor states (index = GS_SUP_*), fault bits (bit i = 1 << i of GS_FAULT_*).
STATE_NAMES = ["waiting", "learning", "ramp_in", "assist", "fade_out", "transparent",
               "safe_stop"]
FAULT_NAMES = ["hb_lost", "stale", "invalid", "range", "stuck", "rate", "est_omega",
               "est_amplitude", "stopped", "force", "overrun", "bus_error", "bus_off",
               "op_stop", "term"]
EVENT_KINDS = {1: "state", 2: "fault", 3: "cleared", 4: "command", 5: "refused"}
REACTIONS = ["none", "fade", "safe_stop"]
COMMAND_NAMES = {1: "assist_on", 2: "assist_off", 4: "stop", 8: "reset", 16: "term"}

# (name, JSON type, unit, meaning), in gs_tick_t order.
TICK_FIELDS: list[tuple[str, str, str, str]] = [
    ("tick", "integer", "", "tick index since start (skipped ticks are counted in it)"),
    ("t_sched_ns", "integer", "ns", "scheduled wake-up, CLOCK_MONOTONIC"),
    ("t_wake_ns", "integer", "ns", "actual wake-up, CLOCK_MONOTONIC"),
    ("latency_ns", "integer", "ns", "wake-up latency t_wake - t_sched"),
    ("compute_ns", "integer", "ns", "from wake-up to the end of the tick's work"),
    ("overruns", "integer", "", "ticks whose work ended after the next deadline, total"),
    ("skipped", "integer", "", "ticks skipped after late wake-ups, total"),
    ("ring_dropped", "integer", "", "tick records dropped (ring full), total"),
    ("frames_dropped", "integer", "", "frame records dropped (ring full), total"),
    ("skipped_now", "integer", "", "ticks skipped just before this one"),
    ("overrun_run", "integer", "", "consecutive overruns up to this tick"),
    ("dt_s", "number", "s", "time since the previous executed tick"),
    ("sync_counter", "integer", "", "SYNC counter sent this tick (1..240)"),
    ("rx_count", "integer", "", "frames received since the previous tick"),
    ("tx_count", "integer", "", "frames sent this tick"),
    ("missing_mask", "integer", "", "bit n: cyclic node n did not answer the previous SYNC"),
    ("bus_err_flags", "integer", "", "GS_CAN_ERR_* bits seen this tick"),
    ("state", "integer", "", "supervisor state (index into names.states)"),
    ("faults", "integer", "", "active fault bits (names.faults)"),
    ("faults_latched", "integer", "", "fault bits since the last operator reset"),
    ("scale", "number", "1", "supervisor torque scale (ramp-in / fade-out) in [0, 1]"),
    ("level", "number", "1", "support ratio (kappa / kf) in use, rate-limited"),
    ("assist_requested", "integer", "", "operator asked for assistance (0/1)"),
    ("ready", "integer", "", "estimators converged by the supervisor's criterion, no fault (0/1)"),
    ("n_joints", "integer", "", "joints in use"),
]

JOINT_FIELDS: list[tuple[str, str, str, str]] = [
    ("meas_angle_rad", "number", "rad", "decoded encoder angle, NaN (null) if invalid/missing"),
    ("force_n", "number", "N", "decoded load-cell force, NaN (null) if invalid/missing"),
    ("grf_n", "number", "N", "insole vertical force of this foot, NaN (null) if invalid"),
    ("fed_angle_rad", "number", "rad", "angle fed to the estimator, as fed (NaN/null when "
     "the input is bad: the oscillators then run on their memory, Yan 2017 4.3)"),
    ("fed_dt_s", "number", "s", "dt fed to the estimator (as fed)"),
    ("fed_ev", "number", "N", "event signal fed to the estimator (insole force; null: none)"),
    ("contact", "integer", "", "insole contact of this foot: 1 stance, 0 swing, -1 unknown"),
    ("converged", "integer", "", "estimator converged flag"),
    ("theta_hat_rad", "number", "rad", "estimated angle"),
    ("dtheta_hat_rad_s", "number", "rad/s", "estimated angular velocity"),
    ("ddtheta_hat_rad_s2", "number", "rad/s^2", "estimated angular acceleration"),
    ("omega_rad_s", "number", "rad/s", "estimated gait frequency"),
    ("phase_rad", "number", "rad", "gait phase in [0, 2pi)"),
    ("amplitude_rad", "number", "rad", "first-harmonic amplitude"),
    ("q_ref_rad", "number", "rad", "reference angle (phase-shifted look-up)"),
    ("dq_ref_rad_s", "number", "rad/s", "reference angular velocity"),
    ("tau_raw_nm", "number", "N m", "assistance torque of the mode at level 1"),
    ("tau_cmd_nm", "number", "N m", "torque commanded after level, scale and slew limit"),
    ("force_cmd_n", "number", "N", "muscle force set-point of the force loop"),
    ("valve_mv", "number", "mV", "valve set-point sent (5000 closed)"),
    ("valve_mode", "integer", "", "valve mode sent: 0 vent, 1 hold, 2 proportional"),
    ("faults", "integer", "", "fault bits active on this joint"),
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


def _nullable(kind: str) -> Any:
    return [kind, "null"] if kind == "number" else kind


def _props(fields: list[tuple[str, str, str, str]]) -> dict[str, Any]:
    return {name: {"type": _nullable(kind),
                   "description": f"{meaning}" + (f" [{unit}]" if unit else "")}
            for name, kind, unit, meaning in fields}


def tick_schema() -> dict[str, Any]:
    props = _props(TICK_FIELDS)
    props["state_name"] = {"type": "string", "description": "supervisor state name"}
    props["joints"] = {"type": "array", "description": "per joint: 0 left, 1 right",
                       "items": {"type": "object", "properties": _props(JOINT_FIELDS)}}
    return {"title": "gaitsync.Tick", "type": "object", "properties": props}


def packed_schema() -> dict[str, Any]:
    return {"title": "gaitsync.TickPacked", "type": "object", "properties": {
        "first_tick": {"type": "integer", "description": "tick of the first record"},
        "count": {"type": "integer", "description": "records in data"},
        "record_size": {"type": "integer", "description": "bytes per record (gs_tick_t)"},
        "data": {"type": "string", "contentEncoding": "base64",
                 "description": "count gs_tick_t records, layout in metadata tick_layout"},
    }}


def frame_schema() -> dict[str, Any]:
    return {"title": "gaitsync.CanFrame", "type": "object", "properties": {
        "t_ns": {"type": "integer", "description": "receive or send time, CLOCK_MONOTONIC [ns]"},
        "tick": {"type": "integer", "description": "tick that handled or sent the frame"},
        "id": {"type": "integer", "description": "CAN id with SocketCAN flag bits"},
        "len": {"type": "integer", "description": "data length 0..8"},
        "data": {"type": "string", "description": "payload, hex, 2 digits per byte"},
    }}


def event_schema() -> dict[str, Any]:
    return {"title": "gaitsync.SupervisorEvent", "type": "object",
            "properties": _props(EVENT_FIELDS)}


def log_schema() -> dict[str, Any]:
    return {"title": "gaitsync.LogLine", "type": "object", "properties": {
        "level": {"type": "string", "description": "info | warning | error"},
        "message": {"type": "string", "description": "one line"},
    }}


# topic -> (schema name, schema factory)
SCHEMAS = {
    TOPIC_TICK: ("gaitsync.Tick", tick_schema),
    TOPIC_TICK_PACKED: ("gaitsync.TickPacked", packed_schema),
    TOPIC_CAN_RX: ("gaitsync.CanFrame", frame_schema),
    TOPIC_CAN_TX: ("gaitsync.CanFrame", frame_schema),
    TOPIC_EVENTS: ("gaitsync.SupervisorEvent", event_schema),
    TOPIC_LOG: ("gaitsync.LogLine", log_schema),
}


def fault_names(bits: int) -> list[str]:
    """Fault bit mask -> names."""
    return [name for i, name in enumerate(FAULT_NAMES) if bits & (1 << i)]


# -- the packed layout --------------------------------------------------------
_CTYPE_TO_NUMPY = {"double": "<f8", "int64_t": "<i8", "uint64_t": "<u8", "int32_t": "<i4",
                   "uint32_t": "<u4", "uint8_t": "u1", "int": "<i4", "unsigned int": "<u4"}


def tick_layout() -> dict[str, str]:
    """The metadata record ``tick_layout`` of the running build (from cffi)."""
    from gaitsync._ffi import ffi

    def walk(ctype: Any, prefix: str, base: int, out: list[list[Any]]) -> None:
        for name, field in ctype.fields:
            t = field.type
            off = base + field.offset
            if t.kind == "struct":
                walk(t, f"{prefix}{name}.", off, out)
            elif t.kind == "array" and t.item.kind == "struct":
                for i in range(t.length):
                    walk(t.item, f"{prefix}{name}.{i}.", off + i * ffi.sizeof(t.item), out)
            elif t.kind == "array":
                out.append([prefix + name, f"{t.length}{_CTYPE_TO_NUMPY[t.item.cname]}", off])
            else:
                out.append([prefix + name, _CTYPE_TO_NUMPY[t.cname], off])

    fields: list[list[Any]] = []
    tick_t = ffi.typeof("gs_tick_t")
    walk(tick_t, "", 0, fields)
    return {"itemsize": str(ffi.sizeof(tick_t)), "fields": json.dumps(fields)}


def tick_dtype(layout: dict[str, str]):
    """NumPy structured dtype from a ``tick_layout`` metadata record. Joint fields are
    named ``joints.0.phase_rad`` etc."""
    import numpy as np
    fields = json.loads(layout["fields"])
    return np.dtype({"names": [f[0] for f in fields], "formats": [f[1] for f in fields],
                     "offsets": [f[2] for f in fields], "itemsize": int(layout["itemsize"])})


def tick_records(path: str, result: Any = None):
    """All ``/tick/packed`` records of a log as one NumPy structured array."""
    import numpy as np

    from gaitsync.mcaplog import ReadResult, read_messages
    res = result if result is not None else ReadResult()
    chunks = [base64.b64decode(m["data"])
              for _, _, m in read_messages(path, {TOPIC_TICK_PACKED}, res)]
    dtype = tick_dtype(res.metadata["tick_layout"])
    return np.frombuffer(b"".join(chunks), dtype=dtype)


def nan_if_none(x: Any) -> float:
    """JSON null back to NaN (the inverse of mcaplog.sanitize for one number)."""
    return math.nan if x is None else float(x)


# -- record -> message (cffi cdata of gs_tick_t / gs_frame_rec_t / gs_event_t) --------
_TICK_NAMES = [f[0] for f in TICK_FIELDS]
_JOINT_NAMES = [f[0] for f in JOINT_FIELDS]


def tick_message(rec: Any) -> dict[str, Any]:
    """The ``/tick`` JSON object of one gs_tick_t."""
    msg = {name: getattr(rec, name) for name in _TICK_NAMES}
    state = msg["state"]
    msg["state_name"] = STATE_NAMES[state] if 0 <= state < len(STATE_NAMES) else str(state)
    msg["joints"] = [{name: getattr(rec.joints[j], name) for name in _JOINT_NAMES}
                     for j in range(rec.n_joints)]
    return msg


def frame_message(rec: Any) -> dict[str, Any]:
    """The ``/can/rx`` or ``/can/tx`` JSON object of one gs_frame_rec_t."""
    n = min(int(rec.len), 8)
    return {"t_ns": rec.t_ns, "tick": rec.tick, "id": rec.can_id, "len": n,
            "data": bytes(rec.data[0:n]).hex()}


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


def register_channels(log: Any) -> dict[str, int]:
    """Register every daemon topic on an McapLog; returns topic -> channel handle."""
    return {topic: log.channel(topic, name, factory()) for topic, (name, factory) in SCHEMAS.items()}
