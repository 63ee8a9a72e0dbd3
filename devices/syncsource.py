"""A minimal controller stand-in: SYNC at a fixed rate, valve RPDOs, heartbeat; timings.

Used by ``gaitsync bench emulator`` and the process tests to drive an emulator from
another process and measure, per SYNC, when each expected answer arrived::

    python -m gaitsync.devices.syncsource --bus unix:/tmp/gs.sock --ticks 5000 --json

Per tick k: wait for the absolute deadline t0 + k * period, send SYNC (counter 1..240),
both valve RPDOs (PROPORTIONAL, a slow sine around 5000 mV, counter +1; every valve of
``--nodes N``) and every
100th tick the controller heartbeat (OPERATIONAL); then receive until one period
after the send (or the next deadline, if later). Latency of SYNC k = arrival of its
last expected TPDO minus the send, twice: as this (Python) source read it, and by the
kernel's receive stamp (when the hub queued the frame for this socket: the answer on the
bus, without this source's own reading time); "complete" = all of them read within one
period of the send. The insole gateway's frame is expected after SYNCs whose counter % 10
== 0.
"""
from __future__ import annotations

import argparse
import json
import math
import sys
import time

import can

from . import frames as fr

__all__ = ["run_sync_source", "summarize"]


def run_sync_source(bus: can.BusABC, ticks: int, period_s: float = 0.001, *,
                    nodes: dict[str, int] | None = None, start_nmt: bool = True,
                    divider: int = 10, warmup: int = 50, on_start=None,
                    n_nodes: int = 7) -> dict:
    """Drive ``ticks`` SYNCs; returns counts and per-SYNC latencies [s]. ``n_nodes``:
    the emulator's ``--nodes`` (devices.layout.bench_layout): which TPDOs to expect
    and which valves to command."""
    from .config import DEFAULT_NODES, validate_config
    from .layout import bench_layout
    ids = dict(DEFAULT_NODES, **(nodes or {}))
    lay = bench_layout(n_nodes, validate_config({"nodes": ids}))
    sensors, insoles = lay.sensor_tpdos()
    rpdos = lay.valve_rpdos()
    hb = fr.hb_id(ids["controller"])
    msg = can.Message
    if start_nmt:
        bus.send(msg(arbitration_id=fr.NMT_ID, data=[fr.NMT_START, 0], is_extended_id=False))
        time.sleep(0.05)
        while bus.recv(0) is not None:
            pass
    lat: list[float] = []
    stamp_lat: list[float] = []       # kernel receive stamps (CLOCK_REALTIME, as python-can)
    complete = incomplete = late = missing_total = 0
    others = 0
    counter = 0
    if on_start is not None:
        on_start()
    t0 = time.monotonic() + 0.01
    overruns = 0
    for k in range(ticks + warmup):
        deadline = t0 + k * period_s
        now = time.monotonic()
        while now < deadline:
            m = bus.recv(deadline - now) if deadline - now > 0.0002 else None
            if m is not None:
                others += 1  # stragglers of the previous tick count as late below
                if m.arbitration_id in sensors or m.arbitration_id in insoles:
                    late += 1 if k > warmup else 0
            now = time.monotonic()
        if now - deadline > period_s:
            overruns += 1
        counter = counter % 240 + 1
        t_send_wall = time.time()
        t_send = time.monotonic()
        bus.send(msg(arbitration_id=fr.SYNC_ID, data=[counter], is_extended_id=False))
        mv = int(5000 + 2000 * math.sin(2 * math.pi * k * period_s))
        data = fr.pack_valve(mv, 2, k & 0xF)
        for rpdo in rpdos:
            bus.send(msg(arbitration_id=rpdo, data=data, is_extended_id=False))
        if k % 100 == 0:
            bus.send(msg(arbitration_id=hb, data=[fr.HB_OPERATIONAL], is_extended_id=False))
        want = set(sensors)
        if counter % divider == 0:  # the gateway answers SYNCs whose counter % divider == 0
            want |= insoles
        # answers count as "within the tick" if they arrive within one period of this
        # SYNC (not just before the next deadline: when this source itself runs late,
        # that would charge its own lateness to the emulator)
        window_end = max(t0 + (k + 1) * period_s, t_send + period_s)
        last = last_stamp = None
        while want:
            now = time.monotonic()
            if now >= window_end:
                break
            m = bus.recv(window_end - now)
            if m is None:
                break
            if m.arbitration_id in want:
                want.discard(m.arbitration_id)
                last = time.monotonic()
                last_stamp = m.timestamp if last_stamp is None else max(last_stamp, m.timestamp)
        if k < warmup:
            continue
        if not want:
            complete += 1
            lat.append(last - t_send)
            stamp_lat.append(last_stamp - t_send_wall)
        else:
            incomplete += 1
            missing_total += len(want)
    return {"ticks": ticks, "period_s": period_s, "complete": complete,
            "incomplete": incomplete, "missing_answers": missing_total,
            "late_answers": late, "overruns": overruns, "latencies_s": lat,
            "stamp_latencies_s": stamp_lat}


def summarize(res: dict) -> dict:
    """Percentiles over ALL SYNCs: an incomplete answer set counts as infinitely late
    (so a p99 of inf means more than 1 % of SYNCs lacked an answer within the period)."""
    lat = sorted(res["latencies_s"] + [math.inf] * res["incomplete"])
    stamp = sorted(res.get("stamp_latencies_s", []) + [math.inf] * res["incomplete"])

    def pct(p, xs=lat):
        return xs[min(len(xs) - 1, int(p / 100 * len(xs)))] * 1e6 if xs else math.nan
    return {"ticks": res["ticks"], "complete": res["complete"],
            "incomplete": res["incomplete"], "missing_answers": res["missing_answers"],
            "late_answers": res["late_answers"], "overruns": res["overruns"],
            "latency_p50_us": pct(50), "latency_p90_us": pct(90), "latency_p99_us": pct(99),
            "stamp_latency_p50_us": pct(50, stamp), "stamp_latency_p90_us": pct(90, stamp),
            "stamp_latency_p99_us": pct(99, stamp),
            "latency_max_complete_us": max(res["latencies_s"]) * 1e6
            if res["latencies_s"] else math.nan}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m gaitsync.devices.syncsource",
                                 description=__doc__.split("\n")[0])
    ap.add_argument("--bus", required=True, metavar="URL")
    ap.add_argument("--ticks", type=int, default=2000)
    ap.add_argument("--period", type=float, default=0.001, metavar="S")
    ap.add_argument("--no-nmt", action="store_true", help="do not send NMT START first")
    ap.add_argument("--nodes", type=int, default=7, help="the emulator's --nodes (7..32)")
    ap.add_argument("--rt-priority", type=int, default=0, metavar="N",
                    help="SCHED_FIFO priority N when permitted (a controller's loop is RT)")
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--ready", action="store_true",
                    help="print 'ready' (flushed) just before the first SYNC")
    args = ap.parse_args(argv)
    from gaitsync.bus.url import open_bus
    if args.rt_priority:
        from gaitsync.bus.hub import set_rt_priority
        note = set_rt_priority(args.rt_priority, "syncsource")
        if note:
            print(note, file=sys.stderr)
    bus = open_bus(args.bus)
    try:
        ready = (lambda: print("ready", flush=True)) if args.ready else None
        res = summarize(run_sync_source(bus, args.ticks, args.period,
                                        start_nmt=not args.no_nmt, on_start=ready,
                                        n_nodes=args.nodes))
    finally:
        bus.shutdown()
    from gaitsync.mcaplog import sanitize
    text = "\n".join(f"{k}: {v}" for k, v in res.items())
    print(json.dumps(sanitize(res)) if args.json else text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
