"""``gaitsync log plot``: one PNG with the pictures people look at after a trial.

Panels (matplotlib, Agg backend, no display needed), for the first joint unless noted:
1. gait phase over a 10 s window after convergence: oscillator, Lenzi, Ferris and the
   reference (truth with its event offset removed, or Yan's benchmark phase);
2. phase error vs % stride, mean +- SD over all converged strides (like Yan 2017 Fig. 9),
   per method;
3. angular velocity vs truth and the Kalman baseline over 3 s (like Ronsse 2013 Fig. 4);
4. angular acceleration, same;
5. commanded torque of every joint over the whole run with the supervisor states shaded;
6. loop timing: histograms of wake-up latency and compute time (us, log counts).
"""
from __future__ import annotations

import math
import pathlib
from typing import Any

import numpy as np

__all__ = ["plot_log", "STATE_COLOURS"]

STATE_COLOURS = {"waiting": "#d9d9d9", "learning": "#fff2b3", "ramp_in": "#c7e9c0",
                 "assist": "#a1d99b", "fade_out": "#fdd0a2", "transparent": "#deebf7",
                 "safe_stop": "#fc9272"}
METHOD_COLOURS = {"oscillator": "#1f77b4", "lenzi": "#ff7f0e", "ferris": "#2ca02c",
                  "reference": "#000000", "truth": "#000000", "kalman": "#d62728"}


def _window(t: np.ndarray, valid: np.ndarray, length: float) -> slice:
    idx = np.flatnonzero(valid)
    if not len(idx):
        return slice(0, min(len(t), int(length * 1000)))
    a = int(idx[0])
    # start 2 s into the converged part when there is room
    a2 = int(np.searchsorted(t, t[a] + 2.0))
    if a2 < len(t) and t[-1] - t[a2] > length:
        a = a2
    b = int(np.searchsorted(t, t[a] + length))
    return slice(a, max(b, a + 2))


def plot_log(dlog: Any, truth: Any, out: str | pathlib.Path, params: Any = None) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from gaitsync import logschema as ls
    from gaitsync.tools.metrics import N_BINS, log_metrics

    arrays: dict[str, Any] = {}
    m = log_metrics(dlog, truth, params, arrays=arrays)
    t = dlog.t_s
    name0 = dlog.joint_names[0]
    a0 = arrays[name0]
    valid = a0["valid"]
    fig, axes = plt.subplots(3, 2, figsize=(15, 13))
    fig.suptitle(f"{dlog.path.name}: {len(t)} ticks, {t[-1]:.1f} s — reference: {m['reference']}",
                 fontsize=10)

    # 1. phase vs reference
    ax = axes[0, 0]
    w = _window(t, valid, 10.0)
    if a0["ref"] is not None:
        ax.plot(t[w], a0["ref"][w], color=METHOD_COLOURS["truth"], lw=2.2, label="truth (offset removed)")
    else:
        ev = a0["events"]
        ref = np.full(len(t), np.nan)
        for k in range(len(ev) - 1):
            a, b = ev[k], ev[k + 1]
            ref[a:b] = 2 * math.pi * (t[a:b] - t[a]) / (t[b] - t[a])
        ax.plot(t[w], ref[w], color=METHOD_COLOURS["reference"], lw=2.2,
                label="benchmark φ_lin (between detected events)")
    ax.plot(t[w], dlog.joint(0, "phase_rad")[w], color=METHOD_COLOURS["oscillator"], lw=1.2,
            label="oscillator (Yan)")
    ax.plot(t[w], a0["rep"]["phase_lenzi"][w], color=METHOD_COLOURS["lenzi"], lw=1, ls="--",
            label="Lenzi")
    ax.plot(t[w], a0["rep"]["phase_ferris"][w], color=METHOD_COLOURS["ferris"], lw=1, ls=":",
            label="Ferris")
    ax.set(xlabel="time [s]", ylabel="gait phase [rad]", title=f"gait phase, joint {name0}",
           ylim=(-0.2, 2 * math.pi + 0.6))
    ax.legend(loc="upper right", fontsize=8, ncol=2)
    ax.grid(alpha=0.3)

    # 2. error vs % stride
    ax = axes[0, 1]
    pct = np.linspace(0, 100, N_BINS)
    jm = m["joints"][name0]["phase"]
    for label in ("oscillator", "lenzi", "ferris"):
        g = jm[label].get("all")
        if not g:
            continue
        mu, sd = np.array(g["profile_mean_rad"]), np.array(g["profile_sd_rad"])
        ax.plot(pct, mu, color=METHOD_COLOURS[label], label=f"{label} (RMSE@events "
                f"{g['rmse_events_rad']:.3f} rad, {g['strides']} strides)")
        ax.fill_between(pct, mu - sd, mu + sd, color=METHOD_COLOURS[label], alpha=0.2)
    ax.axhline(0, color="k", lw=0.6)
    ax.set(xlabel="stride [%]", ylabel="phase error [rad]",
           title="phase error within the stride, mean ± SD (cf. Yan 2017 Fig. 9)")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)

    # 3-4. derivatives
    w3 = _window(t, valid, 3.0)
    for ax, est_f, kal, tr, unit, title in (
            (axes[1, 0], "dtheta_hat_rad_s", "kalman_vel", "rad_s", "rad/s", "angular velocity"),
            (axes[1, 1], "ddtheta_hat_rad_s2", "kalman_acc", "rad_s2", "rad/s²",
             "angular acceleration")):
        if tr in a0["truth"]:
            ax.plot(t[w3], a0["truth"][tr][w3], color=METHOD_COLOURS["truth"], lw=2.2,
                    label=f"truth ({m['joints'][name0].get('truth_joint', '')})")
        ax.plot(t[w3], dlog.joint(0, est_f)[w3], color=METHOD_COLOURS["oscillator"], lw=1.2,
                label="oscillators / kernel filter (logged)")
        ax.plot(t[w3], a0["rep"][kal][w3], color=METHOD_COLOURS["kalman"], lw=1, ls="--",
                label="Kalman (replayed)")
        ax.set(xlabel="time [s]", ylabel=f"{title} [{unit}]",
               title=f"{title}, joint {name0} (cf. Ronsse 2013 Fig. 4)")
        ax.legend(fontsize=8)
        ax.grid(alpha=0.3)

    # 5. torque with supervisor states
    ax = axes[2, 0]
    st = dlog.ticks["state"]
    ch = np.concatenate([[0], np.flatnonzero(np.diff(st)) + 1, [len(st)]])
    seen = set()
    for a, b in zip(ch[:-1], ch[1:]):
        s = int(st[a])
        nm = ls.STATE_NAMES[s] if 0 <= s < len(ls.STATE_NAMES) else str(s)
        ax.axvspan(t[a], t[b - 1], color=STATE_COLOURS.get(nm, "#eeeeee"), alpha=0.8,
                   label=None if nm in seen else nm, lw=0)
        seen.add(nm)
    tcols = ["#08519c", "#a50f15", "#54278f", "#006d2c"]
    for j in range(dlog.n_joints):
        ax.plot(t, dlog.joint(j, "tau_cmd_nm"), color=tcols[j % 4], lw=0.8,
                label=f"τ_cmd {dlog.joint_names[j]}")
    ax.set(xlabel="time [s]", ylabel="torque [N m]",
           title="commanded torque, supervisor states shaded")
    ax.legend(fontsize=8, loc="upper left", ncol=3)
    ax.grid(alpha=0.3)

    # 6. timing
    ax = axes[2, 1]
    lat = dlog.ticks["latency_ns"] / 1e3
    comp = dlog.ticks["compute_ns"] / 1e3
    hi = max(float(np.percentile(lat, 99.9)), float(np.percentile(comp, 99.9)), 1.0) * 1.5
    bins = np.linspace(0, hi, 80)
    ax.hist(lat, bins=bins, color="#6a51a3", alpha=0.7,
            label=f"wake-up latency (median {np.median(lat):.0f} µs, max {lat.max():.0f})")
    ax.hist(comp, bins=bins, color="#e6550d", alpha=0.7,
            label=f"compute (median {np.median(comp):.0f} µs, max {comp.max():.0f})")
    ax.axvline(1e6 / dlog.tick_hz, color="k", ls="--", lw=0.8, label="tick period")
    ax.set_yscale("log")
    ax.set(xlabel="time [µs]", ylabel="ticks", title="RT loop timing")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)

    fig.tight_layout(rect=(0, 0, 1, 0.97))
    fig.savefig(out, dpi=90)
    plt.close(fig)
