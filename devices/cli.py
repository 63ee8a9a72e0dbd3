"""``gaitsync emulate``: the emulated orthosis (wearer, pneumatics, 7 CAN nodes) on a bus."""
from __future__ import annotations

import argparse

EPILOG = """\
bus URLs: unix:PATH (gaitsync userspace hub), socketcan:IFNAME, virtual:CHANNEL

examples:
  gaitsync emulate --bus unix:/run/gaitsync/bus.sock --config config/gaitsync.toml
  gaitsync emulate --bus socketcan:vcan0 --scenario enc_stuck --seed 3 --truth truth.mcap
  gaitsync emulate --bus unix:/tmp/bus.sock --free-run --duration 10
  gaitsync emulate --bus unix:/tmp/bus.sock --control /tmp/emu.ctl
  gaitsync emulate --control /tmp/emu.ctl --send "fault enc_l spike duration_s=2"
  gaitsync emulate --list-scenarios

Time advances one tick (1 / loop.rate_hz) per SYNC from the controller; --free-run
ticks on the wall clock instead (no controller needed; nodes start OPERATIONAL).
The nodes run in the C node engine (csrc/gs_emu.c); on unix: and socketcan: URLs it
also does the frame I/O (--io c), on virtual: it goes through python-can (--io python
forces that on any URL). --engine python runs the Python reference instead (same
frames for a seed, ~10x the CPU). --nodes N (7..32) adds the bench's extra joints and
muscles (gaitsync.devices.layout); the controller knows the standard 7 only.
Live commands (--send): "fault NODE TYPE [key=value ...]", "clear NODE|all".
"""


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "emulate", help="run the emulated orthosis (wearer + nodes) on a CAN bus",
        description="Emulated bilateral orthosis: walking wearer, pneumatic muscles and "
                    "the encoder, load-cell, valve and insole nodes, with fault injection.",
        epilog=EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--bus", metavar="URL", help="bus URL (see below)")
    p.add_argument("--config", metavar="FILE", help="TOML with [nodes] and [emulator]")
    p.add_argument("--scenario", metavar="NAME|FILE",
                   help="fault scenario: a name from config/scenarios or a TOML file")
    p.add_argument("--seed", type=int, help="random seed (default: emulator.seed)")
    p.add_argument("--truth", metavar="OUT.mcap", help="write the ground-truth MCAP log")
    p.add_argument("--free-run", action="store_true",
                   help="tick on the wall clock instead of the controller's SYNC")
    p.add_argument("--duration", type=float, metavar="S", help="stop after S seconds")
    p.add_argument("--control", metavar="PATH",
                   help="AF_UNIX datagram socket for live fault commands")
    p.add_argument("--send", metavar="CMD",
                   help="send CMD to a running emulator's --control socket and exit")
    p.add_argument("--rt-priority", type=int, default=0, metavar="N",
                   help="run with SCHED_FIFO priority N (1..99) when permitted (default 0: "
                        "normal scheduling)")
    p.add_argument("--engine", choices=("c", "python"), default="c",
                   help="node engine: c (default) or the Python reference")
    p.add_argument("--io", choices=("auto", "c", "python"), default="auto",
                   help="frame I/O: C on unix:/socketcan: (auto, default), or python-can")
    p.add_argument("--nodes", type=int, default=7, metavar="N",
                   help="emulated nodes, 7 (the orthosis of the DBC, default) .. 32")
    p.add_argument("--list-scenarios", action="store_true", help="list scenario names")
    p.set_defaults(func=run)


def _send(path: str, line: str) -> int:
    import os
    import socket
    import tempfile
    s = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    me = os.path.join(tempfile.gettempdir(), f"gaitsync-emu-ctl-{os.getpid()}")
    try:
        s.bind(me)
        s.settimeout(2.0)
        try:
            s.sendto(line.encode(), path)
            reply = s.recv(4096).decode()
        except (FileNotFoundError, ConnectionRefusedError):
            from gaitsync.cli import CliError
            raise CliError(f"--control {path}: no emulator listening there") from None
        except TimeoutError:
            from gaitsync.cli import CliError
            raise CliError(f"--control {path}: no reply within 2 s") from None
    finally:
        s.close()
        try:
            os.unlink(me)
        except FileNotFoundError:
            pass
    print(reply)
    return 0 if reply.startswith("ok") else 1


def run(args) -> int:
    import signal
    import sys
    import threading

    from gaitsync.cli import CliError

    from .config import ConfigError
    from .faults import list_scenarios

    if args.list_scenarios:
        print("\n".join(list_scenarios()))
        return 0
    if args.send is not None:
        if not args.control:
            raise CliError("--send needs --control PATH")
        return _send(args.control, args.send)
    if not args.bus:
        raise CliError("--bus URL is required (unix:PATH, socketcan:IFNAME or virtual:CH)")
    import can

    from gaitsync.bus.url import BusUrlError, parse_url

    from .emulator import Emulator, open_bus
    try:
        scheme, _ = parse_url(args.bus)
    except BusUrlError as exc:
        raise CliError(f"--bus {args.bus}: {exc}") from None
    c_io = args.io == "c" or (args.io == "auto" and args.engine == "c"
                              and scheme in ("unix", "socketcan"))
    if c_io and (scheme == "virtual" or args.engine == "python"):
        raise CliError("--io c: needs --engine c and a unix: or socketcan: bus "
                       "(virtual: is python-can's, in-process)")
    if args.nodes != 7 and args.engine == "python":
        raise CliError("--nodes: the Python reference emulates the standard 7 nodes only")
    try:
        if args.engine == "python":
            emu = Emulator(args.config, None, scenario=args.scenario, seed=args.seed,
                           truth=None, free_run=args.free_run)
        else:
            from .engine import NodeEngine
            from .layout import bench_layout
            try:
                layout = None if args.nodes == 7 else bench_layout(args.nodes)
            except ValueError as exc:
                raise CliError(str(exc)) from None
            emu = NodeEngine(args.config, None, scenario=args.scenario, seed=args.seed,
                             truth=None, free_run=args.free_run, layout=layout)
    except ConfigError as exc:
        raise CliError(str(exc)) from None
    bus = None
    if c_io:
        try:
            emu.open_bus(args.bus)
        except OSError as exc:
            raise CliError(f"--bus {args.bus}: cannot open ({exc})") from None
    else:
        try:
            bus = open_bus(args.bus)
        except Exception as exc:  # python-can / our plugin: one line naming the URL
            raise CliError(f"--bus {args.bus}: cannot open ({exc})") from None
    emu.bus = bus
    if args.rt_priority and not 1 <= args.rt_priority <= 99:
        raise CliError("--rt-priority: expected 1..99")
    if args.rt_priority and c_io:
        # only the C thread that answers the SYNCs: at one SCHED_FIFO priority with it,
        # Python's thread (the truth MCAP, the control socket) would hold off the answers
        # on a shared CPU for as long as it writes (FIFO threads do not preempt equals)
        emu.rt_priority = args.rt_priority
    elif args.rt_priority:
        import os
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(args.rt_priority))
        except (OSError, AttributeError) as exc:
            print(f"gaitsync emulate: SCHED_FIFO not permitted ({exc}); normal scheduling",
                  file=sys.stderr)
    stop = threading.Event()

    def _stop(signum, frame):
        stop.set()

    signal.signal(signal.SIGTERM, _stop)
    signal.signal(signal.SIGINT, _stop)
    try:
        if args.truth:
            try:
                emu._open_truth(args.truth)
            except OSError as exc:
                raise CliError(f"--truth {args.truth}: {exc.strerror}") from None
        if args.control:
            emu.open_control(args.control)
        sc = emu.scenario.name if emu.scenario else "none"
        io = "C frame I/O" if c_io else "python-can"
        print(f"gaitsync emulate: bus {args.bus}, scenario {sc}, seed {emu.seed}, "
              f"{'free run' if args.free_run else 'SYNC-driven'}, {args.engine} engine, "
              f"{io}", file=sys.stderr, flush=True)
        try:
            stats = emu.run(duration_s=args.duration, stop=stop)
        except can.CanError as exc:  # e.g. the hub went away: one line, truth kept
            raise CliError(f"--bus {args.bus}: {exc}") from None
        finally:
            if getattr(emu, "rt_note", None):
                print(f"gaitsync emulate: {emu.rt_note}", file=sys.stderr)
    finally:
        emu.close()       # (the C engine's own bus too)
        if bus is not None:
            bus.shutdown()
    print("gaitsync emulate: " + ", ".join(f"{k} {v}" for k, v in stats.items()),
          file=sys.stderr)
    return 0
