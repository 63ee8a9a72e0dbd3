"""``gaitsync bench loop``: the RT loop's timing with the daemon and emulator running,
next to cyclictest with the same period and priority.

Workload: hub + emulator (nominal walking) + ``gaitsync run`` at ``--rate`` Hz
(SCHED_FIFO ``--priority`` when permitted), for ``--seconds`` per run, ``--repeat``
runs. During each run ``cyclictest -t1 -p PRIO -i PERIOD_US -D SECONDS -h`` measures
the same machine's wake-up latency at the same time. From the daemon's own log
(every tick record): wake-up latency p50/p99/max, compute p99, overruns, skipped
ticks, and the integrity check that every skipped tick is accounted for: tick
indices advance by exactly 1 + skipped_now, dt = period * (1 + skipped_now), so
none is silently lost and none runs twice. Printed: medians over the runs, and the
ratio of the p99 latencies (daemon / cyclictest; target <= 1.2).
"""
from __future__ import annotations

import json
import pathlib
import re
import shutil
import statistics
import subprocess
import tempfile
from typing import Any


def add_arguments(parser: Any) -> None:
    parser.add_argument("--seconds", type=float, default=10.0, help="per run (default %(default)s)")
    parser.add_argument("--repeat", type=int, default=3, help="runs (default %(default)s)")
    parser.add_argument("--rate", type=int, default=1000, help="loop rate, Hz (default %(default)s)")
    parser.add_argument("--priority", type=int, default=80,
                        help="SCHED_FIFO priority of both (default %(default)s)")
    parser.add_argument("--out", help="keep the logs here (default: a temporary folder)")


def _cyclictest_cmd(seconds: float, period_us: int, prio: int) -> list[str]:
    return ["cyclictest", "-t1", "-p", str(prio), "-i", str(period_us), "-D", f"{int(seconds)}s",
            "-m", "-q", "-h", "20000"]


def parse_cyclictest(text: str) -> dict[str, float]:
    """p50/p99/max (us) from cyclictest's histogram output (-h)."""
    counts: list[tuple[int, int]] = []
    for line in text.splitlines():
        m = re.match(r"^(\d+)\s+(\d+)\s*$", line.strip())
        if m:
            counts.append((int(m.group(1)), int(m.group(2))))
    overflow = re.search(r"Histogram Overflows:\s*(\d+)", text)
    mx = re.search(r"Max Latencies:\s*(\d+)", text)
    total = sum(c for _, c in counts) + (int(overflow.group(1)) if overflow else 0)
    if total == 0:
        raise RuntimeError("cyclictest printed no histogram")

    def pct(q: float) -> float:
        need, acc = q * total, 0
        for us, c in counts:
            acc += c
            if acc >= need:
                return float(us)
        return float(mx.group(1)) if mx else float("nan")
    return {"p50": pct(0.5), "p99": pct(0.99), "max": float(mx.group(1)) if mx else pct(1.0),
            "samples": total}


def check_ticks(ticks: list[dict[str, Any]], period_s: float) -> dict[str, Any]:
    """Every tick accounted for: index steps of 1 + skipped_now, dt to match."""
    bad_step = bad_dt = 0
    for a, b in zip(ticks, ticks[1:]):
        if b["tick"] - a["tick"] != 1 + b["skipped_now"]:
            bad_step += 1
        if abs(b["dt_s"] - period_s * (1 + b["skipped_now"])) > 1e-12:
            bad_dt += 1
    span = ticks[-1]["tick"] - ticks[0]["tick"] + 1
    executed = len(ticks)
    skipped = sum(t["skipped_now"] for t in ticks[1:])
    return {"executed": executed, "skipped": skipped, "span": span,
            "accounted": executed + skipped == span, "bad_index_steps": bad_step,
            "bad_dt": bad_dt}


def one_run(out: pathlib.Path, args: Any) -> dict[str, Any]:
    from gaitsync.demo import Processes
    from gaitsync.tools.logread import open_log
    out.mkdir(parents=True, exist_ok=True)
    period_us = round(1e6 / args.rate)
    with Processes(out, "nominal", seed=3, rate_hz=args.rate,
                   overrides={"priority": str(args.priority)}) as procs:
        ct = subprocess.run(_cyclictest_cmd(args.seconds, period_us, args.priority),
                            capture_output=True, text=True, timeout=args.seconds + 30)
        procs.stop_daemon()
    tk = open_log(out / "run.mcap").ticks
    keys = ("tick", "skipped_now", "dt_s", "latency_ns", "compute_ns", "overruns")
    ticks = [dict(zip(keys, row)) for row in zip(*(tk[k].tolist() for k in keys))]
    # skip the first 0.5 s (start-up: page faults, nodes booting)
    ticks = ticks[int(0.5 * args.rate):]
    lat = sorted(t["latency_ns"] / 1e3 for t in ticks)
    comp = sorted(t["compute_ns"] / 1e3 for t in ticks)

    def pct(v: list[float], q: float) -> float:
        return v[min(len(v) - 1, int(q * len(v)))]
    daemon = {"p50": pct(lat, 0.5), "p99": pct(lat, 0.99), "max": lat[-1],
              "compute_p99": pct(comp, 0.99), "overruns": ticks[-1]["overruns"] - ticks[0]["overruns"],
              **check_ticks(ticks, 1.0 / args.rate)}
    if ct.returncode != 0:
        raise RuntimeError(f"cyclictest failed ({ct.returncode}): {ct.stderr.strip()[:200]}")
    cyc = parse_cyclictest(ct.stdout)
    return {"daemon": daemon, "cyclictest": cyc, "p99_ratio": daemon["p99"] / max(cyc["p99"], 1.0)}


def run(args: Any) -> int:
    from gaitsync.cli import CliError
    if shutil.which("cyclictest") is None:
        script = pathlib.Path(__file__).resolve().parents[2] / "tests" / "deps" / "ensure-debian.sh"
        r = subprocess.run([str(script), "cyclictest:rt-tests"], capture_output=True, text=True) \
            if script.exists() else None
        if shutil.which("cyclictest") is None:
            why = r.stderr.strip().splitlines()[-1] if r is not None and r.stderr.strip() else \
                "install the Debian package rt-tests"
            raise CliError(f"cyclictest is not available: {why}")
    base = pathlib.Path(args.out) if args.out else pathlib.Path(tempfile.mkdtemp(prefix="gsbench-"))
    runs = []
    try:
        for r in range(args.repeat):
            runs.append(one_run(base / f"run{r}", args))
    finally:
        if not args.out:
            shutil.rmtree(base, ignore_errors=True)

    def med(path: tuple[str, str]) -> float:
        return statistics.median(x[path[0]][path[1]] for x in runs)
    summary = {
        "workload": f"hub + emulator (nominal walking) + daemon at {args.rate} Hz, SCHED_FIFO "
                    f"{args.priority}, {args.seconds:g} s x {args.repeat} runs; cyclictest "
                    f"-t1 -p {args.priority} -i {round(1e6 / args.rate)} at the same time",
        "daemon_latency_us": {k: med(("daemon", k)) for k in ("p50", "p99", "max")},
        "daemon_compute_p99_us": med(("daemon", "compute_p99")),
        "daemon_overruns": [x["daemon"]["overruns"] for x in runs],
        "daemon_skipped": [x["daemon"]["skipped"] for x in runs],
        "ticks_accounted": all(x["daemon"]["accounted"] and not x["daemon"]["bad_index_steps"]
                               and not x["daemon"]["bad_dt"] for x in runs),
        "cyclictest_latency_us": {k: med(("cyclictest", k)) for k in ("p50", "p99", "max")},
        "p99_ratio": statistics.median(x["p99_ratio"] for x in runs),
        "runs": runs,
    }
    if args.json:
        print(json.dumps(summary, indent=2))
    else:
        d, c = summary["daemon_latency_us"], summary["cyclictest_latency_us"]
        print(summary["workload"])
        print(f"  daemon RT loop  wake-up latency p50 {d['p50']:.0f} us, p99 {d['p99']:.0f} us, "
              f"max {d['max']:.0f} us (medians of {args.repeat}); compute p99 "
              f"{summary['daemon_compute_p99_us']:.0f} us")
        print(f"                  overruns {summary['daemon_overruns']}, skipped ticks "
              f"{summary['daemon_skipped']}, every tick accounted for: {summary['ticks_accounted']}")
        print(f"  cyclictest      p50 {c['p50']:.0f} us, p99 {c['p99']:.0f} us, max {c['max']:.0f} us")
        print(f"  p99 ratio       {summary['p99_ratio']:.2f} (daemon / cyclictest; target <= 1.2)")
    return 0 if summary["ticks_accounted"] else 1
