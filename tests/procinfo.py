"""What the kernel says about a running process, read from /proc: its threads by name,
their status lines (VmLck, SigBlk, ...), scheduling policy and priority. For tests that
check the daemon's real-time set-up as the kernel applied it, not as the daemon reports it."""
from __future__ import annotations

import os
import signal
import time

__all__ = ["threads", "status", "kib", "sched", "blocked_signals", "blockable_signals",
           "unlocked_mappings", "busy_ns", "sigkill_after_a_chunk"]

SCHED_FIFO = 1      # the policy field of /proc/PID/task/TID/stat (sched.h)


def threads(pid: int | str) -> dict[int, str]:
    """tid -> comm (the thread's name) of every thread of ``pid``."""
    out = {}
    for tid in os.listdir(f"/proc/{pid}/task"):
        try:
            with open(f"/proc/{pid}/task/{tid}/comm") as f:
                out[int(tid)] = f.read().strip()
        except OSError:          # ended since the listing
            pass
    return out


def status(pid: int | str, tid: int | None = None) -> dict[str, str]:
    """The ``Name: value`` lines of /proc/PID/status (or of one thread's)."""
    path = f"/proc/{pid}/status" if tid is None else f"/proc/{pid}/task/{tid}/status"
    with open(path) as f:
        return dict(line.rstrip("\n").split(":\t", 1) for line in f if ":\t" in line)


def kib(value: str) -> int:
    """'1234 kB' -> 1234."""
    number, unit = value.split()
    assert unit == "kB", value
    return int(number)


def sched(pid: int | str, tid: int) -> tuple[int, int]:
    """(policy, rt_priority) of a thread: fields 41 and 40 of its stat line."""
    with open(f"/proc/{pid}/task/{tid}/stat") as f:
        fields = f.read().rsplit(")", 1)[1].split()   # after "pid (comm)", fields 3...
    return int(fields[41 - 3]), int(fields[40 - 3])


def blocked_signals(pid: int | str, tid: int) -> set[int]:
    """The signals a thread blocks (its SigBlk mask: bit n-1 is signal n)."""
    mask = int(status(pid, tid)["SigBlk"], 16)
    return {n + 1 for n in range(64) if mask >> n & 1}


def blockable_signals() -> set[int]:
    """Every signal a thread can block: 1..64 but SIGKILL and SIGSTOP (the kernel
    refuses them) and the C library's reserved real-time signals below SIGRTMIN (glibc
    keeps 32 and 33 for thread cancellation and set*id; sigprocmask leaves them out)."""
    return {n for n in range(1, 65) if n not in (signal.SIGKILL, signal.SIGSTOP)
            and not 32 <= n < signal.SIGRTMIN}


def unlocked_mappings(pid: int | str) -> list[str]:
    """The mappings of ``pid`` that are not locked in memory (no ``lo`` in their smaps
    VmFlags), leaving out those the kernel never locks (mm/mlock.c): VM_SPECIAL mappings
    (VmFlags ``io``, ``de``, ``pf``, ``mm``: [vdso], [vvar], device memory) and the
    vsyscall gate. After mlockall(MCL_CURRENT | MCL_FUTURE) this list is empty."""
    out, head = [], None
    with open(f"/proc/{pid}/smaps") as f:
        for line in f:
            if line.startswith("VmFlags:"):
                flags = set(line.split()[1:])
                if "lo" not in flags and not flags & {"io", "de", "pf", "mm"} \
                        and not head.endswith("[vsyscall]"):
                    out.append(head)
            elif not line[:1].isupper():
                head = line.strip()
    return out


def busy_ns(pid: int | str, tid: int | str | None = None) -> int:
    """Nanoseconds a thread (default: the main thread) has spent on a CPU or waiting for
    one (/proc/PID/task/TID/schedstat: run time + run-queue wait), i.e. not asleep."""
    with open(f"/proc/{pid}/task/{tid or pid}/schedstat") as f:
        run, wait, _ = f.read().split()
    return int(run) + int(wait)


def sigkill_after_a_chunk(proc, path, delay_s: float, timeout_s: float = 5.0) -> dict[str, int]:
    """SIGKILL ``proc`` ``delay_s`` after its log ``path`` grew (for a writer that writes
    only when it closes a chunk, a growth is a chunk closed), so that the kill lands
    where a writer closing its chunks later than ``delay_s`` loses more than that.

    Returns ``kill_ns`` (CLOCK_MONOTONIC just before the signal), ``closed_after_ns`` (the
    chunk was closed after this: the size seen before the growth was read then) and
    ``busy_ns``: how long the writer's main thread ran or waited for a CPU from then to
    the kill, i.e. was not asleep between its drains (on a loaded machine, the part of a
    loss that is the machine's, not the writer's period)."""
    closed_after_ns, busy_at_closed = time.monotonic_ns(), busy_ns(proc.pid)
    size = os.stat(path).st_size
    t_end = time.monotonic() + timeout_s
    while True:
        time.sleep(0.0005)
        before_ns, busy0 = time.monotonic_ns(), busy_ns(proc.pid)
        if os.stat(path).st_size != size:
            break
        if time.monotonic() > t_end:
            raise AssertionError(f"{path} did not grow within {timeout_s} s ({size} bytes)")
        closed_after_ns, busy_at_closed = before_ns, busy0
    time.sleep(max(0.0, delay_s - (time.monotonic_ns() - closed_after_ns) * 1e-9))
    busy = busy_ns(proc.pid) - busy_at_closed
    kill_ns = time.monotonic_ns()
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    return {"kill_ns": kill_ns, "closed_after_ns": closed_after_ns, "busy_ns": busy}
