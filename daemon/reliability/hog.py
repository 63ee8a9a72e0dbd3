"""A bounded SCHED_FIFO busy loop pinned to one CPU: stalls whatever runs there at a
lower real-time priority (the daemon's RT loop) for a known time.

    python -m gaitsync.reliability.hog --cpu 1 --priority 90 --seconds 0.04

Prints one JSON line {"t0_ns", "t1_ns", "cpu", "priority"} (CLOCK_MONOTONIC of the
busy loop's start and end; with --on-stdin a READY line first, and the loop starts
when a line arrives on stdin) and exits 0; exits 3 with one line on stderr when
SCHED_FIFO or the pinning is not permitted. The kernel's RT throttling
(sched_rt_runtime_us, 95 % by default) bounds it anyway; --seconds is capped at 1.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time


def hog(cpu: int, priority: int, seconds: float, on_stdin: bool = False) -> dict:
    """Pin, go SCHED_FIFO, spin for ``seconds``; raises PermissionError/OSError if refused.
    ``on_stdin``: print READY once pinned and SCHED_FIFO, spin when a line arrives on
    stdin (the caller times the start to the millisecond: the interpreter's start-up
    is behind it)."""
    os.sched_setaffinity(0, {cpu})
    os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    if on_stdin:
        print("READY", flush=True)
        sys.stdin.readline()
    t0 = time.monotonic_ns()
    end = t0 + int(seconds * 1e9)
    while time.monotonic_ns() < end:
        pass
    t1 = time.monotonic_ns()
    os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    return {"t0_ns": t0, "t1_ns": t1, "cpu": cpu, "priority": priority}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m gaitsync.reliability.hog",
                                 description=__doc__.split("\n\n")[0])
    ap.add_argument("--cpu", type=int, required=True)
    ap.add_argument("--priority", type=int, default=90)
    ap.add_argument("--seconds", type=float, required=True)
    ap.add_argument("--on-stdin", action="store_true",
                    help="print READY, then spin when a line arrives on stdin")
    a = ap.parse_args(argv)
    if not 0 < a.seconds <= 1.0:
        print(f"hog: --seconds {a.seconds}: must be in (0, 1]", file=sys.stderr)
        return 2
    try:
        rec = hog(a.cpu, a.priority, a.seconds, a.on_stdin)
    except OSError as exc:
        print(f"hog: SCHED_FIFO {a.priority} on CPU {a.cpu} refused: {exc.strerror or exc}",
              file=sys.stderr)
        return 3
    print(json.dumps(rec), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
