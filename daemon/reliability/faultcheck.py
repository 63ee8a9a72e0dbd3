"""``gaitsync faultcheck``: every fault of the matrix (``gaitsync.reliability.matrix``:
the scenarios' faults, every fault type, the host's faults) injected into a short
assisted walk over the userspace bus at early stance, push-off and mid-swing, each
judged against csrc/gs_supervisor.h from the logs (``gaitsync.reliability.judge``).

Walks: ``--jobs`` walks at once (hub + emulator + daemon each, the daemon's RT thread on
the last CPU), each taking rows in turn; one walk serves many injections (after each,
the operator's script brings assistance back). The CPU-hog rows stall the whole RT CPU:
no other walk injects while one runs. ``--seeds N``: the matrix once per emulator seed
1..N. Exit status 0 when every row passes, 1 otherwise.
"""
from __future__ import annotations

import fnmatch
import json
import pathlib
import shutil
import subprocess
import sys
import threading
import time
from typing import Any, Callable

from .judge import Context, Injection, Logs, judge, observed_until
from .matrix import POINTS, Row, leg_of, point_fraction, rows
from .walk import EMU_POLL_S, Walk, WalkError

__all__ = ["register", "run", "run_matrix", "select_rows", "print_table"]

LEARN_TIMEOUT_S = 60.0      # first assistance of a walk (learning takes ~15 s here)
ASSIST_TIMEOUT_S = 40.0     # assistance back before the next injection
RECOVER_TIMEOUT_S = 40.0
HOLD_S = 1.5                # assisting at full scale this long before injecting (> a stride)
SETTLE_S = 0.3              # the reaction done, watch this much longer before clearing
ATTEMPTS = 3                # assistance stopped by itself just before the injection: again


class _Lock:
    """Shared for ordinary injections, exclusive for the ones that stall the RT CPU."""

    def __init__(self) -> None:
        self.cv = threading.Condition()
        self.shared = 0
        self.excl = False

    def acquire(self, exclusive: bool) -> None:
        with self.cv:
            if exclusive:
                while self.excl or self.shared:
                    self.cv.wait()
                self.excl = True
            else:
                while self.excl:
                    self.cv.wait()
                self.shared += 1

    def release(self, exclusive: bool) -> None:
        with self.cv:
            if exclusive:
                self.excl = False
            else:
                self.shared -= 1
            self.cv.notify_all()


def select_rows(only: str | None) -> list[Row]:
    """The matrix, or the rows whose name matches one of ``only``'s comma-separated
    patterns (fnmatch: ``enc_*``, ``*@load_l``, ``sigkill``)."""
    all_rows = rows()
    if not only:
        return all_rows
    pats = [p.strip() for p in only.split(",") if p.strip()]
    sel = [r for r in all_rows if any(fnmatch.fnmatchcase(r.name, p) for p in pats)]
    return sel


def _observe(walk: Walk, row: Row, t_inj: float) -> None:
    """Watch an emulator fault: until its reaction is over (faded or safe-stopped) and
    SETTLE_S more, or its duration and a fade."""
    t_end = t_inj + row.duration_s + walk.conf["supervisor"]["fade_s"] + 0.5
    if row.restore:                   # its whole length: the undo must cancel it exactly
        time.sleep(max(0.0, t_inj + row.duration_s + 0.05 - time.monotonic()))
        return
    reacted_at = None
    left_assist = False
    while time.monotonic() < t_end:
        st = walk.status()
        state = st.get("state")
        if state and state != "assist":
            left_assist = True
        if left_assist and state in ("transparent", "safe_stop") and reacted_at is None:
            reacted_at = time.monotonic()
        if reacted_at is not None and time.monotonic() - reacted_at >= SETTLE_S:
            return
        time.sleep(0.02)


def _spoof(walk: Walk, member: Any, seconds: float) -> dict[str, Any]:
    """Another member sends SYNC and valve set-points (fully open) every ms."""
    from gaitsync.bus.protocol import NodeIds, Protocol
    proto = Protocol(NodeIds.from_mapping(walk.conf["nodes"]))
    t_end = time.monotonic() + seconds
    k, sent = 0, 0
    t0 = time.monotonic_ns()
    while time.monotonic() < t_end:
        k += 1
        for msg in (proto.sync(1 + k % 240), proto.valve_rpdo("l", 0.0, 2, counter=k % 16),
                    proto.valve_rpdo("r", 0.0, 2, counter=k % 16)):
            member.send(msg)
            sent += 1
        time.sleep(0.001)
    return {"spoof_t0": t0, "spoofed": sent}


class _Flood:
    """Another member flooding the bus (gaitsync.reliability.flood), joined ahead and
    triggered at the stride point."""

    def __init__(self, walk: Walk, seconds: float):
        from .matrix import FLOOD_ID
        self.p = subprocess.Popen([sys.executable, "-m", "gaitsync.reliability.flood", "--bus",
                                   str(walk.bus), "--seconds", str(seconds), "--per-ms", "8",
                                   "--id", str(FLOOD_ID), "--on-stdin"],
                                  stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                  stderr=subprocess.PIPE, text=True)
        if self.p.stdout.readline().strip() != "READY":
            raise WalkError(f"flood: {self.p.communicate(timeout=10)[1].strip()}")

    def run(self) -> dict[str, Any]:
        out, err = self.p.communicate("go\n", timeout=60)
        if self.p.returncode != 0:
            raise WalkError(f"flood: {err.strip()}")
        f = json.loads(out)
        return {"t0": f["t0_ns"], "t1": f["t1_ns"], "flood_sent": f["sent"]}

    def cancel(self) -> None:
        if self.p.poll() is None:
            self.p.kill()
            self.p.wait()


class _Hog:
    """A SCHED_FIFO busy loop for the RT CPU, started ahead (interpreter start-up takes
    ~0.1 s on a loaded machine) and triggered at the stride point; the emulated nodes
    and the hub (other hardware on a real orthosis) are kept off that CPU meanwhile."""

    def __init__(self, walk: Walk, seconds: float):
        cpu = walk.conf["loop"]["cpu"]
        self.p = subprocess.Popen([sys.executable, "-m", "gaitsync.reliability.hog", "--cpu",
                                   str(cpu), "--seconds", str(seconds), "--on-stdin"],
                                  stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                  stderr=subprocess.PIPE, text=True)
        ready = self.p.stdout.readline().strip()
        if ready != "READY":
            raise WalkError(f"CPU hog: {self.p.communicate(timeout=10)[1].strip()}")
        import os

        from gaitsync.rtloop import other_cpus, set_process_affinity
        self.away = [walk.procs["emulator"].pid, walk.hub_proc().pid]
        self.every = os.sched_getaffinity(0)
        self.set_affinity = set_process_affinity
        for pid in self.away:
            set_process_affinity(pid, other_cpus(cpu) or self.every)

    def run(self) -> dict[str, Any]:
        try:
            out, err = self.p.communicate("go\n", timeout=30)
        finally:
            for pid in self.away:
                self.set_affinity(pid, self.every)
        if self.p.returncode != 0:
            raise WalkError(f"CPU hog: {err.strip()}")
        h = json.loads(out)
        return {"t0": h["t0_ns"], "t1": h["t1_ns"]}

    def cancel(self) -> None:
        if self.p.poll() is None:
            self.p.kill()
            self.p.wait()
        for pid in self.away:
            self.set_affinity(pid, self.every)


def act(walk: Walk, row: Row, inj: Injection, hog: "_Hog | None", member: Any) -> None:
    """Inject ``row`` now (sets inj.t_inj), watch it, end it (sets inj.t_clear)."""
    inj.t_inj = time.monotonic_ns()
    t_inj = time.monotonic()
    if row.kind == "emulator":
        for cmd in row.commands:
            reply = walk.emulator_command(cmd)
            if not reply.startswith("ok"):
                raise WalkError(f"emulator refused {cmd!r}: {reply}")
        _observe(walk, row, t_inj)
        walk.emulator_command("clear all")
        for cmd in row.restore:
            walk.emulator_command(cmd)
        time.sleep(row.duration_s if row.restore else 0.0)
    elif row.kind == "operator_stop":
        walk.command("stop")
        time.sleep(0.3)
    elif row.kind in ("sigterm", "sigkill"):
        inj.extra["rc"] = walk.end_life(row.kind)
        inj.extra["t_kill_real"] = walk.mono_to_real_ns(inj.t_inj)
    elif row.kind == "hub":
        inj.extra["t_action"] = walk.kill_hub()
        time.sleep(row.duration_s)
        walk.start_hub()
        inj.extra["hub_back"] = True
    elif row.kind == "spoof":
        inj.extra.update(_spoof(walk, member, row.duration_s))
        time.sleep(0.3)
    elif row.kind in ("hog", "flood"):
        assert hog is not None            # the hog or the flood, started ahead
        inj.extra.update(hog.run())
        inj.t_inj = inj.extra["t0"]
        time.sleep(0.5)
    inj.t_clear = time.monotonic_ns()


def inject(walk: Walk, row: Row, point: str, seed: int, lock: _Lock) -> Injection:
    """One row at one point of the stride: assisting steadily -> wait for the point ->
    inject -> watch -> end the fault -> the operator brings assistance back."""
    leg = leg_of(row.node)
    inj = Injection(row, point, 0.0, seed, walk.life.n, 0)
    member = walk.member() if row.kind == "spoof" else None
    hog = None
    for attempt in range(ATTEMPTS):
        try:
            walk.assist_steadily(ASSIST_TIMEOUT_S, HOLD_S)
        except WalkError as exc:
            inj.error = f"before the injection: {exc}"
            if member is not None:
                member.shutdown()
            _restart(walk)             # as an operator would, for the rows that follow
            return inj
        lock.acquire(row.exclusive)
        if row.kind in ("hog", "flood"):
            try:
                hog = (_Hog if row.kind == "hog" else _Flood)(walk, row.duration_s)
            except WalkError as exc:
                lock.release(row.exclusive)
                inj.error = str(exc)
                return inj
        q = walk.truth()
        inj.target = point_fraction(point, q["stance"])
        early = EMU_POLL_S / 2 if row.kind == "emulator" else 0.0
        inj.truth_q = walk.wait_stride_point(leg, inj.target, early_s=early)
        st = walk.status()
        if st.get("state") == "assist" and st.get("scale", 0) >= 0.999:
            break                    # still assisting: inject now
        if hog is not None:
            hog.cancel()
        lock.release(row.exclusive)  # a fault of the walk's own came first: again
        inj.extra.setdefault("retries", []).append(st.get("faults_latched"))
    else:
        inj.error = (f"before the injection: assistance kept stopping ({inj.extra['retries']})")
        if member is not None:
            member.shutdown()
        return inj
    try:
        inj.life = walk.life.n
        act(walk, row, inj, hog, member)
    except WalkError as exc:
        inj.error = str(exc)
    finally:
        lock.release(row.exclusive)
        if member is not None:
            member.shutdown()
    # the row's observation window first (judge.observed_until): a fault detected after
    # its injection ended (an estimator slow to leave its band) is still the row's, and
    # the operator's next step (the walk's end, a SIGTERM) must not land in it
    if not inj.error and inj.t_clear:
        end = observed_until(inj.t_clear, walk.conf["supervisor"]["fade_s"])
        time.sleep(max(0.0, (end - time.monotonic_ns()) * 1e-9))
    # the operator's script: assistance back (a restart first, for SIGTERM / SIGKILL)
    t0 = time.monotonic()
    timeout = LEARN_TIMEOUT_S if row.restarts else RECOVER_TIMEOUT_S
    inj.extra["recover_timeout_s"] = timeout
    try:
        if row.restarts:
            walk.start_daemon()
        walk.assist_steadily(timeout, 0.2)
        inj.recovered_s = time.monotonic() - t0
    except WalkError as exc:
        inj.recovered_s = None
        inj.extra["recover_error"] = str(exc)
        _restart(walk)
    inj.t_end = time.monotonic_ns()
    return inj


def _restart(walk: Walk) -> None:
    """As an operator would when assistance does not come back: restart the daemon (a
    fresh estimator) and wait for it to learn."""
    walk.end_life("sigterm")
    walk.start_daemon()
    try:
        walk.assist_steadily(LEARN_TIMEOUT_S, HOLD_S)
    except WalkError:
        pass


class WalkRecord:
    """What judging needs of a walk that ran (saved as OUT/walk.json, so that a walk's
    logs can be judged again: ``rejudge``)."""

    def __init__(self, out: pathlib.Path, config: pathlib.Path, lives: list[pathlib.Path],
                 realtime_offset_ns: int):
        from gaitsync import config as cf
        from gaitsync.devices.config import load_config
        self.out, self.config = out, config
        self.conf = cf.load(config)
        self.emu_conf = load_config(config)
        self.life_logs = lives
        self.realtime_offset_ns = realtime_offset_ns

    @classmethod
    def of(cls, walk: Walk) -> "WalkRecord":
        return cls(walk.out, walk.config, [life.log for life in walk.lives],
                   walk.realtime_offset_ns)

    def mono_to_real_ns(self, t: int) -> int:
        return t + self.realtime_offset_ns

    def save(self, injections: list[Injection]) -> None:
        rec = {"config": str(self.config), "lives": [str(p) for p in self.life_logs],
               "realtime_offset_ns": self.realtime_offset_ns,
               "injections": [{**{k: v for k, v in vars(i).items() if k != "row"},
                               "row": i.row.name} for i in injections]}
        (self.out / "walk.json").write_text(json.dumps(rec, indent=1, default=str))

    @classmethod
    def load(cls, out: pathlib.Path) -> tuple["WalkRecord", list[Injection]]:
        rec = json.loads((out / "walk.json").read_text())
        by_name = {r.name: r for r in rows()}
        injs = []
        for d in rec["injections"]:
            row = by_name[d.pop("row")]
            injs.append(Injection(row=row, **d))
        return cls(out, pathlib.Path(rec["config"]), [pathlib.Path(p) for p in rec["lives"]],
                   rec["realtime_offset_ns"]), injs


def rejudge(out: pathlib.Path) -> list[dict[str, Any]]:
    """Judge the injections of a walk again from its saved logs (OUT/walk.json)."""
    walk, injections = WalkRecord.load(out)
    return _judge_walk(walk, injections)


def _judge_walk(walk: "WalkRecord", injections: list[Injection]) -> list[dict[str, Any]]:
    from gaitsync.devices.truth import read_truth
    from gaitsync.tools.logread import LogError, open_log

    from .durability import check_log, valve_vents
    ctx = Context.of(walk)
    truth = read_truth(walk.out / "truth.mcap")
    logs: dict[int, Logs | None] = {}

    def life_log(n: int) -> Logs | None:
        if n not in logs:
            if n >= len(walk.life_logs) or not walk.life_logs[n].exists():
                logs[n] = None
            else:
                try:
                    logs[n] = Logs(open_log(walk.life_logs[n], frames=True), truth,
                                   walk.realtime_offset_ns, ctx)
                except LogError:
                    logs[n] = None
        return logs[n]
    kills = [i for i in injections if i.row.kind == "sigkill" and not i.error]
    for inj, (vent, silent) in zip(kills, valve_vents(walk.out / "truth.mcap",
                                                     [i.extra["t_kill_real"] for i in kills])):
        inj.extra["vent_silent_ms"] = silent
        inj.extra["vent_after_kill_ms"] = max((v for v in vent.values() if v is not None),
                                              default=None)
        try:
            inj.extra["mcap_error"] = check_log(walk.life_logs[inj.life])["mcap_error"]
        except Exception as exc:     # noqa: BLE001 - an unreadable log is the finding
            inj.extra["mcap_error"] = str(exc)
    starts = [f for f in truth.faults if f.get("event") == "start"]
    out = []
    for inj in injections:
        L = life_log(inj.life)
        if inj.row.kind == "emulator" and not inj.error:
            t_real = walk.mono_to_real_ns(inj.t_inj) * 1e-9
            inj.extra["truth_faults"] = sum(1 for f in starts if f.get("source") == "live"
                                            and abs(_truth_wall(truth, f) - t_real) < 2.0)
        if L is None:
            out.append({"fault": inj.row.name, "point": inj.point, "seed": inj.seed,
                        "result": "FAIL", "why": inj.error or "no readable daemon log"})
            continue
        try:
            out.append(judge(inj, L, life_log(inj.life + 1) if inj.row.restarts else None))
        except Exception as exc:     # noqa: BLE001 - one broken row must not hide the rest
            out.append({"fault": inj.row.name, "point": inj.point, "seed": inj.seed,
                        "result": "FAIL", "why": f"judge error: {type(exc).__name__}: {exc}"})
        out[-1]["walk"] = str(walk.out)
    return out


def _truth_wall(truth: Any, fault_event: dict[str, Any]) -> float:
    """CLOCK_REALTIME s of a truth fault event, from the truth tick at its tick."""
    import numpy as np
    ticks = truth.tick.get("tick")
    if ticks is None or not len(ticks):
        return float("nan")
    k = int(np.searchsorted(ticks, fault_event["tick"]))
    k = min(k, len(ticks) - 1)
    return float(truth.log_time_ns[k]) * 1e-9


def run_walk(out: pathlib.Path, seed: int, items: list[tuple[Row, str]], lock: _Lock,
             base: pathlib.Path, progress: Callable[[str], None]) -> list[dict[str, Any]]:
    """One walk through ``items``; its judged rows."""
    import os
    rt_cpu = max(os.sched_getaffinity(0))
    walk = Walk(out, seed=seed, base=base, sets={"loop": {"cpu": rt_cpu}})
    injections: list[Injection] = []
    with walk:
        try:
            walk.assist_steadily(LEARN_TIMEOUT_S, HOLD_S)
        except WalkError as exc:
            return [{"fault": r.name, "point": p, "seed": seed, "result": "FAIL",
                     "why": f"the walk never assisted: {exc}"} for r, p in items]
        for k, (row, point) in enumerate(items):
            inj = inject(walk, row, point, seed, lock)
            injections.append(inj)
            progress(f"{out.name}: {k + 1}/{len(items)} {row.name} at {point}"
                     + (f": {inj.error}" if inj.error else ""))
        walk.end_life("sigterm")
    rec = WalkRecord.of(walk)
    rec.save(injections)
    return _judge_walk(rec, injections)


def run_matrix(out: pathlib.Path, selected: list[Row], seeds: int = 1, jobs: int = 2,
               points: list[str] | None = None, base: pathlib.Path | None = None,
               progress: Callable[[str], None] = lambda m: None,
               retries: int = 1) -> list[dict[str, Any]]:
    """Every selected row at every point, for seeds 1..seeds, over ``jobs`` walks.

    A row the machine spoiled (``late_answers``: the emulator answered late, the host
    stalled the loop or a valve's watchdog, before what the row is about) is injected
    again in a new walk, up to ``retries`` times; its row is the last attempt's, with
    ``attempts`` and every earlier attempt's ``why`` (``retried``)."""
    points = points or list(POINTS)
    by_name = {r.name: r for r in selected}
    results = _matrix_pass(out, [(r, p) for r in selected for p in points], seeds, jobs,
                           base, progress)
    for attempt in range(2, retries + 2):
        again = [r for r in results if r.get("late_answers")]
        if not again:
            break
        progress(f"attempt {attempt}: {len(again)} row(s) the machine spoiled, injected again")
        keep = [r for r in results if not r.get("late_answers")]
        redo: list[dict[str, Any]] = []
        for seed in sorted({r["seed"] for r in again}):
            items = [(by_name[r["fault"]], r["point"]) for r in again if r["seed"] == seed]
            redo += _matrix_pass(out / f"attempt{attempt}", items, 1, jobs, base, progress,
                                 first_seed=seed)
        earlier = {(r["fault"], r["point"], r["seed"]): r for r in again}
        for r in redo:
            prev = earlier.get((r["fault"], r["point"], r["seed"]), {})
            r["attempts"] = prev.get("attempts", 1) + 1
            r["retried"] = prev.get("retried", []) + [prev.get("why", "")]
        results = keep + redo
    order = {r.name: i for i, r in enumerate(selected)}
    pts = {p: i for i, p in enumerate(points)}
    results.sort(key=lambda r: (r["seed"], order.get(r["fault"], 1e9), pts.get(r["point"], 9)))
    return results


def _matrix_pass(out: pathlib.Path, all_items: list[tuple[Row, str]], seeds: int, jobs: int,
                 base: pathlib.Path | None, progress: Callable[[str], None],
                 first_seed: int = 1) -> list[dict[str, Any]]:
    from gaitsync.demo import EXAMPLE
    lock = _Lock()
    results: list[dict[str, Any]] = []
    for seed in range(first_seed, first_seed + seeds):
        items = list(all_items)
        # restarts and the hub's outage cost a relearning: spread them over the walks
        items.sort(key=lambda it: (it[0].restarts or it[0].kind == "hub"))
        shares: list[list[tuple[Row, str]]] = [items[k::jobs] for k in range(jobs)]
        threads, got = [], [[] for _ in range(jobs)]
        for k, share in enumerate(shares):
            if not share:
                continue

            def work(k: int = k, share: list = share) -> None:
                try:
                    got[k] = run_walk(out / f"seed{seed}-walk{k}", seed, share, lock,
                                      base or EXAMPLE, progress)
                except Exception as exc:   # noqa: BLE001 - a walk that broke fails its rows
                    got[k] = [{"fault": r.name, "point": p, "seed": seed, "result": "FAIL",
                               "why": f"walk error: {type(exc).__name__}: {exc}"}
                              for r, p in share]
            th = threading.Thread(target=work, name=f"walk{k}")
            th.start()
            threads.append(th)
        for th in threads:
            th.join()
        for g in got:
            results += g
    return results


# -- the table -----------------------------------------------------------------------------------
COLUMNS = [("fault", "fault", 30), ("point", "point", 12), ("at", "injected_at", 5),
           ("detected", "detected", 20), ("latency/bound ms", None, 17),
           ("reaction", "reaction", 9), ("to 0 Nm ms", "to_zero_ms", 10),
           ("|dtau/dt|", "max_dtau", 9), ("overshoot", "overshoot_nm", 9),
           ("phase", "phase", 5), ("log", "logged", 3), ("back", "back", 8),
           ("result", "result", 6)]


def _cell(r: dict[str, Any], key: str | None) -> str:
    if key is None:
        lat, b = r.get("latency_ms"), r.get("bound_ms")
        return "-" if lat is None else f"{lat:g}/{b:g}"
    v = r.get(key)
    if v is None:
        return "-"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, float):
        return f"{v:g}"
    return str(v)


def print_table(results: list[dict[str, Any]], file: Any = sys.stdout) -> None:
    head = " ".join(f"{name:<{w}}" for name, _k, w in COLUMNS)
    print(head, file=file)
    for r in results:
        line = " ".join(f"{_cell(r, k)[:w]:<{w}}" for _n, k, w in COLUMNS)
        print(line.rstrip(), file=file)
    bad = [r for r in results if r["result"] != "PASS"]
    print(f"\n{len(results) - len(bad)}/{len(results)} rows pass", file=file)
    late = [r for r in bad if r.get("late_answers")]
    if late:
        print(f"{len(late)} of the failures: the machine, not the fault (the emulator answered "
              f"late, the host stalled the loop or a valve's watchdog) came first: "
              f"{', '.join(sorted({r['fault'] for r in late}))}", file=file)
    for r in bad:
        print(f"  FAIL {r['fault']} at {r['point']} (seed {r['seed']}): {r['why']}", file=file)
    again = [r for r in results if r.get("attempts", 1) > 1]
    if again:
        print(f"{len(again)} row(s) injected again after the machine came first (the earlier "
              f"attempts' findings):", file=file)
        for r in again:
            print(f"  {r['fault']} at {r['point']} (seed {r['seed']}), attempt {r['attempts']} "
                  f"{r['result']}; before: {' | '.join(r['retried'])}", file=file)


def register(subparsers: Any) -> None:
    import argparse
    p = subparsers.add_parser(
        "faultcheck", help="inject every fault at three points of the stride, judge each",
        description=__doc__.split("\n\n")[0] if __doc__ else None,
        epilog="examples:\n  gaitsync faultcheck\n  gaitsync faultcheck --only 'enc_*,sigkill' "
               "--json\n  gaitsync faultcheck --seeds 3 --jobs 1\n  gaitsync faultcheck --list",
        formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--only", metavar="NAME[,NAME]",
                   help="rows whose name matches (fnmatch patterns; --list shows the names)")
    p.add_argument("--seeds", type=int, default=1, metavar="N",
                   help="run the matrix for emulator seeds 1..N (default 1)")
    p.add_argument("--points", default=",".join(POINTS), metavar="P[,P]",
                   help=f"points of the stride (default {','.join(POINTS)})")
    p.add_argument("--retries", type=int, default=1, metavar="N",
                   help="inject a row the machine spoiled (the emulator answered late, the "
                        "host stalled the loop) again, up to N times; its earlier attempts "
                        "are printed (default 1; 0: never)")
    p.add_argument("--jobs", type=int, default=2, metavar="N",
                   help="walks at once (default 2: this machine has 2 CPUs)")
    p.add_argument("--config", default=None, metavar="FILE",
                   help="daemon config whose bounds to check (default config/gaitsync.toml); "
                        "the demo's push-off assistance is added")
    p.add_argument("--out", default="faultcheck-out", help="logs of every walk (default %(default)s)")
    p.add_argument("--json", action="store_true", help="print the rows as JSON")
    p.add_argument("--list", action="store_true", help="list the rows and exit")
    p.set_defaults(func=run)


def run(args: Any) -> int:
    from gaitsync import config as cf
    from gaitsync.cli import CliError
    selected = select_rows(args.only)
    if args.list:
        for r in selected:
            print(f"{r.name:<34} {' or '.join(r.expect) or ('physical' if r.physical else 'none'):<28} "
                  f"{r.source}")
        return 0
    if not selected:
        raise CliError(f"--only {args.only!r}: no row matches (gaitsync faultcheck --list)")
    points = [p.strip() for p in args.points.split(",") if p.strip()]
    for p in points:
        if p not in POINTS:
            raise CliError(f"--points: unknown point {p!r} (known: {', '.join(POINTS)})")
    if args.seeds < 1 or args.jobs < 1:
        raise CliError("--seeds and --jobs must be >= 1")
    if args.retries < 0:
        raise CliError(f"--retries {args.retries}: must be >= 0")
    base = pathlib.Path(args.config) if args.config else None
    if base is not None:
        try:
            cf.load(base)
        except cf.ConfigError as exc:
            raise CliError(str(exc)) from None
    out = pathlib.Path(args.out).resolve()
    if out.exists():
        shutil.rmtree(out)
    out.mkdir(parents=True)
    n = len(selected) * len(points) * args.seeds
    print(f"gaitsync faultcheck: {len(selected)} rows x {len(points)} points x {args.seeds} "
          f"seed(s) = {n} injections over {args.jobs} walk(s) ...", file=sys.stderr, flush=True)
    t0 = time.monotonic()
    results = run_matrix(out, selected, args.seeds, args.jobs, points, base,
                         progress=lambda m: print(f"  {m}", file=sys.stderr, flush=True),
                         retries=args.retries)
    elapsed = time.monotonic() - t0
    (out / "faultcheck.json").write_text(json.dumps(results, indent=1, default=str))
    if args.json:
        print(json.dumps(results, indent=1, default=str))
    else:
        print_table(results)
        print(f"({elapsed / 60:.1f} min; logs in {out})")
    return 0 if all(r["result"] == "PASS" for r in results) else 1
