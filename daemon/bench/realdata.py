"""``gaitsync bench accuracy --real [DIR]``: the estimator on recorded walking (issue 10).

Every recording of ``DIR`` (default ``../shared/data/real``, see its README): the thigh
angles of ``tum_walk_*`` (peaks; the oscillators track the angle) and the insole totals of
``GaCo*`` (heel strikes; the oscillators track the force), each leg a signal, fed at the
recording's own sample times (actual dt). The truth is the recording's offline heel strikes
(``*_events.csv``). The phase of each method (the estimator's, Lenzi's, Ferris's) at those
heel strikes is compared with 0 after removing the constant offset between the two event
conventions (a peak of the thigh is not a heel strike; initial contact comes before the
40 N crossing the insole files mark), and that offset is taken leave-one-recording-out: the
circular mean of the method's phase at the truth events of the OTHER recordings of the same
kind. The parameters are chosen without the scored recording as well: the named preset (by
default the kind's default, tuned on generated inputs only), or with ``--loo-tune BUDGET``
``gaitsync tune`` on the other recordings of the kind. The first ``WARMUP_S`` seconds (the
oscillators learning) are not scored.
"""
from __future__ import annotations

import csv
import json
import math
import pathlib
from typing import Any

import numpy as np

WARMUP_S = 10.0
ROOT = pathlib.Path(__file__).resolve().parents[2]
REAL_DATA = ROOT.parent / "shared" / "data" / "real"
METHODS = (("ao", "phase"), ("lenzi", "phase_lenzi"), ("ferris", "phase_ferris"))


def _read(path: pathlib.Path) -> dict[str, np.ndarray]:
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    head = rows[0]
    data = np.array([[float(x) if x else np.nan for x in r] for r in rows[1:] if r])
    return {h: data[:, i] for i, h in enumerate(head)}


def _events(path: pathlib.Path, side: str) -> np.ndarray:
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    key = "leg" if rows and "leg" in rows[0] else "foot"
    return np.array(sorted(float(r["time_s"]) for r in rows
                           if r[key] == side and r["event"] == "HS"))


def signals(root: pathlib.Path) -> list[dict[str, Any]]:
    """One dict per leg of every recording: name, recording, kind, t, theta, ev, truth."""
    out = []
    for path in sorted(root.glob("*.csv")):
        if path.name.endswith("_events.csv"):
            continue
        ev_path = path.with_name(path.stem + "_events.csv")
        if not ev_path.exists():
            continue
        d = _read(path)
        for side in ("L", "R"):
            if f"thigh_angle_{side}_deg" in d:
                kind, theta = "hip", np.deg2rad(d[f"thigh_angle_{side}_deg"])
                ev = None
            elif f"Ftot_{side}_N" in d:
                kind, theta = "vgrf", d[f"Ftot_{side}_N"]
                ev = theta
            else:
                continue
            t = d["time_s"] - d["time_s"][0]
            out.append({"name": f"{path.stem}:{side}", "recording": path.stem, "kind": kind,
                        "t": t, "theta": theta, "ev": ev,
                        "truth": _events(ev_path, side) - d["time_s"][0]})
    return out


def run_signal(sig: dict[str, Any], params: Any) -> dict[str, np.ndarray]:
    """Phases of the three methods at the truth events after the warm-up."""
    from gaitsync.estimator import GaitEstimator
    t = sig["t"]
    dt = np.diff(t, prepend=t[0] - np.median(np.diff(t)))
    out = GaitEstimator(params).run(sig["theta"], sig["ev"], dt=dt)
    truth = sig["truth"][(sig["truth"] >= WARMUP_S) & (sig["truth"] <= t[-1])]
    # the phase at a truth event: at the sample nearest it
    k = np.clip(np.searchsorted(t, truth), 1, len(t) - 1)
    k = np.where(np.abs(t[k - 1] - truth) < np.abs(t[k] - truth), k - 1, k)
    return {m: out[f][k] for m, f in METHODS}


def _circ_mean(x: np.ndarray) -> float:
    return float(np.angle(np.mean(np.exp(1j * x)))) if len(x) else 0.0


def _wrap(x: np.ndarray) -> np.ndarray:
    return (x + np.pi) % (2 * np.pi) - np.pi


def evaluate(root: pathlib.Path = REAL_DATA, preset: str | None = None,
             loo_tune: int = 0) -> dict[str, Any]:
    """Per signal RMSE (rad) of each method, leave-one-recording-out (module doc)."""
    from gaitsync.params import KIND_PRESETS, EstimatorParams
    sigs = signals(root)
    if not sigs:
        raise FileNotFoundError(f"{root}: no recordings with *_events.csv")
    phases: dict[str, dict[str, np.ndarray]] = {}
    used: dict[str, str] = {}
    for s in sigs:
        name = preset or KIND_PRESETS[s["kind"]]
        table: dict[str, Any] = {"preset": name}
        if loo_tune:
            table = _tuned_without(sigs, s, loo_tune, name)
        used[s["name"]] = name if not loo_tune else f"{name} + tune on the other recordings"
        phases[s["name"]] = run_signal(s, EstimatorParams(table))
    rows = []
    for s in sigs:
        others = [o for o in sigs if o["kind"] == s["kind"] and o["recording"] != s["recording"]]
        row: dict[str, Any] = {"signal": s["name"], "kind": s["kind"],
                               "events": int(len(phases[s["name"]]["ao"])),
                               "params": used[s["name"]]}
        for m, _ in METHODS:
            off = _circ_mean(np.concatenate([phases[o["name"]][m] for o in others])) \
                if others else 0.0
            e = _wrap(phases[s["name"]][m] - off)
            row[f"{m}_rmse_rad"] = float(np.sqrt(np.mean(e ** 2))) if len(e) else None
            row[f"{m}_offset_rad"] = off
        rows.append(row)
    return {"root": str(root), "warmup_s": WARMUP_S, "rows": rows}


def _tuned_without(sigs: list[dict[str, Any]], s: dict[str, Any], budget: int,
                   preset: str) -> dict[str, Any]:
    """``gaitsync tune`` (tools/tune.py) on the other recordings of s's kind."""
    from gaitsync.tools import tune as tn
    files = sorted({str(REAL_DATA / f"{o['recording']}.csv") for o in sigs
                    if o["kind"] == s["kind"] and o["recording"] != s["recording"]})
    event = "peak" if s["kind"] == "hip" else "heel-strike"
    res = tn.tune(files, event, budget, None, 1, 0, WARMUP_S, 1.0, None, False, preset)
    table = res["final"]["table"]
    if event == "heel-strike":            # tune scales the force to ~1; here it is in N
        table.get("ao", {}).pop("amp_floor", None)
        table.get("gait", {}).pop("amp_min", None)
    return table


def format_rows(res: dict[str, Any]) -> str:
    lines = [f"{'signal':16s} {'kind':5s} {'events':>6s} | {'AO':>6s} {'Lenzi':>6s} "
             f"{'Ferris':>6s}  rad RMSE at the recordings' heel strikes (offset LOO) | params"]
    for r in res["rows"]:
        lines.append(f"{r['signal']:16s} {r['kind']:5s} {r['events']:6d} | "
                     f"{r['ao_rmse_rad']:6.3f} {r['lenzi_rmse_rad']:6.3f} "
                     f"{r['ferris_rmse_rad']:6.3f} | {r['params']}")
    return "\n".join(lines)


def add_arguments(parser) -> None:
    g = parser.add_argument_group("recorded walking (--real)")
    g.add_argument("--real", nargs="?", const=str(REAL_DATA), default=None, metavar="DIR",
                   help=f"score the recordings in DIR (default {REAL_DATA}) leave-one-"
                        "recording-out")
    g.add_argument("--loo-tune", type=int, default=0, metavar="BUDGET",
                   help="with --real: tune on the other recordings (gaitsync tune, BUDGET "
                        "evaluations) before scoring each one")


def run(args) -> int:
    from gaitsync.cli import CliError
    from gaitsync.params import PRESETS
    if args.preset and args.preset not in PRESETS:
        raise CliError(f"--preset {args.preset}: unknown (known: {', '.join(PRESETS)})")
    root = pathlib.Path(args.real)
    try:
        res = evaluate(root, args.preset, args.loo_tune)
    except FileNotFoundError as exc:
        raise CliError(str(exc)) from None
    if args.json:
        print(json.dumps(res, indent=1))
        return 0
    print(f"recordings in {root}, first {WARMUP_S:g} s not scored; offsets between the event "
          "conventions leave-one-recording-out")
    print(format_rows(res))
    return 0
