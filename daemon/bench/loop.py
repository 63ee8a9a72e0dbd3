"""``gaitsync bench loop``: the RT loop's timing with the daemon and emulator running,
next to cyclictest with the same period, priority, CPU and duration, at the same time.

Workload: hub + emulator (nominal walking) + ``gaitsync run`` at ``--rate`` Hz
(SCHED_FIFO ``--priority`` when permitted), ``--repeat`` runs of ``--seconds``.
In each run, while all three processes run, ``cyclictest -t1 -p PRIO -i PERIOD_US
-D SECONDS -m -h`` measures the same machine's wake-up latency.

Fair comparison (the reference is never made worse than a real deployment):
- same priority, same period, same duration, at the same time (both see the same
  load, the same host preemptions and the same PM QoS request cyclictest makes);
- same affinity: with ``--cpu N`` (default: the last CPU) the daemon's RT thread
  runs on CPU N (``loop.cpu``) and the hub, the emulator, the daemon's Python side,
  this script and cyclictest's main thread on the others, as a deployment would;
  cyclictest's measurement thread is pinned to CPU N too (``-a N``). ``--cpu -1``:
  nothing pinned (the scheduler places both threads);
- no collisions between the two threads: the daemon's deadlines are whole periods
  plus a phase on CLOCK_MONOTONIC (``loop.phase_us``, drawn at random for each run)
  and cyclictest's are half a period after them (``--secaligned``), so neither
  waits for the other; the random phase makes any other periodic real-time load
  on the machine (another engineer's daemon) hit either thread alike over the runs.

From the daemon's own log (every tick record, ``gaitsync.tools.logread``): wake-up
latency p50/p99/max and compute p99 over the ticks during cyclictest's run,
overruns, skipped ticks, and over the whole log the check that every skipped tick
is accounted for: tick indices advance by exactly 1 + skipped_now and dt = period
* (1 + skipped_now), so none is silently lost and none runs twice. Printed: each
run's p99 ratio (daemon / cyclictest; target <= 1.2) and medians over the runs.
"""
from __future__ import annotations

import json
import os
import pathlib
import random
import re
import shutil
import statistics
import subprocess
import tempfile
import time
from typing import Any


def default_cpu() -> int:
    """The last CPU this process may use, or -1 when there is only one."""
    cpus = sorted(os.sched_getaffinity(0))
    return cpus[-1] if len(cpus) > 1 else -1


def add_arguments(parser: Any) -> None:
    parser.add_argument("--seconds", type=float, default=10.0, help="per run (default %(default)s)")
    parser.add_argument("--repeat", type=int, default=5, help="runs (default %(default)s)")
    parser.add_argument("--rate", type=int, default=1000, help="loop rate, Hz (default %(default)s)")
    parser.add_argument("--priority", type=int, default=80,
                        help="SCHED_FIFO priority of both (default %(default)s)")
    parser.add_argument("--cpu", type=int, default=None,
                        help="CPU of the RT thread and of cyclictest's thread; everything else "
                             "runs on the other CPUs; -1: no pinning (default: the last CPU)")
    parser.add_argument("--out", help="keep the logs here (default: a temporary folder)")


def cyclictest_cmd(seconds: float, period_us: int, prio: int, cpu: int = -1,
                   others: set[int] | None = None, phase_us: int = 0) -> list[str]:
    """cyclictest with the daemon's period, priority, duration and CPU, its deadlines
    half a period after the daemon's (whole seconds + offset on CLOCK_MONOTONIC; the
    daemon's are whole periods + ``phase_us`` and the period divides a second)."""
    offset = (phase_us + period_us // 2) % period_us
    cmd = ["cyclictest", "-t1", "-p", str(prio), "-i", str(period_us), "-D", f"{int(seconds)}s",
           "-m", "-q", "-h", "20000", "--secaligned", str(offset)]
    if cpu >= 0:
        cmd += ["-a", str(cpu)]
        if others:
            cmd += [f"--mainaffinity={','.join(str(c) for c in sorted(others))}"]
    return cmd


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


def _pct(v: Any, q: float) -> float:
    import numpy as np
    return float(np.percentile(v, 100 * q, method="lower")) if len(v) else float("nan")


def daemon_figures(ticks: Any, period_ns: int, t0_ns: int, t1_ns: int) -> dict[str, Any]:
    """Latency and compute over the ticks scheduled in [t0_ns, t1_ns] (cyclictest's run);
    the skipped-tick accounting over every tick of the log."""
    import numpy as np
    win = ticks[(ticks["t_sched_ns"] >= t0_ns) & (ticks["t_sched_ns"] <= t1_ns)]
    phase = ticks["t_sched_ns"] % period_ns
    if len(win) < 2:
        raise RuntimeError("the daemon logged no ticks during cyclictest's run")
    lat = win["latency_ns"] / 1e3
    comp = win["compute_ns"] / 1e3
    rows = [{"tick": int(t), "skipped_now": int(k), "dt_s": float(d)}
            for t, k, d in zip(ticks["tick"], ticks["skipped_now"], ticks["dt_s"])]
    return {"p50": _pct(lat, 0.5), "p99": _pct(lat, 0.99), "max": float(lat.max()),
            "compute_p99": _pct(comp, 0.99), "samples": len(win),
            "overruns": int(win["overruns"][-1] - win["overruns"][0]),
            "skipped_in_window": int(win["skipped_now"][1:].sum()),
            "phase_ns": int(phase[0]), "on_grid": bool(np.all(phase == phase[0])),
            **check_ticks(rows, period_ns * 1e-9)}


def foreign_rt_threads(ours: set[int]) -> list[str]:
    """SCHED_FIFO/RR threads of other processes (not ``ours``, not kernel threads):
    on a shared machine they can take the RT CPU at a fixed phase and hurt either
    thread of the comparison. "pid/tid comm" each."""
    found = []
    for pid in filter(str.isdigit, os.listdir("/proc")):
        if int(pid) in ours:
            continue
        try:
            tids = os.listdir(f"/proc/{pid}/task")
            if not open(f"/proc/{pid}/cmdline", "rb").read():
                continue                                  # kernel thread
        except OSError:
            continue
        for tid in tids:
            try:
                stat = open(f"/proc/{pid}/task/{tid}/stat").read()
            except OSError:
                continue
            fields = stat[stat.rindex(")") + 2:].split()
            if len(fields) > 38 and int(fields[38]) in (1, 2):   # policy: 1 FIFO, 2 RR
                found.append(f"{pid}/{tid} {stat[stat.index('(') + 1:stat.rindex(')')]}")
    return found


def rt_thread_counters(pid: int) -> dict[str, int] | None:
    """Page faults and context switches of ``pid``'s SCHED_FIFO thread (None: none)."""
    try:
        for tid in os.listdir(f"/proc/{pid}/task"):
            if os.sched_getscheduler(int(tid)) != os.SCHED_FIFO:
                continue
            stat = open(f"/proc/{pid}/task/{tid}/stat").read()
            fields = stat[stat.rindex(")") + 2:].split()
            status = dict(line.split(":\t", 1) for line in
                          open(f"/proc/{pid}/task/{tid}/status").read().splitlines()
                          if ":\t" in line)
            return {"minflt": int(fields[7]), "majflt": int(fields[9]),
                    "nonvoluntary_ctxt_switches": int(status["nonvoluntary_ctxt_switches"])}
    except (OSError, KeyError, ValueError):
        pass
    return None


def one_run(out: pathlib.Path, args: Any, phase_us: int) -> dict[str, Any]:
    from gaitsync.demo import Processes
    from gaitsync.rtloop import other_cpus
    from gaitsync.tools.logread import open_log
    out.mkdir(parents=True, exist_ok=True)
    period_us = round(1e6 / args.rate)
    cpu = args.cpu
    with Processes(out, "nominal", seed=3, rate_hz=args.rate,
                   overrides={"priority": str(args.priority), "phase_us": str(phase_us)},
                   rt_cpu=cpu if cpu >= 0 else None) as procs:
        time.sleep(0.5)                          # start-up: nodes booting, first faults
        cmd = cyclictest_cmd(args.seconds, period_us, args.priority, cpu, other_cpus(cpu),
                             phase_us)
        ct = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        ours = {os.getpid(), ct.pid, *(p.pid for p in procs.procs.values())}
        daemon_pid = procs.procs["daemon"].pid
        before = rt_thread_counters(daemon_pid)
        time.sleep(min(2.0, args.seconds / 2))
        foreign = foreign_rt_threads(ours)
        try:
            stdout, stderr = ct.communicate(timeout=args.seconds + 30)
        except subprocess.TimeoutExpired:
            ct.kill()
            stdout, stderr = ct.communicate()
        t1 = time.monotonic_ns()
        after = rt_thread_counters(daemon_pid)
        procs.stop_daemon()
    (out / "cyclictest.txt").write_text(" ".join(cmd) + "\n" + stdout + stderr)
    said = (out / "daemon.log").read_text()
    refused = [ln for ln in said.splitlines() if "warning:" in ln and
               ("SCHED_FIFO" in ln or "pinning" in ln or "mlockall" in ln)]
    if refused:                                  # not the same priority/CPU as cyclictest
        raise RuntimeError(f"no fair comparison: {refused[0]}")
    if ct.returncode != 0:
        raise RuntimeError(f"cyclictest failed ({ct.returncode}): {stderr.strip()[:200]}")
    log = open_log(out / "run.mcap")
    # cyclictest's samples are the last --seconds before it exits (it first waits for
    # the next whole second): the daemon's ticks of that same window
    daemon = daemon_figures(log.ticks, round(1e9 / args.rate), t1 - round(args.seconds * 1e9), t1)
    if before and after:      # the RT thread while cyclictest ran (+ its 1..2 s start)
        daemon.update({f"rt_thread_{k}": after[k] - before[k] for k in before})
    cyc = parse_cyclictest(stdout)
    if daemon["phase_ns"] != phase_us * 1000:
        raise RuntimeError(f"the daemon's deadlines are not at phase {phase_us} us")
    return {"daemon": daemon, "cyclictest": cyc, "foreign_rt_threads": foreign,
            "phase_us": phase_us, "p99_ratio": daemon["p99"] / max(cyc["p99"], 1.0)}


def workload(args: Any) -> str:
    where = (f"RT thread and cyclictest's thread on CPU {args.cpu}, hub, emulator and "
             f"the daemon's Python side on the other CPUs" if args.cpu >= 0 else
             "nothing pinned")
    return (f"hub + emulator (nominal walking) + daemon at {args.rate} Hz, SCHED_FIFO "
            f"{args.priority}, {args.seconds:g} s x {args.repeat} runs; cyclictest -t1 -p "
            f"{args.priority} -i {round(1e6 / args.rate)} -m at the same time, its deadlines "
            f"half a period after the daemon's (daemon at a random phase each run); {where}")


def run(args: Any) -> int:
    from gaitsync.cli import CliError
    from gaitsync.rtloop import keep_off_cpu
    if shutil.which("cyclictest") is None:
        script = pathlib.Path(__file__).resolve().parents[2] / "tests" / "deps" / "ensure-debian.sh"
        r = subprocess.run([str(script), "cyclictest:rt-tests"], capture_output=True, text=True) \
            if script.exists() else None
        if shutil.which("cyclictest") is None:
            why = r.stderr.strip().splitlines()[-1] if r is not None and r.stderr.strip() else \
                "install the Debian package rt-tests"
            raise CliError(f"cyclictest is not available: {why}")
    if args.repeat < 1 or args.seconds < 2:
        raise CliError("--repeat must be >= 1 and --seconds >= 2")
    if args.cpu is None:
        args.cpu = default_cpu()
    allowed = os.sched_getaffinity(0)
    if args.cpu >= 0 and args.cpu not in allowed:
        raise CliError(f"--cpu {args.cpu}: not one of this process's CPUs "
                       f"({','.join(str(c) for c in sorted(allowed))})")
    if 1_000_000 % round(1e6 / args.rate):
        raise CliError(f"--rate {args.rate}: the period must divide one second (whole "
                       f"microseconds) so that cyclictest's deadlines can be placed between "
                       f"the daemon's")
    base = pathlib.Path(args.out) if args.out else pathlib.Path(tempfile.mkdtemp(prefix="gsbench-"))
    runs = []
    period_us = round(1e6 / args.rate)
    keep_off_cpu(args.cpu)                       # this script too stays off the RT CPU
    try:
        for r in range(args.repeat):
            runs.append(one_run(base / f"run{r}", args, random.randrange(period_us)))
    except RuntimeError as exc:
        raise CliError(f"bench loop: {exc}") from None
    finally:
        os.sched_setaffinity(0, allowed)
        if not args.out:
            shutil.rmtree(base, ignore_errors=True)

    def med(path: tuple[str, str]) -> float:
        return statistics.median(x[path[0]][path[1]] for x in runs)
    summary = {
        "workload": workload(args),
        "daemon_latency_us": {k: med(("daemon", k)) for k in ("p50", "p99", "max")},
        "daemon_compute_p99_us": med(("daemon", "compute_p99")),
        "daemon_overruns": [x["daemon"]["overruns"] for x in runs],
        "daemon_skipped": [x["daemon"]["skipped_in_window"] for x in runs],
        "ticks_accounted": all(x["daemon"]["accounted"] and not x["daemon"]["bad_index_steps"]
                               and not x["daemon"]["bad_dt"] for x in runs),
        "deadlines_on_grid": all(x["daemon"]["on_grid"] for x in runs),
        "rt_thread_page_faults": [x["daemon"].get("rt_thread_minflt", -1)
                                  + x["daemon"].get("rt_thread_majflt", 0) for x in runs],
        "rt_thread_preempted": [x["daemon"].get("rt_thread_nonvoluntary_ctxt_switches", -1)
                                for x in runs],
        "cyclictest_latency_us": {k: med(("cyclictest", k)) for k in ("p50", "p99", "max")},
        "p99_ratios": [round(x["p99_ratio"], 3) for x in runs],
        "foreign_rt_threads": sorted({t for x in runs for t in x["foreign_rt_threads"]}),
        "p99_ratio": statistics.median(x["p99_ratio"] for x in runs),
        "runs": runs,
    }
    if args.out:
        (base / "summary.json").write_text(json.dumps(summary, indent=2))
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
        print(f"                  RT thread page faults {summary['rt_thread_page_faults']}, "
              f"preempted {summary['rt_thread_preempted']} times (per run)")
        print(f"  cyclictest      p50 {c['p50']:.0f} us, p99 {c['p99']:.0f} us, max {c['max']:.0f} us")
        print(f"  p99 ratio       {summary['p99_ratio']:.2f} (median; daemon / cyclictest; target "
              f"<= 1.2); per run {', '.join(f'{r:.2f}' for r in summary['p99_ratios'])}")
        if summary["foreign_rt_threads"]:
            print(f"  note            other processes' real-time threads ran meanwhile (they can "
                  f"delay either thread): {', '.join(summary['foreign_rt_threads'][:6])}")
    return 0 if summary["ticks_accounted"] else 1
