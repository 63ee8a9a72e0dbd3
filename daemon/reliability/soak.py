"""``gaitsync soak --minutes N``: one walk for N minutes with the ``stop_and_go`` wearer
(stands, walks, stands ... for random times), random faults at random moments, and the
operator's script (``reset`` after a safe stop, ``assist on`` once ready) all along.

Faults: the rows of ``gaitsync.reliability.matrix`` that leave the processes running
(every emulator fault, the operator's stop, a spoofer, a flood, the CPU hogs; the
daemon's and the hub's restarts are faultcheck's and durability's, and would reset the
memory figures), one every INJECT_EVERY_S on average (exponential gaps). An injection
made while the daemon assisted (a due fault waits up to WAIT_ASSIST_S for it) is judged as ``gaitsync faultcheck`` judges a row (from
the logs, against csrc/gs_supervisor.h), except that assistance need not come back
before the next one (the wearer may be standing); it must never come back on its own.

Reported: resident memory of every process (after WARMUP_S, at the end, growth per
hour), ring drops (the RT loop's rings and the log writer's), missed deadlines, the
fault-reaction figures (per fault: injections, judged, passed, detection latency), log
size and rate. Fails (exit 1) when a judged injection fails, a process died, a ring
dropped a record, or a process grew by more than RSS_GROWTH_MAX_KB.
"""
from __future__ import annotations

import json
import math
import pathlib
import random
import shutil
import sys
import time
from typing import Any

from .judge import Context, Injection, Logs, judge, observed_until
from .matrix import leg_of, rows
from .walk import TWO_PI, Walk, WalkError

__all__ = ["soak", "rejudge", "register", "run", "life_logs", "RSS_GROWTH_MAX_KB"]

INJECT_EVERY_S = 6.0        # mean time between injections
# a due fault waits this long for the daemon to assist: learning after a reset takes
# ~7-15 s (the demo's first ramp-in 7-11 s); with 5 s, the first 60-minute soak injected
# 2 of 257 faults while assisting (47 of 49 learning phases were cut short by the next
# fault, mostly safe stops), so its reaction figures were empty
WAIT_ASSIST_S = 60.0
WARMUP_S = 30.0             # memory is compared from here (imports, first chunks, learning)
RSS_EVERY_S = 10.0
# What legitimately grows: the log backlog (logging.backlog_mb, 8 MB) and each MCAP writer's
# chunk index, kept for the file's summary: 127 B per chunk (an 86-byte record as a Python
# bytes object and its list slot), freed when the file rotates (the daemon's
# logging.rotate_minutes = 60, rotate_mb) -- the truth log does not rotate. Measured on the
# 60-minute soak of 2026-12-24: the daemon +10.7 MB/h with 71773 chunks in its second file
# (9.1 MB) at the end, the emulator +7.6 MB with 69565 truth chunks (8.8 MB). At the demo's
# 56 chunks/s an hour of chunk index is 25.6 MB: with the backlog, 34 MB. A leak of a
# record per tick would be 3.6 M records an hour.
RSS_GROWTH_MAX_KB = (8 + 26) * 1024
SOAK_KINDS = ("emulator", "operator_stop", "spoof", "flood", "hog")
# The wearer: stop_and_go at its own durations (stands 3-8 s, walks 10-25 s,
# devices/profiles.py), not config/scenarios/stop_and_go.toml's 4x compressed one made for
# short tests: its walks of 2.5-6 s end before learning (~11 s in the demo) is over
WEARER = """description = "gaitsync soak: stand, walk, stand, walk ... for hours"
[wearer]
profile = "stop_and_go"
"""


def life_logs(log_dir: pathlib.Path) -> list[pathlib.Path]:
    """A daemon life's log files in order: run.mcap, then run.0001.mcap, run.0002 ..."""
    def order(p: pathlib.Path) -> int:
        mid = p.name[len("run."):-len(".mcap")]
        return int(mid) if mid.isdigit() else 0
    return sorted(log_dir.glob("run*.mcap"), key=order)


def _soak_rows() -> list[Any]:
    return [r for r in rows() if r.kind in SOAK_KINDS]


def soak(out: pathlib.Path, minutes: float, seed: int = 1, base: pathlib.Path | None = None,
         progress: Any = None) -> dict[str, Any]:
    from gaitsync.demo import EXAMPLE

    from .faultcheck import _Flood, _Hog
    import os
    rng = random.Random(seed)
    candidates = _soak_rows()
    rt_cpu = max(os.sched_getaffinity(0))
    out.mkdir(parents=True, exist_ok=True)
    wearer = out / "soak-wearer.toml"
    wearer.write_text(WEARER)
    walk = Walk(out, seed=seed, scenario=str(wearer), base=base or EXAMPLE,
                sets={"loop": {"cpu": rt_cpu}})
    t_stop = time.monotonic() + minutes * 60.0
    injections: list[Injection] = []
    rss: list[tuple[float, dict[str, int]]] = []
    alive_end: dict[str, bool] = {}
    last_status: dict[str, Any] = {}
    with walk:
        t_start = time.monotonic()
        next_inject = t_start + 15.0 + rng.expovariate(1.0 / INJECT_EVERY_S)
        next_rss = t_start
        while time.monotonic() < t_stop:
            now = time.monotonic()
            if now >= next_rss:
                rss.append((now - t_start, walk.rss_kb()))
                next_rss = now + RSS_EVERY_S
            st = walk.status()
            if st:
                last_status = st
            assisting = st.get("state") == "assist" and st.get("scale", 0) >= 0.999
            # a fault is due: inject while assisting if that comes within WAIT_ASSIST_S
            # (what the judge can judge), else anyway (robustness in any state)
            if now >= next_inject and now + 8.0 < t_stop and \
                    (assisting or now >= next_inject + WAIT_ASSIST_S):
                row = rng.choice(candidates)
                inj = _inject_now(walk, row, st, seed,
                                  _Hog if row.kind == "hog" else _Flood)
                injections.append(inj)
                if progress:
                    progress(f"{(now - t_start) / 60:5.1f} min: {row.name}"
                             + (" (while assisting)" if inj.extra.get("assisting") else "")
                             + (f": {inj.error}" if inj.error else ""))
                next_inject = time.monotonic() + rng.expovariate(1.0 / INJECT_EVERY_S)
                if inj.t_clear:
                    # not within the row's observation window: what is raised there is its
                    window_end_s = observed_until(inj.t_clear, walk.conf["supervisor"]["fade_s"]) * 1e-9
                    next_inject = max(next_inject, window_end_s)
                continue
            walk.operator_step(st)     # the operator's script, all along
            time.sleep(0.05)
        rss.append((time.monotonic() - t_start, walk.rss_kb()))
        alive_end = {name: p.poll() is None for name, p in walk.procs.items()}
        final = walk.status()
        walk.end_life("sigterm")
    from .faultcheck import WalkRecord
    record = WalkRecord.of(walk)
    record.save(injections)             # OUT/walk.json: `gaitsync soak --rejudge OUT`
    return _figures(record, injections, rss, alive_end, final or last_status, minutes)


def _inject_now(walk: Walk, row: Any, st: dict[str, Any], seed: int, hog_cls: Any
                ) -> Injection:
    """Inject ``row`` now, whatever the state; watch it; end it."""
    from .faultcheck import act
    inj = Injection(row, "random", math.nan, seed, walk.life.n, 0)
    inj.extra["assisting"] = st.get("state") == "assist" and st.get("scale", 0) >= 0.999
    hog = member = None
    try:
        if row.kind in ("hog", "flood"):
            hog = hog_cls(walk, row.duration_s)
        if row.kind == "spoof":
            member = walk.member()
        q = walk.truth()
        inj.truth_q = q
        inj.target = q[f"phase_{leg_of(row.node)}"] / TWO_PI
        act(walk, row, inj, hog, member)
    except WalkError as exc:
        inj.error = str(exc)
        if hog is not None:
            hog.cancel()
    finally:
        if member is not None:
            member.shutdown()
    inj.t_end = inj.t_clear
    inj.recovered_s = 0.0          # the soak does not wait for it: see the module docstring
    return inj


def rejudge(out: pathlib.Path) -> dict[str, Any]:
    """Judge a soak's injections again from what it left in OUT (walk.json, the logs):
    after a change of the judge, without walking the hour again."""
    from .faultcheck import WalkRecord
    record, injections = WalkRecord.load(out)
    return _judge(record, injections)


def _open_logs(record: Any) -> list[Logs]:
    """The life's log, rotated at logging.max_file_mb into run.0001.mcap ...: each
    injection is judged in the file that holds it."""
    from gaitsync.devices.truth import read_truth
    from gaitsync.tools.logread import open_log
    ctx = Context.of(record)
    truth = read_truth(record.out / "truth.mcap")
    files = life_logs(record.life_logs[-1].parent)
    logs = [Logs(open_log(p, frames=True), truth, record.realtime_offset_ns, ctx) for p in files]
    for prev, nxt in zip(logs, logs[1:]):
        nxt.follow_rotation(prev)
    return logs


def _judge(record: Any, injections: list[Injection],
           logs: list[Logs] | None = None) -> dict[str, Any]:
    """The judged injections (those made while assisting), per fault and in all."""
    if logs is None:
        logs = _open_logs(record)
    judged: list[dict[str, Any]] = []
    per_fault: dict[str, dict[str, Any]] = {}
    unjustified = 0
    by_itself = 0
    for inj, nxt in zip(injections, [*injections[1:], None]):
        f = per_fault.setdefault(inj.row.name, {"injected": 0, "judged": 0, "passed": 0,
                                                "latency_ms": []})
        f["injected"] += 1
        if inj.error or not inj.extra.get("assisting"):
            continue
        L = next((x for x in reversed(logs) if len(x.wake) and x.wake[0] <= inj.t_inj), None)
        if L is None:
            continue
        r = judge(inj, L, None, until_ns=nxt.t_inj if nxt is not None and nxt.t_inj else None)
        # what a soak cannot require: the stride point (random) and assistance back
        # before the next injection (the wearer may stand); the rest stands
        whys = [w for w in r.get("why", "").split("; ") if w and
                not w.startswith("injected at") and "did not come back" not in w
                and "shows no ramp-in" not in w]
        unjustified += sum("without its condition" in w for w in whys)
        by_itself += sum("without an operator" in w for w in whys)
        r["result"] = "PASS" if not whys else "FAIL"
        r["why"] = "; ".join(whys)
        judged.append(r)
        f["judged"] += 1
        f["passed"] += r["result"] == "PASS"
        if r.get("latency_ms") is not None:
            f["latency_ms"].append(r["latency_ms"])
    for f in per_fault.values():
        lat = sorted(f.pop("latency_ms"))
        f["latency_ms_median"] = lat[len(lat) // 2] if lat else None
        f["latency_ms_max"] = lat[-1] if lat else None
    return {"injections": len(injections), "judged": len(judged),
            "passed": sum(r["result"] == "PASS" for r in judged),
            "late_answers": sum(bool(r.get("late_answers")) for r in judged),
            "wearer_stopped": sum(bool(r.get("wearer_stopped")) for r in judged),
            "unjustified_detections": unjustified, "assisted_by_itself": by_itself,
            "per_fault": per_fault, "rows": judged}


def _figures(record: Any, injections: list[Injection], rss: list[tuple[float, dict[str, int]]],
             alive: dict[str, bool], final: dict[str, Any], minutes: float) -> dict[str, Any]:
    logs = _open_logs(record)
    j = _judge(record, injections, logs)
    judged = j["rows"]
    log_dir = record.life_logs[-1].parent
    lg = logs[-1].lg
    # memory: from the end of the warm-up to the end
    warm = next((r for t, r in rss if t >= WARMUP_S), rss[0][1] if rss else {})
    end = rss[-1][1] if rss else {}
    hours = max(1e-9, (rss[-1][0] - next((t for t, _ in rss if t >= WARMUP_S), 0.0)) / 3600) \
        if rss else 1e-9
    memory = {name: {"start_kb": warm.get(name), "end_kb": end.get(name),
                     "growth_kb": (end[name] - warm[name]) if name in end and name in warm
                     else None}
              for name in sorted(set(warm) | set(end))}
    for m in memory.values():
        m["growth_kb_per_h"] = None if m["growth_kb"] is None else round(m["growth_kb"] / hours)
    t = lg.ticks
    log_bytes = sum(p.stat().st_size for p in log_dir.glob("*.mcap"))
    figures = {
        "minutes": round((rss[-1][0] if rss else 0) / 60, 2), "asked_minutes": minutes,
        **{k: v for k, v in j.items() if k != "rows"},
        "memory": memory, "processes_alive": alive,
        "ring_dropped": {"ticks": int(t["ring_dropped"][-1]), "frames": int(t["frames_dropped"][-1])},
        "log_dropped": {k: final.get(f"log_dropped_{k}") for k in ("ticks", "frames", "other")},
        "missed_deadlines": {"overruns": final.get("overruns"), "skipped": final.get("skipped"),
                             "ticks": final.get("ticks")},
        "log": {"files": len(list(log_dir.glob('*.mcap'))), "mb": round(log_bytes / 1e6, 1),
                "mb_per_min": round(log_bytes / 1e6 / max(minutes, 1e-9), 2)},
        "rows": judged, "out": str(record.out),
    }
    why = []
    if not all(alive.values()):
        why.append(f"processes died: {', '.join(n for n, a in alive.items() if not a)}")
    if figures["ring_dropped"]["ticks"] or figures["ring_dropped"]["frames"]:
        why.append(f"the RT loop's rings dropped {figures['ring_dropped']}")
    if any(v for v in figures["log_dropped"].values()):
        why.append(f"the log writer dropped {figures['log_dropped']}")
    grown = [n for n, m in memory.items() if (m["growth_kb"] or 0) > RSS_GROWTH_MAX_KB]
    if grown:
        why.append(f"memory grew by more than {RSS_GROWTH_MAX_KB // 1024} MB: {', '.join(grown)}")
    failed = [r for r in judged if r["result"] != "PASS"]
    if injections and not judged:
        why.append(f"none of {len(injections)} injections came while assisting: the fault "
                   f"reactions were not exercised")
    if failed:
        why.append(f"{len(failed)} of {len(judged)} judged injections failed")
    figures.update(ok=not why, why="; ".join(why))
    return figures


def print_report(f: dict[str, Any], file: Any = sys.stdout) -> None:
    p = lambda *a: print(*a, file=file)      # noqa: E731
    p(f"gaitsync soak: {f['minutes']} min, stop_and_go wearer, {f['injections']} faults "
      f"injected, {f['judged']} while assisting (judged), {f['passed']} passed"
      + (f", {f['late_answers']} of the failures late answers of the emulator"
         if f["late_answers"] else "")
      + (f"; in {f['wearer_stopped']} the wearer stood before the fault's own detector "
         "(STOPPED faded)" if f["wearer_stopped"] else ""))
    p("  memory (RSS, kB)   " + "; ".join(
        f"{n} {m['start_kb']} -> {m['end_kb']} ({m['growth_kb']:+d}, {m['growth_kb_per_h']:+d}/h)"
        if m["growth_kb"] is not None else f"{n} -" for n, m in f["memory"].items()))
    md = f["missed_deadlines"]
    p(f"  rings              RT loop drops {f['ring_dropped']}, log writer drops "
      f"{f['log_dropped']}")
    p(f"  missed deadlines   {md['overruns']} overruns, {md['skipped']} skipped of "
      f"{md['ticks']} ticks")
    p(f"  log                {f['log']['mb']} MB in {f['log']['files']} file(s), "
      f"{f['log']['mb_per_min']} MB/min")
    p(f"  detections         unjustified {f['unjustified_detections']}, assistance back "
      f"without the operator {f['assisted_by_itself']}")
    p("  per fault          injected/judged/passed, latency median/max ms")
    for name, pf in sorted(f["per_fault"].items()):
        p(f"    {name:<32} {pf['injected']}/{pf['judged']}/{pf['passed']}  "
          f"{pf['latency_ms_median']}/{pf['latency_ms_max']}")
    for r in f["rows"]:
        if r["result"] != "PASS":
            p(f"  FAIL {r['fault']}: {r['why']}")
    p(f"  {'PASS' if f['ok'] else 'FAIL: ' + f['why']}")


def register(subparsers: Any) -> None:
    import argparse
    p = subparsers.add_parser(
        "soak", help="walk with random faults for N minutes: memory, drops, reactions",
        description=__doc__.split("\n\n")[0] if __doc__ else None,
        epilog="examples:\n  gaitsync soak --minutes 60\n  gaitsync soak --minutes 5 --json\n"
               "  gaitsync soak --rejudge soak-out",
        formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--minutes", type=float, default=None, help="how long (required to walk)")
    p.add_argument("--rejudge", default=None, metavar="OUT",
                   help="judge the injections of the soak that left OUT again (its walk.json "
                        "and logs; after a change of the judge) instead of walking")
    p.add_argument("--seed", type=int, default=1, help="faults and emulator seed (default 1)")
    p.add_argument("--config", default=None, metavar="FILE",
                   help="daemon config (default config/gaitsync.toml)")
    p.add_argument("--out", default="soak-out", help="output folder (default %(default)s)")
    p.add_argument("--json", action="store_true", help="print the figures as JSON")
    p.set_defaults(func=run)


def run(args: Any) -> int:
    from gaitsync.cli import CliError
    if args.rejudge:
        out = pathlib.Path(args.rejudge)
        if not (out / "walk.json").is_file():
            raise CliError(f"--rejudge {out}: no walk.json there (a soak's --out folder)")
        j = rejudge(out)
        if args.json:
            print(json.dumps(j, indent=1, default=str))
        else:
            print(f"gaitsync soak --rejudge {out}: {j['passed']} of {j['judged']} judged "
                  f"injections pass ({j['injections']} injected)")
            for r in j["rows"]:
                if r["result"] != "PASS":
                    print(f"  FAIL {r['fault']}: {r['why']}")
        return 0 if j["passed"] == j["judged"] else 1
    if args.minutes is None or not args.minutes > 0:
        raise CliError(f"--minutes {args.minutes}: must be > 0 (or --rejudge OUT)")
    out = pathlib.Path(args.out).resolve()
    if out.exists():
        shutil.rmtree(out)
    f = soak(out, args.minutes, args.seed, pathlib.Path(args.config) if args.config else None,
             progress=None if args.json else lambda m: print(f"  {m}", file=sys.stderr,
                                                              flush=True))
    (out / "soak.json").write_text(json.dumps(f, indent=1, default=str))
    if args.json:
        print(json.dumps(f, indent=1, default=str))
    else:
        print_report(f)
    return 0 if f["ok"] else 1
