"""Synthetic daemon logs and truth logs through the real log contract, for tests and benches.

``write_synthetic(out_dir, seconds=...)`` walks a person through a speed profile with
the emulator's wearer curves (``gaitsync.devices.wearer.fourier_eval``: Winter's hip
angle, speed-dependent cadence ``stride_frequency``, range of motion and stance
fraction), quantises the hip angle like the encoder (0.01 deg, the DBC's scale), runs the
C estimator (``gs_gait_run``, the daemon's parameters from the config text) with the
daemon's one-tick pipeline (tick k feeds the sample answered to SYNC k-1) and writes:

- ``run.mcap``: a daemon log with the channels, schemas and metadata of
  ``gaitsync.logschema`` (``register_channels``; ``/tick`` records in the gs_tick_t
  layout, ``/supervisor/events``, ``/can/tx`` SYNC and ``/can/rx`` encoder TPDOs with
  the DBC's scale);
- ``truth.mcap``: the emulator's truth records (``/truth/tick``: hip angles and
  derivatives, true phase, speed, GRF) for the same walk (emulator tick n = the n-th SYNC).

``frames=False`` leaves the frame channels empty. This is a stand-in for ``gaitsync demo``
runs, built only from the project's own parts; the tools tests prefer real demo runs.
"""
from __future__ import annotations

import hashlib
import math
import pathlib
import time
from typing import Any

import numpy as np

__all__ = ["walk", "write_synthetic", "SPEED_CHANGES"]

# (t_s, v_mps): 0.67 -> 0.94 -> 1.22 -> 0.94 m/s with ramps (Yan 2017's speeds, shortened)
SPEED_CHANGES = [(0.0, 0.94), (12.0, 0.94), (16.0, 1.22), (28.0, 1.22), (32.0, 0.67),
                 (44.0, 0.67), (48.0, 0.94)]

DEG = math.pi / 180.0


def walk(seconds: float, tick_hz: float = 1000.0, profile: list[tuple[float, float]] | None = None,
         seed: int = 0, stride_cv: float = 0.02) -> dict[str, np.ndarray]:
    """Hip angles (rad) + velocity + acceleration, true phase (0 at heel strike), GRF,
    speed, per emulator tick, both legs (``_l``, ``_r``)."""
    from gaitsync.devices.wearer import ROM_GAIN, WINTER_FOURIER, fourier_eval
    rng = np.random.default_rng(seed)
    n = int(round(seconds * tick_hz))
    dt = 1.0 / tick_hz
    t = np.arange(n) * dt
    prof = profile or SPEED_CHANGES
    v = np.interp(t, [p[0] for p in prof], [p[1] for p in prof])
    f = 0.90 * (np.maximum(v, 0.3) / 1.2) ** 0.45
    # stride-to-stride variability: a smooth random period factor (knots 1 s apart)
    knots = np.arange(0.0, seconds + 2.0, 1.0)
    fac = 1.0 + stride_cv * rng.standard_normal(len(knots))
    f = f / np.interp(t, knots, fac)
    p = np.cumsum(f) * dt
    pd = f
    pdd = np.gradient(f, dt)
    out: dict[str, np.ndarray] = {"t_s": t, "speed_mps": v, "freq_hz": f}
    a0 = WINTER_FOURIER["hip"][0]
    kv = 1.0 + ROM_GAIN["hip"] * (v - 1.2)
    s = 0.655 - 0.045 * np.maximum(v, 0.3)
    for leg, name in ((0, "l"), (1, "r")):
        u = np.mod(p + 0.5 * leg, 1.0)
        d0 = fourier_eval("hip", u) - a0
        d1 = fourier_eval("hip", u, 1)
        d2 = fourier_eval("hip", u, 2)
        out[f"hip_{name}_rad"] = (a0 + kv * d0) * DEG
        out[f"hip_{name}_rad_s"] = kv * d1 * pd * DEG
        out[f"hip_{name}_rad_s2"] = kv * (d2 * pd * pd + d1 * pdd) * DEG
        out[f"phase_{name}_rad"] = 2 * math.pi * u
        x = np.clip(u / s, 0.0, 1.0)
        grf = np.where(u < s, 700.0 * (1.1 * np.sin(np.pi * x) + 0.3 * np.sin(3 * np.pi * x)),
                       0.0)
        out[f"grf_{name}_n"] = grf
        out[f"stride_{name}"] = np.floor(p + 0.5 * leg)
    return out


_STATE = {"waiting": 0, "learning": 1, "ramp_in": 2, "assist": 3}


def _frames(ticks: np.ndarray, db: Any) -> tuple[np.ndarray, np.ndarray]:
    """The SYNC sent and the two encoder TPDOs received in each tick, as /can/tx and
    /can/rx records (encoder payloads through the DBC's scale: 0.01 deg, int16 LE)."""
    from gaitsync import logschema as ls
    fdt = ls.frame_dtype()
    n = len(ticks)
    ts = ticks["t_wake_ns"].astype(np.uint64)
    sync = np.zeros(n, fdt)
    sync["t_ns"], sync["tick"], sync["can_id"] = ts + 5000, ticks["tick"], 0x80
    sync["dir"], sync["len"] = 1, 1
    sync["data"][:, 0] = ticks["sync_counter"]
    rx = np.zeros(2 * n, fdt)
    for j, mid in enumerate((0x191, 0x192)):
        scale = db.get_message_by_frame_id(mid).signals[0].scale
        m = ticks[ls_field(j, "meas_angle_rad")]
        raw = np.round(np.nan_to_num(m) / DEG / scale).astype("<i2")
        part = rx[j::2]
        part["t_ns"], part["tick"], part["can_id"] = ts - 300_000, ticks["tick"], mid
        part["len"] = 2
        part["data"][:, :2] = raw.view(np.uint8).reshape(n, 2)
    keep = np.repeat(np.isfinite(ticks[ls_field(0, "meas_angle_rad")]), 2)
    return sync, rx[keep]


def write_synthetic(out_dir: str | pathlib.Path, seconds: float = 30.0, *, seed: int = 0,
                    profile: list[tuple[float, float]] | None = None, frames: bool = True, truth: bool = True, truth_every: int = 2,
                    config_text: str | None = None, name: str = "run.mcap",
                    tick_hz: float = 1000.0, chunk_ticks: int = 0,
                    compression: str = "zstd") -> dict[str, pathlib.Path]:
    """Write a daemon log (and truth log) of a synthetic walk; returns their paths.
    ``chunk_ticks``: close the chunks every that many ticks, like the daemon (50 at
    its default 50 ms and 1 kHz); 0: 1 MiB chunks."""
    import cantools

    from gaitsync import logschema as ls
    from gaitsync.mcaplog import McapLog
    from gaitsync.tools.estim import params_from_table, run_joint
    import tomllib

    root = pathlib.Path(__file__).resolve().parent.parent
    out_dir = pathlib.Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    if config_text is None:
        config_text = (root / "config" / "gaitsync.toml").read_text()
    est_table = tomllib.loads(config_text).get("estimator", {})
    params = params_from_table(est_table)
    rng = np.random.default_rng(seed + 1)
    w = walk(seconds + 0.002, tick_hz, profile, seed)
    n = len(w["t_s"]) - 1
    dt = 1.0 / tick_hz
    layout = ls.tick_layout()
    dtype = ls.tick_dtype(layout)
    ticks = np.zeros(n, dtype=dtype)
    k = np.arange(n)
    t0 = 1_000_000_000_000
    lat = rng.integers(20_000, 90_000, n)
    ticks["tick"] = k
    ticks["t_sched_ns"] = t0 + k * int(round(dt * 1e9))
    ticks["t_wake_ns"] = ticks["t_sched_ns"] + lat
    ticks["latency_ns"] = lat
    ticks["compute_ns"] = rng.integers(8_000, 40_000, n)
    ticks["dt_s"] = dt
    ticks["sync_counter"] = (k % 240) + 1
    ticks["rx_count"] = 7
    ticks["tx_count"] = 3
    ticks["n_joints"] = 2
    ticks["level"] = 0.3
    ticks["assist_requested"] = 1
    ticks["missing_mask"][0] = 0x7F
    conv_any = np.zeros(n, dtype=bool)
    for j, leg in enumerate(("l", "r")):
        # daemon tick k uses the answer to SYNC k-1: emulator sample k-1 (none at k = 0)
        q = np.round(w[f"hip_{leg}_rad"][:n] / DEG / 0.01) * 0.01 * DEG
        meas = np.concatenate([[np.nan], q[:-1]])
        grf = np.concatenate([[np.nan], np.round(w[f"grf_{leg}_n"][:n - 1])])
        res = run_joint(params, meas, grf, dt,
                        ("theta_hat", "dtheta", "ddtheta", "omega", "phase", "alpha1",
                         "converged", "q_ref", "dq_ref", "kernel_weight"))
        f = lambda name: ls_field(j, name)  # noqa: E731
        ticks[f("meas_angle_rad")] = meas
        ticks[f("force_n")] = 5.0
        ticks[f("grf_n")] = grf
        ticks[f("fed_angle_rad")] = meas
        ticks[f("fed_dt_s")] = dt
        ticks[f("fed_ev")] = grf
        ticks[f("contact")] = np.where(np.isnan(grf), -1, (grf > 30).astype(int))
        ticks[f("converged")] = res["converged"]
        ticks[f("theta_hat_rad")] = res["theta_hat"]
        ticks[f("dtheta_hat_rad_s")] = res["dtheta"]
        ticks[f("ddtheta_hat_rad_s2")] = res["ddtheta"]
        ticks[f("omega_rad_s")] = res["omega"]
        ticks[f("phase_rad")] = res["phase"]
        ticks[f("amplitude_rad")] = res["alpha1"]
        ticks[f("kernel_weight")] = res["kernel_weight"]
        ticks[f("q_ref_rad")] = res["q_ref"]
        ticks[f("dq_ref_rad_s")] = res["dq_ref"]
        conv_any |= res["converged"].astype(bool)
    # supervisor: waiting 0.1 s, learning until both joints converged, 2 s ramp-in, assist
    state = np.full(n, _STATE["learning"], dtype=np.int32)
    state[: int(0.1 * tick_hz)] = _STATE["waiting"]
    both = ticks[ls_field(0, "converged")].astype(bool) & ticks[ls_field(1, "converged")].astype(bool)
    idx = np.flatnonzero(both[int(0.1 * tick_hz):])
    scale = np.zeros(n)
    if len(idx):
        c0 = int(0.1 * tick_hz) + int(idx[0])
        r1 = min(n, c0 + int(2.0 * tick_hz))
        state[c0:r1] = _STATE["ramp_in"]
        state[r1:] = _STATE["assist"]
        x = (k[c0:r1] - c0) / max(r1 - c0, 1)
        scale[c0:r1] = 0.5 - 0.5 * np.cos(np.pi * x)
        scale[r1:] = 1.0
    ticks["state"] = state
    ticks["scale"] = scale
    for j in range(2):
        ph = ticks[ls_field(j, "phase_rad")]
        tau = np.clip(20.0 * np.sin(ph), 0.0, None)
        ticks[ls_field(j, "tau_raw_nm")] = tau
        ticks[ls_field(j, "tau_cmd_nm")] = tau * 0.3 * scale
        ticks[ls_field(j, "force_cmd_n")] = tau * 0.3 * scale / 0.1 + 5.0
        ticks[ls_field(j, "valve_mv")] = 5000.0 + 2.0 * ticks[ls_field(j, "force_cmd_n")]
        ticks[ls_field(j, "valve_mode")] = np.where(state >= _STATE["ramp_in"], 2, 1)

    config_sha = hashlib.sha256(config_text.encode()).hexdigest()
    meta = {
        "config": {"toml": config_text, "sha256": config_sha, "path": "config/gaitsync.toml"},
        "gaitsync": {"version": "0.1.0", "tick_hz": str(int(tick_hz)), "joints": "left,right"},
        "tick_layout": layout,
        "clock": {"monotonic_ns": str(t0), "realtime_ns": str(time.time_ns())},
        "names": {"states": ",".join(ls.STATE_NAMES), "faults": ",".join(ls.FAULT_NAMES)},
    }
    paths: dict[str, pathlib.Path] = {}
    log_path = out_dir / name
    db = cantools.database.load_file(str(root / "config" / "orthosis.dbc")) if frames else None
    with McapLog(log_path, metadata=meta, chunk_ms=1e6, compression=compression) as log:
        ch = ls.register_channels(log)
        # state changes
        changes = np.flatnonzero(np.diff(state)) + 1
        prev = int(state[0])
        for i in changes:
            log.write(ch[ls.TOPIC_EVENTS], int(ticks["t_sched_ns"][i]), {
                "tick": int(i), "t_ns": int(ticks["t_wake_ns"][i]), "kind": "state",
                "from_state": ls.STATE_NAMES[prev], "to_state": ls.STATE_NAMES[int(state[i])],
                "joint": -1, "fault": "", "reaction": "none", "value": float(scale[i])})
            prev = int(state[i])
        step = chunk_ticks or 50_000
        for a in range(0, n, step):
            b = min(a + step, n)
            part = ticks[a:b]
            log.write_records(ch[ls.TOPIC_TICK], part["t_sched_ns"], part)
            if frames:
                sync, rx = _frames(part, db)
                log.write_records(ch[ls.TOPIC_CAN_TX], sync["t_ns"], sync)
                log.write_records(ch[ls.TOPIC_CAN_RX], rx["t_ns"], rx)
            if chunk_ticks:
                log.flush()         # close the chunks like the daemon does every chunk_ms
    paths["log"] = log_path
    if truth:
        tpath = out_dir / "truth.mcap"
        schema = {"type": "object"}
        with McapLog(tpath, metadata={"emulator": {"seed": str(seed), "tick_s": str(dt),
                                                   "scenario": "synthetic"}},
                     chunk_ms=1e6) as tl:
            ct = tl.channel("/truth/tick", "gaitsync.TruthTick", schema)
            for i in range(0, n, truth_every):
                rec = {"t_s": i * dt, "tick": i, "sync": int(i % 240) + 1}
                for leg in ("l", "r"):
                    for suf in ("rad", "rad_s", "rad_s2"):
                        rec[f"hip_{leg}_{suf}"] = float(w[f"hip_{leg}_{suf}"][i])
                    rec[f"phase_{leg}_rad"] = float(w[f"phase_{leg}_rad"][i])
                    rec[f"stride_{leg}"] = int(w[f"stride_{leg}"][i])
                    rec[f"grf_{leg}_n"] = float(w[f"grf_{leg}_n"][i])
                rec.update({"freq_hz": float(w["freq_hz"][i]),
                            "speed_mps": float(w["speed_mps"][i]), "walking": True})
                tl.write(ct, t0 + i * 1_000_000, rec)
        paths["truth"] = tpath
    return paths


def ls_field(j: int, name: str) -> str:
    return f"joints.{j}.{name}"
