"""Judging one injection from the logs: the daemon's (ticks, supervisor events, CAN
frames) and the emulator's truth, against what ``csrc/gs_supervisor.h`` documents.

For each injection (``Injection``: a row of ``matrix`` at a point of the stride) the
judge computes the columns of the faultcheck table and says PASS or why not:

- *injected at*: the true stride fraction at the injection (emulator truth) must be
  within POINT_TOL of the point's;
- *detected*: every fault raised from the injection to the end of its reaction must
  be *justified* (its documented condition is visible in the logged inputs: a run of
  missing / invalid / out-of-range / unchanged / implausible samples, the estimator
  out of band, the node's heartbeats missing, an EMCY frame, error flags, a frame on
  the controller's ids, missed deadlines ...) and the first must be one the row
  expects (``Row.expect``; for a physical row, whatever the inputs justify; none);
- *latency*: from the first bad sample of the justifying run (or the injection, for
  the host's faults) to the detection, against ``matrix.bound_ticks`` (+ one tick:
  the loop uses tick k-1's samples at tick k) plus the documented delay of the
  path (HOST_PATH_S);
- *reaction*: the event's, against ``matrix.reaction_of``; a fade reaches zero torque
  within fade_s, with |dtau/dt| <= assist.tau_slew_nm_s and |d scale/dt| <=
  pi / (2 fade_s); a safe stop vents and zeroes the torque in the same tick;
- *overshoot*: the largest |commanded torque| from the detection to zero torque,
  beyond the largest of the joint's stride before (the estimator's 2 pi / omega), against
  one tick of slew; where nothing
  reacts (assistance goes on through the fault), beyond the larger of the stride before
  and the stride after the fault (``_overshoot``);
- *phase*: the phase of every joint stays finite and continuous (per tick within
  PHASE_JUMP_RAD of omega * dt) through the reaction, on the oscillators' memory;
- *logged*: the fault is in /supervisor/events (and the injection in the truth log);
- *back*: no ramp-in after the detection before an operator's ``assist on`` (after a
  safe stop: before ``reset`` and then ``assist on``), and assistance came back once
  the operator asked; after the wearer's stand alone (STOPPED, with
  ``supervisor.resume_after_stop``) a ramp-in by itself, once the wearer walks again.

Faults a row does not expect but the logs justify, and that come from the machine
rather than the fault -- ``stale`` because the Python emulator answered late, an
``overrun`` because the host stalled the RT loop, a valve's own watchdog EMCY because
it got no set-point in time -- fail the row, named as such (``late_answers``), so the
table shows which rows the host's load affected.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .matrix import Row, bound_ticks, joint_of, reaction_of

__all__ = ["Injection", "Context", "judge", "observed_until", "PHASE_JUMP_RAD", "POINT_TOL",
           "HOST_PATH_S"]

TWO_PI = 2 * math.pi
# a phase step at most a quarter of the push-off profile's 6.25 % sample spacing
# (2 pi / 16 / 4 = 0.098 rad) moves the profile torque by at most a quarter step
PHASE_JUMP_RAD = TWO_PI / 16 / 4
# the stride points span their gait phase +- 5 % (loading response is 0-12 %)
POINT_TOL = 0.05
DRAIN_S = 0.010           # gaitsync run's main loop period (run.DRAIN_S)
# the documented delay from the host's action to the loop's tick, beyond bound_ticks
HOST_PATH_S = {
    "op_stop": 2 * DRAIN_S,     # the control socket is served once per main-loop pass
    "term": 2 * DRAIN_S,        # the signal handler runs, the next pass queues TERM
    "bus_off": 0.0, "spoof": 0.0, "overrun": 0.0,
}
# missed deadlines the host causes anyway (VM stalls of up to ~50 ms: demo.write_config)
HOST_STALL_S = 0.050


OBSERVE_AFTER_S = 0.5     # a row's detections are looked for until t_clear + fade_s + this


def observed_until(t_clear_ns: int, fade_s: float) -> int:
    """The end of a row's observation window (CLOCK_MONOTONIC ns): every fault raised
    from the injection to here is the row's; a fault that outlasts its injection (an
    estimator still out of band) can be detected after the fault ended. The walk's
    operator does nothing before it (faultcheck.inject)."""
    return t_clear_ns + int((fade_s + OBSERVE_AFTER_S) * 1e9)


@dataclass
class Injection:
    """What the walk did for one row at one point (all times CLOCK_MONOTONIC ns)."""

    row: Row
    point: str
    target: float                      # stride fraction aimed at
    seed: int
    life: int                          # daemon life (log) at the injection
    t_inj: int
    t_clear: int = 0                   # the fault was ended (or the host's action over)
    t_end: int = 0                     # recovery over (or given up)
    recovered_s: float | None = None   # operator asked -> assisting again
    truth_q: dict[str, float] = field(default_factory=dict)
    extra: dict[str, Any] = field(default_factory=dict)   # hog t0/t1, rc, spoof ids...
    error: str | None = None           # the walk could not do it


@dataclass
class Context:
    """What the judge needs from the config: the supervisor's parameters (as the
    daemon builds them), ticks, slew limits, CAN ids of the nodes."""

    sup: Any
    tick_s: float
    fade_s: float
    slew: list[float]
    joints: list[str]
    ids: dict[str, dict[str, int]]     # node -> {"hb", "emcy", "tpdo"/"rpdo"}
    own_ids: set[int]                  # the controller's transmit ids
    valve_mask: int
    node_bits: dict[str, int]          # node -> supervisor node index
    watchdog_s: float
    insole_len: int = 6                # bytes of an insole TPDO (config/orthosis.dbc)

    @classmethod
    def of(cls, walk: Any) -> "Context":
        """From a Walk or a faultcheck.WalkRecord (``conf``, ``emu_conf``)."""
        from gaitsync import config as cf
        from gaitsync.devices.emulator import protocol_ids
        conf = walk.conf
        sup = cf.sup_params(conf)[0]
        ids = protocol_ids(dict(conf["nodes"]))
        own = {ids["_sync"]["sync"], ids["_sync"]["nmt"], ids["controller"]["hb"],
               ids["valve_l"]["rpdo"], ids["valve_r"]["rpdo"], ids["_sync"]["sync"] + 1}
        order = ["enc_l", "enc_r", "load_l", "load_r", "valve_l", "valve_r", "insole"]
        return cls(sup=sup, tick_s=1.0 / conf["loop"]["rate_hz"],
                   fade_s=conf["supervisor"]["fade_s"],
                   slew=[conf.joint_assist(j)["tau_slew_nm_s"] for j in conf["assist"]["joints"]],
                   joints=list(conf["assist"]["joints"]), ids=ids, own_ids=own,
                   valve_mask=int(sup.valve_node_mask),
                   node_bits={n: i for i, n in enumerate(order)},
                   watchdog_s=walk.emu_conf["emulator.valve"]["watchdog_s"])


# -- the logs, as arrays ---------------------------------------------------------------------
class Logs:
    """One daemon life's log and the walk's truth, with lookups by time."""

    def __init__(self, lg: Any, truth: Any, walk_offset_ns: int, ctx: Context):
        from gaitsync import logschema as ls
        self.lg, self.tr, self.ctx = lg, truth, ctx
        self.t = lg.ticks
        self.wake = self.t["t_wake_ns"].astype(np.int64)
        self.events = lg.events
        self.rx = lg.frames.get(ls.TOPIC_CAN_RX) if lg.frames else None
        self.offset = walk_offset_ns
        self.truth_mono = truth.log_time_ns - walk_offset_ns if truth is not None else None
        self.state_names = ls.STATE_NAMES
        # the supervisor's ticks since its last reset before this file's first tick: a
        # log rotated into run.0001.mcap ... starts with the supervisor's windows running
        # (follow_rotation sets it; 0: the file starts with the daemon)
        self.sup_ticks_before = 0

    def follow_rotation(self, prev: "Logs") -> None:
        """This file continues prev's life (the log rotated): carry the supervisor's tick
        count since its last reset, which places the windows' blocks (_block_phase)."""
        lo = _last_reset(prev, len(prev.t) - 1)
        self.sup_ticks_before = len(prev.t) - lo + (prev.sup_ticks_before if lo == 0 else 0)

    def index(self, t_ns: int) -> int:
        """First tick waking at or after t_ns."""
        return int(np.searchsorted(self.wake, t_ns))

    def jf(self, j: int, name: str) -> np.ndarray:
        return self.t[f"joints.{j}.{name}"]

    def truth_at(self, t_mono: int, key: str) -> float:
        tm = self.truth_mono
        if tm is None or not len(tm):
            return math.nan
        k = int(np.searchsorted(tm, t_mono))
        k = min(max(k, 1), len(tm) - 1)
        a, b = self.tr.tick[key][k - 1], self.tr.tick[key][k]
        if key.startswith("phase_"):           # interpolate the wrapped phase
            d = (b - a + math.pi) % TWO_PI - math.pi
            w = (t_mono - tm[k - 1]) / max(1, tm[k] - tm[k - 1])
            return float((a + d * min(max(w, 0.0), 1.0)) % TWO_PI)
        return float(a)

    def read_by(self, d: int) -> int:
        """The end of tick d's work: a frame received before it was read by tick d
        (the loop drains the bus after waking, so a frame can arrive after t_wake and
        still be read in that tick)."""
        return int(self.wake[d]) + max(0, int(self.t["compute_ns"][d]))

    def tick_reading(self, t_ns: int) -> int:
        """The tick that read a frame received at t_ns."""
        k = self.index(t_ns)
        return k - 1 if k > 0 and t_ns <= self.read_by(k - 1) else k

    def rx_of(self, can_id: int, t0: int, t1: int, length: int | None = None) -> np.ndarray:
        """Receive times (CLOCK_MONOTONIC ns) of frames with this id (and length) in
        [t0, t1]."""
        if self.rx is None or not len(self.rx):
            return np.zeros(0, np.int64)
        sel = (self.rx["can_id"] == can_id) & (self.rx["t_ns"] >= t0) & (self.rx["t_ns"] <= t1)
        if length is not None:
            sel &= self.rx["len"] == length
        return self.rx["t_ns"][sel].astype(np.int64)

    def rx_first_data(self, can_id: int, t0: int, t1: int) -> bytes | None:
        """The data of the first frame with this id in [t0, t1]."""
        if self.rx is None or not len(self.rx):
            return None
        sel = np.flatnonzero((self.rx["can_id"] == can_id) & (self.rx["t_ns"] >= t0) &
                             (self.rx["t_ns"] <= t1))
        return bytes(self.rx["data"][sel[0]]) if len(sel) else None


# -- is a detection justified by the logged inputs, and from when ----------------------------
def _run_start(bad: np.ndarray, end: int, allow_gaps: np.ndarray | None = None) -> int | None:
    """Start of the run of ``bad`` ticks ending at index ``end`` (inclusive); None if
    ``bad[end]`` is false. ``allow_gaps``: ticks that neither break nor extend it."""
    if end < 0 or end >= len(bad):
        return None
    k = end
    if not bad[k]:
        return None
    while k > 0 and (bad[k - 1] or (allow_gaps is not None and allow_gaps[k - 1])):
        k -= 1
    return k


def onset(L: Logs, fault: str, d: int, joint: int, node: str | None,
          hb_node: int | None = None) -> tuple[int | None, str, int]:
    """(tick index of the first bad sample of the run that justifies ``fault``
    detected at tick index d, or None if the logs do not justify it; a note; what the
    detector had counted at d: bad samples, or ticks for the faults counted in ticks --
    the figure its bound is about)."""
    k, note, count = _onset(L, fault, d, joint, node, hb_node)
    return k, note, (d - k + 1 if count is None and k is not None else (count or 0))


def _onset(L: Logs, fault: str, d: int, joint: int, node: str | None,
           hb_node: int | None) -> tuple[int | None, str, int | None]:
    c, t, sup = L.ctx, L.t, L.ctx.sup
    j = joint if joint is not None and joint >= 0 else 0
    lo = max(0, d - 20000)
    if fault == "stale":
        for n in (f"enc_{'lr'[j]}", f"load_{'lr'[j]}"):
            bit = 1 << c.node_bits[n]
            miss = (t["missing_mask"][lo:d + 1] & bit) != 0   # this tick's samples missing
            k = _run_start(miss, len(miss) - 1)
            if k is not None and len(miss) - k >= sup.stale_ticks:
                return lo + k, n, len(miss) - k
        # the insole: its frames in the log (of the right length: a wrong one is no sample)
        tp = c.ids["insole"]["tpdo"]
        last = L.rx_of(tp, int(L.wake[max(0, d - 5000)]), int(L.wake[d]), c.insole_len)
        gap = (L.wake[d] - (last[-1] if len(last) else L.wake[max(0, d - 5000)])) * 1e-9
        if gap >= (sup.stale_ticks * sup.insole_period_ticks - 1) * c.tick_s:
            start = last[-1] if len(last) else L.wake[max(0, d - 5000)]
            return L.index(int(start) + 1), "insole", None
        return None, "no run of missing samples", None
    if fault in ("invalid", "range", "rate", "stuck", "force"):
        a = L.jf(j, "meas_angle_rad")[lo:d + 1]
        f = L.jf(j, "force_n")[lo:d + 1]
        miss_a = (t["missing_mask"][lo:d + 1] & (1 << c.node_bits[f"enc_{'lr'[j]}"])) != 0
        miss_f = (t["missing_mask"][lo:d + 1] & (1 << c.node_bits[f"load_{'lr'[j]}"])) != 0
        e = len(a) - 1
        if fault == "invalid":
            for bad, what in ((np.isnan(a) & ~miss_a, "angle"), (np.isnan(f) & ~miss_f, "force")):
                k = _run_start(bad, e, allow_gaps=miss_a if what == "angle" else miss_f)
                if k is not None and bad[k:e + 1].sum() >= sup.invalid_ticks:
                    return lo + k, f"{what} NaN", int(bad[k:e + 1].sum())
            return None, "no run of invalid samples", None
        if fault == "range":
            bad_a = (a < sup.angle_min_rad) | (a > sup.angle_max_rad)
            bad_f = np.abs(f) > sup.force_max_n
            for bad, what in ((bad_a, "angle"), (bad_f, "force")):
                k = _run_start(bad, e, allow_gaps=np.isnan(a) if what == "angle" else np.isnan(f))
                if k is not None and bad[k:e + 1].sum() >= sup.range_ticks:
                    return lo + k, what, int(bad[k:e + 1].sum())
            return None, "no run of out-of-range samples", None
        if fault == "rate":
            ok = ~np.isnan(a)
            idx = np.flatnonzero(ok)
            if len(idx) < 2:
                return None, "no samples", None
            # the supervisor's clock: a sample's age is the ticks' dt added up from 0 since
            # the previous valid one (gs_supervisor.c prev_age_s), not the wake times, and
            # added in the same order: an encoder step of exactly rate_max x dt (1.5 deg
            # at 1 kHz) is decided by the last bit (a cumulative sum's difference is not)
            dts = t["dt_s"][lo:d + 1].tolist()
            age = np.array([sum(dts[p + 1:q + 1]) for p, q in zip(idx[:-1], idx[1:])])
            r = np.abs(np.diff(a[idx])) / np.maximum(age, 1e-9)
            bad = r > sup.rate_max_rad_s
            k = _run_start(bad, len(bad) - 1)
            if k is not None and len(bad) - k >= sup.rate_ticks:
                return lo + int(idx[k + 1]), f"{len(bad) - k} implausible rates", len(bad) - k
            return None, "no run of implausible rates", None
        if fault == "stuck":
            ok = ~np.isnan(a)
            idx = np.flatnonzero(ok)
            if not len(idx):
                return None, "no samples", None
            last_change = idx[0]
            for p, q in zip(idx[:-1], idx[1:]):
                if a[q] != a[p]:
                    last_change = q
            if e - last_change >= sup.stuck_ticks - 1:
                k = lo + int(last_change) + 1
                # STUCK waits for another joint's motion (gs_supervisor.h): a joint that
                # stood still while the others did too is timed from when it could be
                # told from a stand (the soak's load_offset_drift: "837 ms, bound 302"
                # for a still ankle whose other leg moved again 540 ms after it stopped)
                m0 = _others_moving_since(L, j, d)
                if m0 is not None:
                    k = max(k, m0 - sup.stuck_ticks + 1)
                return k, "unchanged angle", None
            return None, f"the angle changed {e - last_change} ticks before", None
        # force: |force - previous tick's command| > force_err on fresh samples
        cmd = L.jf(j, "force_cmd_n")[lo:d + 1]
        prev = np.concatenate([[np.nan], cmd[:-1]])
        bad = ~np.isnan(f) & (np.abs(f - prev) > sup.force_err_n)
        k = _run_start(bad, e, allow_gaps=np.isnan(f))
        if k is not None and bad[k:e + 1].sum() >= sup.force_ticks:
            return lo + k, "force not following", int(bad[k:e + 1].sum())
        return None, "no run of force errors", None
    if fault in ("est_omega", "est_amplitude", "est_tracking"):
        # the estimator's outputs of tick k-1 are the supervisor's inputs at tick k; a
        # tick where the joint had not moved by stop_range within stuck_ticks holds the
        # count (gs_supervisor.h): count the moving ones
        lo = _last_reset(L, d)
        if fault == "est_tracking":
            # the angle's motion the estimate does not explain, over the learnt amplitude
            bad = _track_ratios(L, j, lo, d + 1) > sup.track_ratio
        elif fault == "est_omega":
            w = L.jf(j, "omega_rad_s")[lo:d + 1]     # what the supervisor saw in each tick
            bad = (w < sup.omega_min_rad_s) | (w > sup.omega_max_rad_s) | np.isnan(w)
        else:
            bad = ~(np.abs(L.jf(j, "amplitude_rad")[lo:d + 1]) >= sup.amp_min_rad)
        moving = _moving(L, j, lo, d + 1)
        k = _run_start(bad, len(bad) - 1)
        if k is None:
            return None, "estimator in band", None
        counted = int(moving[k:].sum())
        if counted >= sup.est_ticks:
            return lo + k, "estimator out of band", counted
        return None, f"out of band {counted} moving ticks only", None
    if fault == "stopped":
        # the anchor (the angle at the last motion) depends on every sample since the
        # supervisor's last reset: start there
        lo = _last_reset(L, d)
        still = _still_runs(L, j, lo, d + 1)
        if still[-1] >= sup.stop_ticks:
            return d - int(still[-1]) + 1, "no motion", int(still[-1])
        return None, f"the joint moved {int(still[-1])} ticks before", None
    if fault == "hb_lost":
        # the event names the node (its supervisor index) in ``value``: hb_node
        names = {i: k for k, i in c.node_bits.items()}
        cand = [names[hb_node]] if hb_node is not None and hb_node in names else list(c.node_bits)
        for n in cand:
            if n is None or n not in c.ids:
                continue
            hb = L.rx_of(c.ids[n]["hb"], int(L.wake[lo]), int(L.wake[d]))
            since = (L.wake[d] - (hb[-1] if len(hb) else L.wake[lo])) * 1e-9
            if since > sup.hb_timeout_ticks * c.tick_s - c.tick_s:
                return L.index(int(hb[-1]) + 1) if len(hb) else lo, f"{n}: no heartbeat", None
        return None, "heartbeats arrived", None
    if fault == "emcy":
        for n, i in c.ids.items():
            if "emcy" in i and n in c.node_bits:
                got = L.rx_of(i["emcy"], int(L.wake[max(0, d - 2)]), L.read_by(d))
                if len(got):
                    return L.tick_reading(int(got[0])), n, None
        return None, "no EMCY frame", None
    if fault == "bus_error":
        return (d, "error flags", 1) if t["bus_err_flags"][d] & (2 | 4 | 8) else (None, "no flags", None)
    if fault == "bus_off":
        return (d, "peer gone", 1) if t["bus_err_flags"][d] & (1 | 16) else (None, "no flags", None)
    if fault == "spoof":
        for i in c.own_ids:
            got = L.rx_of(i, int(L.wake[max(0, d - 2)]), L.read_by(d))
            if len(got):
                return L.tick_reading(int(got[0])), f"id 0x{i:03x}", None
        return None, "no frame on our ids", None
    if fault == "overrun":
        # missed deadlines in a row: ticks skipped before each tick, plus one for a
        # previous tick whose work overran (gs_supervisor.h OVERRUN)
        lo2 = max(1, d - 2 * sup.overrun_ticks - 2)
        sk = t["skipped_now"][lo2:d + 1].astype(np.int64)
        ov = (t["overrun_run"][lo2 - 1:d] > 0).astype(np.int64)
        m = sk + ov
        k = _run_start(m > 0, len(m) - 1)
        if k is not None and (m[k:].sum() >= sup.overrun_ticks or
                              t["overrun_run"][d - 1] >= sup.overrun_ticks):
            return lo2 + k, f"{int(m[k:].sum())} missed deadlines", None
        return None, "no run of missed deadlines", None
    if fault in ("op_stop", "term"):
        return d, "command", None
    return None, f"no rule for {fault}", None


def _last_reset(L: Logs, d: int) -> int:
    """Index of the first tick the supervisor looked at the joints after it last
    started from scratch (the log's start or an operator reset out of a safe stop,
    then waiting for the nodes: it looks at no sample while waiting), at or before d."""
    waiting = L.state_names.index("waiting")
    st = L.t["state"][:d + 1]
    k = np.flatnonzero((st[1:] != waiting) & (st[:-1] == waiting))
    # the tick that left waiting (logged with its new state) still looked at no sample:
    # the supervisor detects with the state it had at the start of the tick
    return int(k[-1]) + 2 if len(k) else 0


def _still_runs(L: Logs, j: int, lo: int, hi: int) -> np.ndarray:
    """The supervisor's still_run of joint j for ticks lo..hi-1 (ticks since the joint
    last moved by stop_range), from lo on (a start of the supervisor: _last_reset)."""
    a = L.jf(j, "meas_angle_rad")[lo:hi]
    out = np.zeros(len(a), np.int64)
    anchor, have, still = 0.0, False, 0
    rng = L.ctx.sup.stop_range_rad
    for k, v in enumerate(a.tolist()):
        if v == v and (not have or abs(v - anchor) > rng):
            anchor, have, still = v, True, 0
        still += 1
        out[k] = still
    return out


def _moving(L: Logs, j: int, lo: int, hi: int) -> np.ndarray:
    """The supervisor's j->moving of joint j for ticks lo..hi-1, from lo on (a start of
    the supervisor: _last_reset): the range of the valid angles over the last
    stuck_ticks, kept as GS_SUP_MOVE_BLOCKS blocks of floor(stuck_ticks / blocks) ticks
    (gs_supervisor.c motion_window, the same blocks: the window's length varies by up to
    one block, and the judge must count the ticks the C counted)."""
    blocks = 8                                   # GS_SUP_MOVE_BLOCKS
    n = max(1, L.ctx.sup.stuck_ticks // blocks)
    rng = L.ctx.sup.stop_range_rad
    a = L.jf(j, "meas_angle_rad")[lo:hi]
    out = np.zeros(len(a), bool)
    mn, mx, cnt = [0.0] * blocks, [0.0] * blocks, [0] * blocks
    blk, age = _block_phase(L, lo, n, blocks)
    for k, v in enumerate(a.tolist()):
        age += 1
        if age > n:
            blk = (blk + 1) % blocks
            cnt[blk] = 0
            age = 1
        if v == v:
            if cnt[blk] == 0 or v < mn[blk]:
                mn[blk] = v
            if cnt[blk] == 0 or v > mx[blk]:
                mx[blk] = v
            cnt[blk] += 1
        filled = [i for i in range(blocks) if cnt[i] > 0]
        out[k] = bool(filled) and max(mx[i] for i in filled) - min(mn[i] for i in filled) >= rng
    return out


def _others_moving_since(L: Logs, j: int, d: int) -> int | None:
    """The tick from which the supervisor's others_moving held for joint j up to tick d
    (gs_supervisor.c: another joint moved by stop_range within the window, from the
    motion windows of the tick before); None with one joint (STUCK does not wait)."""
    others = [o for o in range(len(L.ctx.joints)) if o != j]
    if not others or d < 1:
        return None
    r = _last_reset(L, d)
    if r >= d:
        return None
    mv = np.zeros(d - r, bool)
    for o in others:
        mv |= _moving(L, o, r, d)          # ticks r .. d-1: what tick r+1 .. d looked at
    m = _run_start(mv, len(mv) - 1)
    return None if m is None else r + m + 1


def _block_phase(L: Logs, lo: int, n_len: int, nb: int) -> tuple[int, int]:
    """(block, age) of a supervisor window (blocks of n_len ticks, nb of them) before tick
    lo: zero at a reset; where the file starts with the windows running (a rotated log,
    lo 0), where the supervisor's tick count since its reset puts them. The blocks'
    contents from before the file are not in it: the replay equals the C's once the
    window has turned over (nb * n_len ticks); their order fixes the sums' rounding."""
    c = L.sup_ticks_before if lo == 0 else 0
    if c <= 0:
        return 0, 0
    return ((c - 1) // n_len) % nb, (c - 1) % n_len + 1


def _track_ratios(L: Logs, j: int, lo: int, hi: int) -> np.ndarray:
    """EST_TRACK's statistic of joint j for ticks lo..hi-1, from lo on (a start of the
    supervisor: _last_reset): gs_supervisor.c track_window's blocks and arithmetic, in its
    order (the same doubles: a ratio at the threshold is decided as the C decided it)."""
    nb = 8                                       # GS_SUP_TRACK_BLOCKS
    sup = L.ctx.sup
    n_len = sup.track_window_ticks // nb
    xs = L.jf(j, "meas_angle_rad")[lo:hi].tolist()
    ys = L.jf(j, "theta_hat_rad")[lo:hi].tolist()
    amps = np.abs(L.jf(j, "amplitude_rad")[lo:hi]).tolist()
    sx, sy, sxx, syy, sxy = ([0.0] * nb for _ in range(5))
    amin, cnt, ticks = [0.0] * nb, [0] * nb, [0] * nb
    blk, age = _block_phase(L, lo, n_len, nb)
    out = np.zeros(len(xs))
    for k, (x, y, a) in enumerate(zip(xs, ys, amps)):
        age += 1
        if age > n_len:
            blk = (blk + 1) % nb
            sx[blk] = sy[blk] = sxx[blk] = syy[blk] = sxy[blk] = 0.0
            cnt[blk] = ticks[blk] = 0
            age = 1
        if ticks[blk] == 0 or not a >= amin[blk]:
            amin[blk] = 0.0 if a != a else a
        ticks[blk] += 1
        if math.isfinite(x) and math.isfinite(y):
            sx[blk] += x
            sy[blk] += y
            sxx[blk] += x * x
            syy[blk] += y * y
            sxy[blk] += x * y
            cnt[blk] += 1
        tx = ty = txx = tyy = txy = 0.0
        n, amp = 0, math.inf
        for b in range(nb):
            if ticks[b] <= 0:
                continue
            tx += sx[b]
            ty += sy[b]
            txx += sxx[b]
            tyy += syy[b]
            txy += sxy[b]
            n += cnt[b]
            amp = min(amp, amin[b])
        amp = max(amp, sup.amp_min_rad)
        if 2 * n < sup.track_window_ticks or not amp > 0:
            continue
        mx, my = tx / n, ty / n
        vx, vy, c = txx / n - mx * mx, tyy / n - my * my, txy / n - mx * my
        vu = vx - c * c / vy if c > 0 and vy > 0 else vx
        out[k] = math.sqrt(vu if vu > 0 else 0.0) / amp
    return out


def _emcy_code(L: Logs, ev: dict[str, Any]) -> int | None:
    """The error code of the EMCY frame that raised ``ev`` (bytes 0-1, little-endian)."""
    d = ev["d"]
    for n, i in L.ctx.ids.items():
        if "emcy" in i:
            data = L.rx_first_data(i["emcy"], int(L.wake[max(0, d - 2)]), L.read_by(d))
            if data:
                return data[0] | data[1] << 8
    return None


def _emulator_silent(L: Logs, d: int) -> bool:
    """Every sensor node's samples missed the stale_ticks SYNCs before tick d together:
    the emulator's process did not answer (a fault injected into one node silences that
    node only)."""
    c = L.ctx
    bits = 0
    for n in ("enc_l", "enc_r", "load_l", "load_r"):
        bits |= 1 << c.node_bits[n]
    lo = max(0, d - c.sup.stale_ticks + 1)
    return bool(np.all((L.t["missing_mask"][lo:d + 1] & bits) == bits))


def _is_valve(L: Logs, fault: str, ev: dict[str, Any], d: int) -> bool:
    c = L.ctx
    if fault == "hb_lost":
        return bool(c.valve_mask & (1 << int(ev["value"])))
    if fault == "emcy":
        for n in ("valve_l", "valve_r"):
            if len(L.rx_of(c.ids[n]["emcy"], int(L.wake[max(0, d - 2)]), L.read_by(d))):
                return True
    return False


# -- the judge ---------------------------------------------------------------------------------
def judge(inj: Injection, L: Logs, L_next: Logs | None = None,
          until_ns: int | None = None) -> dict[str, Any]:
    """The table row of one injection; ``L`` the log of the life injected into,
    ``L_next`` the next life's (sigterm / sigkill); ``until_ns``: the next injection, where
    this row's observation window ends at the latest (a soak injects again once assisting:
    the spoof after a flood was not the flood's)."""
    row, c = inj.row, L.ctx
    res: dict[str, Any] = {"fault": row.name, "point": inj.point, "seed": inj.seed,
                           "target": round(inj.target, 3), "source": row.source}
    why: list[str] = []
    if inj.error:
        # the walk could not assist steadily before it: the emulator's late answers
        # (stale) are what stops it on a loaded machine
        res.update(result="FAIL", why=inj.error,
                   late_answers="stale" in inj.error and "before the injection" in inj.error)
        return res
    # the stride point, from the truth
    leg = "r" if row.node.endswith("_r") else "l"
    ph = L.truth_at(inj.t_inj, f"phase_{leg}_rad")
    frac = ph / TWO_PI if math.isfinite(ph) else math.nan
    res["injected_at"] = round(frac, 3)
    miss = abs((frac - inj.target + 0.5) % 1.0 - 0.5) if math.isfinite(frac) else math.inf
    if miss > POINT_TOL:
        why.append(f"injected at {frac:.2f} of the stride, not {inj.target:.2f}")
    i0 = L.index(inj.t_inj)
    s_names = L.state_names
    if 0 < i0 <= len(L.t) and s_names[L.t["state"][i0 - 1]] != "assist":
        why.append(f"not assisting at the injection ({s_names[L.t['state'][i0 - 1]]})")
    if 0 < i0 <= len(L.t):
        why += _on_the_fundamental(L, i0 - 1, inj.t_inj)
    if row.kind == "sigkill":
        return _judge_kill(inj, L, L_next, res, why)
    if i0 >= len(L.t) or i0 == 0:
        res.update(result="FAIL", why="the injection is outside the daemon's log")
        return res
    evs = _row_faults(L, inj, until_ns)
    detected: list[dict[str, Any]] = []
    for e in evs:
        for name in e["fault"].split(","):
            detected.append({**e, "fault": name})
    res["detected"] = ",".join(dict.fromkeys(e["fault"] for e in detected)) or "-"
    justified, unjustified, late = [], [], []
    for e in detected:
        d = L.index(int(e["t_ns"]))
        k, note, count = onset(L, e["fault"], d, e["joint"], row.node or None,
                               int(e["value"]) if e["fault"] == "hb_lost" else None)
        e["onset"], e["note"], e["d"], e["count"] = k, note, d, count
        (justified if k is not None else unjustified).append(e)
    for e in unjustified:
        why.append(f"{e['fault']} raised without its condition in the log ({e['note']})")
    first = detected[0] if detected else None
    stood_at = None          # STOPPED's tick, where the wearer stood before the fault's detector
    expect = set(row.expect)
    if row.kind == "hog":
        # what a stall of this length must raise with this config: overrun once it is
        # longer than overrun_ticks; the valves' EMCY too once longer than their watchdog
        stall = (inj.extra.get("t1", inj.t_inj) - inj.t_inj) * 1e-9
        expect = ({"overrun"} if stall >= c.sup.overrun_ticks * c.tick_s else set()) | \
                 ({"emcy"} if stall > c.watchdog_s else set())
        res["expect"] = ",".join(sorted(expect)) or "none"
    if row.physical:
        expect = {e["fault"] for e in justified}
    if first is None:
        if row.expect:
            why.append(f"nothing detected (expected {' or '.join(row.expect)})")
    else:
        same_tick = [e for e in detected if e["d"] == first["d"]]
        if not expect & {e["fault"] for e in same_tick}:
            culprit = same_tick[0]
            code = _emcy_code(L, culprit) if culprit["fault"] == "emcy" else None
            if culprit["fault"] == "stale" and (culprit["note"] != row.node or
                                                _emulator_silent(L, culprit["d"])):
                late.append(culprit["note"])
                why.append(f"late_answers: stale {culprit['note']} (the emulator answered "
                           f"late) before what the row expects "
                           f"({' or '.join(sorted(expect)) or 'nothing'})")
            elif culprit["fault"] == "overrun" and row.kind != "hog":
                late.append("host stall")
                why.append(f"late_answers: overrun ({culprit['note']}: the host stalled the "
                           f"RT loop) before what the row expects "
                           f"({' or '.join(sorted(expect)) or 'nothing'})")
            elif code in (0x8250, 0x8130):
                late.append("valve watchdog")
                why.append(f"late_answers: a valve's own watchdog (EMCY 0x{code:04x}: no set-"
                           f"point or controller heartbeat within its watchdog: the host or the emulator "
                           f"stalled) before what the row expects "
                           f"({' or '.join(sorted(expect)) or 'nothing'})")
            elif culprit["fault"] == "stopped" and _wearer_stood(L, culprit["d"]):
                # the wearer (stop_and_go) stood before the fault's own detector could act:
                # STOPPED's fade is the right reaction, and the row says so instead
                res["wearer_stopped"] = True
                stood_at = culprit["d"]
            else:
                why.append(f"{culprit['fault']} detected, expected "
                           f"{' or '.join(sorted(expect)) or 'nothing'}")
    res["late_answers"] = bool(late)

    # the primary detection: the first expected one
    prim = next((e for e in detected if e["fault"] in expect), None)
    if prim is not None:
        d = prim["d"]
        f = prim["fault"]
        # the host's faults are timed from the action, except a spoofer's frames: from
        # the first one the daemon received (its log has them)
        host = row.kind not in ("emulator", "spoof")
        # + 1: a sample answering SYNC k is the input of tick k + 1
        b_ticks = bound_ticks(c.sup, f) + 1
        if f == "stale" and prim["note"] != "insole":
            b_ticks = c.sup.stale_ticks + 1         # the insole's bound is the longer one
        if host:
            # from the host's action, in wall-clock time; the path's own documented delay
            # on top (for the hub: the time the kernel took to take it down, measured)
            t0 = inj.t_inj
            bound_s = b_ticks * c.tick_s + HOST_PATH_S.get(f, 0.0) + \
                max(0, inj.extra.get("t_action", t0) - t0) * 1e-9
            if row.kind == "hog":
                t0, bound_s = inj.t_inj, (inj.extra["t1"] - inj.t_inj) * 1e-9 + b_ticks * c.tick_s
            lat = (int(L.wake[d]) - t0) * 1e-9
            late = lat > bound_s + 1e-9
        else:
            # from the first bad sample, in the supervisor's ticks (executed ticks: a tick
            # the loop skipped after a host stall is not a sample)
            k0 = prim["onset"] if prim["onset"] is not None else d   # unjustified: said above
            lat = prim["count"] * c.tick_s
            bound_s = b_ticks * c.tick_s
            late = prim["count"] > b_ticks
            res["latency_wall_ms"] = round((int(L.wake[d]) - int(L.wake[k0])) * 1e-6, 1)
        res["latency_ms"] = round(lat * 1e3, 1)
        res["bound_ms"] = round(bound_s * 1e3, 1)
        res["from_injection_ms"] = round((int(L.wake[d]) - inj.t_inj) * 1e-6, 1)
        if late:
            why.append(f"{f} detected {lat * 1e3:.1f} ms after its first bad sample, bound "
                       f"{bound_s * 1e3:.1f} ms")
        want = reaction_of(f, _is_valve(L, f, prim, d))
        # the strongest reaction of that tick is what the supervisor did
        got = "safe_stop" if any(e["reaction"] == "safe_stop" for e in detected
                                 if e["d"] == d) else prim["reaction"]
        res["reaction"] = got
        if prim["reaction"] != want:
            why.append(f"{f}: reaction {prim['reaction']}, documented {want}")
        why += _reaction(L, d, got, res)
    elif not row.expect and not expect:
        res["reaction"] = "none"
        if stood_at is None:
            why += _no_reaction(L, i0, L.index(inj.t_clear), res)
        else:
            # nothing to react to until the wearer stood: then STOPPED's fade, judged as
            # a fade (the soak's floods had failed "assistance changed without a fault")
            why += _no_reaction(L, i0, max(i0, stood_at - 1), res)
            res["reaction"] = "none; the wearer's stop: fade"
            why += _reaction(L, stood_at, "fade", res)
    if row.kind == "flood":
        # the loop kept its deadlines under the flood (beyond what the host stalls anyway)
        i1 = L.index(inj.extra.get("t1", inj.t_clear))
        missed = int(L.t["skipped"][i1 - 1] - L.t["skipped"][i0] +
                     L.t["overruns"][i1 - 1] - L.t["overruns"][i0]) if i1 > i0 else 0
        res["missed_deadlines"] = missed
        if missed > HOST_STALL_S / c.tick_s:
            why.append(f"{missed} deadlines missed under the flood")
    # the log holds it
    logged = prim is not None or not (row.expect or expect)
    if row.kind == "emulator" and inj.extra.get("truth_faults") == 0:
        why.append("the truth log does not hold the injected fault")
        logged = False
    res["logged"] = logged
    # phase continuity through the reaction
    z = res.pop("_zero_index", None)
    end = z if z is not None else L.index(inj.t_clear)
    res["phase"] = _phase_ok(L, max(0, i0 - 1), min(max(i0, end), _stand_start(L, i0, end)))
    if res["phase"] != "ok":
        why.append(f"phase: {res['phase']}")
    # overshoot (commanded torque)
    over, ref = _overshoot(inj, L, i0, end, reacted=z is not None,
                           d=prim["d"] if prim is not None else stood_at)
    res["overshoot_nm"] = round(over, 2)
    if over > max(c.slew) * c.tick_s + 1e-9:
        why.append(f"torque overshoot {over:.2f} N m over {ref}")
    # back only when it should
    if prim is not None and row.kind not in ("sigterm",):
        raised = {e["fault"] for e in detected if e["d"] == prim["d"]}
        why += _came_back(inj, L, prim, res, raised)
    elif row.kind == "sigterm":
        if inj.extra.get("rc") != 0:
            why.append(f"the daemon exited {inj.extra.get('rc')} after SIGTERM")
        why += _new_life_waits(inj, L_next, res)
    elif inj.recovered_s is None and not row.expect and prim is None and not expect:
        res["back"] = "never left"
    if why and not res["late_answers"] and row.kind != "hog" and \
            any(e["fault"] == "overrun" for e in detected):
        # the host stalled the RT loop during the row (OVERRUN raised): what failed may be
        # the machine's (a fade stretched by the stalls, 1.33 s for 1 s) -- said, and
        # injected again by faultcheck --retries
        res["late_answers"] = True
        why.append("late_answers: overrun during the row (the host stalled the RT loop)")
    res.update(result="PASS" if not why else "FAIL", why="; ".join(why))
    return res


def _row_faults(L: Logs, inj: Injection, until_ns: int | None = None) -> list[dict[str, Any]]:
    """The fault events of the row's observation window: from the injection (a tick
    early: a sample answering SYNC k is tick k+1's) to observed_until, or to the next
    injection if that comes first."""
    c = L.ctx
    end = observed_until(inj.t_clear, c.fade_s)
    if until_ns is not None:
        end = min(end, until_ns)
    return [e for e in L.events if e["kind"] == "fault"
            and inj.t_inj - c.tick_s * 1e9 <= e["t_ns"] <= end]


def _wearer_stood(L: Logs, d: int) -> bool:
    """Whether the truth log says the wearer stood (walking false) at some tick of the
    stop_ticks before tick d (STOPPED's own window)."""
    return _stand_start(L, max(0, d - int(L.ctx.sup.stop_ticks)), d) < d


def _peak_tau(L: Logs, a: int, b: int, joints: Any = None) -> float:
    """The largest |commanded torque| of any joint (or of ``joints``) over ticks a..b-1
    (0 if none)."""
    a = max(0, a)
    if b <= a:
        return 0.0
    js = range(len(L.ctx.joints)) if joints is None else joints
    return float(np.max(np.abs(np.stack([L.jf(j, "tau_cmd_nm")[a:b] for j in js]))))


def _overshoot(inj: Injection, L: Logs, i0: int, end: int, reacted: bool,
               d: int | None = None) -> tuple[float, str]:
    """(the largest |commanded torque| beyond the reference up to ``end``, what the
    reference is). A reaction (fade, safe stop) must only take torque away: from the
    detection ``d`` on, no joint above its own stride before it (the assistance's stride,
    2 pi / omega: what the fade's hold in csrc/gs_assist.h holds to). Until the detection the
    assistance goes on as designed, following the gait stride by stride (a fault found
    by STOPPED 2.5 s after the injection, in the 60-minute soak's stop_and_go walks, had
    strides 0.4-1.9 N m above the one before the injection: 133 of 266 rows failed on
    it); the latency figure is what judges that time. Without a reaction the assistance goes on for
    the whole fault (5 s for a gain), and its torque follows the gait stride by stride as
    designed -- with the first-harmonic amplitude between walk_amp_zero_deg and
    walk_amp_full_deg (a wearer who starts walking again, stop_and_go) a fault-free
    demo's consecutive strides peaked at 5.2 then 13.8 N m -- so one stride before is
    no bound for it: the reference is the larger of the stride before the injection and
    the stride after the fault ended, both fault-free assistance at that gait."""
    freq = inj.truth_q.get("freq_hz", 1.0) or 1.0
    stride = int(1e9 / freq)
    if reacted and d is not None and d >= i0:
        # per joint, against its own assistance's stride before the detection: 1.5 x the
        # estimator's 2 pi / omega at the detection tick, in ticks, as the fade's hold in
        # csrc/gs_assist.c takes it (stride_peak; the truth's stride is no stride of the
        # assistance when the wearer stood while the oscillators ran on)
        over = 0.0
        for j in range(len(L.ctx.joints)):
            n = _assist_stride_ticks(float(L.jf(j, "omega_rad_s")[d]), float(L.t["dt_s"][d]))
            over = max(over, _peak_tau(L, d, max(d + 1, end + 1), (j,))
                       - _peak_tau(L, d - n, d, (j,)))
        return max(0.0, over), "the stride before the detection"
    ref = _peak_tau(L, L.index(inj.t_inj - stride), i0)
    what = "the stride before"
    if not reacted:
        a, b = L.index(inj.t_clear), L.index(inj.t_clear + stride)
        assist = L.state_names.index("assist")
        if b < len(L.t) and b > a and np.all(L.t["state"][a:b] == assist):
            after = _peak_tau(L, a, b)
            if after > ref:
                ref, what = after, "the stride after the fault"
    return max(0.0, _peak_tau(L, i0, max(i0 + 1, end + 1)) - ref), what


def _assist_stride_ticks(omega: float, dt: float) -> int:
    """The ticks of the assistance's stride that the fade's hold looks back on (the C's
    own count: csrc/gs_assist.h gs_assist_hold_ticks, 1.5 x 2 pi / omega)."""
    from gaitsync._ffi import lib
    return int(lib.gs_assist_hold_ticks(omega, dt))


def _on_the_fundamental(L: Logs, k: int, t_mono: int) -> list[str]:
    """The row starts from a walk the estimator follows: each joint's omega at tick k
    nearer the gait's true frequency than its second harmonic or its sub-harmonic
    (within a factor sqrt 2, the geometric midpoint). An injection into assistance timed
    on a wrong harmonic judges the fault on a broken start (the matrix found both ankles
    on 2x the gait after a vibrating insole, assisting for 15 s)."""
    f = L.truth_at(t_mono, "freq_hz")
    if not (f > 0.1):                  # the wearer stands: no gait frequency to compare
        return []
    out = []
    for j, name in enumerate(L.ctx.joints):
        ratio = float(L.jf(j, "omega_rad_s")[k]) / (TWO_PI * f)
        if not (2 ** -0.5 < ratio < 2 ** 0.5):
            out.append(f"estimator: {name} omega x{ratio:.2f} the gait's at the injection")
    return out


def _reaction(L: Logs, d: int, got: str, res: dict[str, Any]) -> list[str]:
    c, t, why = L.ctx, L.t, []
    n = len(c.joints)
    tau = np.stack([L.jf(j, "tau_cmd_nm") for j in range(n)])
    if got == "safe_stop":
        vents = all(L.jf(j, "valve_mode")[d] == 0 for j in range(n))
        if L.state_names[t["state"][d]] != "safe_stop" or not vents or np.any(tau[:, d] != 0):
            why.append("safe stop: not vented with zero torque in the detection tick")
        res["to_zero_ms"] = 0.0
        res["_zero_index"] = d
        res["max_dtau"] = 0.0
        return why
    # zero for good: faded out (transparent, or a safe stop that came on top)
    done = np.isin(t["state"][d:], [L.state_names.index("transparent"),
                                    L.state_names.index("safe_stop")])
    zero = np.flatnonzero(np.all(np.abs(tau[:, d:]) <= 1e-9, axis=0) & done)
    if not len(zero):
        why.append("fade: the torque never reached zero")
        return why
    z = d + int(zero[0])
    res["_zero_index"] = z
    res["to_zero_ms"] = round((L.wake[z] - L.wake[d]) * 1e-6, 1)
    if (L.wake[z] - L.wake[d]) * 1e-9 > c.fade_s + 2 * c.tick_s:
        why.append(f"fade: zero torque {res['to_zero_ms']} ms after the detection, "
                   f"fade_s {c.fade_s * 1e3:.0f} ms")
    # a safe stop raised during the fade (another fault: the hub's BUS_OFF a few ms after
    # its STALE) takes over: it vents and zeroes the torque in its own tick, as a safe stop
    # must; the fade's bounds hold up to the tick before it
    stop = np.flatnonzero(t["state"][d:z + 1] == L.state_names.index("safe_stop"))
    if len(stop) and d + int(stop[0]) == z:
        res["reaction"] = "fade, then safe_stop"
        if not all(L.jf(j, "valve_mode")[z] == 0 for j in range(n)):
            why.append("safe stop during the fade: not vented in its tick")
        z -= 1
    w = slice(max(0, d - 10), z + 1)
    dt = t["dt_s"][w][1:]
    rates = np.abs(np.diff(tau[:, w], axis=1)) / dt
    res["max_dtau"] = round(float(rates.max()) if rates.size else 0.0, 1)
    res["slew_bound"] = max(c.slew)
    for j in range(n):
        if rates[j].size and rates[j].max() > c.slew[j] + 1e-6:
            why.append(f"fade: |dtau/dt| {rates[j].max():.1f} > {c.slew[j]:g} N m/s ({c.joints[j]})")
    sc = t["scale"][d:z + 1]
    srate = np.abs(np.diff(sc)) / t["dt_s"][d + 1:z + 1] if len(sc) > 1 else np.zeros(0)
    if srate.size and srate.max() > math.pi / (2 * c.fade_s) * (1 + 1e-6) + 1e-9:
        why.append(f"fade: |d scale/dt| {srate.max():.3f} > pi / (2 fade_s)")
    return why


def _no_reaction(L: Logs, i0: int, i1: int, res: dict[str, Any]) -> list[str]:
    t = L.t
    sc = t["scale"][i0:i1 + 1]
    st = t["state"][i0:i1 + 1]
    res["to_zero_ms"] = None
    if len(sc) and (sc.min() < 0.999 or np.any(st != L.state_names.index("assist"))):
        return [f"assistance changed without a fault (scale down to {sc.min():.2f})"]
    return []


def _stand_start(L: Logs, i0: int, i1: int) -> int:
    """The first tick in i0..i1 at which the truth says the wearer stands (i1 if none): a
    stand ends the gait phase the memory carries (the next walk is re-timed on its first
    event, csrc/gs_gait.h), so continuity is judged up to it."""
    for k in range(i0, i1 + 1, 20):
        if L.truth_at(int(L.wake[min(k, len(L.wake) - 1)]), "walking") == 0.0:
            return max(i0, k - 20)
    return i1


def _phase_ok(L: Logs, i0: int, i1: int) -> str:
    t = L.t
    for j in range(len(L.ctx.joints)):
        ph = L.jf(j, "phase_rad")[i0:i1 + 1]
        w = L.jf(j, "omega_rad_s")[i0:i1 + 1]
        if not np.all(np.isfinite(ph)):
            return f"{L.ctx.joints[j]}: NaN phase"
        if len(ph) < 2:
            continue
        dev = (np.diff(ph) + math.pi) % TWO_PI - math.pi - w[1:] * t["dt_s"][i0 + 1:i1 + 1]
        if np.max(np.abs(dev)) > PHASE_JUMP_RAD:
            return f"{L.ctx.joints[j]}: jump of {np.max(np.abs(dev)):.3f} rad"
    return "ok"


def _commands(L: Logs, after_ns: int) -> list[tuple[int, str]]:
    return [(int(e["t_ns"]), e["fault"]) for e in L.events
            if e["kind"] == "command" and e["t_ns"] >= after_ns]


def _came_back(inj: Injection, L: Logs, prim: dict[str, Any], res: dict[str, Any],
               raised: set[str]) -> list[str]:
    """Whether assistance came back as it should after the detection ``prim``; ``raised``:
    the faults raised in its tick (STOPPED alone, with resume_after_stop, keeps the
    operator's request: gs_supervisor.h)."""
    t, d = L.t, prim["d"]
    assisting = np.isin(t["state"][d + 1:], [L.state_names.index("ramp_in"),
                                             L.state_names.index("assist")])
    cmds = _commands(L, int(L.wake[d]))
    if inj.recovered_s is None:
        res["back"] = "no"
        return [f"assistance did not come back within {inj.extra.get('recover_timeout_s')} s "
                f"of the operator's script"]
    if not assisting.any():
        return ["the walk recovered but this log shows no ramp-in"]
    res["back_s"] = round(inj.recovered_s, 1)
    k = d + 1 + int(np.flatnonzero(assisting)[0])
    t_back = int(L.wake[k])
    on = [c for c in cmds if c[1] == "assist_on" and c[0] <= t_back]
    reset = [c for c in cmds if c[1] == "reset" and c[0] <= t_back]
    safe = L.state_names[t["state"][d]] == "safe_stop" or "safe_stop" in res.get("reaction", "")
    why = []
    if not on and L.ctx.sup.resume_after_stop and raised == {"stopped"}:
        # resume_after_stop (gs_supervisor.h): the stand's fade kept the operator's
        # request; the ramp-in must wait for the wearer to walk again
        res["back"] = "resumed"
        if not L.truth_at(t_back, "walking") > 0:
            why.append("assistance resumed while the wearer stood")
        return why
    if not on:
        why.append("assistance came back without an operator's assist on")
    elif safe and not (reset and reset[0][0] <= on[-1][0]):
        why.append("assistance came back after a safe stop without an operator's reset")
    res["back"] = "operator" if not why else "by itself"
    return why


def _new_life_waits(inj: Injection, L_next: Logs | None, res: dict[str, Any]) -> list[str]:
    """After a restart: the new daemon assists only after an assist on."""
    if L_next is None:
        return ["no log of the daemon started after it"]
    t = L_next.t
    assisting = np.flatnonzero(np.isin(t["state"], [L_next.state_names.index("ramp_in"),
                                                    L_next.state_names.index("assist")]))
    if not len(assisting):
        res["back"] = "no"
        return ["the restarted daemon never assisted"]
    t_back = int(L_next.wake[assisting[0]])
    on = [c for c in _commands(L_next, 0) if c[1] == "assist_on" and c[0] <= t_back]
    res["back"] = "operator" if on else "by itself"
    if inj.recovered_s is not None:
        res["back_s"] = round(inj.recovered_s, 1)
    return [] if on else ["the restarted daemon assisted without an operator's assist on"]


def _judge_kill(inj: Injection, L: Logs, L_next: Logs | None, res: dict[str, Any],
                why: list[str]) -> dict[str, Any]:
    """SIGKILL: no detection in the daemon (it is gone); the valves' own watchdog vents
    them; the log is readable with at most LOSS_BOUND_S lost; the next life waits."""
    from .durability import LOSS_BOUND_S, VENT_SLACK_S
    c = L.ctx
    lost = (inj.t_inj - int(L.wake[-1])) * 1e-9
    res["detected"] = "valves' watchdog"
    res["lost_ms"] = round(lost * 1e3, 1)
    if lost > LOSS_BOUND_S:
        why.append(f"the log lost {lost * 1e3:.0f} ms > {LOSS_BOUND_S * 1e3:.0f} ms")
    if inj.extra.get("mcap_error"):
        why.append(f"mcap's reader: {inj.extra['mcap_error']}")
    vent = inj.extra.get("vent_silent_ms", {})
    res["latency_ms"] = max(vent.values()) if vent and None not in vent.values() else None
    res["bound_ms"] = round((c.watchdog_s + VENT_SLACK_S) * 1e3, 1)
    res["reaction"] = "vent"
    res["to_zero_ms"] = inj.extra.get("vent_after_kill_ms")
    if not vent or None in vent.values():
        why.append("the valves did not vent on their own")
    elif max(vent.values()) > res["bound_ms"]:
        why.append(f"a valve vented {max(vent.values())} ms after its last set-point")
    res["logged"] = inj.extra.get("mcap_error") is None
    res["phase"] = _phase_ok(L, max(0, L.index(inj.t_inj) - 200), len(L.t) - 1)
    res["overshoot_nm"] = 0.0
    why += _new_life_waits(inj, L_next, res)
    res.update(result="PASS" if not why else "FAIL", why="; ".join(why))
    return res
