"""``gaitsync bench estimator``: nanoseconds per estimator step, C vs the NumPy reference.

Workload: a 3-harmonic hip-like signal (period 1.1 s, 14-bit quantised, noise 2e-4 rad) at
1 kHz. Each configuration runs ``--ticks`` ticks through ``gs_gait_run`` in C (one cffi call,
no per-tick Python), ``--repeats`` times after a warm-up run; the figure is the median (min
also printed). ``*_ns_per_step`` runs without storing outputs (the cost of gs_gait_step);
``batch_*`` stores every output struct (what replay and tuning do). The NumPy reference
(tests/estimator/gs_reference.py, from the source tree: the papers' equations) runs the
papers' chain (oscillators, Yan's events, eqs 6-11, the baselines) on fewer ticks. Times are CPU time of the calling thread (time.thread_time), so that other processes
on a shared machine do not inflate them (cache and hyper-thread sharing still can). The
extension is built with the shipped flags (-O2, no -march).
"""
from __future__ import annotations

import importlib.util
import json
import pathlib
import time

import numpy as np

REFERENCE = pathlib.Path(__file__).resolve().parents[2] / "tests" / "estimator" / "gs_reference.py"

SHIFT = 3 * 2 * 3.141592653589793 / 90   # 3 kernel spacings, 0.209 rad

CONFIGS = {
    # name: (description, dict of EstimatorParams overrides)
    "full_pipeline": ("AO K=10 nu=17 (Lintzen) + kernel N=90 h=144 + gait phase + AO and kernel "
                      "derivatives + q_ref 3 kernels ahead + Lenzi/Ferris + Kalman",
                      {"ao": {"preset": "lintzen"}, "kernel": {"shift_rad": SHIFT}}),
    "full_pipeline_any_shift": ("the same with q_ref at 0.2 rad (not a whole number of kernel "
                                "spacings: second kernel evaluation)",
                                {"ao": {"preset": "lintzen"}, "kernel": {"shift_rad": 0.2}}),
    "full_pipeline_no_skip": ("the same as full_pipeline with every kernel evaluated "
                              "(skip_eps = 0)",
                              {"ao": {"preset": "lintzen"},
                               "kernel": {"shift_rad": SHIFT, "skip_eps": 0.0}}),
    "ronsse2013": ("AO K=6 nu=6 + kernel N=90 h=36 (Ronsse 2013)",
                   {"ao": {"preset": "ronsse"}, "kernel": {"preset": "ronsse"}}),
    "yan2017_hip": ("AO K=3 normalised + gait phase, no kernel filter (Yan 2017 hip)",
                    {"ao": {"preset": "yan_hip"}, "kernel": {"enabled": False}}),
    "yan2017_vgrf": ("AO K=5 normalised + heel-strike phase, no kernel (Yan 2017 insole)",
                     {"ao": {"preset": "yan_vgrf"}, "kernel": {"enabled": False},
                      "phase": {"event": "heel-strike"}}),
}


def signal(n: int) -> np.ndarray:
    from gaitsync.signals import periodic
    return periodic(duration_s=n / 1000.0, seed=5).theta


def time_c(params, theta, repeats: int, store: bool) -> list[float]:
    from gaitsync.estimator import GaitEstimator
    est = GaitEstimator(params)
    run = est.run if store else est.run_final
    run(theta[: min(len(theta), 20000)])                       # warm-up
    out = []
    for _ in range(repeats):
        est.reset()
        t0 = time.thread_time()
        run(theta)
        out.append((time.thread_time() - t0) / len(theta) * 1e9)
    return out


def load_reference():
    if not REFERENCE.is_file():
        return None
    spec = importlib.util.spec_from_file_location("gs_reference", REFERENCE)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def time_reference(ref, params, theta, repeats: int) -> list[float]:
    """The equation-level reference's oscillators + events + phase + baselines (its
    paper_pipeline) on the same input: what the C replaces."""
    out = []
    p = params.to_cdata()
    heel = params["phase.event"] == "heel-strike"
    for _ in range(repeats):
        t0 = time.thread_time()
        ref.paper_pipeline(theta, 1e-3, p.ao, p.phase.beta, p.phase.rho, p.phase.kp,
                           ev=theta if heel else None, threshold=p.phase.hs_on if heel else None)
        out.append((time.thread_time() - t0) / len(theta) * 1e9)
    return out


def add_arguments(parser) -> None:
    parser.add_argument("--ticks", type=int, default=200000, help="ticks per C run")
    parser.add_argument("--repeats", type=int, default=7, help="timed runs (median reported)")
    parser.add_argument("--ref-ticks", type=int, default=2000, help="ticks per NumPy run")
    parser.add_argument("--ref-repeats", type=int, default=3, help="NumPy runs")
    parser.add_argument("--no-reference", action="store_true", help="skip the NumPy runs")


def run(args) -> int:
    from gaitsync.cli import CliError
    from gaitsync.params import EstimatorParams

    if args.ticks < 1000 or args.repeats < 1:
        raise CliError("--ticks must be >= 1000 and --repeats >= 1")
    theta = signal(args.ticks)
    ref = None if args.no_reference else load_reference()
    res: dict = {"workload": f"{args.ticks} ticks at 1 kHz of a quantised 3-harmonic hip "
                             f"signal per run, median of {args.repeats} runs of thread CPU time, extension built "
                             f"-O2 without -march; NumPy reference on {args.ref_ticks} ticks"}
    rows = []
    for name, (desc, over) in CONFIGS.items():
        p = EstimatorParams(over)
        if p["phase.event"] == "heel-strike":
            p = p.replace(**{"phase.hs_on": 0.2, "phase.hs_off": 0.1})
        step = time_c(p, theta, args.repeats, store=False)
        batch = time_c(p, theta, args.repeats, store=True)
        res[f"{name}_ns_per_step"] = float(np.median(step))
        res[f"{name}_ns_per_step_min"] = float(np.min(step))
        res[f"{name}_batch_ns_per_tick"] = float(np.median(batch))
        res[f"{name}_batch_ticks_per_s"] = 1e9 / float(np.median(batch))
        r_ns = None
        if ref is not None and name not in ("full_pipeline_no_skip", "full_pipeline_any_shift"):
            r = time_reference(ref, p, theta[: args.ref_ticks], args.ref_repeats)
            r_ns = float(np.median(r))
            res[f"{name}_numpy_ns_per_step"] = r_ns
            res[f"{name}_numpy_over_c_ratio"] = r_ns / res[f"{name}_ns_per_step"]
        rows.append((name, desc, r_ns))
    if ref is None and not args.no_reference:
        res["numpy_reference"] = f"not available ({REFERENCE} not found)"
    if args.json:
        print(json.dumps(res, indent=1))
        return 0
    print(res["workload"])
    print(f"{'configuration':24s} {'ns/step':>9s} {'min':>8s} {'batch ticks/s':>14s} "
          f"{'NumPy ns/step':>14s} {'ratio':>8s}")
    for name, desc, r_ns in rows:
        ratio = f"{r_ns / res[name + '_ns_per_step']:8.0f}" if r_ns else f"{'-':>8s}"
        rn = f"{r_ns:14.0f}" if r_ns else f"{'-':>14s}"
        print(f"{name:24s} {res[name + '_ns_per_step']:9.1f} {res[name + '_ns_per_step_min']:8.1f} "
              f"{res[name + '_batch_ticks_per_s']:14.3g} {rn} {ratio}")
    for name, desc, _ in rows:
        print(f"  {name}: {desc}")
    if "numpy_reference" in res:
        print(f"  NumPy reference {res['numpy_reference']}")
    return 0
