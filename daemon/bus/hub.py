"""``gaitsync bus``: run the userspace CAN hub (C, csrc/gs_hub.c) on a socket.

The hub loop runs in C with the GIL released (cffi); Python only wakes up every
``--report`` seconds (or on a signal) to print the report and to check for
SIGTERM / SIGINT, which stop the hub cleanly (members see the connection close,
the socket file is removed).
"""
from __future__ import annotations

import argparse
import errno
import os
import signal
import sys
import time

HELP = """\
Run the userspace CAN bus: a hub on an AF_UNIX SOCK_SEQPACKET socket with vcan
semantics (every frame goes to every other member; own echo on request). Members
open it with the bus URL unix:PATH (C core, devices, tools) or python-can's
interface "gaitsync" with channel PATH.

CAN bus URLs (everywhere in gaitsync):
  unix:PATH          this hub, e.g. unix:/run/gaitsync/can0.sock
  socketcan:IFNAME   a SocketCAN interface, e.g. socketcan:can0, socketcan:vcan0
  virtual:CHANNEL    python-can's in-process virtual bus (Python tests only)

examples:
  gaitsync bus --socket /tmp/gs.sock
  gaitsync bus --socket /run/gaitsync/can0.sock --mode 0666 --bitrate 1000000 --report 1
  python -m can.logger -i gaitsync -c /tmp/gs.sock -f trace.log
"""


def _mode(text: str) -> int:
    try:
        value = int(text, 8)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an octal mode like 0660") from None
    if not 0 <= value <= 0o777:
        raise argparse.ArgumentTypeError(f"mode {text} is outside 0000..0777")
    return value


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "bus", help="run the userspace CAN hub (vcan semantics) on a socket",
        description=HELP, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--socket", required=True, metavar="PATH",
                   help="socket path the hub listens on (a stale socket file is replaced)")
    p.add_argument("--mode", type=_mode, default=0o660, metavar="OCTAL",
                   help="permission bits of the socket file (default 0660)")
    p.add_argument("--group", default="", metavar="NAME|GID",
                   help="members of this group may join (the socket file gets it); "
                        "root and the hub's own uid always may, anyone else is refused by "
                        "its peer credentials (default: nobody else)")
    p.add_argument("--bitrate", type=int, default=0, metavar="BIT/S",
                   help="wire mode: serialise frames in arbitration order at this bit rate "
                        "(worst-case stuffed length) and report the bus load; 0 = vcan (default)")
    p.add_argument("--report", type=float, default=0.0, metavar="SECONDS",
                   help="print a status line (members, frames, drops, load) this often")
    p.add_argument("--sndbuf", type=int, default=0, metavar="BYTES",
                   help="send buffer per member socket, as given to setsockopt (the kernel doubles "
                        "it, capped by net.core.wmem_max; default net.core.rmem_default / 2: the "
                        "queue of a CAN_RAW socket); bounds the frames queued for a slow member "
                        "before the hub drops for it")
    p.add_argument("--rt-priority", type=int, default=0, metavar="N",
                   help="run the hub under SCHED_FIFO priority N (1..99) when permitted; "
                        "0 = normal scheduling (default)")
    p.set_defaults(func=run)


def set_rt_priority(priority: int, who: str) -> str | None:
    """SCHED_FIFO at priority for this process; returns a note when not permitted."""
    if priority <= 0:
        return None
    if priority > 99:
        raise ValueError(f"rt priority {priority}: must be 1..99")
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except (PermissionError, OSError) as exc:
        return f"{who}: SCHED_FIFO {priority} not permitted ({exc.strerror}); normal priority"
    return None


class Hub:
    """The C hub, owned by Python (for the CLI, tests and the bench)."""

    def __init__(self, path: str, mode: int = 0o660, bitrate: int = 0, sndbuf: int = 0,
                 group_gid: int | None = None):
        from gaitsync._ffi import ffi, lib
        self._ffi, self._lib = ffi, lib
        raw = os.fsencode(path)
        if not raw or len(raw) >= lib.GS_HUB_PATH_MAX:
            raise ValueError(f"socket path {path!r}: must be 1..{lib.GS_HUB_PATH_MAX - 1} bytes")
        if bitrate < 0 or bitrate > 10_000_000:
            raise ValueError(f"bit rate {bitrate}: must be 0 (vcan) or 1..10000000 bit/s")
        if sndbuf < 0:
            raise ValueError(f"sndbuf {sndbuf}: must be >= 0")
        params = ffi.new("gs_hub_params_t *")
        lib.gs_hub_params_default(params)
        params.path = raw
        params.mode = mode
        params.bitrate = bitrate
        params.sndbuf = sndbuf
        params.group_gid = -1 if group_gid is None else group_gid
        self.hub = ffi.new("gs_hub_t *")
        rc = lib.gs_hub_init(self.hub, params)
        if rc != 0:
            err = ffi.errno
            why = os.strerror(err) if err else ""
            if rc == lib.GS_E_STATE:
                why = ("another hub is running there" if err == errno.EADDRINUSE
                       else "the path exists and is not a socket")
            raise OSError(err, f"cannot start hub at {path}: {why}")
        self.path = path
        self.bitrate = bitrate

    def run(self, timeout_s: float) -> int:
        """Serve for up to timeout_s (returns early on a signal); 1 when stopped."""
        rc = self._lib.gs_hub_run(self.hub, int(timeout_s * 1e9))
        if rc < 0:
            raise OSError(self._ffi.errno, f"hub at {self.path} failed")
        return rc

    def stop(self) -> None:
        self._lib.gs_hub_stop(self.hub)

    def close(self) -> None:
        if self.hub is not None:
            self._lib.gs_hub_close(self.hub)
            self.hub = None

    def stats(self) -> dict:
        h = self.hub
        elapsed = (self._lib.gs_can_now_ns() - h.t_start_ns) * 1e-9
        out = {
            "members": h.n_members, "joined": h.joined, "left": h.left,
            "rejected": h.rejected, "garbage": h.garbage, "refused": h.refused_cred,
            "frames_in": h.frames_in,
            "deliveries": h.deliveries, "dropped": h.dropped, "elapsed_s": elapsed,
            "per_member": [
                {"serial": m.serial, "rx": m.rx_frames, "tx": m.tx_frames,
                 "dropped": m.dropped, "wire_dropped": m.wire_dropped}
                for m in h.members if m.fd >= 0 and not m.refused],
        }
        if self.bitrate:
            out.update(wire_frames=h.wire_frames, wire_bits=h.wire_bits,
                       wire_busy_ns=h.wire_busy_ns, wire_dropped=h.wire_dropped)
        return out

    def __enter__(self) -> Hub:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


LOAD_WARN = 0.60     # sound-practice bus load limit (config/BUS_BUDGET.md)


def _report(hub: Hub, prev: dict | None) -> tuple[str, dict]:
    s = hub.stats()
    line = (f"members {s['members']} (joined {s['joined']}, left {s['left']}, "
            f"garbage {s['garbage']}, refused {s['refused']}) frames in {s['frames_in']} delivered {s['deliveries']} "
            f"dropped {s['dropped']}")
    if hub.bitrate:
        dt = s["elapsed_s"] - (prev["elapsed_s"] if prev else 0.0)
        busy = s["wire_busy_ns"] - (prev["wire_busy_ns"] if prev else 0)
        load = 100.0 * busy * 1e-9 / dt if dt > 0 else 0.0
        line += (f" | wire {hub.bitrate} bit/s load {load:.1f} % "
                 f"(frames {s['wire_frames']}, queue drops {s['wire_dropped']})")
        if load > 100 * LOAD_WARN:
            line += f" OVER {100 * LOAD_WARN:.0f} %"
    drops = [f"#{m['serial']}:{m['dropped']}" for m in s["per_member"] if m["dropped"]]
    if drops:
        line += " | drops per member " + " ".join(drops)
    return line, s


def run(args) -> int:
    from gaitsync.cli import CliError
    stop = {"sig": None}

    def on_signal(signum, _frame):
        stop["sig"] = signum

    from gaitsync.ctl import CtlError, resolve_group
    try:
        gid = resolve_group(args.group, "--group")
        hub = Hub(args.socket, mode=args.mode, bitrate=args.bitrate, sndbuf=args.sndbuf,
                  group_gid=gid)
    except CtlError as exc:
        raise CliError(str(exc)) from None
    except (OSError, ValueError) as exc:
        raise CliError(str(exc).split("] ", 1)[-1]) from None
    try:
        note = set_rt_priority(args.rt_priority, "gaitsync bus")
    except ValueError as exc:
        hub.close()
        raise CliError(str(exc)) from None
    if note:
        print(note, file=sys.stderr, flush=True)
    old = {s: signal.signal(s, on_signal) for s in (signal.SIGTERM, signal.SIGINT)}
    print(f"gaitsync bus: hub on {args.socket} (mode {args.mode:04o}"
          + (f", group {args.group}" if args.group else "") + ", "
          + (f"wire {args.bitrate} bit/s" if args.bitrate else "vcan semantics") + ")",
          file=sys.stderr, flush=True)
    prev = None
    next_report = time.monotonic() + args.report if args.report > 0 else None
    try:
        while stop["sig"] is None:
            timeout = 0.5
            if next_report is not None:
                timeout = max(0.0, min(timeout, next_report - time.monotonic()))
            if hub.run(timeout) == 1:
                break
            if next_report is not None and time.monotonic() >= next_report:
                line, prev = _report(hub, prev)
                print(line, flush=True)
                next_report += args.report
    finally:
        line, _ = _report(hub, None)
        hub.close()
        for s, h in old.items():
            signal.signal(s, h)
    print(f"gaitsync bus: stopped ({line})", file=sys.stderr, flush=True)
    return 0
