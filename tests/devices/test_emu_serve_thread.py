"""The node engine's serve thread (gs_emu_serve_start, NodeEngine._run_c) on the
userspace hub, in this process: it answers SYNCs while Python is busy, and it answers
with the same frames and truth as the engine driven from Python (which
test_emu_engine.py holds to the Python reference)."""
from __future__ import annotations

import json
import math
import select
import statistics
import subprocess
import sys
import threading
import time

import can
import pytest
from gaitsync.bus.url import open_bus
from gaitsync.devices import frames as fr
from gaitsync.devices.config import validate_config
from gaitsync.devices.engine import NodeEngine
from gaitsync.mcaplog import read_messages

from envskip import fifo_or_skip
from procinfo import SCHED_FIFO, blockable_signals, blocked_signals, sched, threads
from test_emu_engine import _compressed
from test_emu_process import PY, wait_path

SENSORS = (0x191, 0x192, 0x1A1, 0x1A2)


@pytest.fixture
def hub(tmp_path):
    sock = str(tmp_path / "bus.sock")
    p = subprocess.Popen(PY + ["bus", "--socket", sock], stdout=subprocess.DEVNULL,
                         stderr=subprocess.DEVNULL)
    wait_path(sock, p, "hub")
    yield sock
    p.terminate()
    p.wait(5)


class Served:
    """A NodeEngine serving the hub from its C thread, run() in a Python thread."""

    def __init__(self, hub, **kw):
        self.emu = NodeEngine(**kw)
        self.emu.open_bus(f"unix:{hub}")
        self.stop = threading.Event()
        self.result: dict = {}
        self.th = threading.Thread(target=lambda: self.result.update(
            self.emu.run(stop=self.stop)), daemon=True)
        self.th.start()

    def close(self):
        self.stop.set()
        self.th.join(10)
        assert not self.th.is_alive()
        self.emu.close()
        return self.result


def _msg(can_id, data):
    return can.Message(arbitration_id=can_id, data=data, is_extended_id=False)


# -- the same frames ---------------------------------------------------------------------------

DOC = {"emulator": {"valve": {"watchdog_s": 10.0}}}   # no vent on the wall clock (host stalls)


def _traffic(k):
    """The controller's frames of tick k: SYNC, both valves' RPDOs, NMT START first."""
    out = [(fr.NMT_ID, bytes((fr.NMT_START, 0)))] if k == 1 else []
    out.append((fr.SYNC_ID, bytes((k % 240 + 1,))))
    for vid in (0x231, 0x232):
        out.append((vid, fr.pack_valve(4000 + (k * 37) % 5000, 2, k & 0xF)))
    return out


COMMANDS = {300: ["fault enc_r spike duration_s=0.3 rate_hz=200", "fault insole noise_burst",
                  "fault load_r invalid duration_s=0.1"],
            500: ["clear all"]}
TICKS = 800


def _not_heartbeat(can_id):
    return not 0x700 <= can_id < 0x780     # heartbeats follow the wall clock, not the ticks


def _truth(path):
    out: dict[str, list] = {}
    for topic, _, m in read_messages(path):
        out.setdefault(topic, []).append(m)
    return out


def test_serve_thread_same_frames_and_truth_as_the_engine_driven_from_python(hub, tmp_path):
    """Seed 5, the compressed combined scenario, live faults and a clear at fixed ticks:
    the frames the serve thread sends on the hub (heartbeats aside) and its truth log
    are those of the same engine fed the same frames by Python (handle / flush)."""
    # the serve thread: frames to the hub, one tick at a time (tick_count says when C
    # has handled a SYNC: its answers are sent before the engine's lock is let go)
    s = Served(hub, config=validate_config(DOC), bus=None, seed=5,
               scenario=_compressed("combined"), truth=str(tmp_path / "thread.mcap"))
    bus = open_bus(f"unix:{hub}")
    got: list[tuple[int, bytes]] = []

    def collect(for_s=0.0):
        t_end = time.monotonic() + for_s       # (heartbeats keep coming: a deadline)
        while (m := bus.recv(max(0.0, t_end - time.monotonic()))) is not None:
            if _not_heartbeat(m.arbitration_id):
                got.append((m.arbitration_id, bytes(m.data)))
    try:
        for k in range(1, TICKS + 1):
            for cmd in COMMANDS.get(k, ()):
                assert s.emu.command(cmd).startswith("ok"), cmd
            for can_id, data in _traffic(k):
                bus.send(_msg(can_id, data))
            t_end = time.monotonic() + 5
            while s.emu.tick_count < k:
                assert time.monotonic() < t_end, f"tick {k} not served"
                time.sleep(0.0002)
            collect()
        collect(0.1)
    finally:
        bus.shutdown()
        stats = s.close()
    assert stats["ticks"] == TICKS and stats["truth_dropped"] == 0

    # the same engine, driven from Python
    class Sink:
        def __init__(self):
            self.frames: list[tuple[int, bytes]] = []

        def send(self, m):
            if _not_heartbeat(m.arbitration_id):
                self.frames.append((m.arbitration_id, bytes(m.data)))
    sink = Sink()
    ref = NodeEngine(validate_config(DOC), sink, seed=5, scenario=_compressed("combined"),
                     truth=str(tmp_path / "python.mcap"), clock=lambda: 0.0)
    ref.flush()
    for k in range(1, TICKS + 1):
        for cmd in COMMANDS.get(k, ()):
            assert ref.command(cmd).startswith("ok"), cmd
        for can_id, data in _traffic(k):
            ref.handle(can_id, data, k * 1e-3)
            ref.flush()
    ref.close()

    assert len(got) > 4 * TICKS
    assert got == sink.frames
    a, b = _truth(tmp_path / "thread.mcap"), _truth(tmp_path / "python.mcap")
    assert len(a["/truth/tick"]) == TICKS
    # start and end of enc_l stuck (0.2 s, ended by the clear) and of the three live ones
    # (the clear drops the pending valve_r silence of 0.7 s)
    assert len(a["/truth/faults"]) == 2 * 4
    for topic in ("/truth/tick", "/truth/faults", "/truth/nodes"):
        assert a[topic] == b[topic], topic


def test_events_are_logged_at_their_own_time_not_when_python_took_them(hub, tmp_path):
    """Fault starts and ends and the nodes' NMT changes carry the wall time C stamped
    them with: each within a few ms of its tick's /truth/tick record, although Python
    takes them out only every DRAIN_S (50 ms; the durability check times the valves'
    vents by these log times)."""
    from gaitsync.devices import engine
    assert engine.DRAIN_S >= 0.04          # else this would not tell the two apart
    s = Served(hub, config=validate_config(DOC), bus=None, seed=5,
               truth=str(tmp_path / "truth.mcap"))
    bus = open_bus(f"unix:{hub}")
    cmds = {50: "fault enc_r spike duration_s=0.05 rate_hz=200",
            170: "fault enc_l stuck duration_s=0.08", 330: "fault insole noise_burst"}
    try:
        t0 = time.monotonic()
        for k in range(1, 500):
            if k in cmds:
                assert s.emu.command(cmds[k]).startswith("ok")
            for can_id, data in _traffic(k):
                bus.send(_msg(can_id, data))
            while time.monotonic() < t0 + k * 1e-3:
                bus.recv(max(0.0, t0 + k * 1e-3 - time.monotonic()))
    finally:
        bus.shutdown()
        s.close()
    tick_ns = {}
    events = []
    for topic, t_ns, m in read_messages(tmp_path / "truth.mcap"):
        if topic == "/truth/tick":
            tick_ns[m["tick"]] = t_ns
        elif topic in ("/truth/faults", "/truth/nodes") and m.get("tick", 0) > 0:
            events.append((topic, m["tick"], t_ns))
    assert len(events) >= 5, events          # 3 starts, 2+ ends, the NMT start
    off_ms = [abs(t_ns - tick_ns[tick]) * 1e-6 for _, tick, t_ns in events]
    assert max(off_ms) < 5.0, list(zip(events, off_ms))


# -- Python busy, answers on time -----------------------------------------------------------------

SENDER = r"""
import json, sys, time
import can
from gaitsync.bus.url import open_bus
sock, n = sys.argv[1], int(sys.argv[2])
bus = open_bus("unix:" + sock)
msg = lambda i, d: can.Message(arbitration_id=i, data=d, is_extended_id=False)
bus.send(msg(0, [1, 0]))
time.sleep(0.1)
while bus.recv(0) is not None:
    pass
ids = (0x191, 0x192, 0x1A1, 0x1A2)
arrivals = {i: [] for i in ids}
def drain(until):
    while (now := time.monotonic()) < until:
        m = bus.recv(until - now)
        if m is not None and m.arbitration_id in arrivals:
            arrivals[m.arbitration_id].append(time.monotonic())
t0 = time.monotonic() + 0.05
print("ready", t0, flush=True)
sends = []
for k in range(n):
    drain(t0 + k * 0.001)
    sends.append(time.monotonic())
    bus.send(msg(0x80, [k % 240 + 1]))
drain(time.monotonic() + 0.2)
lat = [max(arrivals[i][k] for i in ids) - t if all(k < len(arrivals[i]) for i in ids) else None
       for k, t in enumerate(sends)]
print(json.dumps({"send": sends, "lat": lat}), flush=True)
"""


def test_python_holding_the_gil_does_not_delay_the_answers(hub, tmp_path):
    """While this process's main thread holds the GIL for 20 ms at a time (a busy loop,
    switch interval 1 s: run()'s Python thread cannot get it), the SYNCs a controller
    sends from another process meanwhile are answered by the C thread: within ~1 ms (the
    median), and before the window ends -- while the GIL is still held, which nothing
    that needs it can do. (Serving in slices from Python, each slice's end waited for
    the GIL: ~90 % of the SYNCs in the windows were answered 3 .. 16 ms late, all of
    them after their window.)"""
    s = Served(hub, config=None, bus=None, seed=3, truth=str(tmp_path / "truth.mcap"))
    src = subprocess.Popen([sys.executable, "-c", SENDER, hub, "400"], stdout=subprocess.PIPE,
                           text=True)
    windows = []
    try:
        word, t0 = src.stdout.readline().split()
        assert word == "ready"
        time.sleep(max(0.0, float(t0) + 0.05 - time.monotonic()))
        old = sys.getswitchinterval()
        for _ in range(5):
            sys.setswitchinterval(1.0)
            try:
                w0 = time.monotonic()
                while time.monotonic() < w0 + 0.020:
                    pass
                w1 = time.monotonic()
            finally:
                sys.setswitchinterval(old)
            windows.append((w0, w1))
            time.sleep(0.040)
        out = json.loads(src.stdout.readline())
        src.wait(10)
    finally:
        if src.poll() is None:
            src.kill()
            src.wait()
        stats = s.close()
    during = [(t, math.inf if lat is None else lat, w1)   # unanswered: infinitely late
              for t, lat in zip(out["send"], out["lat"])
              for w0, w1 in windows if w0 <= t <= w1 - 0.001]
    assert len(during) >= 5 * 15
    lat = sorted(x for _, x, _ in during)
    assert statistics.median(lat) < 0.001, lat
    # the busy loop takes one of the host's two CPUs; the hub, the sender and the serve
    # thread share the other at normal priority, where this VM's scheduler leaves one of
    # them waiting a whole 4 ms tick now and then (25 runs on a quiet host: 76 .. 100 %
    # of these answers within 2 ms, 94 .. 100 % before their window's end). So not a
    # latency bound here (the bench's, at the nodes' SCHED_FIFO), but who answered: an
    # answer before the GIL came back can only be the C thread's
    held = sum(t + x < w1 for t, x, w1 in during)
    assert held >= 0.8 * len(during), (held, len(during), lat)
    assert lat[-1] < 0.1, lat
    assert stats["truth_dropped"] == 0


def test_sync_lag_counts_the_emulators_own_lateness(hub):
    """SYNCs that wait 5 ms in the emulator's socket before it serves them count as
    answered late by the emulator itself (sync_late, sync_lag_max_us), measured from
    their receive stamp: how the bench's missing answers split between the emulator
    and the rest (hub, SYNC source, host). The 5 ms count from their arrival in the
    emulator's socket, not from the send: a loaded host holds the hub up too (4 of 8 runs
    beside two busy loops: the SYNCs reached the socket 3.6 ms after the send, and waited
    1.4 ms there)."""
    emu = NodeEngine(None, None, seed=1)
    emu.open_bus(f"unix:{hub}")
    lib, bus = emu._lib, open_bus(f"unix:{hub}")
    try:
        bus.send(_msg(fr.NMT_ID, bytes((fr.NMT_START, 0))))
        for k in (1, 2, 3):
            bus.send(_msg(fr.SYNC_ID, bytes((k,))))
        # the first frame (NMT START) in the emulator's socket: the hub forwarded the burst
        assert select.select([emu._cbus.fd], [], [], 5.0)[0], "the hub forwarded nothing"
        time.sleep(0.010)
        t_end = time.monotonic() + 0.02
        while time.monotonic() < t_end:              # the slice returns for the events
            lib.gs_emu_serve(emu.c, emu._cbus, int(t_end * 1e9), -1)
            emu._drain()
    finally:
        bus.shutdown()
        emu.close()
    st = emu.stats
    assert st["sync"] == 3 and st["sync_late"] == 3
    assert 5000 <= st["sync_lag_max_us"] < 1e6


def test_serve_thread_ends_at_max_ticks(hub):
    """run(max_ticks=N) on the C thread (free run: it ticks on the wall clock): the
    thread stops itself at tick N and run() returns, nothing served past it."""
    emu = NodeEngine(None, None, seed=1, free_run=True)
    emu.open_bus(f"unix:{hub}")
    result: dict = {}
    th = threading.Thread(target=lambda: result.update(emu.run(max_ticks=300)), daemon=True)
    th.start()
    th.join(10)
    assert not th.is_alive(), "run(max_ticks=300) did not return"
    assert result["ticks"] == 300
    time.sleep(0.05)
    assert emu.tick_count == 300
    emu.close()


def test_rt_priority_is_the_serve_threads_alone(hub, tmp_path):
    """gaitsync emulate --rt-priority N on the hub: the thread that answers SYNCs runs
    SCHED_FIFO N with every signal blocked; Python's main thread stays under normal
    scheduling (at one FIFO priority with the serve thread it would hold off the
    answers on a shared CPU while it writes the truth MCAP)."""
    fifo_or_skip()
    ctl = str(tmp_path / "emu.ctl")
    p = subprocess.Popen(PY + ["emulate", "--bus", f"unix:{hub}", "--free-run",
                               "--rt-priority", "7", "--control", ctl,
                               "--truth", str(tmp_path / "truth.mcap")],
                         stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        wait_path(ctl, p, "emulator")
        time.sleep(0.2)
        pols = {tid: sched(p.pid, tid) for tid in threads(p.pid)}
        fifo = [tid for tid, s in pols.items() if s == (SCHED_FIFO, 7)]
        assert len(fifo) == 1, pols
        assert pols[p.pid][0] != SCHED_FIFO, pols
        assert blocked_signals(p.pid, fifo[0]) >= blockable_signals()
    finally:
        p.terminate()
        err = p.communicate(timeout=10)[1]
    assert p.returncode == 0, err
    assert "not permitted" not in err
