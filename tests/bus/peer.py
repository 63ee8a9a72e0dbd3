"""A bus member in its own process, for the cross-process tests and the bench.

    python peer.py recv IMPL URL N [--filter ID:MASK ...] [--timeout S]
    python peer.py send IMPL URL N [--start K]
    python peer.py flood IMPL URL SECONDS

IMPL is "py" (python-can via gaitsync.bus.url.open_bus) or "c" (the C transport,
gs_can_* through cffi). recv prints READY once open, then one line per frame
"can_id len data_hex" (can_id with the SocketCAN EFF/RTR flags), then END.
"""
from __future__ import annotations

import argparse
import sys
import time

EFF = 0x80000000
RTR = 0x40000000


def frame(i: int) -> tuple[int, int, bytes]:
    """The i-th test frame: (can_id with flags, dlc, data); base and extended ids,
    every DLC 0..8, a remote frame every 50th."""
    dlc = i % 9
    if i % 50 == 49:
        return (0x100 + i % 0x600) | RTR, dlc, b""
    if i % 3 == 2:
        can_id = ((i * 2654435761) & 0x1FFFFFFF) | EFF
    else:
        can_id = (i * 37) & 0x7FF
    data = bytes(((i >> (8 * (k % 4))) + k * 31) & 0xFF for k in range(dlc))
    return can_id, dlc, data


def fmt(can_id: int, dlc: int, data: bytes) -> str:
    return f"{can_id:08x} {dlc} {data.hex()}"


def to_msg(can_id: int, dlc: int, data: bytes):
    import can
    return can.Message(arbitration_id=can_id & 0x1FFFFFFF, is_extended_id=bool(can_id & EFF),
                       is_remote_frame=bool(can_id & RTR), dlc=dlc, data=data)


def from_msg(msg) -> tuple[int, int, bytes]:
    can_id = msg.arbitration_id | (EFF if msg.is_extended_id else 0)
    if msg.is_remote_frame:
        return can_id | RTR, msg.dlc, b""
    return can_id, msg.dlc, bytes(msg.data)


class Member:
    """One interface for both implementations."""

    def __init__(self, impl: str, url: str, filters=(), own_echo=False):
        self.impl = impl
        if impl == "py":
            from gaitsync.bus.url import open_bus
            kw = {"receive_own_messages": own_echo}
            if filters:   # kernel-style (id, mask) -> python-can filter dicts
                kw["can_filters"] = [
                    {"can_id": i & 0x1FFFFFFF, "can_mask": m & 0x1FFFFFFF,
                     **({"extended": bool(i & EFF)} if m & EFF else {})}
                    for i, m in filters]
            self.bus = open_bus(url, **kw)
        else:
            from gaitsync.bus.cbus import CBus
            self.bus = CBus(url, filters=filters, own_echo=own_echo)

    def send(self, can_id: int, dlc: int, data: bytes) -> None:
        if self.impl == "py":
            self.bus.send(to_msg(can_id, dlc, data), timeout=None)
        else:
            while self.bus.write(can_id, data, dlc) != 0:
                time.sleep(0.0002)      # full: the hub drains it at once

    def recv(self, timeout: float):
        if self.impl == "py":
            msg = self.bus.recv(timeout)
            return None if msg is None else from_msg(msg)
        got = self.bus.read(timeout)
        return None if got is None else got[:3]

    def close(self):
        if self.impl == "py":
            self.bus.shutdown()
        else:
            self.bus.close()


def main(argv=None) -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("role", choices=("recv", "send", "flood"))
    ap.add_argument("impl", choices=("py", "c"))
    ap.add_argument("url")
    ap.add_argument("n", type=float)
    ap.add_argument("--filter", action="append", default=[])
    ap.add_argument("--timeout", type=float, default=10.0)
    ap.add_argument("--start", type=int, default=0)
    args = ap.parse_args(argv)
    filters = [tuple(int(x, 16) for x in f.split(":")) for f in args.filter]
    m = Member(args.impl, args.url, filters=filters)
    out = sys.stdout
    try:
        if args.role == "recv":
            print("READY", flush=True)
            for _ in range(int(args.n)):
                got = m.recv(args.timeout)
                if got is None:
                    break
                out.write(fmt(*got) + "\n")
            print("END", flush=True)
        elif args.role == "send":
            for i in range(args.start, args.start + int(args.n)):
                m.send(*frame(i))
            print("DONE", flush=True)
        else:
            end = time.monotonic() + args.n
            sent = full = 0
            while time.monotonic() < end:
                for _ in range(100):
                    rc = m.bus.write(0x7F0, b"\xff" * 8) if args.impl == "c" else None
                    if rc:
                        full += 1
                    else:
                        sent += 1
            print(f"FLOOD sent={sent} full={full}", flush=True)
    finally:
        m.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
