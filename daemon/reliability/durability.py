"""``gaitsync durability``: what the daemon's log and the orthosis do when the daemon
is killed, the disk fills up or the disk stalls.

- ``kill``: one walk (hub + emulator + daemon); the daemon is started ``--kills``
  times and SIGKILLed at a random moment of each life (uniform in 0.1 s ..
  ``--max-life`` after its loop's first tick). Every life's log must be readable by our tools
  (``gaitsync.tools.logread.open_log``) and by mcap's own reader (CRCs checked), lose
  at most LOSS_BOUND_S (100 ms) before the kill, and the emulated valves must vent on
  their own watchdog: within ``emulator.valve.watchdog_s`` + VENT_SLACK_S of the last
  set-point they took (also reported: how long after the kill that was).
- ``disk-full``: the daemon logs to a small tmpfs (mounted here; root) or ``--dir``;
  the disk is filled, then room is made again.
- ``disk-stall``: the log file is a FIFO read by a process that is SIGSTOPped for
  ``--stall-s`` seconds (a disk that does not answer: writes block).

In both disk cases: the RT loop keeps its deadlines (missed deadlines in the degraded
window no more than in as long a window before it, plus HOST_STALL_TICKS), the
ticks are accounted for (every tick is in the log, counted as dropped by the logger,
or skipped by the loop), ``ctl status`` answers all along and says ``log_state``, the
daemon says it on stderr and in /daemon/log, and logging resumes when the disk does.
"""
from __future__ import annotations

import json
import os
import pathlib
import random
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from typing import Any

__all__ = ["kills", "disk_full", "disk_stall", "register", "run", "check_log", "valve_vents",
           "LOSS_BOUND_S", "VENT_SLACK_S"]

LOSS_BOUND_S = 0.100      # the README's bound on what a SIGKILL loses (logging.chunk_ms <= 100)
# The valves' watchdog is checked in the emulator's housekeeping, every 1 ms of a Python
# loop that other processes on this 2-core machine preempt for up to ~20 ms (its late
# answers in `gaitsync demo`); a vent later than that is the valve's fault, not the host's
VENT_SLACK_S = 0.020
# these VMs stall every process now and then for up to ~50 ms (demo.write_config): missed
# deadlines the host causes in any window, not something the disk did to the loop
HOST_STALL_TICKS_S = 0.050


def check_log(path: pathlib.Path) -> dict[str, Any]:
    """Read a daemon log with our tools and with mcap's own reader: ticks, the last
    tick's wake-up, counts per topic by both, what each said."""
    from mcap.exceptions import EndOfFile
    from mcap.reader import NonSeekingReader, make_reader

    from gaitsync.tools.logread import open_log
    out: dict[str, Any] = {"path": str(path)}
    lg = open_log(path)
    out["ticks"] = len(lg.ticks)
    out["last_wake_ns"] = int(lg.ticks["t_wake_ns"][-1]) if len(lg.ticks) else None
    out["complete"] = lg.complete
    out["warning"] = lg.warning
    out["ours"] = {t: n for t, n in lg.counts.items() if n}
    counts: dict[str, int] = {}
    out["mcap_error"] = None
    with open(path, "rb") as f:
        # streamed from the start, CRCs checked: a file without a footer (killed writer)
        # ends in EndOfFile after its last whole record, anything else is an error
        try:
            for _schema, channel, _msg in NonSeekingReader(
                    f, validate_crcs=True).iter_messages(log_time_order=False):
                counts[channel.topic] = counts.get(channel.topic, 0) + 1
        except EndOfFile:
            if lg.complete:
                out["mcap_error"] = "EndOfFile in a file with a footer"
        except Exception as exc:        # noqa: BLE001 - any other complaint is reported
            out["mcap_error"] = f"{type(exc).__name__}: {exc}"
        if lg.complete and out["mcap_error"] is None:
            f.seek(0)                   # complete: its summary and index agree too
            summary = make_reader(f, validate_crcs=True).get_summary()
            stats = summary.statistics.channel_message_counts if summary else {}
            by_topic = {summary.channels[c].topic: n for c, n in stats.items() if n}
            if by_topic != counts:
                out["mcap_error"] = f"summary counts {by_topic} != messages {counts}"
    out["mcap"] = counts
    out["lg"] = lg
    return out


def valve_vents(truth_path: pathlib.Path, kills_real_ns: list[int]
                ) -> list[tuple[dict[str, float | None], dict[str, float | None]]]:
    """For each kill (CLOCK_REALTIME ns): per valve, how long after the kill the
    emulator logged its first vent, and how long it had been without a set-point then
    (its watchdog's own measure); 0 and 0 when it had vented already (e.g. on a host
    stall during the life) and waited for the next daemon's NMT start; None: no vent."""
    import numpy as np

    from gaitsync.devices.truth import read_truth
    from gaitsync.mcaplog import read_messages
    truth = read_truth(truth_path)
    events = [(m["node"], t_ns, float(m.get("silent_s") or 0.0))
              for _topic, t_ns, m in read_messages(truth_path, {"/truth/nodes"})
              if m.get("event") == "watchdog" and m.get("action") == "vent"]
    out = []
    for t_kill in kills_real_ns:
        vent: dict[str, float | None] = {}
        silent: dict[str, float | None] = {}
        k = int(np.searchsorted(truth.log_time_ns, t_kill)) - 1
        for node, leg in (("valve_l", "l"), ("valve_r", "r")):
            if k >= 0 and truth.tick[f"vented_{leg}"][k]:
                vent[node], silent[node] = 0.0, 0.0
                continue
            after = [(t, sil) for nd, t, sil in events if nd == node and t >= t_kill]
            vent[node] = None if not after else round((after[0][0] - t_kill) * 1e-6, 1)
            silent[node] = None if not after else round(after[0][1] * 1e3, 1)
        out.append((vent, silent))
    return out


# -- SIGKILL at random moments ------------------------------------------------------------
def _wait_ticking(walk: Any, timeout_s: float = 10.0) -> None:
    """Until the new life's loop ticks: its control socket exists from the start, but the
    loop's set-up (SCHED_FIFO, mlockall) comes after it, and a kill in between has no
    tick to log (a suite run beside a soak killed one life 115 ms after its socket, with
    nothing logged yet)."""
    t_end = time.monotonic() + timeout_s
    while time.monotonic() < t_end and not walk.status().get("ticks"):
        time.sleep(0.005)


def kills(out: pathlib.Path, n: int = 20, seed: int = 1, max_life_s: float = 3.0,
          base: pathlib.Path | None = None, progress: Any = None) -> dict[str, Any]:
    from gaitsync.demo import EXAMPLE

    from .walk import Walk
    rng = random.Random(seed)
    walk = Walk(out, seed=seed, base=base or EXAMPLE)
    kills_at: list[tuple[int, int, float]] = []         # (mono, real, life seconds)
    with walk:
        for k in range(n):
            if k:
                walk.start_daemon()
            _wait_ticking(walk)
            life_s = rng.uniform(0.1, max_life_s)
            time.sleep(life_s)
            walk.emulator_command("truth")               # the emulator answers: alive
            kills_at.append((time.monotonic_ns(), time.time_ns(), life_s))
            walk.end_life("sigkill")
            if progress:
                progress(f"kill {k + 1}/{n} after {life_s:.2f} s")
        time.sleep(0.3)
    watchdog_s = walk.emu_conf["emulator.valve"]["watchdog_s"]
    vents = valve_vents(out / "truth.mcap", [k[1] for k in kills_at])
    rows = []
    for life, (t_mono, _t_real_kill, life_s) in zip(walk.lives, kills_at):
        r: dict[str, Any] = {"life": life.n, "life_s": round(life_s, 3)}
        try:
            c = check_log(life.log)
        except Exception as exc:         # noqa: BLE001 - reported as the row's failure
            r.update(ok=False, why=f"log unreadable: {exc}")
            rows.append(r)
            continue
        lost = (t_mono - c["last_wake_ns"]) * 1e-9 if c["last_wake_ns"] else None
        r.update(ticks=c["ticks"], lost_ms=None if lost is None else round(lost * 1e3, 1),
                 mcap_error=c["mcap_error"], mcap_messages=sum(c["mcap"].values()))
        vent, silent = vents[life.n]
        r["vent_ms"], r["silent_ms"] = vent, silent
        why = []
        if c["mcap_error"]:
            why.append(f"mcap's reader: {c['mcap_error']}")
        if c["mcap"] != c["ours"]:
            why.append(f"mcap read {c['mcap']}, ours {c['ours']}")
        if lost is None or lost > LOSS_BOUND_S:
            why.append(f"lost {r['lost_ms']} ms > {LOSS_BOUND_S * 1e3:.0f} ms")
        for node, ms in vent.items():
            # the valve's watchdog counts from the last set-point it took; the Python
            # emulator takes them late on a loaded machine, so its vent can come later
            # after the kill than the watchdog (vent_ms, reported) without the valve
            # being at fault
            bound = (watchdog_s + VENT_SLACK_S) * 1e3
            if ms is None or silent[node] > bound:
                why.append(f"{node} vented {ms} ms after the kill, {silent[node]} ms without a "
                           f"set-point (watchdog {watchdog_s * 1e3:.0f} ms)")
        r.update(ok=not why, why="; ".join(why))
        rows.append(r)
    lost_all = [r["lost_ms"] for r in rows if r.get("lost_ms") is not None]
    vent_all = [v for r in rows for v in (r.get("vent_ms") or {}).values() if v is not None]
    silent_all = [v for r in rows for v in (r.get("silent_ms") or {}).values() if v is not None]
    return {"check": "kill", "kills": n, "rows": rows, "ok": all(r["ok"] for r in rows),
            "lost_ms_max": max(lost_all) if lost_all else None,
            "lost_ms_median": sorted(lost_all)[len(lost_all) // 2] if lost_all else None,
            "vent_ms_max": max(vent_all) if vent_all else None,
            "silent_ms_max": max(silent_all) if silent_all else None,
            "watchdog_ms": watchdog_s * 1e3}


# -- the disk: full, stalled ----------------------------------------------------------------
class _Daemon:
    """hub + daemon (no nodes: it waits for them, ticking and logging at the loop
    rate) with its log in ``log_dir``."""

    def __init__(self, out: pathlib.Path, log_dir: pathlib.Path, sets: dict | None = None):
        from gaitsync.demo import EXAMPLE, gaitsync_cmd

        from .walk import walk_config
        self.out = out
        self.socks = pathlib.Path(tempfile.mkdtemp(prefix="gsdur-"))
        cfg = out / "gaitsync.toml"
        cfg.write_text(walk_config(EXAMPLE, self.socks, log_dir, sets=sets))
        self.err_path = out / "daemon.log"
        self.hub = subprocess.Popen(gaitsync_cmd() + ["bus", "--socket", str(self.socks / "bus.sock")],
                                    stderr=subprocess.DEVNULL)
        self._wait(self.socks / "bus.sock")
        self.proc = subprocess.Popen(gaitsync_cmd() + ["run", "--config", str(cfg)],
                                     stderr=open(self.err_path, "w"))
        self._wait(self.socks / "ctl.sock")
        from gaitsync import config as cf
        self.rate = cf.load(cfg)["loop"]["rate_hz"]

    def _wait(self, path: pathlib.Path) -> None:
        t0 = time.monotonic()
        while not path.exists():
            if time.monotonic() - t0 > 15:
                raise RuntimeError(f"{path} did not appear (see {self.out})")
            time.sleep(0.02)

    def status(self) -> dict[str, Any]:
        from gaitsync.ctl import request
        t0 = time.monotonic()
        st = request(str(self.socks / "ctl.sock"), {"cmd": "status"})
        st["_reply_s"] = time.monotonic() - t0
        return st

    def stop(self) -> int:
        self.proc.send_signal(signal.SIGTERM)
        try:
            rc = self.proc.wait(30)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            rc = self.proc.wait()
        self.hub.send_signal(signal.SIGTERM)
        self.hub.wait(10)
        shutil.rmtree(self.socks, ignore_errors=True)
        return rc


def _watch(d: _Daemon, seconds: float, until: Any = None) -> list[dict[str, Any]]:
    """ctl status every 0.1 s for ``seconds`` (or until ``until(status)``)."""
    seen = []
    t_end = time.monotonic() + seconds
    while time.monotonic() < t_end:
        st = d.status()
        st["_t"] = time.monotonic()
        seen.append(st)
        if until is not None and until(st):
            break
        time.sleep(0.1)
    return seen


def _degraded_figures(d: _Daemon, base: list[dict], bad: list[dict], after: list[dict],
                      log: pathlib.Path, expect_line: str) -> dict[str, Any]:
    """What both disk checks report and judge."""
    def missed(w: list[dict]) -> int:
        return (w[-1]["skipped"] + w[-1]["overruns"]) - (w[0]["skipped"] + w[0]["overruns"])
    span_base = base[-1]["_t"] - base[0]["_t"]
    span_bad = bad[-1]["_t"] - bad[0]["_t"]
    # missed deadlines per second of window, the degraded window's against the baseline's
    allowed = missed(base) * span_bad / max(span_base, 1e-3) + HOST_STALL_TICKS_S * d.rate
    rc = d.stop()
    c = check_log(log)
    lg = c["lg"]
    t = lg.ticks
    final = after[-1]
    span = int(t["tick"][-1]) - int(t["tick"][0]) + 1
    accounted = len(t) + final["log_dropped_ticks"] + int(t["skipped"][-1]) + \
        int(t["ring_dropped"][-1])
    err = d.err_path.read_text()
    in_log = [m.get("message", "") for m in lg.daemon_log]
    states = sorted({s["log_state"] for s in bad})
    figures = {
        "degraded_s": round(span_bad, 2),
        "states_seen": states,
        "dropped": {"ticks": final["log_dropped_ticks"], "frames": final["log_dropped_frames"],
                    "other": final["log_dropped_other"]},
        "missed_deadlines": {"baseline": missed(base), "degraded": missed(bad),
                             "allowed": round(allowed, 1)},
        "ticks_per_s_degraded": round((bad[-1]["ticks"] - bad[0]["ticks"]) / span_bad, 1),
        "ctl_reply_ms_max": round(max(s["_reply_s"] for s in bad) * 1e3, 1),
        "recovered_after_s": round(after[0]["_t"] - bad[-1]["_t"], 2) if after else None,
        "ticks": {"span": span, "logged": len(t), "accounted": accounted},
        "rc": rc, "mcap_error": c["mcap_error"],
    }
    why = []
    if not any(s["log_state"] != "ok" for s in bad):
        why.append("ctl status never showed the degradation")
    if final["log_state"] != "ok":
        why.append(f"logging did not recover: {final['log_state']}")
    if final["log_dropped_ticks"] == 0:
        why.append("no tick was counted as dropped")
    if accounted != span:
        why.append(f"{span} ticks spanned, {accounted} accounted for (logged + dropped + "
                   f"skipped + ring drops)")
    if missed(bad) > allowed:
        why.append(f"{missed(bad)} deadlines missed while degraded, {allowed:.0f} allowed")
    if expect_line not in err:
        why.append(f"no {expect_line!r} status line on stderr")
    if not any(m.startswith("logging resumed") for m in in_log):
        why.append("no 'logging resumed' line in /daemon/log")
    if c["mcap_error"]:
        why.append(f"mcap's reader: {c['mcap_error']}")
    if rc != 0:
        why.append(f"daemon exited {rc}")
    figures.update(ok=not why, why="; ".join(why))
    return figures


def disk_full(out: pathlib.Path, size_mb: float = 4.0, full_s: float = 3.0,
              mount_dir: pathlib.Path | None = None, baseline_s: float = 2.0) -> dict[str, Any]:
    """Fill the log's filesystem for ``full_s``, then make room again."""
    out.mkdir(parents=True, exist_ok=True)
    mounted = None
    if mount_dir is None:
        if os.geteuid() != 0:
            raise PermissionError("disk-full mounts a small tmpfs: run as root, or give "
                                  "--dir on a small filesystem of your own")
        mounted = pathlib.Path(tempfile.mkdtemp(prefix="gsfull-"))
        subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={int(size_mb * 1024)}k", "tmpfs",
                        str(mounted)], check=True)
        mount_dir = mounted
    log_dir = mount_dir / "log"
    filler = mount_dir / "filler"
    try:
        d = _Daemon(out, log_dir)
        base = _watch(d, baseline_s)
        # the disk fills up ... (unbuffered: a buffered file's close flushes its rest into
        # the full disk and raises ENOSPC out of the check, as `gaitsync durability` did)
        with open(filler, "wb", buffering=0) as f:
            try:
                while True:
                    f.write(b"\0" * (1 << 16))
            except OSError:
                pass
        # ... but for a page or so: the next chunk is written in part before ENOSPC (the
        # writer must cut it back, or the file has a torn record in it)
        os.truncate(filler, max(0, filler.stat().st_size - 6000))
        bad = _watch(d, 10.0, until=lambda s: s["log_state"] != "ok")
        bad += _watch(d, full_s)
        filler.unlink()                         # room again
        after = _watch(d, RETRY_WAIT_S, until=lambda s: s["log_state"] == "ok")
        after += _watch(d, 1.0)
        res = _degraded_figures(d, base, bad, after, log_dir / "run.mcap", "log writes fail")
        shutil.copy(log_dir / "run.mcap", out / "run.mcap")
    finally:
        if mounted is not None:
            subprocess.run(["umount", "-l", str(mounted)], check=False)
            shutil.rmtree(mounted, ignore_errors=True)
    res.update(check="disk-full", fs_mb=size_mb)
    return res


RETRY_WAIT_S = 5.0      # recovery must show within this (a few of mcaplog.RETRY_S)


def disk_stall(out: pathlib.Path, stall_s: float = 5.0, backlog_mb: float = 0.3,
               baseline_s: float = 2.0) -> dict[str, Any]:
    """The log file is a FIFO drained by ``cat`` into OUT/run.mcap; ``cat`` is stopped
    for ``stall_s`` (writes block once the pipe's 64 KiB are full)."""
    out.mkdir(parents=True, exist_ok=True)
    log_dir = pathlib.Path(tempfile.mkdtemp(prefix="gsstall-"))
    fifo = log_dir / "run.mcap"
    os.mkfifo(fifo)
    copy = out / "run.mcap"
    reader = subprocess.Popen(["cat", str(fifo)], stdout=open(copy, "wb"))
    try:
        d = _Daemon(out, log_dir, sets={"logging": {"backlog_mb": backlog_mb}})
        base = _watch(d, baseline_s)
        reader.send_signal(signal.SIGSTOP)      # the disk stops answering
        bad = _watch(d, stall_s)
        reader.send_signal(signal.SIGCONT)
        after = _watch(d, RETRY_WAIT_S, until=lambda s: s["log_state"] == "ok")
        after += _watch(d, 1.0)
        res = _degraded_figures(d, base, bad, after, copy, "log writes stalled")
        reader.wait(10)
    finally:
        if reader.poll() is None:
            reader.send_signal(signal.SIGCONT)
            reader.kill()
        shutil.rmtree(log_dir, ignore_errors=True)
    res.update(check="disk-stall", stall_s=stall_s, backlog_mb=backlog_mb)
    return res


# -- CLI -------------------------------------------------------------------------------------
CHECKS = ("kill", "disk-full", "disk-stall")


def register(subparsers: Any) -> None:
    import argparse
    p = subparsers.add_parser(
        "durability", help="SIGKILL at random moments, a full disk, a stalling disk",
        description=__doc__.split("\n\n")[0] if __doc__ else None,
        epilog="examples:\n  gaitsync durability\n  gaitsync durability kill --kills 50\n"
               "  gaitsync durability disk-full --dir /mnt/small\n"
               "  gaitsync durability disk-stall --stall-s 10 --json",
        formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("checks", nargs="*", metavar="CHECK",
                   help=f"any of {', '.join(CHECKS)} (default: all)")
    p.add_argument("--kills", type=int, default=20, help="kill: daemon lives (default %(default)s)")
    p.add_argument("--max-life", type=float, default=3.0, metavar="S",
                   help="kill: longest life before the kill, s (default %(default)s)")
    p.add_argument("--seed", type=int, default=1, help="kill moments and emulator seed")
    p.add_argument("--dir", default=None, metavar="DIR",
                   help="disk-full: a small filesystem to fill (default: a 4 MB tmpfs, root)")
    p.add_argument("--stall-s", type=float, default=5.0, help="disk-stall: seconds (default 5)")
    p.add_argument("--out", default="durability-out", help="output folder (default %(default)s)")
    p.add_argument("--json", action="store_true", help="print the figures as JSON")
    p.set_defaults(func=run)


def _line(r: dict[str, Any]) -> str:
    if r["check"] == "kill":
        return (f"kill        {r['kills']} SIGKILLs: lost max {r['lost_ms_max']} ms (median "
                f"{r['lost_ms_median']} ms, bound {LOSS_BOUND_S * 1e3:.0f}), valves vented "
                f"{r['vent_ms_max']} ms after at most, {r['silent_ms_max']} ms without a "
                f"set-point (watchdog {r['watchdog_ms']:.0f} ms), every log "
                f"read by ours and mcap's reader: {'PASS' if r['ok'] else 'FAIL'}")
    m = r["missed_deadlines"]
    return (f"{r['check']:<11} degraded {r['degraded_s']} s ({', '.join(r['states_seen'])}): "
            f"dropped {r['dropped']['ticks']} ticks, {r['dropped']['frames']} frames, "
            f"{r['dropped']['other']} other; ticks accounted {r['ticks']['accounted']}/"
            f"{r['ticks']['span']}; missed deadlines {m['degraded']} (baseline {m['baseline']}, "
            f"allowed {m['allowed']}); ctl reply max {r['ctl_reply_ms_max']} ms; recovered "
            f"{r['recovered_after_s']} s after: {'PASS' if r['ok'] else 'FAIL'}")


def run(args: Any) -> int:
    from gaitsync.cli import CliError
    checks = args.checks or list(CHECKS)
    for name in checks:
        if name not in CHECKS:
            raise CliError(f"unknown check {name!r} (known: {', '.join(CHECKS)})")
    out = pathlib.Path(args.out).resolve()
    results = []
    for name in checks:
        sub = out / name
        if sub.exists():
            shutil.rmtree(sub)
        try:
            if name == "kill":
                r = kills(sub, args.kills, args.seed, args.max_life,
                          progress=None if args.json else lambda m: print(f"  {m}",
                                                                          file=sys.stderr))
            elif name == "disk-full":
                r = disk_full(sub, mount_dir=pathlib.Path(args.dir) if args.dir else None)
            else:
                r = disk_stall(sub, args.stall_s)
        except (PermissionError, RuntimeError, OSError) as exc:
            raise CliError(f"durability {name}: {exc}") from None
        results.append(r)
        if not args.json:
            print(_line(r), flush=True)
            if not r["ok"]:
                for row in r.get("rows", []):
                    if not row["ok"]:
                        print(f"    life {row['life']}: {row['why']}")
                if r.get("why"):
                    print(f"    {r['why']}")
    if args.json:
        print(json.dumps(results, indent=2, default=str))
    return 0 if all(r["ok"] for r in results) else 1
