"""The emulator's configuration: the ``[nodes]`` and ``[emulator]`` tables of the TOML file.

``[nodes]`` is shared with the controller (``gaitsync.bus.protocol``): node name ->
CANopen node id (1..127). Defaults equal the ids the DBC was written for::

    [nodes]
    controller = 0x01
    enc_l = 0x11
    enc_r = 0x12
    load_l = 0x21
    load_r = 0x22
    valve_l = 0x31
    valve_r = 0x32
    insole = 0x40

The emulator follows the controller's rates, read from the daemon's tables (the same
keys as ``gaitsync.bus.budget``): ``[bus] insole_sync_divider`` (SYNCs per insole frame,
default 10, see config/BUS_BUDGET.md), ``[bus] heartbeat_ms`` (heartbeat period of every
node, default 100) and ``[loop] rate_hz`` (ticks per second = SYNCs, default 1000: one
emulator tick of 1 / rate_hz per SYNC). No other key of those tables is looked at.

``[emulator]`` and its sub-tables belong to the emulator only (see ``SCHEMA`` for
every key, its type, default, allowed range and unit). Other top-level tables
(the daemon's) are ignored. An unknown key, a wrong type or a value out of range is
a ``ConfigError`` naming the key, before anything starts.
"""
from __future__ import annotations

import copy
import pathlib
from gaitsync.tomlfile import read_toml
from typing import Any

__all__ = ["ConfigError", "load_config", "validate_config", "DEFAULT_NODES", "SCHEMA",
           "NODE_NAMES"]


class ConfigError(ValueError):
    """A bad configuration value; the message names the key."""


DEFAULT_NODES = {
    "controller": 0x01,
    "enc_l": 0x11, "enc_r": 0x12,
    "load_l": 0x21, "load_r": 0x22,
    "valve_l": 0x31, "valve_r": 0x32,
    "insole": 0x40,
}
NODE_NAMES = tuple(DEFAULT_NODES)
JOINTS = ("hip", "knee", "ankle")
PROFILES = ("constant", "yan2017", "free", "stop_and_go")

# section -> key -> (type, default, lo, hi, help). lo/hi None = unbounded; for str the
# 4th item is the tuple of allowed values.
_F = float
SCHEMA: dict[str, dict[str, tuple]] = {
    "emulator": {
        "seed": (int, 0, 0, 2**63 - 1, "random seed (overridden by --seed)"),
        "autostart": (bool, False, None, None, "nodes enter OPERATIONAL without NMT"),
        "truth_every": (int, 1, 1, 1000, "write truth every N ticks"),
    },
    "emulator.wearer": {
        "body_mass_kg": (_F, 75.0, 20.0, 250.0, "body mass [kg]"),
        "foot_length_mm": (_F, 260.0, 150.0, 350.0, "insole length heel->toe [mm]"),
        "profile": (str, "yan2017", PROFILES, None, "speed profile"),
        "speed_kmh": (_F, 3.4, 0.0, 8.0, "speed of the constant profile [km/h]"),
        "time_scale": (_F, 1.0, 0.01, 1.0, "profile duration factor (<1 = compressed)"),
        "hold_s": (_F, 120.0, 1.0, 3600.0, "yan2017: time at each speed [s]"),
        "ramp_s": (_F, 10.0, 0.0, 600.0, "yan2017: speed change of 1 km/h over [s]"),
        "stand_s": (_F, 10.0, 0.0, 600.0, "yan2017: standing before and after [s]"),
        "stride_cv": (_F, 0.017, 0.0, 0.2, "stride-to-stride CV of the period"),
        "amplitude_cv": (_F, 0.03, 0.0, 0.3, "stride-to-stride CV of the amplitude"),
        "phase_event": (str, "heel_strike", ("heel_strike", "toe_off"), None,
                        "gait event where the true phase is 0"),
    },
    "emulator.encoder": {
        "joint": (str, "ankle", JOINTS, None, "joint the encoders measure / valves act on"),
        "resolution_bits": (int, 14, 8, 24, "absolute encoder counts per turn = 2**bits"),
        "zero_offset_deg": (_F, 0.0, -30.0, 30.0, "mounting offset added to the angle [deg]"),
    },
    "emulator.load_cell": {
        "noise_n": (_F, 0.5, 0.0, 100.0, "white noise sigma [N]"),
        "offset_n": (_F, 2.0, -200.0, 200.0, "constant offset [N]"),
    },
    "emulator.insole": {
        "noise_n": (_F, 3.0, 0.0, 100.0, "white noise sigma on each foot's force [N]"),
        "contact_threshold_n": (_F, 20.0, 0.0, 500.0, "force above which contact = 1 [N]"),
    },
    "emulator.valve": {
        "watchdog_s": (_F, 0.05, 0.002, 10.0, "no valid RPDO for this long -> vent [s]"),
        "controller_hb_timeout_s": (_F, 0.35, 0.01, 10.0,
                                    "controller heartbeat lost for this long -> vent [s]"),
    },
    "emulator.pneumatics": {
        "supply_kpa": (_F, 600.0, 100.0, 1000.0, "supply pressure, gauge [kPa]"),
        "fill_time_s": (_F, 0.08, 0.005, 5.0, "fill time constant at full opening [s]"),
        "exhaust_time_s": (_F, 0.25, 0.005, 5.0, "exhaust time constant at full opening [s]"),
        "valve_time_constant_s": (_F, 0.004, 0.0005, 1.0, "spool first-order lag [s]"),
        "deadband_mv": (_F, 100.0, 0.0, 2000.0, "closed band around 5000 mV [mV]"),
        "muscle_diameter_mm": (_F, 20.0, 5.0, 60.0, "pneumatic muscle inner diameter [mm]"),
        "muscle_length_mm": (_F, 250.0, 50.0, 1000.0, "muscle rest length [mm]"),
        "braid_angle_deg": (_F, 23.0, 10.0, 40.0, "braid angle at rest [deg]"),
        "contraction_gain": (_F, 1.5, 1.0, 3.0, "Tondu-Lopez contraction factor k"),
        "rest_contraction": (_F, 0.05, 0.0, 0.2, "contraction at joint angle 0"),
        "moment_arm_m": (_F, 0.1, 0.01, 0.3, "muscle moment arm about the joint [m]"),
        "torque_sign": (int, -1, -1, 1, "+1 pull flexes, -1 pull extends/plantarflexes"),
    },
    "emulator.joint": {
        "inertia_kgm2": (_F, 0.1, 0.001, 10.0, "interaction inertia [kg m^2]"),
        "stiffness_nm_per_rad": (_F, 300.0, 1.0, 5000.0, "wearer joint impedance K [Nm/rad]"),
        "damping_nms_per_rad": (_F, 5.0, 0.0, 500.0, "wearer joint impedance B [Nms/rad]"),
    },
}


def _check(section: str, key: str, value: Any) -> Any:
    typ, _default, lo, hi, _help = SCHEMA[section][key]
    name = f"{section}.{key}"
    if typ is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{name}: expected true or false, got {value!r}")
        return value
    if typ is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{name}: expected an integer, got {value!r}")
    elif typ is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{name}: expected a number, got {value!r}")
        value = float(value)
        if value != value:
            raise ConfigError(f"{name}: NaN is not allowed")
    elif typ is str:
        if not isinstance(value, str):
            raise ConfigError(f"{name}: expected a string, got {value!r}")
        if value not in lo:
            raise ConfigError(f"{name}: {value!r} is not one of {', '.join(lo)}")
        return value
    if lo is not None and value < lo:
        raise ConfigError(f"{name}: {value} is below the minimum {lo}")
    if hi is not None and value > hi:
        raise ConfigError(f"{name}: {value} is above the maximum {hi}")
    if name == "emulator.pneumatics.torque_sign" and value == 0:
        raise ConfigError(f"{name}: must be +1 or -1")
    return value


def validate_nodes(table: Any) -> dict[str, int]:
    """The ``[nodes]`` table -> {name: node id}, defaults filled, ids unique.

    The format and its checks are the controller's (``gaitsync.bus.protocol.NodeIds``).
    """
    from gaitsync.bus.protocol import NodeIds, ProtocolError
    if table is None:
        table = {}
    if not isinstance(table, dict):
        raise ConfigError("nodes: expected a table")
    for key in table:
        if key not in DEFAULT_NODES:
            raise ConfigError(f"nodes.{key}: unknown node (known: {', '.join(NODE_NAMES)})")
    try:
        return NodeIds.from_mapping(table).as_dict()
    except ProtocolError as exc:
        raise ConfigError(f"nodes: {exc}") from None


def _shared(doc: dict, table: str, key: str, default: int, lo: int, hi: int) -> int:
    """One key of a table the daemon owns (the emulator follows the controller's rates)."""
    t = doc.get(table, {})
    value = t.get(key, default) if isinstance(t, dict) else default
    if isinstance(value, bool) or not isinstance(value, int) or not lo <= value <= hi:
        raise ConfigError(f"{table}.{key}: expected an integer {lo}..{hi}, got {value!r}")
    return value


def validate_config(doc: dict) -> dict:
    """Validate a parsed TOML document; returns the emulator's resolved config.

    Result: ``{"nodes": {...}, "insole_sync_divider": int, "heartbeat_s": float,
    "tick_s": float, "emulator": {...},
    "emulator.wearer": {...}, ...}`` with every key of SCHEMA present.
    """
    if not isinstance(doc, dict):
        raise ConfigError("config: expected a TOML table")
    out: dict[str, Any] = {"nodes": validate_nodes(doc.get("nodes"))}
    out["insole_sync_divider"] = _shared(doc, "bus", "insole_sync_divider", 10, 1, 1000)
    out["heartbeat_s"] = _shared(doc, "bus", "heartbeat_ms", 100, 10, 10000) / 1000.0
    out["tick_s"] = 1.0 / _shared(doc, "loop", "rate_hz", 1000, 10, 10000)
    emu = doc.get("emulator", {})
    if not isinstance(emu, dict):
        raise ConfigError("emulator: expected a table")
    for section in SCHEMA:
        out[section] = {k: copy.deepcopy(v[1]) for k, v in SCHEMA[section].items()}
    subsections = {s.split(".", 1)[1] for s in SCHEMA if "." in s}
    for key, value in emu.items():
        if key in subsections:
            if not isinstance(value, dict):
                raise ConfigError(f"emulator.{key}: expected a table")
            section = f"emulator.{key}"
            for k2, v2 in value.items():
                if k2 not in SCHEMA[section]:
                    raise ConfigError(f"{section}.{k2}: unknown key (known: "
                                      f"{', '.join(SCHEMA[section])})")
                out[section][k2] = _check(section, k2, v2)
        elif key in SCHEMA["emulator"]:
            out["emulator"][key] = _check("emulator", key, value)
        else:
            known = sorted(set(SCHEMA["emulator"]) | subsections)
            raise ConfigError(f"emulator.{key}: unknown key (known: {', '.join(known)})")
    return out


def load_config(path: str | pathlib.Path | None) -> dict:
    """Read and validate a TOML file (None = all defaults)."""
    if path is None:
        return validate_config({})
    return validate_config(read_toml(path, "config", ConfigError))
