"""What the kernel says about a running process, read from /proc: its threads by name,
their status lines (VmLck, SigBlk, ...), scheduling policy and priority. For tests that
check the daemon's real-time set-up as the kernel applied it, not as the daemon reports it."""
from __future__ import annotations

import os
import signal

__all__ = ["threads", "status", "kib", "sched", "blocked_signals", "blockable_signals",
           "unlocked_mappings"]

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
