"""``gaitsync demo``: the whole system as real processes, then a summary.

Starts the userspace CAN hub (``gaitsync bus``), the emulated orthosis walking a
shortened Yan 2017 treadmill protocol (``gaitsync emulate``, truth log) and
the daemon (``gaitsync run``) on one config (the example's, assisting both ankles with
its plantarflexion push-off profile at ``--level``: 15 N m peak at the default 0.5; or any
other mode with ``--assist MODE``, or one per ankle with ``--assist LEFT,RIGHT``);
asks for assistance (``ctl assist on``)
as soon as the supervisor reports the estimators converged, again after any
fault-triggered fade; after ``--seconds`` sends SIGTERM (fade-out) and prints:
strides, phase error against the truth, the torque delivered per stride on each ankle
(from the truth log: peak, its stride phase, work), time in each supervisor state, faults,
loop timing p50/p99/max and overruns, frames, bus load against its budget, log
size. ``OUT/run.mcap``, ``OUT/truth.mcap``, ``OUT/gaitsync.toml`` and
``OUT/summary.json`` stay in the output folder.
"""
from __future__ import annotations

import bisect
import json
import math
import os
import pathlib
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from typing import Any

from gaitsync.paths import shipped

__all__ = ["register", "run", "summarize", "gaitsync_cmd", "write_config", "Processes"]

EXAMPLE = shipped("gaitsync.toml")
TWO_PI = 2 * math.pi
DEMO_LEVEL = 0.5   # 15 N m push-off peak (config/gaitsync.toml profile_nm), ~3 deg at the ankle
DEMO_MODE = "phase_profile"


def demo_modes(spec: str) -> tuple[str, str]:
    """``MODE`` (both ankles) or ``LEFT,RIGHT`` -> (left mode, right mode); ValueError
    naming a mode that is not one of ``gaitsync.config.ASSIST_MODES``."""
    from gaitsync.config import ASSIST_MODES
    parts = [m.strip() for m in spec.split(",")]
    if len(parts) not in (1, 2) or any(m not in ASSIST_MODES for m in parts):
        bad = next((m for m in parts if m not in ASSIST_MODES), spec)
        raise ValueError(f"--assist {spec}: {bad!r} is not a mode (expected MODE or LEFT,RIGHT "
                         f"with modes from {', '.join(ASSIST_MODES)})")
    return (parts[0], parts[-1])


def demo_assist(mode: str = DEMO_MODE) -> str:
    """The demo's [assist.left] / [assist.right] overlay: ``mode`` (one mode or LEFT,RIGHT,
    ``demo_modes``) with the example config's tables and gains, and a force loop that opens
    the valve fully for ~60 N of error (the example's 8 mV/N delivers half the force; see
    config/gaitsync.toml)."""
    return "".join(f'[assist.{j}]\nmode = "{m}"\nkp_mv_n = 80.0\nki_mv_n_s = 10.0\n'
                   for j, m in zip(("left", "right"), demo_modes(mode)))


DEMO_ASSIST = demo_assist()


def gaitsync_cmd() -> list[str]:
    """How to start the gaitsync CLI as a process (the console script if installed)."""
    script = pathlib.Path(sys.executable).with_name("gaitsync")
    return [str(script)] if script.exists() else [sys.executable, "-m", "gaitsync.cli"]


def write_config(out: pathlib.Path, sock_dir: pathlib.Path, rate_hz: int = 1000,
                 extra: str = "", truth_every: int = 5,
                 overrides: dict[str, str] | None = None) -> pathlib.Path:
    """The demo's config: the example with the bus, log and control paths moved, the
    loop (and the emulator's tick) at ``rate_hz``, and ``extra`` TOML appended.

    The safety bounds are the example's (staleness 5 ticks, overrun 10 ticks, the
    valves' 50 ms set-point watchdog): the emulated nodes (the C node engine) answer
    within the tick like real ones, and whatever the host's own stalls still cause is
    counted in the summary (overruns, skipped ticks, stale faults), not hidden by a
    wider bound. ``overrides`` replaces keys of the example for a test that needs to."""
    import re
    text = EXAMPLE.read_text()
    subs = {"url": f'"unix:{sock_dir / "bus.sock"}"', "dir": f'"{out}"',
            "socket": f'"{sock_dir / "ctl.sock"}"', "rate_hz": str(rate_hz),
            "path": f'"{out / "calibration.toml"}"',   # [calibration]: never the system's
            **(overrides or {})}
    for key, value in subs.items():
        text = re.sub(rf"(?m)^{key} = [^#\n]*", f"{key} = {value}  ", text)
    text += (f"\n[emulator]\ntruth_every = {truth_every}\n"   # ticks at loop.rate_hz
             + extra)
    path = out / "gaitsync.toml"
    path.write_text(text)
    return path


# SCHED_FIFO priority of the hub and the emulated nodes when permitted (below the
# daemon's loop, [loop] priority 80): the bus and the nodes of a real orthosis are
# hardware that no other program delays. Under normal scheduling on this 2-core
# machine shared by a test suite (load average 7-8) the hub or the emulator were
# descheduled for > 5 ms 174 times in a 40 s demo (stale faults) and for > 50 ms once
# (both valves' watchdogs vented: a safe stop for the rest of the run).
NODES_PRIORITY = 60


class Processes:
    """hub + emulator + daemon, started in that order, stopped in reverse.

    ``nodes_priority``: SCHED_FIFO for the hub and the emulator (0: normal
    scheduling; not permitted: they say so in their logs and run normally).

    ``rt_cpu``: the CPU of the daemon's RT thread (``loop.cpu``), as in a real
    deployment: the hub, the emulator and the daemon's Python side run on the other
    CPUs, so nothing but the RT thread (and a reference thread pinned there on
    purpose, see ``gaitsync bench loop``) runs on it. None: no pinning."""

    def __init__(self, out: pathlib.Path, scenario: str, seed: int | None = None,
                 rate_hz: int = 1000, extra_config: str = "",
                 overrides: dict[str, str] | None = None,
                 daemon_env: dict[str, str] | None = None, rt_cpu: int | None = None,
                 nodes_priority: int = NODES_PRIORITY):
        from gaitsync.rtloop import other_cpus
        self.out = out
        self.nodes_priority = nodes_priority
        self.daemon_env = daemon_env
        self.rt_cpu = rt_cpu
        self.other_cpus = other_cpus(rt_cpu) if rt_cpu is not None else None
        if rt_cpu is not None:
            overrides = {**(overrides or {}), "cpu": str(rt_cpu)}
        self.sock_dir = pathlib.Path(tempfile.mkdtemp(prefix="gsdemo-"))
        self.config = write_config(out, self.sock_dir, rate_hz, extra_config,
                                   overrides=overrides)
        self.bus = self.sock_dir / "bus.sock"
        self.ctl = self.sock_dir / "ctl.sock"
        self.emu_ctl = self.sock_dir / "emu.ctl"
        self.scenario = scenario
        self.seed = seed
        self.procs: dict[str, subprocess.Popen] = {}
        self.logs: dict[str, Any] = {}

    def _start(self, name: str, args: list[str],
               env: dict[str, str] | None = None) -> subprocess.Popen:
        log = open(self.out / f"{name}.log", "w")
        self.logs[name] = log
        p = subprocess.Popen(gaitsync_cmd() + args, stdout=log, stderr=subprocess.STDOUT,
                             env={**os.environ, **env} if env else None)
        if self.other_cpus:
            from gaitsync.rtloop import set_process_affinity
            # Popen returns once the child has exec'd: the interpreter has not started
            # any thread yet, and those it starts inherit this mask
            set_process_affinity(p.pid, self.other_cpus)
        self.procs[name] = p
        return p

    def _wait_for(self, path: pathlib.Path, name: str, timeout: float = 10.0) -> None:
        t0 = time.monotonic()
        while not path.exists():
            if self.procs[name].poll() is not None:
                raise RuntimeError(f"{name} exited with {self.procs[name].returncode}: "
                                   f"see {self.out / (name + '.log')}")
            if time.monotonic() - t0 > timeout:
                raise RuntimeError(f"{name} did not create {path} within {timeout} s")
            time.sleep(0.02)

    def start(self) -> None:
        rt = ["--rt-priority", str(self.nodes_priority)] if self.nodes_priority else []
        self._start("hub", ["bus", "--socket", str(self.bus), *rt])
        self._wait_for(self.bus, "hub")
        args = ["emulate", "--bus", f"unix:{self.bus}", "--config", str(self.config),
                "--scenario", self.scenario, "--truth", str(self.out / "truth.mcap"),
                "--control", str(self.emu_ctl), *rt]
        if self.seed is not None:
            args += ["--seed", str(self.seed)]
        self._start("emulator", args)
        self._wait_for(self.emu_ctl, "emulator")
        self.start_daemon()

    def start_daemon(self, config: pathlib.Path | None = None, name: str = "daemon") -> None:
        self._start(name, ["run", "--config", str(config or self.config)],
                    env=self.daemon_env if name == "daemon" else None)
        self._wait_for(self.ctl, name)

    def ctl_request(self, req: dict[str, Any]) -> dict[str, Any]:
        from gaitsync.ctl import request
        return request(str(self.ctl), req)

    def emulator_command(self, line: str, timeout: float = 2.0) -> str:
        """One live command to the emulator's control socket (datagram), its reply."""
        import socket
        me = self.sock_dir / f"emu-client-{os.getpid()}"
        s = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
        try:
            if me.exists():
                me.unlink()
            s.bind(str(me))
            s.settimeout(timeout)
            s.sendto(line.encode(), str(self.emu_ctl))
            return s.recv(4096).decode()
        finally:
            s.close()
            if me.exists():
                me.unlink()

    def stop_daemon(self, sig: int = signal.SIGTERM, timeout: float = 15.0,
                    name: str = "daemon") -> int | None:
        p = self.procs.get(name)
        if p is None or p.poll() is not None:
            return p.returncode if p else None
        p.send_signal(sig)
        try:
            return p.wait(timeout)
        except subprocess.TimeoutExpired:
            p.kill()
            return p.wait()

    def stop(self) -> None:
        for name in [n for n in self.procs if n.startswith("daemon")]:
            self.stop_daemon(name=name)
        for name in ("emulator", "hub"):
            p = self.procs.get(name)
            if p is not None and p.poll() is None:
                p.send_signal(signal.SIGTERM)
                try:
                    p.wait(10)
                except subprocess.TimeoutExpired:
                    p.kill()
                    p.wait()
        for log in self.logs.values():
            log.close()
        shutil.rmtree(self.sock_dir, ignore_errors=True)

    def __enter__(self) -> "Processes":
        try:
            self.start()
        except BaseException:
            self.stop()
            raise
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()


def drive(procs: Processes, seconds: float, assist: bool = True,
          on_poll: Any = None) -> dict[str, Any]:
    """Poll the daemon; ask for assistance whenever it is ready and not assisting."""
    t0 = time.monotonic()
    requests = 0
    status: dict[str, Any] = {}
    while time.monotonic() - t0 < seconds:
        time.sleep(0.1)
        try:
            status = procs.ctl_request({"cmd": "status"})
        except OSError:
            continue
        if assist and status.get("ready") and not status.get("assist_requested") and \
                status.get("state") in ("learning", "transparent"):
            procs.ctl_request({"cmd": "assist", "arg": "on"})
            requests += 1
        if on_poll is not None and on_poll(status, time.monotonic() - t0):
            break
    status["assist_requests"] = requests
    return status


# -- the summary ----------------------------------------------------------------------
def _wrap(x: float) -> float:
    return (x + math.pi) % TWO_PI - math.pi


def _pct(sorted_vals: list[float], q: float) -> float:
    if not sorted_vals:
        return float("nan")
    return sorted_vals[min(len(sorted_vals) - 1, int(q * len(sorted_vals)))]


def host_stalls(tk: Any, stale_ticks: int, overrun_ticks: int, dt: float) -> dict[str, Any]:
    """What the host's stalls did, from the ticks: the loop's late wake-ups (ticks
    skipped: the daemon was not run) and the node silences (ticks in a row with no
    frame received while every sensor was expected: the hub or the emulator was not
    run), each counted, the longest, and how many reached the bound that faults them
    (overrun_ticks, stale_ticks)."""
    import numpy as np
    skipped = np.asarray(tk["skipped_now"], np.int64)
    late = skipped[skipped > 0]
    quiet = (np.asarray(tk["rx_count"]) == 0) & (np.asarray(tk["missing_mask"]) != 0)
    runs: list[int] = []
    if quiet.any():
        edges = np.diff(np.concatenate(([0], quiet.astype(np.int8), [0])))
        runs = (np.flatnonzero(edges == -1) - np.flatnonzero(edges == 1)).tolist()
    return {"loop_late_wakeups": int(len(late)),
            "loop_longest_ms": float((late.max() + 1) * dt * 1e3) if len(late) else 0.0,
            "loop_at_overrun_bound": int((late >= overrun_ticks).sum()),
            "node_silences": len(runs),
            "node_longest_ms": float(max(runs) * dt * 1e3) if runs else 0.0,
            "node_at_stale_bound": sum(r >= stale_ticks for r in runs)}


def walking_bouts(marks: list[tuple[int, dict[str, Any]]], ramp_in_ns: list[int],
                  t0_ns: int) -> list[dict[str, Any]]:
    """The wearer's walking bouts from the truth's ticks ((t_ns, tick), time order: its
    ``walking`` flag and stride counters) and the first ramp-in in each: start (s after
    t0_ns), length, the ramp-in's delay from the bout's start (None: not assisted in it)
    and the heel strikes of each foot before it (a stride counter's increments)."""
    bouts: list[dict[str, Any]] = []
    cur: dict[str, Any] | None = None
    last = {"l": None, "r": None}
    for t_ns, m in marks:
        walking = bool(m.get("walking", False))
        if walking and cur is None:
            cur = {"t0": t_ns, "t1": t_ns, "hs": {"l": [], "r": []}}
            bouts.append(cur)
        elif not walking and cur is not None:
            cur = None
        for side in "lr":
            n = m.get(f"stride_{side}")
            if cur is not None and last[side] is not None and n is not None and n != last[side]:
                cur["hs"][side].append(t_ns)
            last[side] = n
        if cur is not None:
            cur["t1"] = t_ns
    res = []
    for b in bouts:
        first = next((r for r in ramp_in_ns if b["t0"] <= r <= b["t1"]), None)
        res.append({
            "start_s": (b["t0"] - t0_ns) * 1e-9,
            "walk_s": (b["t1"] - b["t0"]) * 1e-9,
            "ramp_in_after_s": None if first is None else (first - b["t0"]) * 1e-9,
            "heel_strikes_before": None if first is None else
            {side: sum(t < first for t in b["hs"][side]) for side in "lr"},
            "heel_strikes": {side: len(b["hs"][side]) for side in "lr"}})
    return res


def summarize(out: pathlib.Path) -> dict[str, Any]:
    """Figures from OUT/run.mcap (+ rotated parts) and OUT/truth.mcap."""
    import numpy as np

    from gaitsync import config as cf
    from gaitsync.bus.budget import frame_bits
    from gaitsync.mcaplog import read_messages
    from gaitsync.logschema import STATE_NAMES
    from gaitsync.tools.logread import FRAME_TOPICS, open_log
    runs = sorted(out.glob("run*.mcap"))
    logs = [open_log(p, frames=True, need_ticks=False) for p in runs]
    tk = np.concatenate([lg.ticks for lg in logs]) if logs else np.zeros(0)
    if not len(tk):
        raise RuntimeError(f"{out}: no ticks logged")
    events = [e for lg in logs for e in lg.events]
    metadata = logs[0].metadata
    frames = {"rx": 0, "tx": 0}
    bits = 0
    for lg in logs:
        for topic in FRAME_TOPICS:
            lens = lg.frames[topic]["len"]
            frames["rx" if topic == FRAME_TOPICS[0] else "tx"] += len(lens)
            bits += sum(int(c) * frame_bits(int(n)) for n, c in
                        zip(*np.unique(lens, return_counts=True)))
    conf = cf.loads(metadata["config"]["toml"])
    dt = 1.0 / conf["loop"]["rate_hz"]
    duration = (int(tk["t_sched_ns"][-1]) - int(tk["t_sched_ns"][0])) * 1e-9 + dt
    state_time = np.bincount(tk["state"], weights=tk["dt_s"], minlength=len(STATE_NAMES))
    state_s = {name: float(state_time[i]) for i, name in enumerate(STATE_NAMES)
               if state_time[i] > 0}
    faults: dict[str, int] = {}
    for e in events:
        if e["kind"] == "fault":
            faults[e["fault"]] = faults.get(e["fault"], 0) + 1
    lat = sorted((tk["latency_ns"] / 1e3).tolist())
    comp = sorted((tk["compute_ns"] / 1e3).tolist())
    stalls = host_stalls(tk, conf["supervisor"]["stale_ticks"],
                         conf["supervisor"]["overrun_ticks"], dt)

    # phase error against the truth: the estimate of tick j used the sample taken at
    # the SYNC sent in tick j-1; match that SYNC counter in the truth, nearest in time
    mono0 = int(metadata["clock"]["monotonic_ns"])
    real0 = int(metadata["clock"]["realtime_ns"])
    truth: dict[int, list[tuple[int, dict[str, Any]]]] = {}
    strides = {"l": set(), "r": set()}
    walk_marks: list[tuple[int, dict[str, Any]]] = []   # (t_ns, tick) in time order
    tpath = out / "truth.mcap"
    if tpath.exists():
        for topic, t_ns, m in read_messages(tpath, {"/truth/tick"}):
            truth.setdefault(m["sync"], []).append((t_ns, m))
            strides["l"].add(m.get("stride_l"))
            strides["r"].add(m.get("stride_r"))
            walk_marks.append((t_ns, m))
    for lst in truth.values():
        lst.sort(key=lambda x: x[0])
    joints = conf["assist"]["joints"]
    errs: dict[str, list[float]] = {j: [] for j in joints}
    errs_all: dict[str, list[float]] = {j: [] for j in joints}
    sync, t_sched, state = (tk[k].tolist() for k in ("sync_counter", "t_sched_ns", "state"))
    phase = [tk[f"joints.{j}.phase_rad"].tolist() for j in range(len(joints))]
    conv = [tk[f"joints.{j}.converged"].tolist() for j in range(len(joints))]
    assist = STATE_NAMES.index("assist")
    for i in range(1, len(tk)):
        lst = truth.get(sync[i - 1])
        if not lst:
            continue
        t_real = t_sched[i] - mono0 + real0
        times = [x[0] for x in lst]
        k = bisect.bisect_left(times, t_real)
        cands = [c for c in (k - 1, k) if 0 <= c < len(lst)]
        k = min(cands, key=lambda c: abs(times[c] - t_real))
        if abs(times[k] - t_real) > 100e6:
            continue
        m = lst[k][1]
        for j, name in enumerate(joints):
            side = "l" if name == "left" else "r"
            est = phase[j][i]
            true = m.get(f"phase_{side}_rad")
            if not math.isfinite(est) or true is None or not m.get("walking", True):
                continue
            e = abs(_wrap(est - true))
            if conv[j][i]:
                errs_all[name].append(e)
            if state[i] == assist:
                errs[name].append(e)

    def rms(v: list[float]) -> float:
        return math.sqrt(sum(x * x for x in v) / len(v)) if v else float("nan")

    torque: dict[str, Any] = {}
    if tpath.exists():
        import tomllib

        from gaitsync.tools.logread import open_truth
        from gaitsync.tools.metrics import torque_figures
        joint = tomllib.loads(metadata["config"]["toml"]).get("emulator", {}).get(
            "encoder", {}).get("joint", "ankle")
        tl = open_truth(tpath)
        torque = {j: torque_figures(tl, "l" if j == "left" else "r", joint) for j in joints}
    budget = conf["bus"]["budget_limit"]
    log_bytes = sum(p.stat().st_size for p in runs)
    truth_bytes = tpath.stat().st_size if tpath.exists() else 0
    ramp = np.flatnonzero(tk["state"] == STATE_NAMES.index("ramp_in"))
    first_assist = int(tk["tick"][ramp[0]]) if len(ramp) else None
    starts = ramp[np.diff(np.concatenate(([-2], ramp))) > 1]     # each ramp-in's first tick
    ramp_real = [int(tk["t_sched_ns"][i]) - mono0 + real0 for i in starts]
    t0_real = int(tk["t_sched_ns"][0]) - mono0 + real0
    bouts = walking_bouts(sorted(walk_marks, key=lambda x: x[0]), ramp_real, t0_real)
    return {
        "duration_s": duration,
        "ticks": len(tk),
        "strides": {s: max(0, len({x for x in v if x is not None}) - 1) for s, v in strides.items()},
        "first_ramp_in_s": None if first_assist is None else (first_assist - int(tk["tick"][0])) * dt,
        "bouts": bouts,
        "modes": {j: conf.joint_assist(j)["mode"] for j in joints},
        "phase_error_assist_rms_deg": {j: math.degrees(rms(v)) for j, v in errs.items()},
        "phase_error_converged_rms_deg": {j: math.degrees(rms(v)) for j, v in errs_all.items()},
        "phase_samples_assist": {j: len(v) for j, v in errs.items()},
        "torque": torque,
        "state_s": state_s,
        "faults": faults,
        "latency_us": {"p50": _pct(lat, 0.5), "p99": _pct(lat, 0.99), "max": lat[-1]},
        "compute_us_p99": _pct(comp, 0.99),
        "overruns": int(tk["overruns"][-1]),
        "skipped": int(tk["skipped"][-1]),
        "ring_dropped": int(tk["ring_dropped"][-1]),
        "host_stalls": stalls,
        "frames": frames,
        "bus_load": bits / duration / conf["bus"]["bitrate"],
        "bus_budget": budget,
        "log_bytes": log_bytes,
        "truth_bytes": truth_bytes,
    }


def print_summary(s: dict[str, Any], out: pathlib.Path) -> None:
    def f(x: Any) -> str:
        return "n/a" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{x:.1f}"
    print(f"gaitsync demo: {s['duration_s']:.1f} s, {s['ticks']} ticks, output in {out}")
    print(f"  strides        left {s['strides']['l']}, right {s['strides']['r']}")
    print(f"  first ramp-in  {f(s['first_ramp_in_s'])} s after start")
    for k, b in enumerate(s.get("bouts", [])):
        hs = b["heel_strikes_before"]
        when = ("not assisted" if hs is None else
                f"ramp-in {b['ramp_in_after_s']:.1f} s after it began, after {hs['l']} left / "
                f"{hs['r']} right heel strikes")
        print(f"  walk {k + 1:<9} from {b['start_s']:.1f} s for {b['walk_s']:.1f} s: {when}")
    pe = s["phase_error_assist_rms_deg"]
    pc = s["phase_error_converged_rms_deg"]
    print("  phase error    RMS vs truth while assisting: " +
          ", ".join(f"{j} {f(v)} deg" for j, v in pe.items()) +
          "; all converged ticks: " + ", ".join(f"{j} {f(v)} deg" for j, v in pc.items()))
    for j, tq in s.get("torque", {}).items():
        if tq.get("strides_assisted"):
            print(f"  torque {j:<7} {s.get('modes', {}).get(j, '')}, {tq['strides_assisted']} "
                  f"strides assisted: peak "
                  f"{tq['peak_nm']:.1f} N m at {tq['peak_phase_pct']:.0f} % of the stride, work "
                  f"+{tq['work_pos_j']:.2f} / {tq['work_neg_j']:.2f} J per stride (medians)")
        else:
            print(f"  torque {j:<7} none delivered")
    print("  states         " + ", ".join(f"{k} {v:.1f} s" for k, v in s["state_s"].items()))
    print("  faults         " + (", ".join(f"{k} x{v}" for k, v in s["faults"].items()) or "none"))
    lt = s["latency_us"]
    print(f"  loop           wake-up latency p50 {lt['p50']:.0f} us, p99 {lt['p99']:.0f} us, "
          f"max {lt['max']:.0f} us; compute p99 {s['compute_us_p99']:.0f} us; overruns "
          f"{s['overruns']}, skipped {s['skipped']}, ring drops {s['ring_dropped']}")
    h = s["host_stalls"]
    print(f"  host stalls    loop woke late {h['loop_late_wakeups']} times (longest "
          f"{h['loop_longest_ms']:.0f} ms, {h['loop_at_overrun_bound']} >= the overrun bound); "
          f"no node heard {h['node_silences']} times (longest {h['node_longest_ms']:.0f} ms, "
          f"{h['node_at_stale_bound']} >= the stale bound)")
    print(f"  frames         rx {s['frames']['rx']}, tx {s['frames']['tx']}; bus load "
          f"{100 * s['bus_load']:.1f} % (budget {100 * s['bus_budget']:.0f} %)")
    print(f"  log            run.mcap {s['log_bytes'] / 1e6:.1f} MB, truth.mcap "
          f"{s['truth_bytes'] / 1e6:.1f} MB")


def register(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "demo", help="hub + emulated orthosis + daemon assisting both ankles, then a summary",
        description=__doc__.split("\n\n")[1] if __doc__ else None,
        epilog="examples:\n  gaitsync demo\n  gaitsync demo --assist oscillator_impedance\n"
               "  gaitsync demo --assist oscillator_impedance,predictive   (left, right)\n"
               "  gaitsync demo --seconds 20 --scenario nominal "
               "--out /tmp/demo\n  gaitsync emulate --list-scenarios   (scenario names)",
        formatter_class=__import__("argparse").RawDescriptionHelpFormatter)
    p.add_argument("--seconds", type=float, default=40.0, help="run time (default %(default)s)")
    p.add_argument("--scenario", default="yan2017_fast",
                   help="emulator scenario (default %(default)s: Yan 2017's speeds, 6 s each "
                        "with 2.5 s ramps)")
    p.add_argument("--out", default="demo-out", help="output folder (default %(default)s)")
    p.add_argument("--seed", type=int, default=1, help="emulator seed (default %(default)s)")
    from gaitsync.config import ASSIST_MODES
    p.add_argument("--assist", default=DEMO_MODE, metavar="MODE[,MODE]",
                   help="assistance mode of both ankles, or LEFT,RIGHT, with the example "
                        f"config's parameters: {', '.join(ASSIST_MODES)} (default %(default)s)")
    p.add_argument("--level", type=float, default=DEMO_LEVEL, metavar="KAPPA",
                   help="support ratio while assisting (default %(default)s: the example's "
                        "push-off profile peaks at 30 N m x KAPPA; the example config "
                        "starts at 0.3)")
    p.add_argument("--rate", type=int, default=1000, metavar="HZ",
                   help="loop rate, the emulator ticks with it (default %(default)s)")
    p.add_argument("--live-port", type=int, default=8765, metavar="PORT",
                   help="port of the live view (Foxglove WebSocket, localhost; default "
                        "%(default)s, 0: any free port)")
    p.set_defaults(func=run)


def _free_or_any(port: int) -> int:
    """``port`` when nothing listens on it on localhost, else 0 (any free port): a
    second demo, or a Foxglove bridge on 8765, must not stop this one."""
    import socket
    s = socket.socket()
    try:
        s.bind(("127.0.0.1", port))
        return port
    except OSError:
        return 0
    finally:
        s.close()


def _live_url(procs: Processes, timeout: float = 5.0) -> str | None:
    """The daemon's live view URL (ctl status), once it answers."""
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        try:
            url = procs.ctl_request({"cmd": "status"}).get("live")
            return url if url and url.startswith("ws://") else None
        except OSError:
            time.sleep(0.05)
    return None


def run(args: Any) -> int:
    from gaitsync.cli import CliError
    if not args.seconds > 0:
        raise CliError(f"--seconds {args.seconds}: must be > 0")
    if not 0.0 <= args.level <= 1.0:
        raise CliError(f"--level {args.level}: must be within 0..1 (assist.level_max)")
    out = pathlib.Path(args.out).resolve()
    out.mkdir(parents=True, exist_ok=True)
    for old in list(out.glob("run*.mcap")) + [out / "truth.mcap"]:
        if old.exists():
            old.unlink()
    mode = getattr(args, "assist", DEMO_MODE)
    try:
        demo_modes(mode)
    except ValueError as exc:
        raise CliError(str(exc)) from None
    print(f"gaitsync demo: hub + emulator ({args.scenario}) + daemon for {args.seconds:g} s, "
          f"{mode} at level {args.level:g} ...", flush=True)
    try:
        with Processes(out, args.scenario, args.seed, args.rate, extra_config=demo_assist(mode),
                       overrides={"level": repr(float(args.level)), "enabled": "true",
                                  "port": str(_free_or_any(args.live_port))}) as procs:
            url = _live_url(procs)
            if url:
                print(f"gaitsync demo: live view on {url}: in Foxglove, Open connection -> "
                      f"Foxglove WebSocket -> {url}; layout: {shipped('foxglove-layout.json')}",
                      flush=True)
            drive(procs, args.seconds)
            rc = procs.stop_daemon()
    except RuntimeError as exc:
        raise CliError(str(exc)) from None
    if rc != 0:
        raise CliError(f"daemon exited with {rc}: see {out / 'daemon.log'}")
    s = summarize(out)
    (out / "summary.json").write_text(json.dumps(s, indent=2))
    print_summary(s, out)
    return 0
