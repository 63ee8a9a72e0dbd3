"""``gaitsync bench accuracy``: phase accuracy (AO vs Lenzi vs Ferris) on Yan's treadmill
protocol, and velocity/acceleration accuracy and lag (AO / kernel vs a Kalman sweep) on a
noisy, quantised periodic signal. The metric functions are used by the tests as well.

Phase errors are measured against the generator's TRUE phase at the TRUE events (not the
estimator's own events); the first ``warmup`` strides after walking starts are left out of
the RMSE (cold start; Ferris needs 10 strides of history) and reported separately through
the frequency convergence figure; so are the strides of the last 2.5 s before the wearer
stops (the amplitude fades out there).
"""
from __future__ import annotations

import json
import math
import pathlib

import numpy as np

TUNED_PARAMS = pathlib.Path(__file__).resolve().parents[2] / "config" / "estimator.hip-tuned.toml"
TUNED = {"ao": {"nu_phi": 10.0, "nu_omega": 20.0, "eta": 1.0}}


def wrap_pi(a):
    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi


def phase_metrics(sig, out, warmup: int = 20) -> dict:
    """RMSE of each phase at the true events, split constant speed / transition; largest
    tick-to-tick jump of the AO phase (relative to the true phase advance) within 60 ms of
    a true event; strides until the stride-mean omega stays within 2 % of the truth."""
    dt = sig.dt
    idx = np.round(sig.events_t / dt).astype(int)
    walk_end = np.where(sig.walking)[0][-1]
    stop = walk_end - int(round(2.5 / dt))     # the wearer stops: amplitude fades out
    idx = idx[(idx > 0) & (idx < stop)]
    keep = idx[warmup:]
    tr = sig.transition[keep]
    res: dict = {"events_used": int(len(keep)), "events_transition": int(tr.sum())}
    for name in ("phase", "phase_lenzi", "phase_ferris"):
        e = wrap_pi(out[name][keep] - sig.phase_true[keep])
        res[name] = {"rmse_constant_rad": float(np.sqrt(np.mean(e[~tr] ** 2))),
                     "rmse_transition_rad": float(np.sqrt(np.mean(e[tr] ** 2))) if tr.any()
                     else math.nan}
    dph = wrap_pi(np.diff(out["phase"]))
    dtr = wrap_pi(np.diff(sig.phase_true))
    jump = 0.0
    for i in keep:
        sl = slice(i - 60, i + 60)
        jump = max(jump, float(np.max(np.abs(dph[sl] - dtr[sl]))))
    res["max_jump_at_stride_rad"] = jump
    res["strides_to_2pct_omega"] = strides_to_tol(sig, out["omega"], 0.02)
    return res


def strides_to_tol(sig, omega, tol: float, hold: int = 20) -> int:
    """1-based stride after which the mean omega of each stride is within tol of the true
    stride frequency for ``hold`` strides in a row, counted from the first stride."""
    ev = sig.events_t
    dt = sig.dt
    errs = []
    for k in range(min(len(ev) - 1, 200)):
        a, b = int(round(ev[k] / dt)), int(round(ev[k + 1] / dt))
        errs.append(np.mean(omega[a:b]) / (2 * np.pi / (ev[k + 1] - ev[k])) - 1)
    ok = np.abs(np.array(errs)) < tol
    for k in range(len(ok) - hold):
        if ok[k:k + hold].all():
            return k + 1
    return -1


def lag_ms(est, true, dt: float, max_lag: int = 200) -> float:
    """Lag of est behind true (ms, positive = late) at the cross-correlation peak."""
    e = est - np.mean(est)
    t = true - np.mean(true)
    n = len(e)
    best, best_l = -np.inf, 0
    for lag in range(-max_lag, max_lag + 1):
        c = float(np.dot(e[max_lag + lag:n - max_lag + lag], t[max_lag:n - max_lag]))
        if c > best:
            best, best_l = c, lag
    return best_l * dt * 1e3


def derivative_metrics(sig, vel, acc, skip: int) -> dict:
    sl = slice(skip, None)
    return {"vel_mae": float(np.mean(np.abs(vel[sl] - sig.dtheta_true[sl]))),
            "vel_lag_ms": lag_ms(vel[sl], sig.dtheta_true[sl], sig.dt),
            "acc_mae": float(np.mean(np.abs(acc[sl] - sig.ddtheta_true[sl]))),
            "acc_lag_ms": lag_ms(acc[sl], sig.ddtheta_true[sl], sig.dt)}


KALMAN_Q = (1e0, 1e1, 1e2, 1e3, 1e4, 1e5, 1e6, 1e7)


def derivative_study(params=None, duration_s: float = 40.0, skip_s: float = 20.0,
                     seed: int = 2) -> dict:
    from gaitsync.estimator import GaitEstimator, KalmanFilter
    from gaitsync.params import EstimatorParams
    from gaitsync.signals import periodic

    sig = periodic(duration_s=duration_s, seed=seed)
    skip = int(skip_s / sig.dt)
    params = params or EstimatorParams(TUNED).replace(**{"phase.event": "none"})
    out = GaitEstimator(params).run(sig.theta, dt=sig.dt)
    res = {"ao": derivative_metrics(sig, out["ao_dtheta"], out["ao_ddtheta"], skip),
           "kernel": derivative_metrics(sig, out["kf_dvalue"], out["kf_ddvalue"], skip),
           "kalman": {}}
    from gaitsync.signals import LSB_14BIT
    r = 2e-4 ** 2 + LSB_14BIT ** 2 / 12           # the generator's true measurement variance
    for q in KALMAN_Q:
        k = KalmanFilter(q, r=r).run(sig.theta, sig.dt)
        res["kalman"][f"{q:g}"] = derivative_metrics(sig, k["vel"], k["acc"], skip)
    kal = res["kalman"].values()
    res["kalman_best_acc_mae"] = min(m["acc_mae"] for m in kal)
    fast = [m["acc_mae"] for m in kal if m["acc_lag_ms"] <= 10.0]
    res["kalman_best_acc_mae_lag_le_10ms"] = min(fast) if fast else math.nan
    res["kalman_best_vel_mae"] = min(m["vel_mae"] for m in kal)
    return res


def phase_study(params=None, segment_s: float = 120.0, seed: int = 1, warmup: int = 20) -> dict:
    from gaitsync.estimator import GaitEstimator
    from gaitsync.params import EstimatorParams
    from gaitsync.signals import hip_treadmill

    sig = hip_treadmill(segment_s=segment_s, seed=seed)
    params = params or EstimatorParams()
    out = GaitEstimator(params).run(sig.theta, dt=sig.dt)
    return phase_metrics(sig, out, warmup)


def add_arguments(parser) -> None:
    parser.add_argument("--segment-s", type=float, default=120.0,
                        help="constant-speed segment duration (Yan: 120 s)")
    parser.add_argument("--seeds", type=int, default=3, help="signal seeds (median reported)")
    parser.add_argument("--params", default=None,
                        help="estimator TOML (default: the default, preset gaitsync-hip)")
    from gaitsync.bench import matrix, realdata
    matrix.add_arguments(parser)
    realdata.add_arguments(parser)


def run(args) -> int:
    from gaitsync.cli import CliError
    from gaitsync.params import EstimatorParams, ParamError

    if args.matrix:
        from gaitsync.bench import matrix
        return matrix.run(args)
    if args.real:
        from gaitsync.bench import realdata
        return realdata.run(args)
    try:
        params = EstimatorParams.from_toml(args.params) if args.params else EstimatorParams()
    except ParamError as exc:
        raise CliError(str(exc)) from None
    runs = [phase_study(params, args.segment_s, seed) for seed in range(1, args.seeds + 1)]

    def med(f):
        return float(np.median([f(r) for r in runs]))

    result = {"workload": f"Yan treadmill protocol: 10 s stand, 2.4/3.4/4.4/3.4/2.4 km/h "
                          f"segments of {args.segment_s:g} s with 10 s ramps, 10 s stand; 1 % "
                          f"CV strides, 14-bit quantisation, noise 2e-4 rad, 1 kHz; "
                          f"{args.seeds} seeds (median); params "
                          f"{args.params or 'gaitsync-hip (the default)'}"}
    for name in ("phase", "phase_lenzi", "phase_ferris"):
        key = {"phase": "ao", "phase_lenzi": "lenzi", "phase_ferris": "ferris"}[name]
        result[f"{key}_rmse_constant_rad"] = med(lambda r: r[name]["rmse_constant_rad"])
        result[f"{key}_rmse_transition_rad"] = med(lambda r: r[name]["rmse_transition_rad"])
    result["ao_max_jump_at_stride_rad"] = med(lambda r: r["max_jump_at_stride_rad"])
    result["ao_strides_to_2pct_omega"] = med(lambda r: r["strides_to_2pct_omega"])
    d = derivative_study(params.replace(**{"phase.event": "none"}))
    result["derivatives_workload"] = ("periodic 3-harmonic signal, period 1.1 s, noise 2e-4 "
                                      "rad, 14-bit quantisation, 40 s, first 20 s skipped; "
                                      "Kalman r = true noise + quantisation variance")
    for src in ("ao", "kernel"):
        for k, v in d[src].items():
            result[f"{src}_{k}"] = v
    for q, m in d["kalman"].items():
        for k, v in m.items():
            result[f"kalman_q{q}_{k}"] = v
    for k in ("kalman_best_acc_mae", "kalman_best_acc_mae_lag_le_10ms", "kalman_best_vel_mae"):
        result[k] = d[k]
    from gaitsync.bench import derivatives          # walking hip / demo ankle (issue 11)
    result["derivatives_walking"] = derivatives.run_cases()
    if args.json:
        print(json.dumps(result, indent=1))
        return 0
    print(result["workload"])
    print(f"{'phase error at true events (rad RMSE)':40s} {'constant':>10s} {'transition':>11s}")
    for key in ("ao", "lenzi", "ferris"):
        print(f"  {key:38s} {result[key + '_rmse_constant_rad']:10.4f} "
              f"{result[key + '_rmse_transition_rad']:11.4f}")
    print(f"  AO largest jump at a stride transition: {result['ao_max_jump_at_stride_rad']:.5f} rad")
    print(f"  AO strides until omega within 2 %: {result['ao_strides_to_2pct_omega']:.0f}")
    print(result["derivatives_workload"])
    print(f"  {'estimator':18s} {'vel MAE':>10s} {'vel lag ms':>10s} {'acc MAE':>10s} "
          f"{'acc lag ms':>10s}")
    rows = [("AO (Ronsse eq 6)", d["ao"]), ("kernel filter", d["kernel"])]
    rows += [(f"Kalman q={q}", m) for q, m in d["kalman"].items()]
    for name, m in rows:
        print(f"  {name:18s} {m['vel_mae']:10.4f} {m['vel_lag_ms']:10.0f} {m['acc_mae']:10.4f} "
              f"{m['acc_lag_ms']:10.0f}")
    print(f"  best Kalman acc MAE {d['kalman_best_acc_mae']:.4f}; best with lag <= 10 ms "
          f"{d['kalman_best_acc_mae_lag_le_10ms']:.4f}; best Kalman vel MAE "
          f"{d['kalman_best_vel_mae']:.4f}")
    derivatives.print_table(result["derivatives_walking"])
    return 0
