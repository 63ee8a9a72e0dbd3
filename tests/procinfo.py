"""What the kernel says about a running process, read from /proc: its threads by name,
their status lines (VmLck, SigBlk, ...), scheduling policy and priority. For tests that
check the daemon's real-time set-up as the kernel applied it, not as the daemon reports it."""
from __future__ import annotations

import os
import signal
import time

__all__ = ["threads", "status", "kib", "sched", "blocked_signals", "blockable_signals",
           "unlocked_mappings", "switch_ins", "state", "sigkill_after_a_chunk"]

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


def switch_ins(pid: int | str, tid: int | str | None = None) -> int:
    """How many times the kernel has switched the thread (default: the main thread) in
    (/proc/PID/task/TID/schedstat, third field)."""
    with open(f"/proc/{pid}/task/{tid or pid}/schedstat") as f:
        return int(f.read().split()[2])


def state(pid: int | str, tid: int | str | None = None) -> str:
    """The thread's state letter: R running, S sleeping (interruptible), D disk, ..."""
    with open(f"/proc/{pid}/task/{tid or pid}/stat") as f:
        return f.read().rsplit(")", 1)[1].split()[0]


def _last_pass(samples: list[tuple[int, int, str]]) -> int | None:
    """The latest sample time after which the thread was switched in and later seen
    asleep (S): a whole pass of its loop ran after it. None: no such pass."""
    for i in range(len(samples) - 1, 0, -1):
        if samples[i][2] == "S":
            ran = [t for t, n, _ in samples[:i] if n < samples[i][1]]
            if ran:
                return ran[-1]
    return None


def sigkill_after_a_chunk(proc, path, delay_s: float, timeout_s: float = 5.0) -> dict[str, int]:
    """SIGKILL ``proc`` ``delay_s`` after its log ``path`` grew (for a writer that writes
    only when it closes a chunk, a growth is a chunk closed), so that the kill lands
    where a writer closing its chunks later than ``delay_s`` loses more than that.

    Meanwhile the threads that write the log (all but the RT thread) are watched in
    /proc: ``last_drain_ns`` is the latest moment after which each of them that was
    busy was switched in and then seen asleep again, i.e. made a whole pass of its loop
    (drain, close the chunks if chunk_ms is up, write). A writer whose loop runs every
    P closes its chunks at most chunk_ms + P apart; on a loaded machine (run-queue and
    disk waits, the VM's vCPU stolen) its loop runs late, and ``kill_ns -
    last_drain_ns`` is how late: a SIGKILL loses at most chunk_ms + (kill_ns -
    last_drain_ns), which is chunk_ms + P when it runs freely. Returns ``kill_ns``
    (CLOCK_MONOTONIC just before the signal) and ``last_drain_ns``."""
    from gaitsync.rtloop import RT_THREAD_NAME
    size = os.stat(path).st_size
    t_end = time.monotonic() + timeout_s
    while True:
        before_ns = time.monotonic_ns()
        if os.stat(path).st_size != size:
            break
        if time.monotonic() > t_end:
            raise AssertionError(f"{path} did not grow within {timeout_s} s ({size} bytes)")
        closed_after_ns = before_ns                  # the chunk was closed after this
        time.sleep(0.0005)
    grew_ns = time.monotonic_ns()
    tids = [t for t, name in threads(proc.pid).items() if name != RT_THREAD_NAME]
    samples: dict[int, list[tuple[int, int, str]]] = {t: [] for t in tids}
    while True:
        t = time.monotonic_ns()
        for tid in tids:                             # (time, switch-ins, then state)
            try:
                samples[tid].append((t, switch_ins(proc.pid, tid), state(proc.pid, tid)))
            except OSError:                          # the thread ended
                pass
        if t - grew_ns >= delay_s * 1e9:
            break
        time.sleep(0.0005)
    kill_ns = time.monotonic_ns()
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    last = kill_ns
    for s in samples.values():
        busy = len({n for _, n, _ in s}) > 1 or any(st != "S" for _, _, st in s)
        if busy:                                     # an idle, sleeping thread holds nothing
            seen = _last_pass(s)
            last = min(last, seen if seen is not None else closed_after_ns)
    return {"kill_ns": kill_ns, "last_drain_ns": last if last < kill_ns else closed_after_ns}
