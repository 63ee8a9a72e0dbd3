"""Replay a daemon log's estimator inputs through the same C estimator.

The daemon logs, per joint and tick, the three arguments of ``gs_gait_step``
(``fed_angle_rad``, ``fed_ev``, ``fed_dt_s``) and the estimator's outputs. Replaying the
inputs from a fresh ``gs_gait_init`` with the logged parameters (the config metadata's
``[estimator]`` table, and the gains changed while running, ``/daemon/params``, at the
ticks they took effect) must give the same outputs bit for bit: ``check`` compares the
64-bit patterns of every field in ``CHECKED`` and names the first differing tick and field.

With other parameters (``--params P.toml``), ``replay_log`` writes a new log: the same
tick records with the estimator fields replaced (the CAN frames, supervisor events and
daemon log lines are copied; the config metadata gets the new ``[estimator]`` table and
a ``replay`` record naming the source), and the CLI prints the metric change. Nothing is ever written over an input file.
"""
from __future__ import annotations

import json
import pathlib
from typing import Any

import numpy as np

from gaitsync import logschema as ls

__all__ = ["CHECKED", "replay_outputs", "check", "replay_log", "Mismatch"]

# logged tick field -> gs_gait_out_t field
CHECKED = {
    "theta_hat_rad": "theta_hat",
    "dtheta_hat_rad_s": "dtheta",
    "ddtheta_hat_rad_s2": "ddtheta",
    "omega_rad_s": "omega",
    "phase_rad": "phase",
    "amplitude_rad": "alpha1",
    "converged": "converged",
    "kernel_weight": "kernel_weight",
}


class Mismatch(dict):
    """First difference found by ``check``: tick, index, joint, field, logged, replayed."""


def replay_outputs(dlog: Any, params: Any, fields=tuple(CHECKED.values())) -> list[dict]:
    from gaitsync.tools.estim import run_joints
    inputs = [(dlog.joint(j, "fed_angle_rad"), dlog.joint(j, "fed_ev"), dlog.joint(j, "fed_dt_s"))
              for j in range(dlog.n_joints)]
    return run_joints(params, inputs, fields,
                      [dlog.estimator_changes(j) for j in range(dlog.n_joints)])


def _bits(a: np.ndarray) -> np.ndarray:
    """The 64-bit patterns of a float64 array (a view, no copy), other kinds as int64."""
    if a.dtype == np.float64:
        return a.view(np.uint64)
    if a.dtype.kind == "f":
        return a.astype(np.float64).view(np.uint64)
    return a.astype(np.int64)


def _check_joint(dlog: Any, params: Any, j: int) -> dict[str, tuple[int, int, float]]:
    """Replay joint j chunk by chunk and compare each chunk while it is in cache:
    {logged field: (first differing index, number of differing ticks, replayed value)}
    for the fields that differ."""
    from gaitsync.tools.estim import joint_param, run_chunks
    logged = {name: dlog.joint(j, name) for name in CHECKED}
    found: dict[str, tuple[int, int, float]] = {}
    for a, b, out in run_chunks(joint_param(params, j), dlog.joint(j, "fed_angle_rad"),
                                dlog.joint(j, "fed_ev"), dlog.joint(j, "fed_dt_s"),
                                changes=dlog.estimator_changes(j)):
        for name, out_name in CHECKED.items():
            got = out[out_name]
            diff = _bits(logged[name][a:b]) != _bits(got)
            if diff.any():
                idx = np.flatnonzero(diff)
                first, count, value = found.get(name, (a + int(idx[0]), 0,
                                                       float(got[idx[0]])))
                found[name] = (first, count + len(idx), value)
    return found


def check(dlog: Any, params: Any = None) -> tuple[Mismatch | None, int]:
    """Replay every joint (one thread each: the C estimator and NumPy's compares
    release the GIL) and compare with the logged outputs bit for bit; (first
    mismatch or None, ticks compared)."""
    from concurrent.futures import ThreadPoolExecutor
    if params is None:
        params = dlog.joint_params()
    with ThreadPoolExecutor(max_workers=max(1, dlog.n_joints)) as pool:
        per_joint = list(pool.map(lambda j: _check_joint(dlog, params, j),
                                  range(dlog.n_joints)))
    first: Mismatch | None = None
    for j, found in enumerate(per_joint):
        for name in CHECKED:               # field order breaks ties at one tick
            if name not in found:
                continue
            i, count, value = found[name]
            if first is None or i < first["index"]:
                first = Mismatch(index=i, tick=int(dlog.ticks["tick"][i]), joint=j,
                                 joint_name=dlog.joint_names[j], field=name,
                                 logged=float(dlog.joint(j, name)[i]), replayed=value,
                                 count=count)
    return first, len(dlog.ticks)


def replay_log(dlog: Any, params: Any, table: dict[str, Any], out: pathlib.Path) -> np.ndarray:
    """Write a new log with the estimator outputs of ``params``; returns its ticks."""
    import tomllib

    import tomli_w

    from gaitsync.mcaplog import McapLog
    reps = replay_outputs(dlog, params)
    ticks = dlog.ticks.copy()
    for j, rep in enumerate(reps):
        for logged_name, out_name in CHECKED.items():
            ticks[f"joints.{j}.{logged_name}"] = rep[out_name]
    meta = {k: dict(v) for k, v in dlog.metadata.items()}
    cfg = meta.get("config", {})
    try:
        doc = tomllib.loads(cfg.get("toml", ""))
    except tomllib.TOMLDecodeError:
        doc = {}
    doc["estimator"] = table
    text = tomli_w.dumps(doc)
    import hashlib
    meta["config"] = {"toml": text, "sha256": hashlib.sha256(text.encode()).hexdigest(),
                      "path": cfg.get("path", "")}
    meta["replay"] = {"source": str(dlog.path), "estimator": json.dumps(table)}
    if "tick_layout" not in meta:
        meta["tick_layout"] = ls.tick_layout()
    with McapLog(out, metadata=meta, chunk_ms=1e6) as log:
        ch = ls.register_channels(log)
        for e in dlog.events:
            log.write(ch[ls.TOPIC_EVENTS], int(e.get("t_ns") or 0), e)
        for line in dlog.daemon_log:
            log.write(ch[ls.TOPIC_LOG], 0, line)
        log.write_records(ch[ls.TOPIC_TICK], ticks["t_sched_ns"], ticks)
        for topic, frames in dlog.frames.items():
            log.write_records(ch[topic], frames["t_ns"], frames)
    return ticks
