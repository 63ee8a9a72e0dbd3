"""A babbling member of the bus: ``per_ms`` frames every millisecond on one identifier
(random data) for ``seconds``, from a process of its own (a babbling node is another
device: the emulated nodes must not slow down with it).

    python -m gaitsync.reliability.flood --bus PATH --seconds 1 --per-ms 8 --id 0x7f0

Prints one JSON line {"t0_ns", "t1_ns", "sent", "dropped"} (CLOCK_MONOTONIC) and
exits 0; one line on stderr and 2 when the bus cannot be joined.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m gaitsync.reliability.flood",
                                 description=__doc__.split("\n\n")[0])
    ap.add_argument("--bus", required=True, help="hub socket path")
    ap.add_argument("--seconds", type=float, required=True)
    ap.add_argument("--per-ms", type=int, default=8)
    ap.add_argument("--id", type=lambda v: int(v, 0), default=0x7F0)
    ap.add_argument("--on-stdin", action="store_true",
                    help="print READY once joined, start when a line arrives on stdin")
    a = ap.parse_args(argv)
    from gaitsync._ffi import GsError
    from gaitsync.bus.cbus import CBus
    try:
        bus = CBus(f"unix:{a.bus}")
    except GsError as exc:
        print(f"flood: {exc}", file=sys.stderr)
        return 2
    if a.on_stdin:
        print("READY", flush=True)
        sys.stdin.readline()
    sent = dropped = 0
    t0 = time.monotonic_ns()
    end = t0 + int(a.seconds * 1e9)
    nxt = t0
    while True:
        now = time.monotonic_ns()
        if now >= end:
            break
        if now < nxt:
            time.sleep((nxt - now) * 1e-9)
            continue
        for _ in range(a.per_ms):
            try:
                if bus.write(a.id, os.urandom(8)) == 0:
                    sent += 1
                else:
                    dropped += 1           # the hub's queue for us was full (GS_E_AGAIN)
            except GsError:
                dropped += 1
        nxt += 1_000_000
    t1 = time.monotonic_ns()
    bus.close()
    print(json.dumps({"t0_ns": t0, "t1_ns": t1, "sent": sent, "dropped": dropped}), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
