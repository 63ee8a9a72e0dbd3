"""The RT thread's set-up as the kernel applied it, read from /proc (not as the loop
reports it): README "SCHED_FIFO + mlockall when permitted, every signal blocked". The
loop runs in a child process of its own (mlockall locks the whole process, and must not
lock the test runner's), with the example config's [loop] table."""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import pytest

from procinfo import (SCHED_FIFO, blockable_signals, blocked_signals, kib, sched, status, threads,
                      unlocked_mappings)
from test_loop import hub  # noqa: F401  (the fixture: a real hub)
from gaitsync import config as cf
from gaitsync.demo import EXAMPLE
from gaitsync.rtloop import RT_THREAD_NAME

pytestmark = pytest.mark.timeout(60)

# The loop with the example's [loop] table on the hub argv[1]; once the RT thread ticks,
# maps 8 MB more (the daemon's Python side keeps allocating), prints the loop's start-up
# results as JSON, then waits for stdin to close.
CHILD = r"""
import json, pathlib, re, sys, time
from gaitsync import config as cf
text = pathlib.Path(sys.argv[2]).read_text()
text = re.sub(r'(?m)^url = .*$', f'url = "unix:{sys.argv[1]}"', text)
text = re.sub(r'(?m)^dir = .*$', 'dir = "/tmp"', text)
from gaitsync.rtloop import RtLoop
loop = RtLoop(cf.loads(text))
loop.start()
while loop.status().ticks == 0:
    time.sleep(0.001)
s = loop.status()
later = bytearray(8 << 20)   # mapped after start (malloc mmaps above 128 kB): MCL_FUTURE
print(json.dumps({"rt_ok": s.rt_ok, "rt_errno": s.rt_errno, "mlock_ok": s.mlock_ok,
                  "mlock_errno": s.mlock_errno}), flush=True)
sys.stdin.read()
loop.close()
"""


def _may_lock_all_memory() -> bool:
    """Root (CAP_IPC_LOCK) or an unlimited RLIMIT_MEMLOCK: mlockall of a Python process
    with the C core loaded can succeed."""
    import resource
    soft, _ = resource.getrlimit(resource.RLIMIT_MEMLOCK)
    return os.geteuid() == 0 or soft == resource.RLIM_INFINITY


def test_rt_thread_is_fifo_memory_locked_and_blocks_every_signal(hub):
    example = cf.load(EXAMPLE)["loop"]
    assert example["lock_memory"] and example["priority"] > 0
    p = subprocess.Popen([sys.executable, "-c", CHILD, str(hub), str(EXAMPLE)],
                         stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    try:
        reported = json.loads(p.stdout.readline())
        names = threads(p.pid)
        rt = [tid for tid, name in names.items() if name == RT_THREAD_NAME]
        assert len(rt) == 1, f"threads of the loop's process: {names}"
        rt = rt[0]
        # every signal a thread can block is blocked in the RT thread: SIGTERM, SIGINT,
        # SIGCHLD ... all go to the Python thread, which has them unblocked
        assert blocked_signals(p.pid, rt) == blockable_signals()
        main = blocked_signals(p.pid, p.pid)
        assert not main & {signal.SIGTERM, signal.SIGINT}, f"main thread blocks {main}"
        proc = status(p.pid)
        if os.geteuid() == 0:                        # CAP_SYS_NICE: SCHED_FIFO is granted
            assert reported["rt_ok"] == 1
            assert sched(p.pid, rt) == (SCHED_FIFO, example["priority"])
        if reported["rt_ok"]:
            assert sched(p.pid, rt)[0] == SCHED_FIFO
        else:
            assert sched(p.pid, rt)[0] != SCHED_FIFO and reported["rt_errno"] != 0
        if _may_lock_all_memory():
            assert reported["mlock_ok"] == 1
        if reported["mlock_ok"]:
            # mlockall(MCL_CURRENT | MCL_FUTURE): every mapping the kernel can lock is
            # locked (smaps VmFlags "lo"), those made after start too, and VmLck counts them
            assert unlocked_mappings(p.pid) == []
            assert kib(proc["VmLck"]) > 0
        else:
            assert kib(proc["VmLck"]) == 0 and reported["mlock_errno"] != 0
    finally:
        p.stdin.close()
        try:
            p.wait(10)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()
