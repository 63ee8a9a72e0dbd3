"""Velocity and acceleration accuracy of the estimator (``gaitsync bench accuracy``).

Two signal families, both walked by the emulator's wearer model
(``gaitsync.devices.wearer``: Winter's curves, speed-dependent cadence and range of
motion, 1.7 % stride-to-stride period and 3 % amplitude variability) with its truth
derivatives, no orthosis torque:

- ``hip``: the hip angle measured by a noisy 14-bit encoder (Gaussian noise of
  ``noise_deg`` before quantisation), at 1 kHz or 100 Hz, through speed changes;
  run with the estimator's defaults (``gaitsync estimate`` with no ``--params``);
- ``ankle``: the demo's ankle (``gaitsync demo``: Yan 2017's speeds, 6 s holds, 2.5 s
  ramps) on the demo's clean 14-bit encoder at 1 kHz, run with the demo's estimator
  config (``config/gaitsync.toml`` [estimator]).

Each case is scored after the learning time (``skip_s``) while walking, and separately
on the ticks at constant speed (speed unchanged for 1 s either side). Methods: the
oscillators' derivatives (Ronsse eq 6, ``ao_*``), the kernel filter's (exact quotient
rule of Ronsse eq 7, ``kf_*``), the estimate the loop logs and assists with
(``dtheta`` / ``ddtheta``: the derivative source of ``[estimator.derivatives]``), and the
model-free Kalman filter over a sweep of its jerk density q with r = the true noise
variance (Ronsse 2013 section II). Figures: MAE (Ronsse's measure), RMSE in % of the
truth's RMS, and the lag at the cross-correlation peak (positive = late).
"""
from __future__ import annotations

import dataclasses
import json
import math
import pathlib
from typing import Any

import numpy as np

ROOT = pathlib.Path(__file__).resolve().parents[2]
EXAMPLE_CONFIG = ROOT / "config" / "gaitsync.toml"
LSB_14BIT = 2.0 * math.pi / 2**14
KALMAN_Q = (1e0, 1e1, 1e2, 1e3, 1e4, 1e5, 1e6, 1e7)
CONST_WINDOW_S = 1.0     # a tick is at constant speed when the speed is unchanged this long either side
CONST_TOL_MPS = 1e-3
WEARER_RATE_HZ = 1000.0  # the wearer model is stepped at 1 kHz; slower encoders subsample it


@dataclasses.dataclass
class WalkSignal:
    joint: str
    theta: np.ndarray        # rad, what the encoder reports (noise + quantisation)
    q: np.ndarray            # rad, true angle
    qd: np.ndarray           # rad/s, true velocity
    qdd: np.ndarray          # rad/s^2, true acceleration
    speed: np.ndarray        # m/s
    grf: np.ndarray          # N, vertical force of the same foot (heel-strike events)
    dt: float                # s, sample period
    noise_rad: float         # std of the added noise, rad
    bits: int                # encoder resolution

    @property
    def r(self) -> float:
        """The true measurement variance: noise plus quantisation (LSB^2 / 12)."""
        lsb = 2.0 * math.pi / 2**self.bits
        return self.noise_rad ** 2 + lsb ** 2 / 12.0

    def constant_speed(self) -> np.ndarray:
        """Per sample: walking and the speed unchanged for CONST_WINDOW_S either side."""
        k = max(1, int(round(CONST_WINDOW_S / self.dt)))
        sp = self.speed
        n = len(sp)
        lo = np.array([sp[max(0, i - k):i + k + 1].min() for i in range(0, n, k)])
        hi = np.array([sp[max(0, i - k):i + k + 1].max() for i in range(0, n, k)])
        ok_blocks = (hi - lo <= CONST_TOL_MPS) & (lo > 0)
        ok = np.repeat(ok_blocks, k)[:n]
        return ok & (sp > 0)


def walk_signal(joint: str = "hip", seconds: float = 100.0, rate_hz: float = 1000.0,
                noise_deg: float = 0.3, bits: int = 14, hold_s: float = 15.0,
                ramp_s: float = 3.0, stand_s: float = 2.0, seed: int = 1,
                profile: Any = None) -> WalkSignal:
    """The wearer walking Yan 2017's speeds (2.4-3.4-4.4-3.4-2.4 km/h, ``hold_s`` each,
    ``ramp_s`` ramps), one leg's ``joint`` sampled at ``rate_hz`` with ``noise_deg`` of
    Gaussian noise and ``bits``-bit quantisation (deterministic for ``seed``)."""
    from gaitsync.devices.config import SCHEMA
    from gaitsync.devices.profiles import yan2017
    from gaitsync.devices.wearer import JOINTS, Wearer
    if joint not in JOINTS:
        raise ValueError(f"joint {joint!r}: expected one of {', '.join(JOINTS)}")
    cfg = {k: v[1] for k, v in SCHEMA["emulator.wearer"].items()}
    prof = profile or yan2017(hold_s=hold_s, ramp_s=ramp_s, stand_s=stand_s)
    w = Wearer(cfg, prof, seed=seed, actuated_joint=joint)
    ji = JOINTS.index(joint)
    sub = max(1, int(round(WEARER_RATE_HZ / rate_hz)))
    n = int(round(seconds * WEARER_RATE_HZ)) // sub
    cols = np.zeros((5, n))
    step = w.step
    for i in range(n):
        for _ in range(sub):
            step(1.0 / WEARER_RATE_HZ, 0.0, 0.0)
        cols[:, i] = (w.q[0][ji], w.qd[0][ji], w.qdd[0][ji], w.speed, w.grf[0])
    rng = np.random.default_rng(seed + 1000)
    noise = math.radians(noise_deg)
    lsb = 2.0 * math.pi / 2**bits
    theta = np.round((cols[0] + noise * rng.standard_normal(n)) / lsb) * lsb
    return WalkSignal(joint=joint, theta=theta, q=cols[0], qd=cols[1], qdd=cols[2],
                      speed=cols[3], grf=cols[4], dt=sub / WEARER_RATE_HZ, noise_rad=noise,
                      bits=bits)


def lag_ms(est: np.ndarray, true: np.ndarray, dt: float, max_lag_s: float = 0.1) -> float:
    """Lag of est behind true (ms, positive = late) at the cross-correlation peak."""
    max_lag = max(1, int(round(max_lag_s / dt)))
    e = est - np.mean(est)
    t = true - np.mean(true)
    n = len(e)
    if n <= 2 * max_lag + 1:
        return math.nan
    lags = np.arange(-max_lag, max_lag + 1)
    c = [float(np.dot(e[max_lag + lag:n - max_lag + lag], t[max_lag:n - max_lag])) for lag in lags]
    return float(lags[int(np.argmax(c))]) * dt * 1e3


def _longest_run(mask: np.ndarray) -> slice:
    idx = np.flatnonzero(mask)
    if not len(idx):
        return slice(0, 0)
    cuts = np.flatnonzero(np.diff(idx) > 1)
    starts = np.concatenate([[0], cuts + 1])
    ends = np.concatenate([cuts, [len(idx) - 1]])
    k = int(np.argmax(ends - starts))
    return slice(int(idx[starts[k]]), int(idx[ends[k]]) + 1)


def errors(sig: WalkSignal, vel: np.ndarray, acc: np.ndarray, mask: np.ndarray) -> dict[str, float]:
    """MAE, RMSE (% of the truth's RMS) and lag of a velocity / acceleration estimate over
    the samples in ``mask`` (the lag over its longest contiguous stretch)."""
    out: dict[str, float] = {}
    run = _longest_run(mask)
    for key, est, tr in (("vel", vel, sig.qd), ("acc", acc, sig.qdd)):
        e = est[mask] - tr[mask]
        out[f"{key}_mae"] = float(np.mean(np.abs(e)))
        out[f"{key}_rmse_pct"] = float(100.0 * np.sqrt(np.mean(e ** 2) / np.mean(tr[mask] ** 2)))
        out[f"{key}_lag_ms"] = lag_ms(est[run], tr[run], sig.dt)
    return out


def study(sig: WalkSignal, params: Any, skip_s: float, events: bool = True,
          qs: tuple[float, ...] = KALMAN_Q) -> dict[str, Any]:
    """Every method's figures on one signal: {"all": {method: errors}, "constant": ...}."""
    from gaitsync.estimator import KalmanFilter
    from gaitsync.tools.estim import run_joint
    fields = ("ao_dtheta", "ao_ddtheta", "kf_dvalue", "kf_ddvalue", "dtheta", "ddtheta")
    ev = sig.grf if events else None
    out = run_joint(params, sig.theta, ev, sig.dt, fields)
    scored = np.zeros(len(sig.theta), bool)
    scored[int(round(skip_s / sig.dt)):] = True
    scored &= sig.speed > 0
    masks = {"all": scored, "constant": scored & sig.constant_speed()}
    methods: dict[str, tuple[np.ndarray, np.ndarray]] = {
        "ao": (out["ao_dtheta"], out["ao_ddtheta"]),
        "kernel": (out["kf_dvalue"], out["kf_ddvalue"]),
        "estimate": (out["dtheta"], out["ddtheta"]),
    }
    for q in qs:
        k = KalmanFilter(q, r=sig.r).run(sig.theta, sig.dt)
        methods[f"kalman q={q:g}"] = (k["vel"], k["acc"])
    res: dict[str, Any] = {}
    for split, m in masks.items():
        if m.sum() < 10:
            continue
        res[split] = {name: errors(sig, v, a, m) for name, (v, a) in methods.items()}
        kal = {k: v for k, v in res[split].items() if k.startswith("kalman")}
        res[split]["kalman_best"] = {
            "vel_mae": min(v["vel_mae"] for v in kal.values()),
            "acc_mae": min(v["acc_mae"] for v in kal.values()),
            "acc_mae_lag_le_10ms": min((v["acc_mae"] for v in kal.values()
                                        if abs(v["acc_lag_ms"]) <= 10.0), default=math.nan),
        }
    return res


def demo_estimator_table() -> dict[str, Any]:
    """The [estimator] table of the example config (what ``gaitsync demo`` runs)."""
    import tomllib
    return tomllib.loads(EXAMPLE_CONFIG.read_text()).get("estimator", {})


@dataclasses.dataclass
class Case:
    name: str
    signal: dict[str, Any]       # walk_signal keyword arguments
    params: str                  # "defaults" (gaitsync estimate) or "demo" (config/gaitsync.toml)
    skip_s: float = 30.0


CASES = (
    Case("hip 0.1 deg 1 kHz", {"joint": "hip", "noise_deg": 0.1}, "defaults"),
    Case("hip 0.5 deg 1 kHz", {"joint": "hip", "noise_deg": 0.5}, "defaults"),
    Case("hip 0.5 deg 100 Hz", {"joint": "hip", "noise_deg": 0.5, "rate_hz": 100.0}, "defaults"),
    Case("ankle 0.5 deg 1 kHz", {"joint": "ankle", "noise_deg": 0.5}, "demo"),
    Case("demo ankle (clean 14-bit)", {"joint": "ankle", "noise_deg": 0.0, "hold_s": 6.0,
                                       "ramp_s": 2.5, "seconds": 42.0}, "demo", skip_s=17.0),
)


def case_params(case: Case) -> Any:
    from gaitsync.params import EstimatorParams
    from gaitsync.tools.estim import params_from_table
    if case.params == "demo":
        return params_from_table(demo_estimator_table())
    return EstimatorParams().to_cdata()


def run_cases(cases: tuple[Case, ...] = CASES, seed: int = 1,
              seconds: float | None = None) -> dict[str, Any]:
    res = {}
    for c in cases:
        kw = dict(c.signal, seed=seed)
        if seconds is not None and "seconds" not in c.signal:
            kw["seconds"] = seconds
        sig = walk_signal(**kw)
        events = c.params == "demo"
        res[c.name] = {"signal": kw, "params": c.params,
                       **study(sig, case_params(c), c.skip_s, events=events)}
    return res


def beats_kalman(res: dict[str, Any]) -> dict[str, bool]:
    """Issue 11's criteria on one split of ``study``: the estimate's velocity and acceleration
    MAE no worse than the best Kalman setting at any lag, lag <= 5 ms, and its acceleration
    MAE <= 0.5 x the best Kalman setting lagging <= 10 ms."""
    e, b = res["estimate"], res["kalman_best"]
    return {"vel": e["vel_mae"] <= b["vel_mae"], "acc": e["acc_mae"] <= b["acc_mae"],
            "lag": abs(e["vel_lag_ms"]) <= 5.0 and abs(e["acc_lag_ms"]) <= 5.0,
            "acc_fast": not e["acc_mae"] > 0.5 * b["acc_mae_lag_le_10ms"]}


def add_arguments(parser) -> None:
    parser.add_argument("--seed", type=int, default=1, help="wearer and noise seed")
    parser.add_argument("--seconds", type=float, default=None,
                        help="walk duration of the hip cases (default 100 s)")


def print_table(res: dict[str, Any]) -> None:
    print("derivatives: wearer model (Winter curves, 1.7 % stride / 3 % amplitude variability) "
          "through Yan 2017's speeds; Kalman r = true noise + quantisation variance")
    for name, r in res.items():
        for split in ("all", "constant"):
            if split not in r:
                continue
            print(f"  {name} [{r['params']} params], {split} "
                  f"{'speed' if split == 'constant' else 'walking'}:")
            print(f"    {'method':16s} {'vel MAE':>9s} {'RMSE %':>7s} {'lag ms':>7s} "
                  f"{'acc MAE':>9s} {'RMSE %':>7s} {'lag ms':>7s}")
            for m, e in r[split].items():
                if m == "kalman_best":
                    continue
                print(f"    {m:16s} {e['vel_mae']:9.4f} {e['vel_rmse_pct']:7.1f} "
                      f"{e['vel_lag_ms']:7.0f} {e['acc_mae']:9.3f} {e['acc_rmse_pct']:7.1f} "
                      f"{e['acc_lag_ms']:7.0f}")
            b = r[split]["kalman_best"]
            e = r[split]["estimate"]
            print(f"    best Kalman: vel MAE {b['vel_mae']:.4f}, acc MAE {b['acc_mae']:.3f}, "
                  f"acc MAE lagging <= 10 ms {b['acc_mae_lag_le_10ms']:.3f}; estimate / best: "
                  f"vel x{e['vel_mae'] / b['vel_mae']:.2f}, acc x{e['acc_mae'] / b['acc_mae']:.2f}, "
                  f"acc / best lagging <= 10 ms x"
                  f"{e['acc_mae'] / b['acc_mae_lag_le_10ms']:.2f}")


def run(args) -> int:
    res = run_cases(seed=args.seed, seconds=args.seconds)
    if getattr(args, "json", False):
        print(json.dumps(res, indent=1))
    else:
        print_table(res)
    return 0
