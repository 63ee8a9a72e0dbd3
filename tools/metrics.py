"""Gait-phase figures of Yan et al. 2017 section 2.2.3, on a daemon log.

Per joint and per phase signal (the oscillator phase as logged, and the Lenzi and
Ferris baselines recomputed by replaying the logged estimator inputs through the same
C estimator, ``gs_gait_run``):

- strides: between consecutive reference events t_k, t_{k+1}, only where the logged
  estimator was converged for the whole stride;
- reference phase: with a truth log, the emulator's true phase with its constant offset
  to the estimator's event convention removed (truth phase is 0 at heel strike, the
  estimator's at its own event, e.g. the hip-angle peak; the offset is the circular mean
  of the difference over converged ticks and is reported), reference events where it
  wraps; without truth, Yan's benchmark phase phi_lin = 2 pi (t - t_k) / T_k between the
  estimator's detected events (the metrics then say so);
- phase error e(t) = phi(t) - phi_ref(t) wrapped to (-pi, pi] (Yan's adjusted phase
  phi_g minus phi_lin, equal to it whenever |e| < pi);
- ``rmse_events``: RMSE of e at the events t_k (the residual phase error P_ge(t_k));
- ``profile``: mean and SD of e over 0..100 % of the stride (101 points, Fig. 9);
- ``jump_max``: the largest phase step at the method's stride transitions (the tick its
  event is detected, where Lenzi/Ferris reset and the AO phase learns) beyond the usual
  per-tick increment: Table 1's difference between 100 % of a stride and 0 % of the next;
  signed;
- ``linearity``: per stride the SD of d phi/dt (rad/s), mean and max over strides;
- split by ``constant`` speed and speed ``transition`` strides when the truth log has
  ``speed_mps`` (a stride is a transition when its speed range exceeds 0.01 m/s).

Derivatives (with truth): RMSE of the velocity and acceleration of the estimate the loop
logged and assisted with (``estimator``: the [estimator.derivatives] source, e.g. the kernel
filter handed over from the oscillators), the AO's own analytic derivatives (Ronsse eq 6),
the kernel filter's (exact quotient rule of Ronsse eq 7, on its locked phase) and the
Kalman baseline, against the truth of the joint the encoder measures (found by alignment,
see ``align_truth``), over converged ticks and (``*_constant``) those at constant speed.

Torque delivered (with truth): from the emulator's torque on the actuated joint
(``torque_{leg}_nm``) and that joint's true velocity, per stride between the truth's phase
events (0 at heel strike by default): the peak (the torque of largest magnitude, signed),
the stride phase of the peak (% of the stride from the event), the positive and negative
work (integrals of max(tau q', 0) and min(tau q', 0) over the stride, J); medians over the
strides where the peak exceeds ``TORQUE_MIN_NM`` and the count of those strides.
"""
from __future__ import annotations

import math
from typing import Any

import numpy as np

__all__ = ["wrap_pi", "phase_figures", "align_truth", "log_metrics", "format_metrics",
           "SPEED_RANGE_MPS", "truth_events", "detected_events"]

TWO_PI = 2.0 * math.pi
SPEED_RANGE_MPS = 0.01
ALIGN_OK_RAD = 0.01   # measured vs true angle RMS above this: the truth mapping is doubtful
N_BINS = 101
TORQUE_MIN_NM = 1.0   # a stride counts as assisted above this peak: twice the pretension's
                      # torque (assist.pretension_n 5 N on the 0.1 m lever = 0.5 N m)


def wrap_pi(x: np.ndarray) -> np.ndarray:
    """Wrap to (-pi, pi]."""
    return math.pi - np.mod(math.pi - x, TWO_PI)


def truth_events(ref_phase: np.ndarray) -> np.ndarray:
    """Indices where a phase in [0, 2pi) wraps (drops by more than pi)."""
    return np.flatnonzero(np.diff(ref_phase) < -math.pi) + 1


def phase_figures(t: np.ndarray, phase: np.ndarray, events: np.ndarray, valid: np.ndarray,
                  ref_phase: np.ndarray | None = None,
                  stride_class: np.ndarray | None = None,
                  jump_at: np.ndarray | None = None) -> dict[str, Any]:
    """Yan 2017 2.2.3 figures of one phase signal. ``events``: tick indices of t_k;
    ``valid``: per tick, usable (estimator converged); ``ref_phase``: truth-based
    reference (else phi_lin between events); ``stride_class``: per stride k (between
    events k and k+1) a label, e.g. 'constant' / 'transition'."""
    events = np.asarray(events, dtype=np.int64)
    cum_bad = np.concatenate([[0], np.cumsum(~valid)])
    groups: dict[str, dict[str, list[Any]]] = {}
    for k in range(len(events) - 1):
        a, b = int(events[k]), int(events[k + 1])
        if b - a < 3 or cum_bad[b + 1] - cum_bad[a] > 0 or b >= len(t):
            continue
        tt = t[a:b]
        if ref_phase is None:
            ref = TWO_PI * (tt - t[a]) / (t[b] - t[a])
        else:
            ref = ref_phase[a:b]
        e = wrap_pi(phase[a:b] - ref)
        labels = ["all"]
        if stride_class is not None:
            labels.append(str(stride_class[k]))
        dphi = wrap_pi(np.diff(phase[a:b])) / np.diff(tt)   # inside the stride only
        e_end = float(e[-1])
        pct = (tt - t[a]) / (t[b] - t[a]) * 100.0
        prof = np.interp(np.linspace(0.0, 100.0, N_BINS), np.append(pct, 100.0),
                         np.append(e, e_end))
        for lab in labels:
            g = groups.setdefault(lab, {"ev": [], "prof": [], "jump": [], "lin": []})
            g["ev"].append(float(e[0]))
            g["prof"].append(prof)
            g["lin"].append(float(np.std(dphi)))
    # jumps at the method's stride transitions: the phase step at each detected event minus
    # the usual per-tick increment (median over the 50 ticks before)
    if jump_at is not None:
        for i in np.asarray(jump_at, dtype=np.int64):
            if i < 52 or i >= len(t) or cum_bad[i + 1] - cum_bad[i - 51] > 0:
                continue
            inc = np.median(wrap_pi(np.diff(phase[i - 51:i])))
            jump = float(wrap_pi(phase[i] - phase[i - 1]) - inc)
            k = int(np.searchsorted(events, i, side="right")) - 1
            labels = ["all"]
            if stride_class is not None and 0 <= k < len(stride_class):
                labels.append(str(stride_class[k]))
            for lab in labels:
                if lab in groups:
                    groups[lab]["jump"].append(jump)
    out: dict[str, Any] = {}
    for lab, g in groups.items():
        prof = np.array(g["prof"])
        ev = np.array(g["ev"])
        jumps = np.array(g["jump"])
        lin = np.array(g["lin"])
        jmax = float(jumps[np.argmax(np.abs(jumps))]) if len(jumps) else float("nan")
        out[lab] = {
            "strides": int(len(ev)),
            "rmse_events_rad": float(np.sqrt(np.mean(ev ** 2))),
            "profile_mean_rad": prof.mean(axis=0).tolist(),
            "profile_sd_rad": prof.std(axis=0).tolist(),
            "profile_max_abs_rad": float(np.max(np.abs(prof.mean(axis=0)))),
            "jump_max_rad": jmax,
            "linearity_sd_rad_s_mean": float(lin.mean()),
            "linearity_sd_rad_s_max": float(lin.max()),
        }
    return out


def _sync_offsets(dlog: Any, truth: Any) -> np.ndarray | None:
    """Per truth record, daemon tick - emulator tick modulo the unknown multiple of 240,
    from the SYNC counters: the emulator ticks once per SYNC (counter 1..240) and logs it
    in ``sync``; the daemon sends counter (tick mod 240) + 1 at tick ``tick``. None when
    either side does not follow that."""
    sync = truth.joints.get("sync")
    tk = dlog.ticks["tick"].astype(np.int64)
    if sync is None or not np.isfinite(sync).all() or not len(tk):
        return None
    if not np.array_equal(dlog.ticks["sync_counter"].astype(np.int64), tk % 240 + 1):
        return None
    r = np.mod(sync.astype(np.int64) - 1 - truth.tick, 240).astype(np.float64)
    # unwrap with period 240: lost SYNCs move the offset by a few ticks at a time
    return np.round(np.unwrap(r * (TWO_PI / 240.0)) * (240.0 / TWO_PI))


def align_truth(dlog: Any, truth: Any, j: int, max_lag: int = 2000) -> dict[str, Any]:
    """Map the truth log onto the daemon's ticks for joint j and find the truth joint its
    encoder measures. The daemon uses at tick D the sample answered to the SYNC it sent at
    D - 1. With SYNC counters on both sides (the emulator's ``sync``), each emulator tick
    is placed at the daemon tick that sent its SYNC (+1), which follows lost SYNCs; the
    unknown multiple of 240 ticks and the joint are chosen by the smallest RMS between the
    measured and the true angle. Without them, one constant lag in [-max_lag, max_lag] is
    searched the same way. Returns the truth columns resampled on the log's ticks, the
    placement ``xp`` of every truth record in daemon ticks, the median lag, the joint name,
    the RMS angle mismatch and the method."""
    meas = dlog.joint(j, "meas_angle_rad")
    dtk = dlog.ticks["tick"].astype(np.float64)
    leg = "l" if j == 0 else "r"
    ok = np.flatnonzero(np.isfinite(meas))
    if len(ok) < 100:
        raise ValueError(f"joint {j}: too few valid encoder samples to align with the truth")
    sub = ok[:: max(1, len(ok) // 4000)]
    te = truth.tick.astype(np.float64)
    offs = _sync_offsets(dlog, truth)
    names = [n for n in ("hip", "knee", "ankle") if f"{n}_{leg}_rad" in truth.joints]

    def rms(xp: np.ndarray, col: np.ndarray, a: int = 0, b: int | None = None) -> float:
        seg = xp[a:b]
        x = dtk[sub]
        m = (x >= seg[0]) & (x <= seg[-1])
        if m.sum() < min(20, len(sub)):
            return math.inf
        return float(np.mean((np.interp(x[m], seg, col[a:b]) - meas[sub][m]) ** 2))

    if offs is not None:
        method = "sync counter"
        # a stall longer than the emulator's SYNC gap handling breaks the offset sequence:
        # each piece gets its own multiple of 240, chosen by the angle match
        cuts = np.concatenate([[0], np.flatnonzero(np.abs(np.diff(offs)) > 10) + 1, [len(te)]])
        ms = list(range(-max_lag // 240 - 1, max_lag // 240 + 2))
        longest = int(np.argmax(np.diff(cuts)))
        la, lb = int(cuts[longest]), int(cuts[longest + 1])
        best = (math.inf, 0, "")
        for name in names:
            col = truth.joints[f"{name}_{leg}_rad"]
            for m in ms:
                r = rms(te + offs + 1 + 240 * m, col, la, lb)
                if r < best[0]:
                    best = (r, m, name)
        name = best[2]
        col = truth.joints.get(f"{name}_{leg}_rad") if name else None
        xp = te + offs + 1
        if col is not None:
            for a, b in zip(cuts[:-1], cuts[1:]):
                a, b = int(a), int(b)
                if b - a < 2:
                    continue
                rs = [rms(xp + 240 * m, col, a, b) for m in ms]
                xp[a:b] += 240 * ms[int(np.argmin(rs))]
            # keep the placement increasing (pieces that could not be placed are dropped)
            keep = np.concatenate([[True], np.diff(np.maximum.accumulate(xp)) > 0])
            keep &= xp >= np.maximum.accumulate(xp)
            te, xp = te[keep], xp[keep]
            sel = keep
        best = (rms(xp, col[sel]) if col is not None else math.inf, xp, name)
    else:
        method = "constant lag"
        sel = slice(None)
        best = (math.inf, None, "")
        for name in names:
            col = truth.joints[f"{name}_{leg}_rad"]
            for lag in range(-max_lag, max_lag + 1):
                r = rms(te + lag, col)
                if r < best[0]:
                    best = (r, te + lag, name)
    if best[1] is None or not best[2] or not math.isfinite(best[0]):
        raise ValueError(f"joint {j}: truth log does not overlap the daemon log")
    _, xp, name = best
    tcols = {k: v[sel] for k, v in truth.joints.items()}
    pcols = {k: v[sel] for k, v in truth.phase.items()}
    inside = (dtk >= xp[0]) & (dtk <= xp[-1])
    cols = {}
    for suf in ("rad", "rad_s", "rad_s2"):
        c = tcols.get(f"{name}_{leg}_{suf}")
        if c is not None:
            cols[suf] = np.where(inside, np.interp(dtk, xp, c), np.nan)
    ph = pcols.get(f"phase_{leg}_rad")
    if ph is not None:
        # phase: interpolate the unwrapped phase, wrap back
        cols["phase"] = np.where(inside, np.mod(np.interp(dtk, xp, np.unwrap(ph)), TWO_PI), np.nan)
    sp = pcols.get("speed_mps")
    if sp is not None:
        cols["speed"] = np.where(inside, np.interp(dtk, xp, sp), np.nan)
    return {"lag": int(np.median(xp - te)), "joint": name, "records": sel,
            "rms_rad": math.sqrt(best[0]),
            "cols": cols, "inside": inside, "xp": xp, "method": method}


def _replay_baselines(dlog: Any, params: Any) -> list[dict[str, np.ndarray]]:
    from gaitsync.tools.estim import run_joints
    inputs = [(dlog.joint(j, "fed_angle_rad"), dlog.joint(j, "fed_ev"), dlog.joint(j, "fed_dt_s"))
              for j in range(dlog.n_joints)]
    return run_joints(params, inputs, ("phase_lenzi", "phase_ferris", "event", "kalman_vel",
                                       "kalman_acc", "ao_dtheta", "ao_ddtheta", "kf_dvalue",
                                       "kf_ddvalue", "t", "t_event"))


def torque_figures(truth: Any, leg: str, joint: str) -> dict[str, Any]:
    """Torque delivered on the actuated joint of ``leg`` ('l' / 'r'), per stride of the
    truth log (module docstring). ``joint``: the truth joint whose velocity gives the work."""
    tau = truth.joints.get(f"torque_{leg}_nm")
    qd = truth.joints.get(f"{joint}_{leg}_rad_s")
    ph = truth.phase.get(f"phase_{leg}_rad")
    if tau is None or qd is None or ph is None or len(tau) < 3:
        return {"strides": 0}
    t = truth.t_s
    ph = np.where(np.isfinite(ph), ph, 0.0)
    ev = truth_events(ph)
    power = tau * qd
    rows = []
    for a, b in zip(ev[:-1], ev[1:]):
        a, b = int(a), int(b)
        if b - a < 3:
            continue
        seg = slice(a, b + 1)
        i = a + int(np.argmax(np.abs(tau[a:b])))
        tt = t[seg]
        pw = power[seg]
        rows.append((float(tau[i]), float(100.0 * (t[i] - t[a]) / (t[b] - t[a])),
                     float(np.trapezoid(np.maximum(pw, 0.0), tt)),
                     float(np.trapezoid(np.minimum(pw, 0.0), tt))))
    used = [r for r in rows if abs(r[0]) >= TORQUE_MIN_NM]
    out: dict[str, Any] = {"strides": len(rows), "strides_assisted": len(used),
                           "peak_abs_max_nm": max((abs(r[0]) for r in rows), default=0.0)}
    if used:
        arr = np.array(used)
        out.update(peak_nm=float(np.median(arr[:, 0])),
                   peak_phase_pct=float(np.median(arr[:, 1])),
                   work_pos_j=float(np.median(arr[:, 2])),
                   work_neg_j=float(np.median(arr[:, 3])))
    return out


def detected_events(rep: dict[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """(ticks of the event times t_k, ticks where they were detected) from a replay:
    a peak is detected a few ticks after it happened; t_k is the peak's time."""
    det = np.flatnonzero(rep["event"])
    tk = rep["t_event"][det]
    at = np.searchsorted(rep["t"], tk - 1e-9)
    return np.minimum(at, len(rep["t"]) - 1), det


def leg_of(j: int) -> str:
    """Truth-log leg suffix of joint index j (the daemon's joint 0 is the left leg)."""
    return "l" if j == 0 else "r"


def _constant_speed(speed: np.ndarray, tick_hz: float, window_s: float = 1.0,
                    tol_mps: float = 1e-3) -> np.ndarray:
    """Ticks whose truth speed is unchanged within ``window_s`` either side (walking)."""
    k = max(1, int(round(window_s * tick_hz)))
    sp = np.where(np.isfinite(speed), speed, -1.0)
    n = len(sp)
    from numpy.lib.stride_tricks import sliding_window_view
    pad = np.concatenate([np.full(k, -1.0), sp, np.full(k, -1.0)])
    win = sliding_window_view(pad, 2 * k + 1)
    ok = (win.max(axis=1) - win.min(axis=1) <= tol_mps) & (sp > 0)
    return ok[:n]


def _rmse(a: np.ndarray, b: np.ndarray, mask: np.ndarray) -> float:
    m = mask & np.isfinite(a) & np.isfinite(b)
    return float(np.sqrt(np.mean((a[m] - b[m]) ** 2))) if m.any() else float("nan")


def log_metrics(dlog: Any, truth: Any = None, params: Any = None,
                arrays: dict[str, Any] | None = None,
                require_converged: bool = True) -> dict[str, Any]:
    """All figures of one daemon log (optionally with the emulator's truth log).
    ``arrays``: if given, filled per joint name with the replayed baselines (``rep``), the
    reference phase (``ref``, None without truth), the events and the truth columns.
    ``require_converged=False`` scores every stride, converged or not."""
    if params is None:
        params = dlog.joint_params()
    t = dlog.t_s
    rep = _replay_baselines(dlog, params)
    result: dict[str, Any] = {
        "file": str(dlog.path), "ticks": int(len(t)), "duration_s": float(t[-1]) if len(t) else 0.0,
        "reference": "truth phase (offset removed)" if truth is not None else
        "Yan 2017 benchmark phase: linear between the estimator's detected events (no truth log)",
        "strides_scored": "converged only" if require_converged else "all (converged or not)",
        "joints": {},
    }
    for j in range(dlog.n_joints):
        name = dlog.joint_names[j]
        conv = dlog.joint(j, "converged").astype(bool)
        jr: dict[str, Any] = {"converged_fraction": float(conv.mean())}
        if not require_converged:
            conv = np.ones_like(conv)
        phase = dlog.joint(j, "phase_rad")
        r = rep[j]
        ref = None
        classes = None
        cols = {}
        if truth is not None:
            al = align_truth(dlog, truth, j)
            jr["truth_joint"] = al["joint"]
            jr["truth_lag_ticks"] = al["lag"]
            jr["truth_angle_rms_rad"] = al["rms_rad"]
            jr["truth_alignment"] = al["method"]
            jr["truth_alignment_ok"] = bool(al["rms_rad"] < ALIGN_OK_RAD)
            cols = al["cols"]
            valid = conv & al["inside"]
            if "phase" in cols and valid.any():
                d = wrap_pi(cols["phase"][valid] - phase[valid])
                offset = float(np.angle(np.mean(np.exp(1j * d))))
                ref = np.mod(cols["phase"] - offset, TWO_PI)
                jr["truth_phase_offset_rad"] = offset
                events = truth_events(np.where(np.isfinite(ref), ref, 0.0))
            else:
                events = detected_events(r)[0]
            if "speed" in cols:
                sp = cols["speed"]
                classes = []
                for k in range(len(events) - 1):
                    s = sp[events[k]:events[k + 1] + 1]
                    s = s[np.isfinite(s)]
                    rng = float(s.max() - s.min()) if len(s) else math.inf
                    classes.append("constant" if rng <= SPEED_RANGE_MPS else "transition")
                classes = np.array(classes)
            if ref is not None:
                valid &= np.isfinite(ref)
            masks = {"": valid}
            if "speed" in cols:
                masks["_constant"] = valid & _constant_speed(cols["speed"], dlog.tick_hz)
            deriv = {}
            for suf, key, est_f, ao, kf, kal in (
                    ("rad_s", "velocity_rmse_rad_s", "dtheta_hat_rad_s", "ao_dtheta", "kf_dvalue",
                     "kalman_vel"),
                    ("rad_s2", "acceleration_rmse_rad_s2", "ddtheta_hat_rad_s2", "ao_ddtheta",
                     "kf_ddvalue", "kalman_acc")):
                if suf not in cols:
                    continue
                tr = cols[suf]
                for tag, mask in masks.items():
                    deriv[key + tag] = {
                        "estimator": _rmse(dlog.joint(j, est_f), tr, mask),
                        "ao": _rmse(r[ao], tr, mask), "kernel": _rmse(r[kf], tr, mask),
                        "kalman": _rmse(r[kal], tr, mask),
                        "truth_rms": float(np.sqrt(np.nanmean(tr[mask] ** 2)))
                        if mask.any() else float("nan"), "ticks": int(mask.sum())}
            jr["derivatives"] = deriv
            jr["torque"] = torque_figures(truth, leg_of(j), al["joint"])
        else:
            valid = conv
            events = detected_events(r)[0]
        jr["events"] = int(len(events))
        jr["phase"] = {}
        for label, ph in (("oscillator", phase), ("lenzi", r["phase_lenzi"]),
                          ("ferris", r["phase_ferris"])):
            jr["phase"][label] = phase_figures(t, ph, events, valid, ref, classes,
                                               jump_at=detected_events(r)[1])
        result["joints"][name] = jr
        if arrays is not None:
            arrays[name] = {"rep": r, "ref": ref, "events": events, "truth": cols, "valid": valid}
    return result


def _f(x: float, unit: str = "") -> str:
    return "n/a" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{x:.4f}{unit}"


def format_metrics(m: dict[str, Any]) -> str:
    lines = [f"{m['file']}: {m['ticks']} ticks, {m['duration_s']:.1f} s",
             f"reference: {m['reference']}"]
    for name, jr in m["joints"].items():
        head = f"joint {name}: {jr['events']} events, converged {100 * jr['converged_fraction']:.0f} %"
        if "truth_joint" in jr:
            head += (f"; truth {jr['truth_joint']} ({jr['truth_alignment']}, lag "
                     f"{jr['truth_lag_ticks']} ticks, angle rms "
                     f"{jr['truth_angle_rms_rad']:.2g} rad)")
        if "truth_phase_offset_rad" in jr:
            head += f"; event offset to truth {jr['truth_phase_offset_rad']:.3f} rad removed"
        lines.append(head)
        if jr.get("truth_alignment_ok") is False:
            lines.append(f"  WARNING: the truth does not line up with the measured angle (RMS "
                         f"{jr['truth_angle_rms_rad']:.3f} rad > {ALIGN_OK_RAD} rad; the emulator "
                         "probably lost SYNCs or answered late): truth figures are unreliable")
        lines.append(f"  {'method':<11}{'split':<12}{'strides':>8}{'RMSE@ev':>10}{'max|prof|':>11}"
                     f"{'jump':>9}{'lin SD':>9}   [rad, rad/s]")
        for label, groups in jr["phase"].items():
            for split, g in groups.items():
                lines.append(f"  {label:<11}{split:<12}{g['strides']:>8}"
                             f"{g['rmse_events_rad']:>10.4f}{g['profile_max_abs_rad']:>11.4f}"
                             f"{g['jump_max_rad']:>9.4f}{g['linearity_sd_rad_s_mean']:>9.4f}")
            if not groups:
                lines.append(f"  {label:<11}(no complete converged stride)")
        for key, d in jr.get("derivatives", {}).items():
            lines.append(f"  {key}: estimator {_f(d['estimator'])}, AO {_f(d['ao'])}, "
                         f"kernel {_f(d['kernel'])}, Kalman {_f(d['kalman'])} (truth RMS "
                         f"{_f(d['truth_rms'])}, {d['ticks']} ticks)")
        tq = jr.get("torque")
        if tq is not None:
            if tq.get("strides_assisted"):
                lines.append(f"  torque delivered: {tq['strides_assisted']} of {tq['strides']} "
                             f"strides above {TORQUE_MIN_NM:g} N m; per stride (median) peak "
                             f"{tq['peak_nm']:.1f} N m at {tq['peak_phase_pct']:.0f} % of the "
                             f"stride, work +{tq['work_pos_j']:.2f} / {tq['work_neg_j']:.2f} J")
            else:
                lines.append(f"  torque delivered: none above {TORQUE_MIN_NM:g} N m in "
                             f"{tq['strides']} strides")
    return "\n".join(lines)
