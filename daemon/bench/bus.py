"""``gaitsync bench bus``: the userspace CAN hub against a bare socketpair.

Workload, run ``--repeat`` times (medians printed):
  throughput  one process writes ``--frames`` 8-byte frames as fast as the
              transport takes them (gs_can_write, retry on full) but at most
              ``--window`` frames ahead of the receiver (a shared counter: the hub,
              like vcan, drops for a receiver that falls behind), another reads them
              (gs_can_read_batch of 64, gs_can_wait when empty); frames/s = frames received /
              (last - first receive time). Through the hub the path is sender ->
              hub process -> receiver; the baseline is the same two processes on a
              bare AF_UNIX SOCK_SEQPACKET socketpair, same C read/write code.
  latency     ``--latency-frames`` frames, one every ``--period-us``; the sender puts
              CLOCK_MONOTONIC into the data, the receiver (blocked in gs_can_wait, as
              tools are) takes the time gs_can_read returned it - send time: one-way
              latency to the application, p50 / p99 (latency_*). stamp_latency_* uses
              the kernel receive stamp instead (gs_can_rx_t.t_ns: when the frame was
              queued for the receiver, before its wake-up).
  close       a member that never reads: another writes until the hub drops for it
              (8 x what it can queue), then it closes; the time close() takes (the
              kernel frees its queue there, on this kernel without a preemption point:
              whatever RT thread shares that CPU waits for it) and the frames such a
              queue holds (another member's, read after the same fill).
Both ends use the C transport through cffi; Python drives the loops.
"""
from __future__ import annotations

import json
import multiprocessing as mp
import os
import shutil
import socket
import statistics
import struct
import subprocess
import sys
import tempfile
import time

_STAMP = struct.Struct("<Q")


def add_arguments(parser) -> None:
    parser.add_argument("--frames", type=int, default=200_000,
                        help="frames per throughput run (default 200000)")
    parser.add_argument("--latency-frames", type=int, default=5000,
                        help="frames per latency run (default 5000)")
    parser.add_argument("--period-us", type=float, default=200.0,
                        help="send period of the latency run, µs (default 200)")
    parser.add_argument("--window", type=int, default=200,
                        help="throughput flow control: the sender stays at most this many "
                             "frames ahead of the receiver (vcan semantics drop otherwise: the "
                             "hub queues ~280 for a member by default, net.core.rmem_default; "
                             "default 200)")
    parser.add_argument("--repeat", type=int, default=3, help="runs per figure (median)")
    parser.add_argument("--rt-priority", type=int, default=0, metavar="N",
                        help="run hub, sender and receiver under SCHED_FIFO N when "
                             "permitted (default 0: normal scheduling)")


def _open(endpoint):
    from gaitsync.bus.cbus import CBus
    kind, value = endpoint
    return CBus(value) if kind == "url" else CBus.adopt_fd(value, "socketpair")


def _receiver(endpoint, n: int, latency: bool, conn, prio: int, progress) -> None:
    from gaitsync._ffi import ffi, lib
    from gaitsync.bus.hub import set_rt_priority
    set_rt_priority(prio, "receiver")
    bus = _open(endpoint)
    batch = 64
    rx = ffi.new("gs_can_rx_t[]", batch)
    read, wait, b = lib.gs_can_read_batch, lib.gs_can_wait, bus.bus
    lat, stamp_lat = [], []
    got = 0
    t_first = t_last = 0
    conn.send("ready")
    idle_deadline = None
    while got < n:
        k = read(b, rx, batch)
        if k > 0:
            if got == 0:
                t_first = rx[0].t_ns
            t_last = rx[k - 1].t_ns
            got += k
            progress.value = got
            if latency:
                t_app = lib.gs_can_now_ns()
                for j in range(k):
                    sent = _STAMP.unpack(bytes(rx[j].frame.data))[0]
                    lat.append(t_app - sent)
                    stamp_lat.append(rx[j].t_ns - sent)
            idle_deadline = None
            continue
        if k < 0:
            break
        now = time.monotonic()
        if idle_deadline is None:
            idle_deadline = now + 1.0
        elif now > idle_deadline:
            break          # the rest was dropped
        wait(b, 100_000_000)
    conn.send({"got": got, "t_first": t_first, "t_last": t_last, "lat": lat,
               "stamp_lat": stamp_lat,
               "rx_dropped": b.rx_dropped})
    bus.close()


def _sender(endpoint, n: int, period_ns: int, conn, prio: int, progress, window: int) -> None:
    from gaitsync._ffi import ffi, lib
    from gaitsync.bus.hub import set_rt_priority
    set_rt_priority(prio, "sender")
    bus = _open(endpoint)
    f = ffi.new("struct can_frame *")
    f.can_id, f.len = 0x123, 8
    write, now, b = lib.gs_can_write, lib.gs_can_now_ns, bus.bus
    conn.recv()                                   # go
    full = 0
    t_next = now()
    for i in range(n):
        if period_ns:
            left = t_next - now()
            if left > 0:
                time.sleep(left * 1e-9)      # sleep, not spin: 2 CPUs serve 3 processes
            t_next += period_ns
            ffi.memmove(f.data, _STAMP.pack(now()), 8)
        else:
            f.data[0] = i & 0xFF
            if i % 64 == 0:
                while i - progress.value > window:    # flow control: stay <= window ahead
                    os.sched_yield()
        while write(b, f) != 0:
            full += 1
            os.sched_yield()
    time.sleep(0.05)
    conn.send({"full": full})
    bus.close()


def _run_pair(rx_end, tx_end, n: int, period_ns: int, latency: bool, prio: int,
              window: int) -> dict:
    ctx = mp.get_context("fork")
    progress = ctx.RawValue("q", 0)
    rx_conn, rx_child = ctx.Pipe()
    tx_conn, tx_child = ctx.Pipe()
    prx = ctx.Process(target=_receiver, args=(rx_end, n, latency, rx_child, prio, progress))
    ptx = ctx.Process(target=_sender, args=(tx_end, n, period_ns, tx_child, prio, progress,
                                                  window))
    prx.start()
    ptx.start()
    try:
        if not rx_conn.poll(20):
            raise RuntimeError("receiver did not start")
        rx_conn.recv()
        tx_conn.send("go")
        res = rx_conn.recv()
        res.update(tx_conn.recv())
    finally:
        prx.join(10)
        ptx.join(10)
    return res


def _throughput(res: dict) -> float:
    dt = (res["t_last"] - res["t_first"]) * 1e-9
    return (res["got"] - 1) / dt if dt > 0 and res["got"] > 1 else 0.0


def _percentile(values, q: float) -> float:
    s = sorted(values)
    if not s:
        return float("nan")
    k = min(len(s) - 1, max(0, round(q * (len(s) - 1))))
    return s[k]


def _socketpair_ends():
    a, b = socket.socketpair(socket.AF_UNIX, socket.SOCK_SEQPACKET)
    return ("fd", a.detach()), ("fd", b.detach())


def _one_round(url: str, args) -> dict:
    out = {}
    period_ns = int(args.period_us * 1000)
    for name in ("hub", "socketpair"):
        if name == "hub":
            ends = (("url", url), ("url", url))
        else:
            ends = _socketpair_ends()
        res = _run_pair(ends[0], ends[1], args.frames, 0, False, args.rt_priority, args.window)
        if name == "socketpair":
            for _, fd in ends:
                _close_quietly(fd)
        lat_ends = (("url", url), ("url", url)) if name == "hub" else _socketpair_ends()
        lat = _run_pair(lat_ends[0], lat_ends[1], args.latency_frames, period_ns, True,
                        args.rt_priority, args.window)
        if name == "socketpair":
            for _, fd in lat_ends:
                _close_quietly(fd)
        out[name] = {
            "frames_per_s": _throughput(res),
            "received": res["got"], "dropped": args.frames - res["got"],
            "sender_full_retries": res["full"],
            "latency_p50_us": _percentile(lat["lat"], 0.5) / 1000,
            "latency_p99_us": _percentile(lat["lat"], 0.99) / 1000,
            "latency_max_us": max(lat["lat"], default=float("nan")) / 1000,
            "stamp_latency_p50_us": _percentile(lat["stamp_lat"], 0.5) / 1000,
            "stamp_latency_p99_us": _percentile(lat["stamp_lat"], 0.99) / 1000,
            "latency_received": lat["got"],
        }
    return out


def fill_queues(tx, n: int) -> None:
    """Write n frames from ``tx`` paced so that the hub keeps up with the writer (no drops
    there): whatever is dropped, is dropped for the members that do not read."""
    for k in range(n):
        while tx.write(0x7F0, b"12345678") != 0:
            time.sleep(0.0001)
        if k % 200 == 199:
            time.sleep(0.001)
    time.sleep(0.2)


def _close_cost(url: str, repeat: int) -> dict[str, float]:
    """Median time to close a member whose queue the hub filled, and the frames it held."""
    from gaitsync.bus.cbus import CBus
    tx = CBus(url)
    try:
        probe = CBus(url)
        fill_queues(tx, 20_000)
        held = 0
        while probe.read(0) is not None:
            held += 1
        probe.close()
        times = []
        for _ in range(repeat):
            silent = CBus(url)
            fill_queues(tx, 8 * max(held, 1))
            t0 = time.perf_counter()
            silent.close()
            times.append((time.perf_counter() - t0) * 1e3)
    finally:
        tx.close()
    return {"close_full_ms": statistics.median(times), "close_full_max_ms": max(times),
            "queue_frames": held}


def _close_quietly(fd: int) -> None:
    try:
        os.close(fd)
    except OSError:
        pass


def run(args) -> int:
    from gaitsync.cli import CliError
    if args.frames < 1000 or args.latency_frames < 100 or args.repeat < 1 or args.window < 1:
        raise CliError("bench bus: --frames >= 1000, --latency-frames >= 100, --repeat >= 1, "
                       "--window >= 1")
    load_before = os.getloadavg()[0]
    tmp = tempfile.mkdtemp(prefix="gsbench", dir="/tmp")
    path = os.path.join(tmp, "bench.sock")
    exe = shutil.which("gaitsync") or os.path.join(os.path.dirname(sys.executable), "gaitsync")
    hub = subprocess.Popen([exe, "bus", "--socket", path, "--rt-priority",
                            str(args.rt_priority)], stdout=subprocess.DEVNULL,
                           stderr=subprocess.PIPE, text=True)
    try:
        line = hub.stderr.readline()
        if "not permitted" in line:
            print(line.strip(), file=sys.stderr)
            line = hub.stderr.readline()
        if "hub on" not in line:
            raise CliError("bench bus: the hub did not start")
        rounds = [_one_round(f"unix:{path}", args) for _ in range(args.repeat)]
        close = _close_cost(f"unix:{path}", args.repeat)
    finally:
        hub.terminate()
        hub.wait(10)
        shutil.rmtree(tmp, ignore_errors=True)
    result = {"workload": {
        "frames": args.frames, "latency_frames": args.latency_frames,
        "period_us": args.period_us, "repeat": args.repeat, "dlc": 8, "window": args.window,
        "path": "C gs_can_write -> [hub process] -> C gs_can_read, two processes",
        "cpus": os.cpu_count(), "rt_priority": args.rt_priority,
        "loadavg_1min": [round(load_before, 2), round(os.getloadavg()[0], 2)]}}
    for name in ("hub", "socketpair"):
        keys = rounds[0][name].keys()
        result[name] = {k: statistics.median(r[name][k] for r in rounds) for k in keys}
    result["ratio"] = {
        "frames_per_s": result["hub"]["frames_per_s"] / result["socketpair"]["frames_per_s"]
        if result["socketpair"]["frames_per_s"] else float("nan"),
        "latency_p99": result["hub"]["latency_p99_us"] / result["socketpair"]["latency_p99_us"]
        if result["socketpair"]["latency_p99_us"] else float("nan"),
    }
    targets = {"hub.frames_per_s >= 200000": result["hub"]["frames_per_s"] >= 200_000,
               "hub.latency_p99_us <= 100": result["hub"]["latency_p99_us"] <= 100,
               "ratio.frames_per_s >= 0.5": result["ratio"]["frames_per_s"] >= 0.5}
    result["targets"] = targets
    if args.json:
        flat = {"workload": result["workload"], "targets": targets,
                **{f"close.{k}": v for k, v in close.items()}}
        for name in ("hub", "socketpair", "ratio"):
            for k, v in result[name].items():
                flat[f"{name}.{k}"] = v
        print(json.dumps(flat, indent=1))
        return 0
    w = result["workload"]
    print(f"bench bus: {w['frames']} frames x {w['repeat']} runs (throughput), "
          f"{w['latency_frames']} frames every {w['period_us']:g} µs (latency), 8 data bytes, "
          f"{w['cpus']} CPUs, "
          + (f"SCHED_FIFO {w['rt_priority']}" if w["rt_priority"] else "normal scheduling")
          + f"; load average {w['loadavg_1min'][0]:.2f} -> {w['loadavg_1min'][1]:.2f}; medians")
    print(f"{'':12} {'frames/s':>12} {'dropped':>8} {'p50 µs':>8} {'p99 µs':>8} {'max µs':>9}"
          f"   (kernel stamp: {'p50':>6} {'p99':>6})")
    for name in ("hub", "socketpair"):
        r = result[name]
        print(f"{name:12} {r['frames_per_s']:>12,.0f} {r['dropped']:>8.0f} "
              f"{r['latency_p50_us']:>8.1f} {r['latency_p99_us']:>8.1f} {r['latency_max_us']:>9.1f}"
              f"   {'':15}{r['stamp_latency_p50_us']:>6.1f} {r['stamp_latency_p99_us']:>6.1f}")
    print(f"hub / socketpair: throughput {result['ratio']['frames_per_s']:.2f}, "
          f"p99 latency {result['ratio']['latency_p99']:.2f}")
    print(f"a member that never reads: its queue holds {close['queue_frames']} frames; "
          f"closing it took {close['close_full_ms']:.2f} ms (median, max "
          f"{close['close_full_max_ms']:.2f})")
    for k, ok in targets.items():
        print(f"target {k}: {'met' if ok else 'NOT met'}")
    return 0
