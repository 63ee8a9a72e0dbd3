"""The daemon's one TOML config file, validated before anything moves.

``load(path)`` reads and checks the file and returns a ``Config`` (every default
filled in); any problem raises ``ConfigError`` with one line naming the key, e.g.::

    supervisor.fade_s = 0: must be > 0 (a fade needs time to be smooth)
    assist.tau_max_nm = 120: above hardware.tau_max_nm = 80
    loop.rate_hz: expected an integer, got "fast"
    supervisor.colour: unknown key (known: ramp_s, fade_s, ...)

Checks: unknown keys and sections, types, ranges, and the cross-checks that make a
config unsafe: a limit above the hardware maximum, a fade or ramp time of zero, a
heartbeat timeout not longer than 1.5 x the heartbeat producer period, a bus load
above the budget limit (config/BUS_BUDGET.md), node ids (``[nodes]``, the CAN
layer's format: role = id). The C objects' own ``init`` checks run last, so the C
core never sees a parameter set it would refuse.

``gaitsync config check FILE`` runs all of it and prints a summary; exit 0 when the
file is good, 2 with the error line otherwise. Example: ``config/gaitsync.toml``.
"""
from __future__ import annotations

import copy
import hashlib
import math
import pathlib
import tomllib
from dataclasses import dataclass
from typing import Any

__all__ = ["ConfigError", "Config", "load", "loads", "DEFAULTS", "bus_load",
           "register", "run"]


class ConfigError(ValueError):
    """A config problem: one line naming the key. Control characters that came from
    the file (a key or value with a newline in it) are escaped: it stays one line."""

    def __init__(self, message: object = ""):
        text = str(message)
        super().__init__("".join(c if c.isprintable() else repr(c)[1:-1] for c in text))


ASSIST_MODES = {"transparent": 0, "phase_profile": 1, "impedance": 2,
                "oscillator_impedance": 3, "predictive": 4}   # GS_ASSIST_*
JOINT_NAMES = ("left", "right")

# Hard limits of the protocol, not configurable (config/orthosis.dbc).
VALVE_MV_MAX = 10000.0
ENC_RANGE_DEG = 327.67
LOAD_RANGE_N = 3276.7

_ASSIST_JOINT_KEYS: dict[str, Any] = {
    "mode": "oscillator_impedance",
    "profile_nm": [0.0] * 8 + [2.0, 6.0, 12.0, 18.0, 20.0, 14.0, 4.0, 0.0],
    # oscillator_impedance: the example's push-off tables (config/gaitsync.toml explains them)
    "k_nm_rad": [0.0] * 6 + [30.0, 90.0, 125.0, 125.0, 60.0] + [0.0] * 5,
    "b_nm_s_rad": [0.0] * 6 + [0.6, 1.25, 1.9, 1.9, 0.6] + [0.0] * 5,
    "shift_rad": 0.63,                 # Lintzen eq 12 a_phi: the reference 10 % of a stride ahead
    "shift_table_rad": [0.0] * 16,     # Lintzen eq 12 f(phi), over the stride like profile_nm
    "k_pred_nm_rad": 125.0,            # predictive (Ronsse et al. 2011): stiffness
    "predict_s": 0.1,                  # predictive: horizon
    "walk_amp_zero_deg": 2.0,          # no torque below this gait first-harmonic amplitude
    "walk_amp_full_deg": 4.0,          # full torque above it (ankle ~6 deg, hip ~18 deg)
    "stand_fade_s": 0.5,               # the stand gate's ramp (csrc/gs_assist.h)
    "weight_kg": 70.0,
    "kc_stance": 0.0, "kp_stance": -1.0, "ka_stance": 0.0,
    "kc_swing": 0.0, "kp_swing": 0.0, "ka_swing": 0.0,
    "swing_start_rad": 3.77, "swing_end_rad": 6.28,
    "pull_sign": 1.0,
    "tau_max_nm": 40.0,
    "tau_slew_nm_s": 400.0,
    "lever_m": 0.1,
    "pretension_n": 5.0,
    "force_max_n": 500.0,
    "kp_mv_n": 8.0,
    "ki_mv_n_s": 40.0,
    "mv_closed": 5000.0,
    "mv_min": 0.0,
    "mv_max": 10000.0,
    "mv_slew_per_s": 200000.0,
}

DEFAULTS: dict[str, Any] = {
    "bus": {"url": "unix:/run/gaitsync/can0.sock", "bitrate": 1_000_000,
            "insole_sync_divider": 10, "heartbeat_ms": 100, "budget_limit": 0.60},
    "nodes": {},   # role = node id; roles and defaults from gaitsync.bus.protocol.NodeIds
    "loop": {"rate_hz": 1000, "priority": 80, "cpu": -1, "lock_memory": True,
             "cpu_dma_latency_us": -1, "phase_us": -1, "ring_ticks": 8192,
             "ring_frames": 65536},
    "hardware": {"tau_max_nm": 80.0, "force_max_n": 1000.0, "angle_min_deg": -45.0,
                 "angle_max_deg": 45.0},
    "estimator": {},   # gaitsync.params: [estimator.ao], .kernel, .phase, .kalman, .gait
    "assist": {"joints": ["left", "right"], "level": 0.3, "level_max": 1.0,
               "level_rate_per_s": 0.5, **_ASSIST_JOINT_KEYS,
               "left": {}, "right": {}},
    "supervisor": {"ramp_s": 2.0, "fade_s": 1.0, "hb_timeout_ms": 300, "hb_boot_ms": 3000,
                   "stale_ticks": 5, "invalid_ticks": 3, "range_ticks": 2, "stuck_ms": 300,
                   "rate_ticks": 3, "est_ms": 200, "stop_ms": 2500, "force_ms": 300,
                   "overrun_ticks": 10, "converge_ms": 500, "rate_max_deg_s": 1500.0,
                   "force_err_n": 150.0, "omega_min_rad_s": 2.0, "omega_max_rad_s": 15.0,
                   "amp_min_deg": 2.0, "stop_range_deg": 2.0, "track_window_ms": 1000,
                   "track_ratio": 0.6, "resume_after_stop": True},
    "logging": {"dir": "/var/log/gaitsync", "file": "run.mcap", "chunk_ms": 50,
                "rotate_mb": 1024, "rotate_minutes": 60, "compression": "zstd",
                "frames": True, "backlog_mb": 8.0},
    "control": {"socket": "/run/gaitsync/ctl.sock", "mode": "0660", "allowed_uids": [],
                "group": "", "operator_group": ""},
    # sensor offsets (`gaitsync ctl tare` / `ctl zero`): the file lives in the unit's
    # StateDirectory; offsets beyond the limits are refused (gaitsync.calibration)
    "calibration": {"path": "/var/lib/gaitsync/calibration.toml", "load_offset_max_n": 50.0,
                    "angle_offset_max_deg": 10.0, "window_s": 1.0, "tare_settle_s": 0.5,
                    "tare_still_n": 2.0, "zero_still_deg": 0.5},
    # the live view over Foxglove's WebSocket protocol (gaitsync.live)
    "live": {"enabled": False, "host": "127.0.0.1", "port": 8765, "tick_hz": 100.0,
             "status_hz": 2.0, "queue": 4096, "client_backlog": 1024},
}

# Keys whose value may be any of these Python types (int accepted for floats).
_FLOAT_LIST = "float list"


def _kind(default: Any) -> str:
    if isinstance(default, bool):
        return "boolean"
    if isinstance(default, int):
        return "integer"
    if isinstance(default, float):
        return "number"
    if isinstance(default, str):
        return "string"
    if isinstance(default, list):
        return _FLOAT_LIST if not default or not isinstance(default[0], str) else "string list"
    if isinstance(default, dict):
        return "table"
    raise TypeError(default)


def _check_type(key: str, value: Any, kind: str) -> Any:
    def bad(expected: str) -> ConfigError:
        return ConfigError(f"{key}: expected {expected}, got {value!r}")
    if kind == "boolean":
        if not isinstance(value, bool):
            raise bad("true or false")
    elif kind == "integer":
        if isinstance(value, bool) or not isinstance(value, int):
            raise bad("an integer")
    elif kind == "number":
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise bad("a number")
        value = float(value)
        if not math.isfinite(value):
            raise ConfigError(f"{key} = {value}: must be finite")
    elif kind == "string":
        if not isinstance(value, str):
            raise bad("a string")
    elif kind == _FLOAT_LIST:
        if not isinstance(value, list) or any(
                isinstance(v, bool) or not isinstance(v, (int, float)) for v in value):
            raise bad("a list of numbers")
        value = [float(v) for v in value]
        if not all(math.isfinite(v) for v in value):
            raise ConfigError(f"{key}: every value must be finite")
    elif kind == "string list":
        if not isinstance(value, list) or any(not isinstance(v, str) for v in value):
            raise bad("a list of strings")
    elif kind == "table":
        if not isinstance(value, dict):
            raise bad("a table")
    return value


def _merge(prefix: str, given: dict[str, Any], defaults: dict[str, Any]) -> dict[str, Any]:
    """Defaults overlaid with the given table: unknown keys and wrong types refused."""
    out = copy.deepcopy(defaults)
    for key, value in given.items():
        full = f"{prefix}.{key}" if prefix else key
        if key not in defaults:
            known = ", ".join(defaults) or "(none)"
            raise ConfigError(f"{full}: unknown key (known: {known})")
        kind = _kind(defaults[key])
        value = _check_type(full, value, kind)
        if kind == "table" and defaults[key]:
            out[key] = _merge(full, value, defaults[key])
        else:
            out[key] = value
    return out


def _range(cfg: dict[str, Any], key: str, lo: float | None = None, hi: float | None = None,
           lo_open: bool = False, why: str = "") -> None:
    section, name = key.rsplit(".", 1)
    table = cfg
    for part in section.split("."):
        table = table[part]
    v = table[name]
    tail = f" ({why})" if why else ""
    if lo is not None and (v <= lo if lo_open else v < lo):
        raise ConfigError(f"{key} = {v}: must be {'>' if lo_open else '>='} {lo}{tail}")
    if hi is not None and v > hi:
        raise ConfigError(f"{key} = {v}: must be <= {hi}{tail}")


# -- the estimator section: gaitsync.params (sections ao, kernel, phase, kalman, gait) --
def joint_estimator(est: dict[str, Any], joint: str | None) -> dict[str, Any]:
    """The [estimator] tables of one joint: the common sections overlaid, key by key, by
    [estimator.JOINT] (e.g. ``[estimator.right.derivatives] source = "kalman"``), like
    [assist.JOINT]; ``joint=None``: the common tables alone."""
    out = {k: dict(v) if isinstance(v, dict) else v for k, v in est.items()
           if k not in JOINT_NAMES}
    over = est.get(joint) if joint else None
    if over is None:
        return out
    if not isinstance(over, dict):
        raise ConfigError(f"estimator.{joint}: expected a table, got {over!r}")
    for section, table in over.items():
        if not isinstance(table, dict):
            raise ConfigError(f"estimator.{joint}.{section}: expected a table, got {table!r}")
        base = out.get(section, {})
        if not isinstance(base, dict):
            raise ConfigError(f"estimator.{section}: expected a table, got {base!r}")
        out[section] = {**base, **table}
    return out


def gait_params(est: dict[str, Any], joint: str | None = None) -> Any:
    """``gs_gait_params_t *`` from the ``[estimator]`` table (gaitsync.params' schema)."""
    from gaitsync.params import EstimatorParams, ParamError
    table = joint_estimator(est, joint)
    try:
        return EstimatorParams.from_dict(table, where=f"estimator.{joint}" if joint and
                                         joint in est else "estimator").to_cdata()
    except ParamError as exc:
        raise ConfigError(str(exc)) from None


# -- bus budget ---------------------------------------------------------------------
def bus_load(cfg: dict[str, Any]) -> float:
    """Cyclic bus load as a fraction of the bit rate (gaitsync.bus.budget, from the DBC)."""
    from gaitsync.bus.budget import load_fraction
    return float(load_fraction(cfg))


# -- the whole file ----------------------------------------------------------------
@dataclass
class Config:
    """A validated config: ``data`` is the full tree with defaults filled in."""

    data: dict[str, Any]
    text: str
    path: str
    sha256: str

    def __getitem__(self, key: str) -> Any:
        return self.data[key]

    def joint_assist(self, joint: str) -> dict[str, Any]:
        """The assist keys of one joint: the common ones overlaid by [assist.JOINT]."""
        return self.data["assist"][joint]

    @property
    def tick_s(self) -> float:
        return 1.0 / self.data["loop"]["rate_hz"]


def _validate(cfg: dict[str, Any]) -> None:
    from gaitsync.bus.protocol import NodeIds, ProtocolError
    from gaitsync.bus.url import BusUrlError, parse_url
    try:
        scheme, _ = parse_url(cfg["bus"]["url"])
    except BusUrlError as exc:
        raise ConfigError(f"bus.url: {exc}") from None
    if scheme == "virtual":       # this file configures the daemon, whose bus is the C core's
        raise ConfigError(f"bus.url = {cfg['bus']['url']!r}: the C core cannot open "
                          f"python-can's virtual bus; use unix: or socketcan:")
    try:
        for role, value in cfg["nodes"].items():
            if isinstance(value, bool) or not isinstance(value, int):
                raise ConfigError(f"nodes.{role}: expected an integer node id, got {value!r}")
        NodeIds.from_mapping(cfg["nodes"])
    except ProtocolError as exc:
        raise ConfigError(f"nodes: {exc}") from None

    _range(cfg, "bus.bitrate", 10_000, 1_000_000)
    _range(cfg, "bus.insole_sync_divider", 1, 255)
    _range(cfg, "bus.heartbeat_ms", 1, 65535)
    _range(cfg, "bus.budget_limit", 0.0, 1.0, lo_open=True)
    _range(cfg, "loop.rate_hz", 10, 10000)
    _range(cfg, "loop.priority", 1, 99)
    _range(cfg, "loop.cpu", -1, 1023)
    _range(cfg, "loop.cpu_dma_latency_us", -1, 100_000)
    period_us = 1e6 / cfg["loop"]["rate_hz"]
    _range(cfg, "loop.phase_us", -1, math.ceil(period_us) - 1,
           why=f"below the tick period, {period_us:g} us at loop.rate_hz = {cfg['loop']['rate_hz']}")
    for key, most in (("ring_ticks", 8192), ("ring_frames", 65536)):   # GS_MAX_*_RING
        n = cfg["loop"][key]
        if n < 64 or n > most or n & (n - 1):
            raise ConfigError(f"loop.{key} = {n}: must be a power of two in 64..{most}")

    hw = cfg["hardware"]
    _range(cfg, "hardware.tau_max_nm", 0.0, lo_open=True)
    _range(cfg, "hardware.force_max_n", 0.0, LOAD_RANGE_N, lo_open=True,
           why="the load cell's range in the DBC")
    _range(cfg, "hardware.angle_min_deg", -ENC_RANGE_DEG, ENC_RANGE_DEG)
    _range(cfg, "hardware.angle_max_deg", -ENC_RANGE_DEG, ENC_RANGE_DEG)
    if hw["angle_max_deg"] <= hw["angle_min_deg"]:
        raise ConfigError(f"hardware.angle_max_deg = {hw['angle_max_deg']}: must be above "
                          f"hardware.angle_min_deg = {hw['angle_min_deg']}")

    a = cfg["assist"]
    if not a["joints"] or len(set(a["joints"])) != len(a["joints"]) or \
            any(j not in JOINT_NAMES for j in a["joints"]):
        raise ConfigError(f"assist.joints = {a['joints']}: expected a non-empty list of "
                          f"distinct names from {list(JOINT_NAMES)}")
    _range(cfg, "assist.level_max", 0.0, 1.0)
    _range(cfg, "assist.level", 0.0, a["level_max"], why="at most assist.level_max")
    _range(cfg, "assist.level_rate_per_s", 0.0, lo_open=True)
    _check_assist("assist", a, hw)
    common = {k: a[k] for k in _ASSIST_JOINT_KEYS}
    for joint in JOINT_NAMES:      # [assist.left] / [assist.right] overlay the common keys
        a[joint] = _merge(f"assist.{joint}", a[joint], common)
        _check_assist(f"assist.{joint}", a[joint], hw)

    s = cfg["supervisor"]
    _range(cfg, "supervisor.ramp_s", 0.0, 60.0, lo_open=True, why="a ramp needs time to be smooth")
    _range(cfg, "supervisor.fade_s", 0.0, 60.0, lo_open=True, why="a fade needs time to be smooth")
    hb_min = 1.5 * cfg["bus"]["heartbeat_ms"]
    if s["hb_timeout_ms"] < hb_min:
        raise ConfigError(
            f"supervisor.hb_timeout_ms = {s['hb_timeout_ms']}: must be at least 1.5 x "
            f"bus.heartbeat_ms = {cfg['bus']['heartbeat_ms']} (the producer period), i.e. "
            f">= {hb_min:g}, or a healthy node would be declared lost")
    for key in ("stale_ticks", "invalid_ticks", "range_ticks", "rate_ticks", "overrun_ticks"):
        _range(cfg, f"supervisor.{key}", 1, 100000)
    for key in ("hb_boot_ms", "stuck_ms", "est_ms", "stop_ms", "force_ms", "converge_ms"):
        _range(cfg, f"supervisor.{key}", 1, 3_600_000)
    # EST_TRACK's window: at least one tick in each of its 8 blocks (GS_SUP_TRACK_BLOCKS)
    _range(cfg, "supervisor.track_window_ms", 8 * 1000.0 / cfg["loop"]["rate_hz"], 60_000,
           why="8 blocks of at least one tick each")
    _range(cfg, "supervisor.track_ratio", 0.0, lo_open=True)
    _range(cfg, "supervisor.rate_max_deg_s", 0.0, lo_open=True)
    _range(cfg, "supervisor.force_err_n", 0.0, lo_open=True)
    _range(cfg, "supervisor.omega_min_rad_s", 0.0)
    if s["omega_max_rad_s"] <= s["omega_min_rad_s"]:
        raise ConfigError(f"supervisor.omega_max_rad_s = {s['omega_max_rad_s']}: must be "
                          f"above supervisor.omega_min_rad_s = {s['omega_min_rad_s']}")
    _range(cfg, "supervisor.amp_min_deg", 0.0)
    _range(cfg, "supervisor.stop_range_deg", 0.0, lo_open=True)

    lg = cfg["logging"]
    _range(cfg, "logging.chunk_ms", 1, 100, why="a SIGKILL may lose at most 100 ms")
    _range(cfg, "logging.rotate_mb", 0)
    _range(cfg, "logging.rotate_minutes", 0)
    _range(cfg, "logging.backlog_mb", 0.1, 1024.0,
           why="log data held in locked memory while the disk does not take it")
    if lg["compression"] not in ("zstd", "lz4", "none"):
        raise ConfigError(f"logging.compression = {lg['compression']!r}: expected zstd, lz4 or none")
    if not lg["file"] or "/" in lg["file"]:
        raise ConfigError(f"logging.file = {lg['file']!r}: expected a file name (no '/')")

    c = cfg["control"]
    try:
        mode = int(c["mode"], 8)
    except ValueError:
        raise ConfigError(f"control.mode = {c['mode']!r}: expected an octal string such as "
                          f"\"0660\"") from None
    if mode & 0o007:
        raise ConfigError(f"control.mode = {c['mode']!r}: others must have no access "
                          f"(anyone could stop or drive the orthosis)")
    if not isinstance(c["allowed_uids"], list) or any(
            isinstance(u, bool) or not isinstance(u, (int, float)) or u != int(u) or u < 0
            for u in c["allowed_uids"]):
        raise ConfigError(f"control.allowed_uids = {c['allowed_uids']!r}: expected a list of uids")
    c["allowed_uids"] = [int(u) for u in c["allowed_uids"]]
    from gaitsync.ctl import CtlError, resolve_group
    for key in ("group", "operator_group"):
        try:
            resolve_group(c[key], f"control.{key}")
        except CtlError as exc:
            raise ConfigError(str(exc)) from None

    _validate_trial(cfg)

    load = bus_load(cfg)
    if load > cfg["bus"]["budget_limit"]:
        raise ConfigError(
            f"bus.insole_sync_divider = {cfg['bus']['insole_sync_divider']}: bus load "
            f"{100 * load:.1f} % exceeds bus.budget_limit = {100 * cfg['bus']['budget_limit']:.0f} % "
            f"(loop.rate_hz = {cfg['loop']['rate_hz']}, bus.bitrate = {cfg['bus']['bitrate']}; "
            f"see config/BUS_BUDGET.md)")


def _validate_trial(cfg: dict[str, Any]) -> None:
    """[calibration] and [live]."""
    import ipaddress
    c = cfg["calibration"]
    if not c["path"].strip():
        raise ConfigError("calibration.path = '': expected a path (in the unit's StateDirectory)")
    _range(cfg, "calibration.load_offset_max_n", 0.0, LOAD_RANGE_N, lo_open=True,
           why="the load cell's range in the DBC")
    _range(cfg, "calibration.angle_offset_max_deg", 0.0, 30.0, lo_open=True,
           why="a larger offset is a sensor that slipped: re-mount it")
    _range(cfg, "calibration.window_s", 0.1, 10.0)
    _range(cfg, "calibration.tare_settle_s", 0.0, 10.0)
    _range(cfg, "calibration.tare_still_n", 0.0, lo_open=True)
    _range(cfg, "calibration.zero_still_deg", 0.0, lo_open=True)
    lv = cfg["live"]
    if lv["host"] != "localhost":
        try:
            ipaddress.ip_address(lv["host"])
        except ValueError:
            raise ConfigError(f"live.host = {lv['host']!r}: expected an IP address or "
                              f"\"localhost\"") from None
    _range(cfg, "live.port", 0, 65535, why="0: any free port, printed at start")
    _range(cfg, "live.tick_hz", 0.0, float(cfg["loop"]["rate_hz"]), lo_open=True,
           why="at most loop.rate_hz: the ticks are decimated")
    _range(cfg, "live.status_hz", 0.1, 10.0)
    _range(cfg, "live.queue", 16, 1_000_000)
    _range(cfg, "live.client_backlog", 16, 1_000_000)


def _check_assist(scope: str, t: dict[str, Any], hw: dict[str, Any]) -> None:
    if t["mode"] not in ASSIST_MODES:
        raise ConfigError(f"{scope}.mode = {t['mode']!r}: expected one of {', '.join(ASSIST_MODES)}")
    if t["tau_max_nm"] > hw["tau_max_nm"]:
        raise ConfigError(f"{scope}.tau_max_nm = {t['tau_max_nm']:g}: above "
                          f"hardware.tau_max_nm = {hw['tau_max_nm']:g}")
    if t["force_max_n"] > hw["force_max_n"]:
        raise ConfigError(f"{scope}.force_max_n = {t['force_max_n']:g}: above "
                          f"hardware.force_max_n = {hw['force_max_n']:g}")
    if t["mv_max"] > VALVE_MV_MAX or t["mv_min"] < 0:
        key = "mv_max" if t["mv_max"] > VALVE_MV_MAX else "mv_min"
        raise ConfigError(f"{scope}.{key} = {t[key]:g}: outside the valve's 0..10000 mV")
    if not t["mv_min"] <= t["mv_closed"] <= t["mv_max"]:
        raise ConfigError(f"{scope}.mv_closed = {t['mv_closed']:g}: must lie in "
                          f"[mv_min, mv_max] = [{t['mv_min']:g}, {t['mv_max']:g}]")
    if t["pull_sign"] not in (1.0, -1.0):
        raise ConfigError(f"{scope}.pull_sign = {t['pull_sign']:g}: expected 1 or -1")
    for key in ("tau_slew_nm_s", "lever_m", "mv_slew_per_s", "stand_fade_s"):
        if not t[key] > 0:
            raise ConfigError(f"{scope}.{key} = {t[key]:g}: must be > 0")
    for key in ("pretension_n", "kp_mv_n", "ki_mv_n_s", "weight_kg", "tau_max_nm"):
        if t[key] < 0:
            raise ConfigError(f"{scope}.{key} = {t[key]:g}: must be >= 0")
    if t["pretension_n"] >= t["force_max_n"]:
        raise ConfigError(f"{scope}.pretension_n = {t['pretension_n']:g}: must be below "
                          f"force_max_n = {t['force_max_n']:g}")
    if not 0.0 <= t["predict_s"] <= 1.0:
        raise ConfigError(f"{scope}.predict_s = {t['predict_s']:g}: must lie in [0, 1] s "
                          f"(a prediction over more than a stride is no longer a prediction)")
    if not 0.0 <= t["walk_amp_zero_deg"] < t["walk_amp_full_deg"]:
        raise ConfigError(f"{scope}.walk_amp_full_deg = {t['walk_amp_full_deg']:g}: must be "
                          f"above walk_amp_zero_deg = {t['walk_amp_zero_deg']:g} >= 0")
    if abs(t["shift_rad"]) > 2 * math.pi:
        raise ConfigError(f"{scope}.shift_rad = {t['shift_rad']:g}: must lie within one "
                          f"stride, [-2pi, 2pi]")
    n = len(t["profile_nm"])
    for key in ("profile_nm", "k_nm_rad", "b_nm_s_rad", "shift_table_rad"):
        if not 2 <= len(t[key]) <= 64:
            raise ConfigError(f"{scope}.{key}: needs 2..64 values, got {len(t[key])}")
        if len(t[key]) != n:
            raise ConfigError(f"{scope}.{key}: {len(t[key])} values, profile_nm has {n} "
                              f"(one phase grid for all tables)")
    peak = max(abs(v) for v in t["profile_nm"])
    if t["mode"] == "phase_profile" and peak > hw["tau_max_nm"]:
        raise ConfigError(f"{scope}.profile_nm: peak {peak:g} N m above "
                          f"hardware.tau_max_nm = {hw['tau_max_nm']:g}")


def loads(text: str, path: str = "<string>") -> Config:
    """Parse and validate TOML text."""
    try:
        given = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: not valid TOML: {exc}") from None
    est = given.pop("estimator", {})          # checked field by field against gs_gait_params_t
    est = _check_type("estimator", est, "table")
    emulator = given.pop("emulator", None)    # the emulated orthosis' table (gaitsync emulate)
    if emulator is not None:
        _check_emulator(given, emulator)
    cfg = _merge("", given, DEFAULTS)
    cfg["estimator"] = est
    _validate(cfg)
    conf = Config(cfg, text, path, hashlib.sha256(text.encode()).hexdigest())
    _check_in_c(conf)
    return conf


def _check_emulator(given: dict[str, Any], emulator: Any) -> None:
    """``[emulator]`` belongs to ``gaitsync emulate``, which may share this file: it is
    validated by the emulator's own schema, so a typo there is still an error."""
    try:
        from gaitsync.devices.config import ConfigError as EmuError
        from gaitsync.devices.config import validate_config
    except ImportError:
        return
    try:
        validate_config({"nodes": given.get("nodes", {}), "bus": given.get("bus", {}),
                         "emulator": emulator})
    except EmuError as exc:
        raise ConfigError(str(exc)) from None


def load(path: str | pathlib.Path) -> Config:
    """Read and validate a config file. Its text is the file's bytes decoded as UTF-8
    (TOML's encoding) with the line ends as they are, so that ``sha256`` is the file's
    own (``sha256sum FILE``; a text-mode read would turn CRLF into LF first)."""
    p = pathlib.Path(path)
    try:
        text = p.read_bytes().decode("utf-8")
    except OSError as exc:
        raise ConfigError(f"{p}: cannot read: {exc.strerror or exc}") from None
    except UnicodeDecodeError as exc:
        raise ConfigError(f"{p}: not UTF-8 (TOML files are): byte {exc.start}") from None
    return loads(text, str(p))


# -- C parameter structs --------------------------------------------------------------
def sup_params(conf: Config) -> Any:
    """``gs_sup_params_t *`` from the config."""
    from gaitsync._ffi import ffi
    s, hz = conf["supervisor"], conf["loop"]["rate_hz"]
    ms = hz / 1000.0
    deg = math.pi / 180.0
    p = ffi.new("gs_sup_params_t *")
    p.tick_s = 1.0 / hz
    p.ramp_s, p.fade_s = s["ramp_s"], s["fade_s"]
    p.level_max = conf["assist"]["level_max"]
    p.level_rate_per_s = conf["assist"]["level_rate_per_s"]
    p.n_joints = len(conf["assist"]["joints"])
    p.n_nodes = 7                      # enc L/R, load L/R, valve L/R, insole (GS_NODE_* - 1)
    p.valve_node_mask = 0b0110000
    p.hb_timeout_ticks = max(1, round(s["hb_timeout_ms"] * ms))
    p.hb_boot_ticks = max(0, round(s["hb_boot_ms"] * ms))
    p.insole_used = 1
    p.insole_period_ticks = conf["bus"]["insole_sync_divider"]
    p.stale_ticks, p.invalid_ticks = s["stale_ticks"], s["invalid_ticks"]
    p.range_ticks, p.rate_ticks = s["range_ticks"], s["rate_ticks"]
    p.stuck_ticks = max(2, round(s["stuck_ms"] * ms))
    p.est_ticks = max(1, round(s["est_ms"] * ms))
    p.stop_ticks = max(1, round(s["stop_ms"] * ms))
    p.force_ticks = max(1, round(s["force_ms"] * ms))
    p.overrun_ticks = s["overrun_ticks"]
    p.converge_ticks = max(1, round(s["converge_ms"] * ms))
    hw = conf["hardware"]
    p.angle_min_rad, p.angle_max_rad = hw["angle_min_deg"] * deg, hw["angle_max_deg"] * deg
    p.rate_max_rad_s = s["rate_max_deg_s"] * deg
    p.force_max_n = hw["force_max_n"]
    p.force_err_n = s["force_err_n"]
    p.omega_min_rad_s, p.omega_max_rad_s = s["omega_min_rad_s"], s["omega_max_rad_s"]
    p.amp_min_rad = s["amp_min_deg"] * deg
    p.stop_range_rad = s["stop_range_deg"] * deg
    p.track_window_ticks = max(8, round(s["track_window_ms"] * ms))
    p.track_ratio = s["track_ratio"]
    p.resume_after_stop = int(s["resume_after_stop"])
    return p


def assist_params(conf: Config, joint: str) -> Any:
    """``gs_assist_params_t *`` of one joint."""
    from gaitsync._ffi import ffi
    t = conf.joint_assist(joint)
    p = ffi.new("gs_assist_params_t *")
    p.mode = ASSIST_MODES[t["mode"]]
    p.table_n = len(t["profile_nm"])
    tables = ("profile_nm", "k_nm_rad", "b_nm_s_rad", "shift_table_rad")
    for key in tables:
        getattr(p, key)[0:len(t[key])] = t[key]
    for key, value in t.items():
        if key.endswith("_deg"):
            setattr(p, key[:-4] + "_rad", math.radians(value))
        elif key != "mode" and key not in tables:
            setattr(p, key, value)
    return p


def _check_in_c(conf: Config) -> None:
    """Run the C objects' init checks on the parameters the config produces."""
    from gaitsync._ffi import ERROR_NAMES, ffi, lib
    g = ffi.new("gs_gait_t *")
    for joint in [None, *conf["assist"]["joints"]]:
        rc = lib.gs_gait_init(g, gait_params(conf["estimator"], joint))
        if rc != lib.GS_OK:
            raise ConfigError(f"estimator{'.' + joint if joint else ''}: parameters refused by "
                              f"gs_gait_init ({ERROR_NAMES.get(rc, rc)})")
    s = ffi.new("gs_supervisor_t *")
    rc = lib.gs_supervisor_init(s, sup_params(conf))
    if rc != lib.GS_OK:
        raise ConfigError(f"supervisor: parameters refused by gs_supervisor_init ({ERROR_NAMES.get(rc, rc)})")
    for joint in conf["assist"]["joints"]:
        a = ffi.new("gs_assist_t *")
        rc = lib.gs_assist_init(a, assist_params(conf, joint))
        if rc != lib.GS_OK:
            raise ConfigError(f"assist.{joint}: parameters refused by gs_assist_init ({ERROR_NAMES.get(rc, rc)})")


# -- CLI: gaitsync config check FILE -----------------------------------------------------
def register(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "config", help="check a daemon config file",
        description="Validate a gaitsync TOML config before anything moves.",
        epilog="example: gaitsync config check config/gaitsync.toml")
    sub = p.add_subparsers(dest="config_cmd", metavar="ACTION", required=True)
    c = sub.add_parser("check", help="validate FILE; exit 0 if good, 2 with one error line")
    c.add_argument("file", metavar="FILE")
    c.set_defaults(func=run)


def run(args: Any) -> int:
    from gaitsync.cli import CliError
    try:
        conf = load(args.file)
    except ConfigError as exc:
        raise CliError(str(exc)) from None
    a, lp = conf["assist"], conf["loop"]
    print(f"{conf.path}: OK (sha256 {conf.sha256[:16]})")
    rows = [("bus", conf["bus"]["url"]),
            ("loop", f"{lp['rate_hz']} Hz, SCHED_FIFO priority {lp['priority']}"
                     + (f", RT thread on CPU {lp['cpu']}" if lp["cpu"] >= 0 else "")
                     + (f", CPU latency target {lp['cpu_dma_latency_us']} us"
                        if lp["cpu_dma_latency_us"] >= 0 else "")),
            ("bus load", f"{100 * bus_load(conf.data):.1f} % (limit "
                         f"{100 * conf['bus']['budget_limit']:.0f} %)"),
            ("joints", ", ".join(f"{j}: {conf.joint_assist(j)['mode']}" for j in a["joints"])),
            ("level", f"{a['level']} (max {a['level_max']})"),
            ("fade / ramp", f"{conf['supervisor']['fade_s']} s / {conf['supervisor']['ramp_s']} s"),
            ("log", str(pathlib.Path(conf['logging']['dir']) / conf['logging']['file'])),
            ("control", f"{conf['control']['socket']} mode {conf['control']['mode']}"
                        + (f", group {conf['control']['group']}" if conf['control']['group'] else "")
                        + (f", operators {conf['control']['operator_group']}"
                           if conf['control']['operator_group'] else "")),
            ("calibration", conf["calibration"]["path"]),
            ("live view", (f"ws://{conf['live']['host']}:{conf['live']['port']}, /tick at "
                           f"{conf['live']['tick_hz']:g} Hz") if conf["live"]["enabled"] else "off")]
    for k, v in rows:
        print(f"  {k:<12} {v}")
    return 0
