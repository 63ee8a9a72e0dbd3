"""``gaitsync bench accuracy --matrix``: the estimator's robustness matrix (issue 10).

Rows: input kind (hip angle with peak events; vertical GRF with heel strikes; ankle angle
with insole heel strikes, the daemon's configuration) x rate {100, 200, 1000 Hz} x noise
{0, 0.1, 0.3, 0.5 deg} with 14-bit quantisation x cadence {constant, Yan ramps, abrupt
+-35 % steps within two strides} x history {cold start, 1 min and 25 min standing first,
NaN dropouts, offset drift}; ``--seeds`` walks per row (``gaitsync.signals.gait_input``,
seeded, exact truth). Each walk runs through the C estimator in one ``gs_gait_run`` batch
(the standing before it without per-tick outputs); rows run in ``--jobs`` processes.

Columns, over the scored walk (after its first WARMUP_STRIDES strides, before its last two):
- RMSE of the phase at the TRUE events, AO (the estimator's phase, Yan eq 11) and the
  Lenzi and Ferris baselines from the same run, split constant / transition (Yan ramps)
  / step (the ten strides after an abrupt step); pooled over the seeds;
- jump: the largest step of the AO phase error between two ticks beyond its step the tick
  before (a discontinuity such as Yan's Table 1 gap, not a slope) at the stride
  transitions (-0.05 to +0.35 stride around each true event, which covers the detection
  and the start of the learning), outside the stride after a dropout (rad, max over seeds);
- conv: strides from the walk's start until converged holds (90 % of the next 3 strides),
  max over seeds (-1: never); wrong: seconds converged on a wrong lock (the phase at the
  latest true event > 0.5 rad off, or omega > 25 % off), outside the ten strides after an
  abrupt step (there no causal estimator can know before the next event), summed over
  seeds;
- lock: seconds after the 3rd stride with omega below 0.6 or above 1.6 times the truth (a
  harmonic or sub-harmonic lock: 1/2, 2, ...; a pool lagging a 35 % cadence step stays
  inside), summed over seeds;
- missed / spurious: true events without an accepted event within 0.2 stride, and
  accepted events without a true one, summed over seeds.
"""
from __future__ import annotations

import itertools
import json
import math
import os
import time
from typing import Any

import numpy as np

from gaitsync.signals import (CADENCES, HISTORIES, KINDS, NOISES_DEG, RATES_HZ,
                              WARMUP_STRIDES, gait_input)

METHODS = (("ao", "phase"), ("lenzi", "phase_lenzi"), ("ferris", "phase_ferris"))
CLASSES = ("constant", "transition", "step")
WRONG_RAD = 0.5          # converged while the phase is this far off: a wrong lock
LOCK_LO, LOCK_HI = 0.6, 1.6  # omega / truth outside this: on a (sub-)harmonic (1/2, 2, ...)
MATCH_STRIDES = 0.2      # an accepted event within this fraction of a stride of a true one

# the subset `make test` runs (tests/estimator/test_est_matrix.py): one row per mechanism
SUITE_ROWS = (
    ("hip", 1000.0, 0.5, "constant", "cold"),     # noise-timed peaks at 1 kHz
    ("hip", 100.0, 0.5, "ramps", "cold"),         # ... and at 100 Hz, in Yan's ramps
    ("hip", 100.0, 0.1, "constant", "stand25m"),  # sub-harmonic lock after long standing
    ("hip", 1000.0, 0.3, "constant", "dropouts"),
    ("hip", 200.0, 0.1, "steps", "drift"),
    ("vgrf", 200.0, 0.1, "steps", "cold"),        # the gate at abrupt cadence steps
    ("vgrf", 100.0, 0.3, "constant", "stand1m"),
    ("ankle", 1000.0, 0.1, "ramps", "cold"),      # the daemon's configuration
)


def kind_params(kind: str, preset: str | None = None) -> Any:
    """The estimator parameters a user gets for this input kind: ``gaitsync.params``'
    default for the kind (or the named preset)."""
    from gaitsync.params import EstimatorParams, kind_defaults
    table: dict[str, Any] = dict(kind_defaults(kind))
    if preset:
        table = {"preset": preset, **{k: v for k, v in table.items() if k == "phase"}}
    return EstimatorParams(table)


def _wrap(x: np.ndarray) -> np.ndarray:
    return (x + np.pi) % (2 * np.pi) - np.pi


def score(g: Any, out: np.ndarray) -> dict[str, Any]:
    """The figures of one walk (``g``: gait_input) from the estimator's outputs ``out``
    over g's samples from ``g.n_prefix`` on."""
    dt, n0 = g.dt, g.n_prefix
    ph_true = g.phase_true[n0:]
    ev = g.events_t
    k_ev = np.round(ev / dt).astype(int) - n0
    T = np.diff(np.concatenate([ev, [g.walk_end_t]]))
    cls = np.array(g.event_class)
    scored = np.zeros(len(ev), bool)
    scored[WARMUP_STRIDES:len(ev) - 2] = True
    res: dict[str, Any] = {"sq": {}, "n": {}}
    for m, field in METHODS:
        e = _wrap(out[field][k_ev] - ph_true[k_ev])
        for c in CLASSES:
            sel = scored & (cls == c)
            res["sq"][f"{m}_{c}"] = float(np.sum(e[sel] ** 2))
            res["n"][f"{m}_{c}"] = int(sel.sum())
    t = (np.arange(len(out)) + n0) * dt
    a, b = k_ev[WARMUP_STRIDES], k_ev[-2]
    ok = np.zeros(len(out), bool)
    ok[a:b] = True
    for d0, d1 in g.dropouts:                       # the stride after a dropout: recovery
        ok[(t >= d0) & (t < d1 + float(np.max(T)))] = False
    # a jump is a step of the phase error between two ticks beyond its step the tick before
    # (a slope, e.g. omega still learning, is no jump); wrapped diffs: wraps cancel. At the
    # stride transitions: from just before each true event until its detection has been
    # learnt from (a fitted peak is accepted ~0.15-0.2 stride after it)
    near = np.zeros(len(out), bool)
    for j in range(WARMUP_STRIDES, len(ev) - 2):
        near[max(k_ev[j] - int(0.05 * T[j] / dt), 0):k_ev[j] + int(0.35 * T[j] / dt)] = True
    derr = _wrap(np.diff(out["phase"])) - _wrap(np.diff(ph_true))
    jump = np.abs(np.diff(derr))[(ok & near)[2:] & ok[1:-1] & ok[:-2]]
    res["jump"] = float(jump.max()) if len(jump) else 0.0
    conv = out["converged"].astype(bool)
    k_walk = k_ev[0]
    res["conv_strides"] = -1
    for j in range(len(ev) - 4):
        lo, hi = max(k_ev[j], k_walk), k_ev[j + 3]
        seg = conv[lo:hi]
        if len(seg) and seg.mean() >= 0.9:
            first = lo + int(np.argmax(seg))
            res["conv_strides"] = int(np.searchsorted(k_ev, first, side="right"))
            break
    # a wrong lock: converged while the phase at the latest true event is > 0.5 rad off or
    # omega is off by > 25 % (the phase between events may still bend while the pool learns)
    err_ev = np.abs(_wrap(out["phase"][k_ev] - ph_true[k_ev]))
    idx = np.clip(np.searchsorted(k_ev, np.arange(len(out)), side="right") - 1, 0, len(k_ev) - 1)
    w_true = g.omega_true[n0:]
    ratio = out["omega"] / np.where(w_true > 0, w_true, 1.0)
    walk = np.zeros(len(out), bool)
    walk[k_walk:k_ev[-2]] = True
    for j in np.flatnonzero(cls == "step"):
        walk[k_ev[j]:k_ev[j + 1] if j + 1 < len(k_ev) else len(walk)] = False
    wrong = (err_ev[idx] > WRONG_RAD) | (w_true > 0) & (np.abs(ratio - 1) > 0.25)
    res["wrong_conv_s"] = float(np.sum(conv & walk & wrong) * dt)
    late = np.zeros(len(out), bool)
    late[k_ev[3]:k_ev[-2]] = True
    bad_w = late & (w_true > 0) & ((ratio < LOCK_LO) | (ratio > LOCK_HI))
    res["lock_s"] = float(np.sum(bad_w) * dt)
    acc = np.flatnonzero(out["event"]) + n0
    t_acc = out["t_event"][out["event"] == 1] - dt            # gs clock: sample k at (k+1) dt
    t_acc = t_acc[(t_acc >= ev[WARMUP_STRIDES] - 0.5 * T[0]) & (t_acc < ev[-2])]
    del acc
    ev_sc = ev[WARMUP_STRIDES:-2]
    T_sc = T[WARMUP_STRIDES:-2]
    if len(t_acc):
        d_true = np.array([np.min(np.abs(t_acc - e)) for e in ev_sc])
    else:
        d_true = np.full(len(ev_sc), np.inf)
    res["missed"] = int(np.sum(d_true > MATCH_STRIDES * T_sc))
    spurious = 0
    for ta in t_acc:
        j = int(np.argmin(np.abs(ev - ta)))
        if abs(ev[j] - ta) > MATCH_STRIDES * T[min(j, len(T) - 1)]:
            spurious += 1
    res["spurious"] = spurious
    return res


def run_walk(spec: tuple, preset: str | None = None) -> dict[str, Any]:
    """One (kind, rate, noise, cadence, history, seed) through gs_gait_run."""
    from gaitsync.estimator import GaitEstimator
    kind, rate, noise, cadence, history, seed = spec
    g = gait_input(kind, rate, noise, cadence, history, seed)
    est = GaitEstimator(kind_params(kind, preset))
    n0 = g.n_prefix
    ev = g.ev
    if n0:
        est.run_final(g.theta[:n0], None if ev is None else ev[:n0], dt=g.dt)
    out = est.run(g.theta[n0:], None if ev is None else ev[n0:], dt=g.dt)
    res = score(g, out)
    res["spec"] = list(spec)
    return res


def aggregate(walks: list[dict[str, Any]]) -> dict[str, Any]:
    """Pool the seeds of one row."""
    row: dict[str, Any] = {}
    for m, _ in METHODS:
        for c in CLASSES:
            k = f"{m}_{c}"
            n = sum(w["n"][k] for w in walks)
            row[f"{k}_rad"] = math.sqrt(sum(w["sq"][k] for w in walks) / n) if n else None
    row["jump_rad"] = max(w["jump"] for w in walks)
    cs = [w["conv_strides"] for w in walks]
    row["conv_strides"] = -1 if -1 in cs else max(cs)
    for k in ("wrong_conv_s", "lock_s"):
        row[k] = sum(w[k] for w in walks)
    for k in ("missed", "spurious"):
        row[k] = sum(w[k] for w in walks)
    row["seeds"] = len(walks)
    return row


def _best_is_ao(row: dict[str, Any]) -> bool:
    for c in CLASSES:
        a = row.get(f"ao_{c}_rad")
        if a is None:
            continue
        if any(row.get(f"{m}_{c}_rad") is not None and row[f"{m}_{c}_rad"] <= a
               for m in ("lenzi", "ferris")):
            return False
    return True


def run_matrix(rows: list[tuple], seeds: int = 3, jobs: int | None = None,
               preset: str | None = None) -> list[dict[str, Any]]:
    """Every row x seed, in ``jobs`` processes; one aggregated dict per row."""
    import multiprocessing as mp
    specs = [(*r, s) for r in rows for s in range(1, seeds + 1)]
    # long inputs first: the pool then finishes evenly
    order = sorted(range(len(specs)), key=lambda i: -(_cost(specs[i])))
    jobs = jobs or min(os.cpu_count() or 1, 2)
    results: list[Any] = [None] * len(specs)
    if jobs > 1:
        with mp.get_context("fork").Pool(jobs) as pool:
            for i, r in zip(order, pool.imap(_run_star, [(specs[i], preset) for i in order])):
                results[i] = r
    else:
        for i in order:
            results[i] = run_walk(specs[i], preset)
    out = []
    for ri, r in enumerate(rows):
        walks = results[ri * seeds:(ri + 1) * seeds]
        row = {"kind": r[0], "rate_hz": r[1], "noise_deg": r[2], "cadence": r[3],
               "history": r[4], **aggregate(walks)}
        row["ao_best"] = _best_is_ao(row)
        out.append(row)
    return out


def _run_star(a: tuple) -> dict[str, Any]:
    return run_walk(*a)


def _cost(spec: tuple) -> float:
    kind, rate, _n, _c, history, _s = spec
    stand = {"stand1m": 80.0, "stand25m": 1520.0}.get(history, 0.0)
    return rate * (stand * 0.3 + 100.0)   # standing runs without outputs: cheaper per tick


def all_rows(kinds=KINDS, rates=RATES_HZ, noises=NOISES_DEG, cadences=CADENCES,
             histories=HISTORIES) -> list[tuple]:
    return list(itertools.product(kinds, rates, noises, cadences, histories))


def _f(x: Any, w: int = 6, p: int = 3) -> str:
    if x is None:
        return " " * (w - 1) + "-"
    if isinstance(x, float):
        return f"{x:{w}.{p}f}"
    return f"{x:>{w}}"


def format_table(rows: list[dict[str, Any]]) -> str:
    head = (f"{'kind':5s} {'Hz':>4s} {'deg':>3s} {'cadence':8s} {'history':8s} |"
            f" {'AO c':>6s} {'Lz c':>6s} {'Fe c':>6s} | {'AO tr':>6s} {'Lz tr':>6s}"
            f" {'Fe tr':>6s} | {'AO st':>6s} {'Lz st':>6s} {'Fe st':>6s} | {'jump':>6s}"
            f" {'conv':>4s} {'wrong':>5s} {'lock':>5s} {'miss':>4s} {'spur':>4s} best")
    lines = [head, "-" * len(head)]
    for r in rows:
        cols = []
        for c in CLASSES:
            cols.append(" ".join(_f(r[f"{m}_{c}_rad"]) for m, _ in METHODS))
        lines.append(
            f"{r['kind']:5s} {r['rate_hz']:4.0f} {r['noise_deg']:3.1f} {r['cadence']:8s} "
            f"{r['history']:8s} | " + " | ".join(cols) +
            f" | {_f(r['jump_rad'], 6, 4)} {r['conv_strides']:4d} {r['wrong_conv_s']:5.1f}"
            f" {r['lock_s']:5.1f} {r['missed']:4d} {r['spurious']:4d} "
            f"{'AO' if r['ao_best'] else 'no'}")
    return "\n".join(lines)


def summary(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """Worst figures over the rows, against issue 10's targets."""
    def worst(key):
        v = [r[key] for r in rows if r.get(key) is not None]
        return max(v) if v else None
    return {"rows": len(rows),
            "ao_constant_worst_rad": worst("ao_constant_rad"),
            "ao_transition_worst_rad": worst("ao_transition_rad"),
            "ao_step_worst_rad": worst("ao_step_rad"),
            "jump_worst_rad": worst("jump_rad"),
            "conv_strides_worst": (-1 if any(r["conv_strides"] < 0 for r in rows)
                                   else worst("conv_strides")),
            "rows_ao_best": sum(r["ao_best"] for r in rows),
            "rows_lock": sum(r["lock_s"] > 0 for r in rows),
            "rows_wrong_conv": sum(r["wrong_conv_s"] > 0 for r in rows),
            "missed": sum(r["missed"] for r in rows),
            "spurious": sum(r["spurious"] for r in rows)}


# -- how the defaults were chosen: a search on training walks (other seeds than the matrix's)
TRAIN_SEEDS = (101, 102)
TRAIN_ROWS = [(r, n, c, h) for r in (100.0, 1000.0) for n in (0.1, 0.5)
              for c in CADENCES for h in ("cold", "stand1m", "dropouts", "drift")]
SEARCH_SPACE = {"ao.nu_phi": ("log", 0.5, 40.0), "ao.nu_omega": ("log", 0.5, 60.0),
                "ao.eta": ("log", 0.1, 8.0), "ao.harmonics": ("int", 2, 8),
                "phase.kp": ("log", 0.1, 1.5)}


def objective(walks: list[dict[str, Any]]) -> float:
    """Mean over walks of the AO's RMSE at events (constant + transition + step / 3) plus
    penalties: 0.05 rad per stride of learning beyond 5 (1 rad never), 0.1 rad per second
    converged on a wrong phase or on a wrong harmonic, 0.01 per missed or spurious event,
    0.5 x the jump beyond 0.01 rad."""
    tot = 0.0
    for w in walks:
        for c, wt in (("constant", 1.0), ("transition", 1.0), ("step", 1 / 3)):
            k = f"ao_{c}"
            if w["n"][k]:
                tot += wt * math.sqrt(w["sq"][k] / w["n"][k])
        cs = w["conv_strides"]
        tot += 0.05 * (max(cs - 5, 0) if cs > 0 else 20)
        tot += 0.1 * (w["wrong_conv_s"] + w["lock_s"]) + 0.01 * (w["missed"] + w["spurious"])
        tot += 0.5 * max(w["jump"] - 0.01, 0.0)
    return tot / max(len(walks), 1)


def _table(kind: str, vec: dict[str, float]) -> dict[str, Any]:
    from gaitsync.params import kind_defaults, merge_tables
    over: dict[str, Any] = {}
    for k, v in vec.items():
        sec, name = k.split(".")
        over.setdefault(sec, {})[name] = (int(round(v)) if SEARCH_SPACE[k][0] == "int"
                                          else float(v))
    return merge_tables(kind_defaults(kind), over)


def _walk_table(a: tuple) -> dict[str, Any]:
    from gaitsync.estimator import GaitEstimator
    from gaitsync.params import EstimatorParams
    table, spec = a
    g = gait_input(*spec)
    est = GaitEstimator(EstimatorParams(table))
    ev, n0 = g.ev, g.n_prefix
    if n0:
        est.run_final(g.theta[:n0], None if ev is None else ev[:n0], dt=g.dt)
    return score(g, est.run(g.theta[n0:], None if ev is None else ev[n0:], dt=g.dt))


def search_defaults(kind: str, budget: int = 60, jobs: int | None = None, seed: int = 0,
                    log=None) -> dict[str, Any]:
    """Random then shrinking local search of SEARCH_SPACE around the kind's current default,
    scored by ``objective`` on TRAIN_ROWS x TRAIN_SEEDS (never the matrix's seeds)."""
    import multiprocessing as mp
    from gaitsync.params import EstimatorParams, kind_defaults
    rng = np.random.default_rng(seed)
    p0 = EstimatorParams(kind_defaults(kind))
    start = {k: float(p0[k]) for k in SEARCH_SPACE}
    specs = [(kind, *r, sd) for r in TRAIN_ROWS for sd in TRAIN_SEEDS]
    with mp.get_context("fork").Pool(jobs or min(os.cpu_count() or 1, 2)) as pool:
        def evaluate(vec):
            return objective(pool.map(_walk_table, [(_table(kind, vec), sp) for sp in specs]))
        best, best_s = start, evaluate(start)
        s0 = best_s
        for i in range(budget):
            spread = 0.8 if i < budget // 3 else 0.35 * (1 - i / budget) + 0.05
            vec = {}
            for k, (typ, lo, hi) in SEARCH_SPACE.items():
                c = best[k]
                if typ == "log":
                    v = math.exp(math.log(c) + spread * rng.standard_normal())
                elif typ == "int":
                    v = c + int(rng.integers(-1, 2)) * (rng.random() < 0.4)
                else:
                    v = c + spread * 0.3 * (hi - lo) * rng.standard_normal()
                vec[k] = min(max(v, lo), hi)
            sc = evaluate(vec)
            if sc < best_s:
                best, best_s = vec, sc
                if log:
                    log(f"{i}: {sc:.4f} {json.dumps({k: round(v, 3) for k, v in vec.items()})}")
    return {"kind": kind, "start_score": s0, "score": best_s, "table": _table(kind, best)}


def add_arguments(parser) -> None:
    g = parser.add_argument_group("robustness matrix (--matrix)")
    g.add_argument("--matrix", action="store_true",
                   help="run the robustness matrix (rates x noise x cadence x history x kind)")
    g.add_argument("--kinds", default=",".join(KINDS), help="comma list of input kinds")
    g.add_argument("--rates", default=",".join(f"{r:g}" for r in RATES_HZ))
    g.add_argument("--noises", default=",".join(f"{n:g}" for n in NOISES_DEG),
                   help="noise levels, deg RMS")
    g.add_argument("--cadences", default=",".join(CADENCES))
    g.add_argument("--histories", default=",".join(HISTORIES))
    g.add_argument("--suite-rows", action="store_true",
                   help="only the rows `make test` checks (daemon/bench/matrix.py SUITE_ROWS)")
    g.add_argument("--jobs", type=int, default=None, help="processes (default: 2 or cores)")
    g.add_argument("--preset", default=None,
                   help="run every row with this named preset instead of the kind defaults")
    g.add_argument("--search-defaults", default=None, metavar="KIND",
                   help="search the oscillator gains of KIND's default on training walks "
                        "(TRAIN_SEEDS, not the matrix's seeds) and print the best table")
    g.add_argument("--budget", type=int, default=60, help="evaluations of --search-defaults")


def _split(s: str, conv=str) -> list:
    return [conv(x) for x in s.split(",") if x.strip()]


def run(args) -> int:
    from gaitsync.cli import CliError
    try:
        kinds, cads, hists = _split(args.kinds), _split(args.cadences), _split(args.histories)
        rates, noises = _split(args.rates, float), _split(args.noises, float)
    except ValueError as exc:
        raise CliError(f"--rates/--noises: {exc}") from None
    for name, vals, known in (("--kinds", kinds, KINDS), ("--cadences", cads, CADENCES),
                              ("--histories", hists, HISTORIES)):
        bad = [v for v in vals if v not in known]
        if bad:
            raise CliError(f"{name}: unknown {', '.join(bad)} (known: {', '.join(known)})")
    if args.preset:
        from gaitsync.params import PRESETS
        if args.preset not in PRESETS:
            raise CliError(f"--preset {args.preset}: unknown (known: {', '.join(PRESETS)})")
    if args.search_defaults:
        if args.search_defaults not in KINDS:
            raise CliError(f"--search-defaults {args.search_defaults}: unknown kind (known: "
                           f"{', '.join(KINDS)})")
        res = search_defaults(args.search_defaults, args.budget, args.jobs,
                              log=lambda m: print(m, flush=True))
        print(json.dumps(res, indent=1))
        return 0
    rows = list(SUITE_ROWS) if args.suite_rows else all_rows(kinds, rates, noises, cads, hists)
    t0 = time.monotonic()
    res = run_matrix(rows, args.seeds, args.jobs, args.preset)
    el = time.monotonic() - t0
    summ = summary(res)
    workload = (f"{len(rows)} rows x {args.seeds} seeds (gaitsync.signals.gait_input), "
                f"params: {args.preset or 'the kind defaults'}; {el:.1f} s wall")
    if args.json:
        print(json.dumps({"workload": workload, "summary": summ, "rows": res}, indent=1))
        return 0
    print(workload)
    print(format_table(res))
    print("worst rows: " + ", ".join(f"{k} {v:.4g}" if isinstance(v, float) else f"{k} {v}"
                                     for k, v in summ.items()))
    return 0
