"""One run of the demo as it runs by default (``gaitsync demo``: hub + emulator walking
Yan 2017's speeds + daemon assisting both ankles with the push-off profile at level 0.5,
real processes over the userspace bus, 1 kHz) on the safety bounds of the example config
(config/gaitsync.toml's [supervisor]) and of the emulated valves (config/emulator.toml),
not the demo's widened ones. Shared (the ``demo_1khz`` fixture of tests/conftest.py) by
the tests that need a daemon-written log or a live daemon: tests/integration/
test_demo_1khz.py, tests/foxglove.

Besides the output folder (run.mcap, truth.mcap, gaitsync.toml, the processes' logs),
the run keeps what /proc said about the live daemon ~2 s after its start (the RT thread's
policy, signal mask, the process's locked mappings) and the daemon's exit status after
the SIGTERM that ends it."""
from __future__ import annotations

import pathlib
import time
from typing import Any

from procinfo import blocked_signals, kib, sched, status, threads, unlocked_mappings

SECONDS = 28.0        # learning ends ~15 s after start at 1 kHz: ~10 s of assistance
PROBE_AFTER_S = 2.0   # the RT thread is up once the control socket answers


def example_bounds() -> tuple[dict[str, str], str]:
    """(write_config overrides, extra TOML) that put a demo config on the example's
    [supervisor] table and the emulated valves on their default watchdog."""
    from gaitsync import config as cf
    from gaitsync.demo import EXAMPLE
    sup = cf.load(EXAMPLE)["supervisor"]
    overrides = {key: repr(sup[key]) for key in ("stale_ticks", "overrun_ticks")}
    return overrides, "[emulator.valve]\n"       # no key: config/emulator.toml's default


def probe_daemon(pid: int) -> dict[str, Any]:
    """The live daemon's real-time set-up, from /proc."""
    from gaitsync.rtloop import RT_THREAD_NAME
    names = threads(pid)
    rt = [tid for tid, name in names.items() if name == RT_THREAD_NAME]
    out: dict[str, Any] = {"threads": names, "rt_tids": rt,
                           "main_blocked": blocked_signals(pid, pid),
                           "unlocked": unlocked_mappings(pid),
                           "vm_locked_kib": kib(status(pid)["VmLck"])}
    if len(rt) == 1:
        out["rt_blocked"] = blocked_signals(pid, rt[0])
        out["rt_sched"] = sched(pid, rt[0])
    return out


def demo_defaults() -> Any:
    """``gaitsync demo``'s arguments when none is given (its parser's defaults)."""
    from gaitsync.cli import build_parser
    return build_parser().parse_args(["demo"])


def run_demo_1khz(out: pathlib.Path, seconds: float = SECONDS) -> dict[str, Any]:
    """What ``gaitsync demo`` does with its defaults (daemon/demo.py ``run``), for
    ``seconds``, on the example's bounds, keeping the daemon's pid to read /proc."""
    from gaitsync.demo import DEMO_ASSIST, Processes, drive
    args = demo_defaults()
    overrides, extra = example_bounds()
    probe: dict[str, Any] = {}
    t0 = time.monotonic()
    with Processes(out, args.scenario, args.seed, args.rate, extra_config=DEMO_ASSIST + extra,
                   overrides={"level": repr(float(args.level)), **overrides}) as procs:
        pid = procs.procs["daemon"].pid

        def on_poll(st: dict[str, Any], t: float) -> bool:
            if not probe and st and t >= PROBE_AFTER_S:
                probe.update(probe_daemon(pid))
            return False
        last = drive(procs, seconds, on_poll=on_poll)
        rc = procs.stop_daemon()
    return {"out": out, "rc": rc, "probe": probe, "last_status": last, "args": args,
            "wall_s": time.monotonic() - t0, "config": out / "gaitsync.toml",
            "log": out / "run.mcap", "truth": out / "truth.mcap"}
