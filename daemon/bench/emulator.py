"""``gaitsync bench emulator``: emulator CPU per tick at 1 kHz and answer latency after SYNC.

Workload: three processes on the userspace bus (``gaitsync bus`` hub, C) -- the
emulator (``gaitsync emulate``: all 7 nodes of two legs, wearer and pneumatics, truth
MCAP on unless --no-truth) and a SYNC source (``python -m gaitsync.devices.syncsource``:
SYNC + 2 valve RPDOs every tick, controller heartbeat every 100 ms, as the controller
does). Per run: ``--ticks`` SYNCs at ``--rate`` Hz. Emulator CPU = utime + stime of
its process (from /proc) over the SYNC source's run, divided by ticks (µs/tick) and
by wall time (% of one core). Latency = from sending SYNC to the arrival of the last
of the four sensor TPDOs, measured in the SYNC source; an answer set is "within the
tick" when complete within one period of its SYNC. Medians over ``--repeat`` runs.
"""
from __future__ import annotations

import json
import math
import os
import statistics
import subprocess
import sys
import tempfile
import time


def add_arguments(parser) -> None:
    parser.add_argument("--ticks", type=int, default=5000, help="SYNCs per run (default 5000)")
    parser.add_argument("--rate", type=float, default=1000.0, help="SYNC rate [Hz]")
    parser.add_argument("--repeat", type=int, default=3, help="runs (median reported)")
    parser.add_argument("--no-truth", action="store_true", help="emulator without truth MCAP")
    parser.add_argument("--rt-priority", type=int, default=0, metavar="N",
                        help="run the emulator with SCHED_FIFO priority N (when permitted)")


def _cpu_s(pid: int) -> float:
    with open(f"/proc/{pid}/stat") as f:
        fields = f.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _wait_for(path: str, proc: subprocess.Popen, what: str, timeout: float = 10.0) -> None:
    t_end = time.monotonic() + timeout
    while not os.path.exists(path):
        if proc.poll() is not None or time.monotonic() > t_end:
            raise RuntimeError(f"{what} did not start")
        time.sleep(0.02)


def one_run(ticks: int, rate: float, truth: bool, rt_priority: int = 0) -> dict:
    py = sys.executable
    gs = os.path.join(os.path.dirname(py), "gaitsync")
    with tempfile.TemporaryDirectory(prefix="gs-bench-emu-") as d:
        sock, ctl = os.path.join(d, "bus.sock"), os.path.join(d, "emu.ctl")
        hub = subprocess.Popen([gs, "bus", "--socket", sock],
                               stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        emu = None
        try:
            _wait_for(sock, hub, "the hub")
            cmd = [gs, "emulate", "--bus", f"unix:{sock}", "--scenario", "nominal",
                   "--control", ctl]
            if truth:
                cmd += ["--truth", os.path.join(d, "truth.mcap")]
            if rt_priority:
                cmd += ["--rt-priority", str(rt_priority)]
            emu = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
            _wait_for(ctl, emu, "the emulator")
            time.sleep(0.3)
            src = subprocess.Popen([py, "-m", "gaitsync.devices.syncsource", "--bus",
                                    f"unix:{sock}", "--ticks", str(ticks), "--period",
                                    repr(1.0 / rate), "--json", "--ready"],
                                   stdout=subprocess.PIPE, text=True)
            if src.stdout.readline().strip() != "ready":
                raise RuntimeError("the SYNC source did not start")
            c0, w0 = _cpu_s(emu.pid), time.monotonic()
            out = src.stdout.readline()
            c1, w1 = _cpu_s(emu.pid), time.monotonic()
            src.wait(10)
        finally:
            for p in (emu, hub):
                if p is not None:
                    p.terminate()
                    try:
                        p.wait(5)
                    except subprocess.TimeoutExpired:
                        p.kill()
                        p.wait()
    res = {k: (math.inf if v is None else v) for k, v in json.loads(out).items()}
    total = ticks + 50  # the source's warm-up ticks run too
    res["cpu_us_per_tick"] = (c1 - c0) / total * 1e6
    res["cpu_percent"] = (c1 - c0) / (w1 - w0) * 100
    res["within_tick_percent"] = 100.0 * res["complete"] / ticks
    return res


def run(args) -> int:
    runs = [one_run(args.ticks, args.rate, not args.no_truth, args.rt_priority)
            for _ in range(args.repeat)]
    keys = ("cpu_us_per_tick", "cpu_percent", "latency_p50_us", "latency_p90_us",
            "latency_p99_us",
            "within_tick_percent", "missing_answers", "overruns")
    med = {k: statistics.median(r[k] for r in runs) for k in keys}
    rt = f", SCHED_FIFO {args.rt_priority}" if args.rt_priority else ""
    workload = (f"emulator (7 nodes, wearer, pneumatics, truth {'off' if args.no_truth else 'on'}"
                f"{rt})"
                f" driven by a SYNC source in another process over the userspace hub, "
                f"{args.ticks} SYNCs at {args.rate:g} Hz, {args.repeat} runs, medians; "
                f"load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} CPUs")
    if args.json:
        from gaitsync.mcaplog import sanitize  # inf (answers missing) -> null
        print(json.dumps(sanitize({"workload": workload,
                                   **{f"emulator.{k}": v for k, v in med.items()},
                                   "runs": [{k: r[k] for k in keys} for r in runs]})))
        return 0
    print(workload)
    print(f"  emulator CPU per tick   {med['cpu_us_per_tick']:8.1f} µs   "
          f"({med['cpu_percent']:.1f} % of one core; target <= 30 %)")
    print(f"  answer latency p50      {med['latency_p50_us']:8.1f} µs")
    print(f"  answer latency p90      {med['latency_p90_us']:8.1f} µs")
    print(f"  answer latency p99      {med['latency_p99_us']:8.1f} µs   "
          "(inf = more than 1 % of SYNCs lacked an answer within the period)")
    print(f"  answers within the tick {med['within_tick_percent']:8.2f} %")
    print(f"  SYNC source overruns    {med['overruns']:8.0f}")
    return 0
