"""Python handle of the C real-time loop (csrc/gs_loop.h).

``RtLoop(conf)`` builds ``gs_loop_params_t`` from a validated ``Config``, owns the
loop's memory (allocated and zeroed once, before the thread starts), and gives
batch access to the three rings. Nothing here runs per tick: Python drains the
rings in batches of up to ``BATCH`` records per cffi call.

With ``loop.cpu`` set, ``start`` first moves every thread of this process off that
CPU (threads created later inherit the mask), then the RT thread pins itself to
it: the RT CPU is left to the RT thread, so a wake-up never waits for the
daemon's own Python side to leave the kernel (this kernel may be PREEMPT_NONE).
With ``loop.cpu_dma_latency_us`` >= 0 it also holds a PM QoS request on
/dev/cpu_dma_latency (as cyclictest does) until ``close``.
"""
from __future__ import annotations

import math
import os
from typing import Any

from gaitsync._ffi import check, ffi, lib

__all__ = ["RtLoop", "loop_params", "BATCH", "other_cpus", "keep_off_cpu",
           "set_process_affinity", "request_cpu_latency", "PM_QOS_DEVICE", "RT_THREAD_NAME"]

BATCH = 512
SIDES = {"left": 0, "right": 1}


def loop_params(conf: Any) -> Any:
    """``gs_loop_params_t *`` from a validated config."""
    from gaitsync import config as cf
    from gaitsync.bus.protocol import NodeIds
    p = ffi.new("gs_loop_params_t *")
    url = conf["bus"]["url"].encode()     # a virtual: URL is refused by config validation
    p.url = url
    hz = conf["loop"]["rate_hz"]
    p.tick_ns = round(1e9 / hz)
    p.phase_ns = conf["loop"]["phase_us"] * 1000 if conf["loop"]["phase_us"] >= 0 else -1
    p.priority = conf["loop"]["priority"]
    p.cpu = conf["loop"]["cpu"]
    p.lock_memory = int(conf["loop"]["lock_memory"])
    joints = conf["assist"]["joints"]
    p.n_joints = len(joints)
    for j, name in enumerate(joints):
        p.joint_side[j] = SIDES[name]
        p.assist[j] = cf.assist_params(conf, name)[0]
        p.gait[j] = cf.gait_params(conf["estimator"], name)[0]
    p.hb_period_ticks = max(1, round(conf["bus"]["heartbeat_ms"] * hz / 1000))
    p.nmt_period_ticks = max(1, round(0.5 * hz))
    p.log_frames = int(conf["logging"]["frames"])
    p.tick_ring = conf["loop"]["ring_ticks"]
    p.frame_ring = conf["loop"]["ring_frames"]
    p.event_ring = 1024
    ids = NodeIds.from_mapping(conf["nodes"])
    p.nodes.controller = ids.controller
    p.nodes.enc = [ids.enc_l, ids.enc_r]
    p.nodes.load = [ids.load_l, ids.load_r]
    p.nodes.valve = [ids.valve_l, ids.valve_r]
    p.nodes.insole = ids.insole
    p.sup = cf.sup_params(conf)[0]
    p.switch_fade_s = conf["supervisor"]["fade_s"]   # `ctl set` cross-fades like a fade-out
    return p


def other_cpus(cpu: int) -> set[int] | None:
    """The CPUs this process may use other than ``cpu`` (None: no pinning asked, or
    ``cpu`` is the only one allowed, so there is nowhere else to go)."""
    if cpu < 0:
        return None
    rest = os.sched_getaffinity(0) - {cpu}
    return rest or None


def set_process_affinity(pid: int | str, cpus: set[int]) -> None:
    """Every thread of process ``pid`` ("self": this one) onto ``cpus``; threads it
    starts later inherit their creator's mask."""
    try:
        tids = os.listdir(f"/proc/{pid}/task")
    except FileNotFoundError:
        return                                    # already gone
    for tid in tids:
        try:
            os.sched_setaffinity(int(tid), cpus)
        except (ProcessLookupError, PermissionError):
            pass                                  # thread gone / not ours to move


def keep_off_cpu(cpu: int) -> set[int] | None:
    """Move every thread of this process off ``cpu``; return the new mask (None:
    nothing changed)."""
    rest = other_cpus(cpu)
    if rest is not None:
        set_process_affinity("self", rest)
    return rest


PM_QOS_DEVICE = "/dev/cpu_dma_latency"
RT_THREAD_NAME = "gaitsync-rt"      # the RT thread's comm (csrc/gs_loop.h GS_LOOP_THREAD_NAME)


def request_cpu_latency(us: int, device: str = PM_QOS_DEVICE) -> tuple[Any, str | None]:
    """Hold a PM QoS request: no CPU idle state with an exit latency above ``us``
    (0: idle CPUs poll) for as long as the returned file stays open. (file, None),
    or (None, why not)."""
    import struct
    try:
        f = open(os.open(device, os.O_WRONLY | os.O_CLOEXEC), "wb", buffering=0)  # no O_CREAT
    except OSError as exc:
        return None, f"{device}: {exc.strerror}"
    try:
        f.write(struct.pack("=i", us))
    except OSError as exc:
        f.close()
        return None, f"{device}: {exc.strerror}"
    return f, None


class RtLoop:
    """The C loop: init (opens the bus), start, command, drain, stop, close."""

    def __init__(self, conf: Any):
        self.params = loop_params(conf)
        self._mem = ffi.new("char[]", lib.gs_loop_sizeof())
        self.ptr = ffi.cast("gs_loop_t *", self._mem)
        url = ffi.string(self.params.url).decode()
        check(lib.gs_loop_init(self.ptr, self.params), f"opening the RT loop on {url}")
        self.set_level(conf["assist"]["level"])
        self._ticks = ffi.new("gs_tick_t[]", BATCH)
        self._frames = ffi.new("gs_frame_rec_t[]", BATCH * 8)
        self._events = ffi.new("gs_event_t[]", 64)
        self._status = ffi.new("gs_loop_status_t *")
        self.tick_size = ffi.sizeof("gs_tick_t")
        self.cpu_dma_latency_us = conf["loop"]["cpu_dma_latency_us"]
        self._pm_qos: Any = None
        self.warnings: list[str] = []

    def start(self) -> None:
        """Start the RT thread. ``warnings`` then lists what was asked and refused
        (beyond the C loop's own status: SCHED_FIFO, mlockall, pinning)."""
        keep_off_cpu(self.params.cpu)
        us = self.cpu_dma_latency_us
        if us >= 0 and self._pm_qos is None:
            self._pm_qos, why = request_cpu_latency(us)
            if why:
                self.warnings.append(f"loop.cpu_dma_latency_us = {us} not applied ({why}): "
                                     f"CPUs may sleep in deep idle states; expect larger "
                                     f"wake-up latencies")
        check(lib.gs_loop_start(self.ptr), "starting the RT thread")

    def stop(self) -> None:
        lib.gs_loop_stop(self.ptr)

    def close(self) -> None:
        lib.gs_loop_close(self.ptr)
        if self._pm_qos is not None:
            self._pm_qos.close()                 # drops the PM QoS request
            self._pm_qos = None

    def command(self, bits: int) -> None:
        lib.gs_loop_command(self.ptr, bits)

    def set_level(self, level: float) -> None:
        if not math.isfinite(level):
            raise ValueError("level must be finite")
        lib.gs_loop_set_level(self.ptr, float(level))

    def set_offsets(self, joint: int, angle_offset_rad: float, force_offset_n: float) -> None:
        """Calibration offsets of a joint, from the next tick on."""
        lib.gs_loop_set_offsets(self.ptr, joint, float(angle_offset_rad), float(force_offset_n))

    def set_vent(self, mask: int) -> None:
        """Vent these joints' valves for a tare (bit j; 0 ends it)."""
        lib.gs_loop_set_vent(self.ptr, mask)

    def set_params(self, mask: int, assist: list[Any], gait: Any) -> int:
        """Post a runtime parameter change (gs_loop_set_params); returns its gs_err_t."""
        arr = ffi.new("gs_assist_params_t[]", max(1, len(assist)))
        for j, p in enumerate(assist):
            arr[j] = p[0]
        return lib.gs_loop_set_params(self.ptr, mask, arr, gait if gait is not None else ffi.NULL)

    def status(self) -> Any:
        lib.gs_loop_status(self.ptr, self._status)
        return self._status

    def pop_ticks(self) -> tuple[Any, int]:
        """(buffer, n): the first n records of the buffer are new (valid until the next call)."""
        return self._ticks, lib.gs_loop_pop_ticks(self.ptr, self._ticks, BATCH)

    def pop_frames(self) -> tuple[Any, int]:
        return self._frames, lib.gs_loop_pop_frames(self.ptr, self._frames, BATCH * 8)

    def pop_events(self) -> tuple[Any, int]:
        return self._events, lib.gs_loop_pop_events(self.ptr, self._events, 64)
