"""The RT thread's schedule, run for real (the C thread against a real hub):
with ``loop.phase_us`` the deadlines are whole periods plus that phase on
CLOCK_MONOTONIC; a late wake-up (the
loop's process stopped with SIGSTOP for 40 ms) skips the passed deadlines, counts
them, stretches dt for the estimators and keeps the schedule (no tick lost silently,
none run twice, no burst of catch-up ticks); with ``loop.cpu`` the RT thread runs on
that CPU and every other thread of the process off it. No latency is asserted."""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

from envskip import needs_pm_qos, needs_two_cpus
from test_loop import hub  # noqa: F401  (the fixture: a real hub)
from gaitsync import config as cf
from gaitsync.rtloop import (PM_QOS_DEVICE, RtLoop, keep_off_cpu, other_cpus, request_cpu_latency,
                             set_process_affinity)

pytestmark = pytest.mark.timeout(60)

RATE_HZ = 1000
TICK_NS = 1_000_000
STOP_S = 0.040
PHASE_US = 250
# a loop started in the test runner itself must not mlockall it (MCL_FUTURE would lock
# every later allocation of the whole suite); test_loop_rt_setup checks mlockall in a child
IN_PROCESS = "lock_memory = false\n"

# The loop in a process of its own, so that SIGSTOP stops its RT thread and nothing
# else. It prints "running" once the thread ticks, runs for argv[3] seconds, then
# writes the tick records' timing fields as JSON.
CHILD = r"""
import json, sys, time
from gaitsync import config as cf
from gaitsync.rtloop import RtLoop
conf = cf.loads(f'[bus]\nurl = "unix:{sys.argv[1]}"\n[logging]\ndir = "/tmp"\n'
                f'[loop]\nrate_hz = {sys.argv[4]}\nphase_us = {sys.argv[5]}\n')
loop = RtLoop(conf)
loop.start()
while loop.status().ticks == 0:
    time.sleep(0.001)
print("running", flush=True)
time.sleep(float(sys.argv[3]))
loop.stop()
rows = []
while True:
    buf, n = loop.pop_ticks()
    if not n:
        break
    for i in range(n):
        t = buf[i]
        rows.append([t.tick, t.skipped_now, t.dt_s, t.t_sched_ns, t.t_wake_ns, t.sync_counter,
                     t.skipped] + [t.joints[j].fed_dt_s for j in range(t.n_joints)])
s = loop.status()
loop.close()
json.dump({"rows": rows, "executed": s.executed, "skipped": s.skipped, "ticks": s.ticks,
           "tick_dropped": s.tick_dropped}, open(sys.argv[2], "w"))
"""


def _run_child(hub, tmp_path, seconds, stops):
    out = tmp_path / "ticks.json"
    p = subprocess.Popen([sys.executable, "-c", CHILD, str(hub), str(out), str(seconds),
                          str(RATE_HZ), str(PHASE_US)], stdout=subprocess.PIPE, text=True)
    try:
        assert p.stdout.readline().strip() == "running"
        for at in stops:
            time.sleep(at)
            p.send_signal(signal.SIGSTOP)
            time.sleep(STOP_S)
            p.send_signal(signal.SIGCONT)
        assert p.wait(30) == 0
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()
    return json.loads(out.read_text())


def test_late_wakeups_skip_count_and_stretch_dt_on_the_period_grid(hub, tmp_path):
    got = _run_child(hub, tmp_path, 0.6, stops=[0.15, 0.15])
    r = np.array(got["rows"], dtype=np.float64)
    tick, skipped_now, dt = r[:, 0].astype(np.int64), r[:, 1].astype(np.int64), r[:, 2]
    t_sched = r[:, 3].astype(np.int64)
    assert got["tick_dropped"] == 0 and len(r) == got["executed"]
    # the schedule: every deadline whole periods plus the configured phase
    assert np.all(t_sched % TICK_NS == PHASE_US * 1000)
    # each stop of 40 ms skipped the deadlines it covered (>= 30 of them; the lower
    # bound allows 10 ms for SIGSTOP to take effect), and they are all counted
    late = skipped_now[skipped_now > 0]
    assert (late >= 30).sum() >= 2
    assert skipped_now.sum() == got["skipped"]
    assert len(r) + skipped_now[1:].sum() == tick[-1] - tick[0] + 1
    # none lost silently, none run twice: the index steps by exactly 1 + skipped_now
    assert np.array_equal(np.diff(tick), 1 + skipped_now[1:])
    # the schedule is kept (no drift, no catch-up burst): t_sched_ns is the deadline
    # slept to (latency_ns = t_wake - t_sched, as cyclictest measures it); a late tick
    # runs as tick t_sched + skipped_now periods, the next one sleeps to the deadline
    # after that, so index and deadline stay in step
    assert np.array_equal(np.diff(t_sched), TICK_NS * (1 + skipped_now[:-1]))
    origin = t_sched + skipped_now * TICK_NS - tick * TICK_NS
    assert np.all(origin == origin[0])
    # the estimators' dt covers the skipped ticks (same IEEE expression as the C code)
    want = TICK_NS * 1e-9 * (1 + skipped_now)
    assert np.array_equal(dt, want)
    for j in range(r.shape[1] - 7):
        assert np.array_equal(r[:, 7 + j], want)
    # the SYNC counter advances by 1 + skipped_now too (1..240, wrapping)
    sync = r[:, 5].astype(np.int64)
    assert np.array_equal((sync[1:] - sync[:-1]) % 240, (1 + skipped_now[1:]) % 240)


@needs_two_cpus
def test_rt_cpu_holds_only_the_rt_thread(hub):
    cpu = max(os.sched_getaffinity(0))
    before = {int(t): os.sched_getaffinity(int(t)) for t in os.listdir("/proc/self/task")}
    stop = threading.Event()
    helper = threading.Thread(target=stop.wait)      # a thread started before the loop
    helper.start()
    conf = cf.loads(f'[bus]\nurl = "unix:{hub}"\n[logging]\ndir = "/tmp"\n'
                    f'[loop]\ncpu = {cpu}\n{IN_PROCESS}')
    loop = RtLoop(conf)
    try:
        loop.start()
        t0 = time.monotonic()
        while loop.status().ticks == 0 and time.monotonic() - t0 < 5:
            time.sleep(0.001)
        assert loop.status().affinity_errno == 0
        masks = {int(t): os.sched_getaffinity(int(t)) for t in os.listdir("/proc/self/task")}
        rt = [t for t in masks if t not in before and t != helper.native_id]
        assert len(rt) == 1 and masks[rt[0]] == {cpu}
        assert all(cpu not in m for t, m in masks.items() if t != rt[0])
        assert masks[helper.native_id] == other_cpus(cpu)
    finally:
        loop.close()
        stop.set()
        helper.join()
        for tid, mask in before.items():
            try:
                os.sched_setaffinity(tid, mask)
            except ProcessLookupError:
                pass
        os.sched_setaffinity(0, before[threading.get_native_id()])


def test_no_pinning_asked_changes_nothing():
    before = os.sched_getaffinity(0)
    assert other_cpus(-1) is None and keep_off_cpu(-1) is None
    assert os.sched_getaffinity(0) == before


@needs_two_cpus
def test_set_process_affinity_moves_every_thread_of_a_child():
    cpu = min(os.sched_getaffinity(0))
    code = "import threading, time; threading.Thread(target=time.sleep, args=(30,)).start(); " \
           "print('up', flush=True); time.sleep(30)"
    p = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    try:
        assert p.stdout.readline().strip() == "up"
        set_process_affinity(p.pid, {cpu})
        tids = os.listdir(f"/proc/{p.pid}/task")
        assert len(tids) == 2 and all(os.sched_getaffinity(int(t)) == {cpu} for t in tids)
    finally:
        p.kill()
        p.wait()


def _cpu_latency_target() -> int:
    """The kernel's CPU latency target: the minimum of every process's PM QoS request
    (reading opens a request at the default value, which changes no minimum)."""
    import struct
    with open(PM_QOS_DEVICE, "rb") as f:
        return struct.unpack("=i", f.read(4))[0]


def _pm_qos_fds(pid: str = "self") -> list[str]:
    """The file descriptors of process ``pid`` open on the PM QoS device, from /proc."""
    fds = []
    try:
        names = os.listdir(f"/proc/{pid}/fd")
    except OSError:              # gone, or not ours to read
        return []
    for fd in names:
        try:
            if os.readlink(f"/proc/{pid}/fd/{fd}") == PM_QOS_DEVICE:
                fds.append(fd)
        except OSError:          # closed since the listing
            pass
    return fds


@needs_pm_qos
def test_pm_qos_request_is_held_until_close_and_released_then(hub):
    """loop.cpu_dma_latency_us = 0: while the loop runs, the kernel's CPU latency
    target (the minimum of all requests, read back from the device) is 0; after close
    the request is gone (the kernel drops it with the last descriptor: none is left in
    /proc/self/fd) and the target is what it was before, unless another process holds
    a request of its own (the machine is shared; cyclictest holds one)."""
    conf = cf.loads(f'[bus]\nurl = "unix:{hub}"\n[logging]\ndir = "/tmp"\n'
                    f'[loop]\ncpu_dma_latency_us = 0\n{IN_PROCESS}')
    before = _cpu_latency_target()
    assert _pm_qos_fds() == []
    loop = RtLoop(conf)
    try:
        loop.start()
        assert _cpu_latency_target() == 0
        assert loop.warnings == [] and len(_pm_qos_fds()) == 1
    finally:
        loop.close()
    assert _pm_qos_fds() == [], "the PM QoS request is still open after close"
    after = _cpu_latency_target()
    if after != before:          # only another process's request may explain it
        me = str(os.getpid())
        others = [p for p in os.listdir("/proc") if p.isdigit() and p != me and _pm_qos_fds(p)]
        assert others, f"CPU latency target {after} us after close, {before} us before, " \
                       f"and no other process holds a request"


def test_pm_qos_refusal_is_reported(tmp_path):
    f, why = request_cpu_latency(0, str(tmp_path / "no-such-device"))
    assert f is None and why.endswith("no-such-device: No such file or directory")
