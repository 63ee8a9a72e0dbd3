"""``gaitsync tune``: search the oscillator and phase-learning parameters on recordings.

Yan et al. 2017 section 4.4 names the limitation: parameters were tuned by trial and
error. This command searches them automatically over one or many recordings:

- inputs: daemon logs (``.mcap``: every joint's logged estimator inputs, exactly as fed)
  or CSV recordings (``time_s`` plus signal columns: for ``--event peak`` the thigh/hip
  angle ``*angle*_deg`` / ``*_rad`` columns, for ``--event heel-strike`` the foot-force
  ``Ftot_*_N`` columns; ``--columns`` picks others). A force signal is fed to the
  oscillators divided by its 95th percentile (about body weight per foot) and to the
  event detector in N. Non-uniform timestamps are fed with their actual dt.
- reference events (independent of the parameters being tuned): a ``STEM_events.csv``
  beside a CSV (``time_s, leg|foot, event``: the HS rows of that side), else found
  offline on the whole signal (hip peaks: maxima of the lightly smoothed angle at least
  0.6 median strides apart; heel strikes: the force rising through 40 N after being
  below 20 N);
- score of one signal: RMSE of the phase error at the reference events after the
  warm-up (the error is the estimated phase minus Yan's benchmark phase, linear between
  reference events, with the constant offset between the two event conventions removed by
  its circular mean), plus ``--jitter-weight`` x the frequency jitter (SD of omega within
  each stride over its mean, averaged over strides); the score of a set of files is the
  mean over their signals;
- search: the starting parameters (``--preset``, default gaitsync-hip for peaks and
  gaitsync-vgrf for heel strikes: gaitsync.params.PRESETS), then random samples (log-uniform around the start within bounds), then
  Gaussian refinement around the best with a shrinking step; ``--budget`` evaluations per
  search, evaluated by the batch C estimator in ``--jobs`` processes; progress on stderr;
- cross-validation: the files are split into folds (one file per fold up to
  ``--folds``; a single file is split into its first and second half); each fold tunes on
  the other folds and scores default and tuned parameters on the held-out one. The
  parameters written to ``-o`` are then tuned on all files, in the estimator params
  format of ``gaitsync.params`` (every key explicit), read by ``gaitsync estimate
  --params`` and ``gaitsync log replay --params``; ``--format config`` writes the same
  tables under ``[estimator.*]``, a daemon config (fragment) that ``gaitsync run`` and
  ``gaitsync config check`` accept.

Example: ``gaitsync tune ../shared/data/real/tum_walk_*.csv --event peak --budget 80 -o hip.toml``
"""
from __future__ import annotations

import argparse
import csv
import json
import math
import os
import pathlib
import sys
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

__all__ = ["Signal", "load_signals", "SPACE", "score_signal", "tune", "register", "run"]

TWO_PI = 2.0 * math.pi

# name, kind ('log' or 'lin' or 'int'), low, high; 'beta' only for peaks
SPACE = [
    ("ao.nu_phi", "log", 0.2, 30.0),
    ("ao.nu_omega", "log", 0.2, 30.0),
    ("ao.eta", "log", 0.05, 8.0),
    ("ao.harmonics", "int", 1, 7),
    ("phase.kp", "log", 0.05, 2.0),
    ("phase.rho", "lin", 0.4, 0.9),
    ("phase.beta", "lin", 0.0, 0.9),
]


@dataclass
class Signal:
    """One estimator input stream with its reference events."""
    name: str          # file:column
    file: str
    theta: np.ndarray
    ev: np.ndarray | None
    dt: np.ndarray
    t: np.ndarray      # time of each sample from the start (sum of dt), s
    events_t: np.ndarray  # reference event times, s

    def part(self, a: float, b: float, label: str) -> "Signal":
        m = (self.t >= a) & (self.t < b)
        e = self.events_t[(self.events_t >= a) & (self.events_t < b)]
        t0 = self.t[m][0]
        return Signal(f"{self.name}[{label}]", f"{self.file}[{label}]", self.theta[m],
                      None if self.ev is None else self.ev[m], self.dt[m], self.t[m] - t0,
                      e - t0)


# -- reference events ----------------------------------------------------------------------
def offline_peaks(t: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Hip-angle peak times found on the whole signal (non-causal)."""
    ok = np.isfinite(x)
    if ok.sum() < 10:
        return np.zeros(0)
    x = np.interp(t, t[ok], x[ok])
    dt = float(np.median(np.diff(t)))
    k = max(1, int(round(0.03 / dt)))          # 60 ms moving average
    xs = np.convolve(x, np.ones(2 * k + 1) / (2 * k + 1), mode="same")
    cand = np.flatnonzero((xs[1:-1] > xs[:-2]) & (xs[1:-1] >= xs[2:])) + 1
    cand = cand[xs[cand] > np.mean(xs)]
    if len(cand) < 3:
        return t[cand]
    # stride estimate from the autocorrelation-free heuristic: median spacing of the
    # highest half of the candidates
    order = np.argsort(-xs[cand])
    chosen: list[int] = []
    spacing = np.median(np.diff(np.sort(cand[order[: max(3, len(order) // 2)]])))
    mind = 0.6 * spacing
    for i in order:
        c = cand[i]
        if all(abs(c - d) >= mind for d in chosen):
            chosen.append(int(c))
    return np.sort(t[np.array(chosen)])


def offline_heel_strikes(t: np.ndarray, f: np.ndarray, on: float = 40.0,
                         off: float = 20.0) -> np.ndarray:
    out, contact = [], True
    for i in range(len(f)):
        v = f[i]
        if not np.isfinite(v):
            continue
        if contact and v < off:
            contact = False
        elif not contact and v >= on:
            contact = True
            out.append(t[i])
    return np.array(out)


def _events_csv(path: pathlib.Path, side: str) -> np.ndarray | None:
    ev = path.with_name(path.stem + "_events.csv")
    if not ev.exists():
        return None
    with open(ev) as f:
        rows = list(csv.DictReader(f))
    key = "leg" if rows and "leg" in rows[0] else "foot"
    out = [float(r["time_s"]) for r in rows if r.get(key, "").upper() == side
           and r.get("event", "").upper() == "HS"]
    return np.array(sorted(out))


# -- loading ------------------------------------------------------------------------------
def _csv_signals(path: pathlib.Path, event: str, columns: list[str] | None) -> list[Signal]:
    from gaitsync.cli import CliError
    with open(path, newline="") as f:
        reader = csv.reader(f)
        try:
            header = next(reader)
        except StopIteration:
            raise CliError(f"{path}: empty CSV") from None
        try:
            data = np.array([[float(x) if x not in ("", "nan", "NaN") else np.nan for x in r]
                             for r in reader if r], dtype=float)
        except ValueError as exc:
            raise CliError(f"{path}: not a numeric CSV recording: {exc}") from None
    if "time_s" not in header:
        raise CliError(f"{path}: no time_s column (columns: {', '.join(header[:8])}...)")
    t = data[:, header.index("time_s")]
    t = t - t[0]
    if columns:
        cols = columns
    elif event == "peak":
        cols = [h for h in header if "thigh_angle" in h or h.startswith("hip") and
                ("_deg" in h or "_rad" in h) and "vendor" not in h]
    else:
        cols = [h for h in header if h.startswith("Ftot")]
    cols = [c for c in cols if c in header]
    if not cols:
        raise CliError(f"{path}: no column for --event {event} (use --columns; columns: "
                       f"{', '.join(header[:10])}...)")
    d = np.diff(t)
    dt = np.concatenate([[np.median(d)], d])
    out = []
    for c in cols:
        x = data[:, header.index(c)]
        side = "R" if ("_R" in c or c.endswith("R")) else "L"
        if event == "peak":
            theta = x * (math.pi / 180.0) if c.endswith("_deg") else x
            ev = None
            ref = _events_csv(path, side)
            if ref is None:
                ref = offline_peaks(t, theta)
        else:
            scale = float(np.nanpercentile(x, 95)) or 1.0
            theta, ev = x / scale, x
            ref = _events_csv(path, side)
            if ref is None:
                ref = offline_heel_strikes(t, x)
        out.append(Signal(f"{path.name}:{c}", str(path), theta, ev, dt, t, ref))
    return out


def _log_signals(path: pathlib.Path, event: str) -> list[Signal]:
    from gaitsync.cli import CliError
    from gaitsync.tools.logread import LogError, open_log
    try:
        dlog = open_log(path)
    except LogError as exc:
        raise CliError(str(exc)) from None
    out = []
    for j in range(dlog.n_joints):
        theta = dlog.joint(j, "fed_angle_rad").copy()
        ev = dlog.joint(j, "fed_ev").copy()
        dt = dlog.joint(j, "fed_dt_s").copy()
        t = np.cumsum(np.where(np.isfinite(dt) & (dt > 0), dt, 0.0))
        if event == "peak":
            ref = offline_peaks(t, theta)
        else:
            if not np.isfinite(ev).any():
                raise CliError(f"{path}: joint {j} has no event signal (fed_ev) for heel strikes")
            ref = offline_heel_strikes(t, ev)
        out.append(Signal(f"{path.name}:{dlog.joint_names[j]}", str(path), theta, ev, dt, t, ref))
    return out


def load_signals(paths: list[str], event: str, columns: list[str] | None = None) -> list[Signal]:
    from gaitsync.cli import CliError
    out: list[Signal] = []
    for p in paths:
        path = pathlib.Path(p)
        if not path.is_file():
            raise CliError(f"{path}: no such file")
        if path.name.endswith("_events.csv"):
            print(f"gaitsync: note: {path.name} is an events file (reference events of its "
                  "recording), not a recording: not tuned on", file=sys.stderr)
            continue
        with open(path, "rb") as f:
            magic = f.read(8)
        if magic.startswith(b"\x89MCAP"):
            out += _log_signals(path, event)
        elif path.suffix.lower() == ".csv":
            out += _csv_signals(path, event, columns)
        else:
            raise CliError(f"{path}: neither an MCAP log nor a .csv recording")
    return out


# -- parameters ----------------------------------------------------------------------------
# the named preset the search starts from (``--preset``; tune() sets it before searching)
START_PRESET: dict[str, str | None] = {"name": None}


def start_table(event: str) -> dict[str, Any]:
    """The starting point: ``--preset`` (a gaitsync.params preset) or the default for the
    event: gaitsync-hip for peaks, gaitsync-vgrf for heel strikes. The force is fed to the
    oscillators scaled to ~1 (see the module doc), so for heel strikes the normaliser floor
    and the amplitude bound are the angle presets' (0.05, 0.02), not the vGRF's N."""
    name = START_PRESET["name"] or ("gaitsync-hip" if event == "peak" else "gaitsync-vgrf")
    if event == "peak":
        return {"preset": name, "phase": {"event": "peak"}}
    return {"preset": name, "ao": {"amp_floor": 0.05}, "gait": {"amp_min": 0.02},
            "phase": {"event": "heel-strike", "hs_on": 40.0, "hs_off": 20.0}}


def _space(event: str) -> list[tuple[str, str, float, float]]:
    return [s for s in SPACE if event == "peak" or s[0] != "phase.beta"]


def table_get(table: dict[str, Any], key: str, default: float) -> float:
    sec, name = key.split(".")
    return table.get(sec, {}).get(name, default)


def table_set(table: dict[str, Any], key: str, value: Any) -> dict[str, Any]:
    out = json.loads(json.dumps(table))
    sec, name = key.split(".")
    out.setdefault(sec, {})[name] = value
    return out


def start_vector(event: str) -> dict[str, float]:
    from gaitsync.tools.estim import params_from_table
    p = params_from_table(start_table(event))[0]
    vals = {}
    for key, _k, _lo, _hi in _space(event):
        sec, name = key.split(".")
        vals[key] = float(getattr(getattr(p, sec), name))
    return vals


def vector_table(event: str, vec: dict[str, float]) -> dict[str, Any]:
    t = start_table(event)
    for key, kind, _lo, _hi in _space(event):
        v = vec[key]
        t = table_set(t, key, int(round(v)) if kind == "int" else float(v))
    return t


# -- scoring ---------------------------------------------------------------------------------
def score_signal(sig: Signal, params: Any, warmup_s: float, jitter_weight: float) -> dict[str, float]:
    from gaitsync.tools.estim import run_joint
    from gaitsync.tools.metrics import wrap_pi
    r = run_joint(params, sig.theta, sig.ev, sig.dt, ("phase", "omega", "converged"))
    ev = sig.events_t
    ev = ev[ev >= warmup_s]
    if len(ev) < 3:
        return {"rmse": math.pi, "jitter": 1.0, "score": math.pi + jitter_weight, "events": 0}
    t = sig.t
    i0, i1 = np.searchsorted(t, ev[0]), np.searchsorted(t, ev[-1])
    tt = t[i0:i1]
    k = np.searchsorted(ev, tt, side="right") - 1
    k = np.clip(k, 0, len(ev) - 2)
    lin = TWO_PI * (tt - ev[k]) / (ev[k + 1] - ev[k])
    ph = r["phase"][i0:i1]
    d = wrap_pi(ph - lin)
    ok = np.isfinite(d)
    if not ok.any():
        return {"rmse": math.pi, "jitter": 1.0, "score": math.pi + jitter_weight, "events": 0}
    offset = float(np.angle(np.mean(np.exp(1j * d[ok]))))
    at = np.searchsorted(t, ev[:-1])
    e_ev = wrap_pi(r["phase"][at] - offset)
    rmse = float(np.sqrt(np.mean(e_ev ** 2)))
    om = r["omega"]
    jit = []
    for a, b in zip(np.searchsorted(t, ev[:-1]), np.searchsorted(t, ev[1:])):
        seg = om[a:b]
        if len(seg) > 2 and np.mean(seg) > 0:
            jit.append(float(np.std(seg) / np.mean(seg)))
    jitter = float(np.mean(jit)) if jit else 1.0
    return {"rmse": rmse, "jitter": jitter, "score": rmse + jitter_weight * jitter,
            "events": int(len(e_ev)), "offset": offset}


_WORK: dict[str, Any] = {}


def _init_worker(signals: list[Signal], warmup: float, jw: float) -> None:
    _WORK.update(signals=signals, warmup=warmup, jw=jw)


def _eval(job: tuple[dict[str, Any], list[int]]) -> float:
    from gaitsync.config import ConfigError
    from gaitsync.tools.estim import params_from_table
    table, which = job
    try:
        p = params_from_table(table)
    except ConfigError:
        return math.inf
    sigs = _WORK["signals"]
    return float(np.mean([score_signal(sigs[i], p, _WORK["warmup"], _WORK["jw"])["score"]
                          for i in which]))


class Progress:
    def __init__(self, total: int, label: str, stream=None):
        self.total, self.label, self.n = total, label, 0
        self.stream = stream if stream is not None else sys.stderr
        self.best = math.inf
        self.t0 = time.monotonic()

    def update(self, k: int, best: float) -> None:
        self.n += k
        self.best = min(self.best, best)
        w = 30
        fill = int(w * self.n / max(self.total, 1))
        el = time.monotonic() - self.t0
        self.stream.write(f"\r{self.label} [{'#' * fill}{'.' * (w - fill)}] {self.n}/{self.total}"
                          f" best {self.best:.4f} {el:5.1f} s")
        self.stream.flush()

    def close(self) -> None:
        self.stream.write("\n")
        self.stream.flush()


def _propose(rng: np.random.Generator, event: str, center: dict[str, float], spread: float,
             ) -> dict[str, float]:
    out = {}
    for key, kind, lo, hi in _space(event):
        c = center[key]
        if kind == "log":
            v = math.exp(math.log(max(c, lo)) + spread * rng.standard_normal())
        elif kind == "int":
            v = c + rng.integers(-1, 2) * (1 if spread > 0.3 or rng.random() < 0.3 else 0)
        else:
            v = c + spread * 0.3 * (hi - lo) * rng.standard_normal()
        out[key] = float(min(max(v, lo), hi))
    return out


def search(pool: Any, event: str, which: list[int], budget: int, seed: int,
           label: str, batch: int) -> tuple[dict[str, float], float, float]:
    """(best vector, its score, the start's score) on the signals ``which``."""
    rng = np.random.default_rng(seed)
    start = start_vector(event)
    prog = Progress(budget, label)
    s0 = pool.map(_eval, [(vector_table(event, start), which)])[0]
    best, best_s = start, s0
    prog.update(1, s0)
    done = 1
    n_random = max(0, budget // 2 - 1)
    while done < budget:
        k = min(batch, budget - done)
        if done < n_random:
            cands = [_propose(rng, event, start, 1.2) for _ in range(k)]
        else:
            frac = (done - n_random) / max(budget - n_random, 1)
            spread = 0.5 * (1.0 - frac) + 0.05
            cands = [_propose(rng, event, best, spread) for _ in range(k)]
        scores = pool.map(_eval, [(vector_table(event, c), which) for c in cands])
        for c, s in zip(cands, scores):
            if s < best_s:
                best, best_s = c, s
        done += k
        prog.update(k, best_s)
    prog.close()
    return best, best_s, s0


def folds_of(signals: list[Signal], n_folds: int) -> tuple[list[Signal], list[list[int]]]:
    files = sorted({s.file for s in signals})
    if len(files) == 1:
        # one file: first half / second half in time
        halves = []
        for s in signals:
            mid = s.t[-1] / 2
            halves += [s.part(0.0, mid, "1st half"), s.part(mid, s.t[-1] + 1, "2nd half")]
        signals = halves
        files = sorted({s.file for s in signals})
    k = min(n_folds, len(files))
    groups = [files[i::k] for i in range(k)]
    return signals, [[i for i, s in enumerate(signals) if s.file in g] for g in groups]


def tune(paths: list[str], event: str = "peak", budget: int = 60, jobs: int | None = None,
         folds: int = 5, seed: int = 0, warmup_s: float = 10.0, jitter_weight: float = 1.0,
         columns: list[str] | None = None, cross_validate: bool = True,
         preset: str | None = None) -> dict[str, Any]:
    import multiprocessing as mp

    from gaitsync.tools.estim import params_from_table
    START_PRESET["name"] = preset
    signals = load_signals(paths, event, columns)
    if not signals:
        from gaitsync.cli import CliError
        raise CliError("no signals to tune on")
    sigs, fold_idx = folds_of(signals, folds)
    jobs = jobs or min(os.cpu_count() or 1, 4)
    ctx = mp.get_context("fork")
    result: dict[str, Any] = {"event": event, "budget": budget, "signals": [s.name for s in sigs],
                              "folds": []}
    with ctx.Pool(jobs, initializer=_init_worker, initargs=(sigs, warmup_s, jitter_weight)) as pool:
        if cross_validate and len(fold_idx) > 1:
            for f, held in enumerate(fold_idx):
                train = [i for i in range(len(sigs)) if i not in held]
                best, best_s, s0 = search(pool, event, train, budget, seed + f,
                                          f"fold {f + 1}/{len(fold_idx)}", 2 * jobs)
                start_tab, best_tab = vector_table(event, start_vector(event)), vector_table(event, best)
                held_scores = pool.map(_eval, [(start_tab, held), (best_tab, held)])
                p_def, p_best = params_from_table(start_tab), params_from_table(best_tab)
                detail = []
                for i in held:
                    d0 = score_signal(sigs[i], p_def, warmup_s, jitter_weight)
                    d1 = score_signal(sigs[i], p_best, warmup_s, jitter_weight)
                    detail.append({"signal": sigs[i].name, "default_rmse": d0["rmse"],
                                   "tuned_rmse": d1["rmse"], "default_jitter": d0["jitter"],
                                   "tuned_jitter": d1["jitter"], "events": d1["events"]})
                result["folds"].append({
                    "held_out": sorted({sigs[i].file for i in held}),
                    "train_score_default": s0, "train_score_tuned": best_s,
                    "held_score_default": held_scores[0], "held_score_tuned": held_scores[1],
                    "held_rmse_default": float(np.mean([d["default_rmse"] for d in detail])),
                    "held_rmse_tuned": float(np.mean([d["tuned_rmse"] for d in detail])),
                    "signals": detail, "params": best_tab})
        best, best_s, s0 = search(pool, event, list(range(len(sigs))), budget, seed + 99,
                                  "all files", 2 * jobs)
    result["final"] = {"score_default": s0, "score_tuned": best_s,
                       "table": vector_table(event, best)}
    if result["folds"]:
        fs = result["folds"]
        result["cv"] = {k: float(np.mean([f[k] for f in fs])) for k in
                        ("held_score_default", "held_score_tuned", "held_rmse_default",
                         "held_rmse_tuned")}
    return result


def write_params(path: pathlib.Path, res: dict[str, Any], form: str = "params") -> None:
    """``form`` params: the estimator params file (gaitsync.params); config: the same tables
    as a daemon config fragment (``[estimator.ao]`` ...), valid as a whole config."""
    import tomli_w

    from gaitsync.tools.estim import params_from_table, params_toml, params_values
    head = [f"# gaitsync tune --event {res['event']} --budget {res['budget']}",
            f"# signals: {', '.join(res['signals'])}",
            f"# score (RMSE at events + jitter penalty) on all files: default "
            f"{res['final']['score_default']:.4f} -> tuned {res['final']['score_tuned']:.4f}"]
    if "cv" in res:
        cv = res["cv"]
        head.append(f"# cross-validated held-out RMSE at events: default "
                    f"{cv['held_rmse_default']:.4f} rad -> tuned {cv['held_rmse_tuned']:.4f} rad")
    cdata = params_from_table(res["final"]["table"])
    if form == "config":
        body = tomli_w.dumps({"estimator": params_values(cdata)})
    else:
        body = params_toml(cdata)
    text = "\n".join(head) + "\n" + body
    tmp = path.with_name(path.name + ".part")
    tmp.write_text(text)
    tmp.replace(path)


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "tune", help="tune the estimator parameters on logs / CSV recordings (cross-validated)",
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("files", nargs="+", metavar="FILE", help="daemon logs (.mcap) or CSV recordings")
    p.add_argument("--event", choices=["peak", "heel-strike"], default="peak")
    p.add_argument("--budget", type=int, default=60, help="evaluations per search (default 60)")
    p.add_argument("--jobs", type=int, default=None, help="worker processes (default: cores)")
    p.add_argument("--folds", type=int, default=5)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--warmup", type=float, default=10.0, help="seconds not scored (default 10)")
    p.add_argument("--jitter-weight", type=float, default=1.0,
                   help="rad of score per unit relative omega SD within strides (default 1)")
    p.add_argument("--columns", nargs="+", help="CSV columns to use")
    p.add_argument("--preset", default=None, metavar="NAME",
                   help="start from this named configuration (yan2017-hip, yan2017-vgrf, "
                        "ronsse2013, lintzen, gaitsync-hip, gaitsync-vgrf, "
                        "gaitsync-heel-strike)")
    p.add_argument("--no-cv", action="store_true", help="skip the cross-validation")
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    p.add_argument("--format", choices=["params", "config"], default="params",
                   help="params: estimator params file (gaitsync estimate --params, log replay "
                        "--params); config: the same tables under [estimator.*], a daemon "
                        "config (fragment) for gaitsync run")
    p.add_argument("-o", "--output", required=True, help="params TOML to write")
    p.set_defaults(func=run)


def run(args) -> int:
    from gaitsync.cli import CliError
    from gaitsync.tools.export import safe_output
    if args.budget < 2:
        raise CliError(f"--budget {args.budget}: needs at least 2 evaluations")
    from gaitsync.params import PRESETS
    if args.preset is not None and args.preset not in PRESETS:
        raise CliError(f"--preset {args.preset}: unknown (known: {', '.join(PRESETS)})")
    out = safe_output(args.output, [pathlib.Path(f) for f in args.files])
    res = tune(args.files, "peak" if args.event == "peak" else "heel-strike", args.budget,
               args.jobs, args.folds, args.seed, args.warmup, args.jitter_weight, args.columns,
               not args.no_cv, args.preset)
    write_params(out, res, args.format)
    if args.json:
        print(json.dumps(res))
        return 0
    for f, fold in enumerate(res["folds"]):
        print(f"fold {f + 1}: held out {', '.join(fold['held_out'])}: RMSE at events "
              f"{fold['held_rmse_default']:.4f} -> {fold['held_rmse_tuned']:.4f} rad, score "
              f"{fold['held_score_default']:.4f} -> {fold['held_score_tuned']:.4f}")
    if "cv" in res:
        cv = res["cv"]
        print(f"cross-validated (held-out mean): RMSE at events {cv['held_rmse_default']:.4f} -> "
              f"{cv['held_rmse_tuned']:.4f} rad; score {cv['held_score_default']:.4f} -> "
              f"{cv['held_score_tuned']:.4f}")
    fin = res["final"]
    print(f"all files: score {fin['score_default']:.4f} -> {fin['score_tuned']:.4f}; wrote {out}")
    return 0
