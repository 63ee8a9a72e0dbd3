"""``gaitsync bench emulator``: emulator CPU per tick at 1 kHz and answer latency after SYNC.

Workload: three processes on the userspace bus (``gaitsync bus`` hub, C) -- the
emulator (``gaitsync emulate``: the 7 nodes of two legs, or ``--nodes N`` up to 32 of
gaitsync.devices.layout, wearer and pneumatics, truth MCAP on unless --no-truth; the C
node engine with C frame I/O unless ``--engine python`` / ``--io python``) and a SYNC
source (``python -m gaitsync.devices.syncsource``:
SYNC + every valve's RPDO each tick, controller heartbeat every 100 ms, as the
controller does). Per run: ``--ticks`` SYNCs at ``--rate`` Hz. Emulator CPU = utime + stime of
its process (from /proc) over the SYNC source's run, divided by ticks (µs/tick) and
by wall time (% of one core). Latency = from sending SYNC to the arrival of the last
of the four sensor TPDOs, measured in the SYNC source twice: by the kernel's receive stamp
of that TPDO at the source's socket (the answer on the bus: what a controller's C loop
sees, and the figure the <= 200 µs p99 target is about) and as the Python source read it
(adds its own reading, ~15 µs a frame); an answer set is "within the tick" when read
within one period of its SYNC (p50/p90/p99 over all SYNCs, an incomplete one counting as
infinitely late; max over the complete ones). Medians over
``--repeat`` runs. With several ``--nodes`` it fits cpu = a + b x nodes (linearity: the
worst residual).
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
                        help="run the hub, the emulator and the SYNC source with SCHED_FIFO "
                             "priority N (when permitted; the source at N + 10, as the "
                             "daemon's loop is above the demo's nodes)")
    parser.add_argument("--nodes", default="7", metavar="N[,N...]",
                        help="emulated nodes, 7..32 (gaitsync.devices.layout); a list "
                             "(e.g. 7,12,17,22,27,32) runs each and prints the cost per "
                             "node (default 7)")
    parser.add_argument("--engine", choices=("c", "python"), default="c",
                        help="the emulator's node engine (python: the reference, 7 nodes)")
    parser.add_argument("--io", choices=("auto", "python"), default="auto",
                        help="the emulator's frame I/O (auto: C on the hub; python: "
                             "python-can)")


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


def one_run(ticks: int, rate: float, truth: bool, rt_priority: int = 0, nodes: int = 7,
            engine: str = "c", io: str = "auto") -> dict:
    py = sys.executable
    gs = os.path.join(os.path.dirname(py), "gaitsync")
    with tempfile.TemporaryDirectory(prefix="gs-bench-emu-") as d:
        sock, ctl = os.path.join(d, "bus.sock"), os.path.join(d, "emu.ctl")
        rt = ["--rt-priority", str(rt_priority)] if rt_priority else []
        hub = subprocess.Popen([gs, "bus", "--socket", sock, *rt],
                               stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        emu = None
        try:
            _wait_for(sock, hub, "the hub")
            cmd = [gs, "emulate", "--bus", f"unix:{sock}", "--scenario", "nominal",
                   "--control", ctl, "--nodes", str(nodes), "--engine", engine, "--io", io]
            if truth:
                cmd += ["--truth", os.path.join(d, "truth.mcap")]
            if rt_priority:
                cmd += ["--rt-priority", str(rt_priority)]
            emu = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
            _wait_for(ctl, emu, "the emulator")
            time.sleep(0.3)
            src = subprocess.Popen([py, "-m", "gaitsync.devices.syncsource", "--bus",
                                    f"unix:{sock}", "--ticks", str(ticks), "--period",
                                    repr(1.0 / rate), "--json", "--ready",
                                    "--nodes", str(nodes)]
                                   + (["--rt-priority", str(rt_priority + 10)] if rt_priority
                                      else []),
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


KEYS = ("cpu_us_per_tick", "cpu_percent", "stamp_latency_p50_us", "stamp_latency_p90_us",
        "stamp_latency_p99_us", "latency_p50_us", "latency_p90_us",
        "latency_p99_us", "latency_max_complete_us", "within_tick_percent",
        "missing_answers", "overruns")


def _nodes(text: str) -> list[int]:
    from gaitsync.cli import CliError
    try:
        out = [int(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise CliError(f"--nodes {text!r}: expected N or N,N,... (7..32)") from None
    if not out or any(not 7 <= n <= 32 for n in out):
        raise CliError(f"--nodes {text!r}: each N must be within 7..32")
    return out


def measure(args, nodes: int) -> dict:
    runs = [one_run(args.ticks, args.rate, not args.no_truth, args.rt_priority, nodes,
                    args.engine, args.io) for _ in range(args.repeat)]
    med = {k: statistics.median(r[k] for r in runs) for k in KEYS}
    return {"nodes": nodes, **med, "runs": [{k: r[k] for k in KEYS} for r in runs]}


def run(args) -> int:
    from gaitsync.cli import CliError
    counts = _nodes(args.nodes)
    if args.engine == "python" and counts != [7]:
        raise CliError("--engine python: the reference emulates 7 nodes only")
    results = [measure(args, n) for n in counts]
    rt = (f", hub and emulator SCHED_FIFO {args.rt_priority}, source {args.rt_priority + 10}"
          if args.rt_priority else "")
    io = "python-can" if args.io == "python" or args.engine == "python" else "C frame I/O"
    workload = (f"emulator ({','.join(map(str, counts))} nodes, {args.engine} engine, {io}, "
                f"wearer, pneumatics, truth "
                f"{'off' if args.no_truth else 'on'}{rt}) driven by a SYNC source in another "
                f"process over the userspace hub, {args.ticks} SYNCs at {args.rate:g} Hz, "
                f"{args.repeat} runs, medians; load average {os.getloadavg()[0]:.2f} on "
                f"{os.cpu_count()} CPUs")
    fit = None
    if len(results) >= 2:     # least squares cpu = a + b * nodes, and its worst residual
        xs = [r["nodes"] for r in results]
        ys = [r["cpu_us_per_tick"] for r in results]
        mx, my = statistics.fmean(xs), statistics.fmean(ys)
        b = sum((x - mx) * (y - my) for x, y in zip(xs, ys)) / sum((x - mx) ** 2 for x in xs)
        a = my - b * mx
        fit = {"us_per_tick_fixed": a, "us_per_tick_per_node": b,
               "max_residual_us": max(abs(y - a - b * x) for x, y in zip(xs, ys))}
    if args.json:
        from gaitsync.mcaplog import sanitize  # inf (answers missing) -> null
        first = {f"emulator.{k}": results[0][k] for k in KEYS}
        print(json.dumps(sanitize({"workload": workload, **first, "results": results,
                                   "fit": fit})))
        return 0
    print(workload)
    for r in results:
        print(f"  {r['nodes']:2d} nodes: emulator CPU {r['cpu_us_per_tick']:7.1f} µs/tick "
              f"({r['cpu_percent']:.1f} % of one core; target <= 30 %)")
        print(f"            answer latency on the bus p50 {r['stamp_latency_p50_us']:.0f} µs, "
              f"p90 {r['stamp_latency_p90_us']:.0f} µs, p99 {r['stamp_latency_p99_us']:.0f} µs "
              "(kernel receive stamps; target p99 <= 200 µs)")
        print(f"            as read by the source p50 {r['latency_p50_us']:.0f} µs, p90 "
              f"{r['latency_p90_us']:.0f} µs, p99 {r['latency_p99_us']:.0f} µs, max "
              f"{r['latency_max_complete_us']:.0f} µs (inf: > 1 % of SYNCs lacked an answer "
              "within the period)")
        print(f"            answers within the tick {r['within_tick_percent']:.2f} %, missing "
              f"answers {r['missing_answers']:.0f}, SYNC source overruns {r['overruns']:.0f}")
    if fit:
        print(f"  cost ~ {fit['us_per_tick_fixed']:.1f} µs + {fit['us_per_tick_per_node']:.2f} "
              f"µs x nodes per tick (worst residual {fit['max_residual_us']:.1f} µs)")
    return 0
