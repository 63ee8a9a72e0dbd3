"""The safety supervisor through cffi with synthetic inputs, fault by fault: each
fault is detected within its stated bound in ticks, gets its reaction, and a fade
is smooth (|dscale/dt| <= pi / (2 fade_s) + 1e-9) and ends at zero within fade_s;
ramp-in and fades are raised cosines, sample by sample."""
from __future__ import annotations

import math
import pathlib

import numpy as np
import pytest

from gaitsync._ffi import ffi, lib

TICK = 0.001
FADE_S = 0.5
RAMP_S = 0.4
N_NODES = 6          # enc L/R, load L/R, valve L/R
VALVES = 0b110000
OMEGA = 2 * math.pi  # 1 Hz gait


def params(**over):
    p = ffi.new("gs_sup_params_t *")
    d = dict(tick_s=TICK, ramp_s=RAMP_S, fade_s=FADE_S, level_max=1.0, level_rate_per_s=2.0,
             n_joints=2, n_nodes=N_NODES, valve_node_mask=VALVES, hb_timeout_ticks=250,
             hb_boot_ticks=2000, insole_used=0, insole_period_ticks=10, stale_ticks=5,
             invalid_ticks=3, range_ticks=2, stuck_ticks=100, rate_ticks=3, est_ticks=50,
             stop_ticks=1500, force_ticks=100, overrun_ticks=5, converge_ticks=500,
             angle_min_rad=-0.8, angle_max_rad=0.8, rate_max_rad_s=20.0, force_max_n=800.0,
             force_err_n=100.0, omega_min_rad_s=2.0, omega_max_rad_s=12.0, amp_min_rad=0.05,
             stop_range_rad=0.03, track_window_ticks=1000, track_ratio=0.6)
    d.update(over)
    for k, v in d.items():
        setattr(p, k, v)
    return p


class Harness:
    """A walking wearer: sinusoidal ankles, heartbeats every 100 ms, fresh data."""

    def __init__(self, **over):
        self.p = params(**over)
        self.s = ffi.new("gs_supervisor_t *")
        assert lib.gs_supervisor_init(self.s, self.p) == lib.GS_OK
        self.inp = ffi.new("gs_sup_input_t *")
        self.out = ffi.new("gs_sup_output_t *")
        self.k = 0
        self.level = 1.0
        self.history: list[tuple[int, int, float, int]] = []   # tick, state, scale, faults
        self.events: list[dict] = []
        self.mutate = None
        self.t_inj = -1          # tick of a one-off injection (fault_case)
        self.amp = 0.3           # the gait's (and the estimate's) amplitude, rad

    def step(self, cmd: int = 0):
        i = self.inp
        t = self.k * TICK
        i.dt_s = TICK
        i.hb_rx_mask = (1 << N_NODES) - 1 if self.k % 100 == 0 else 0
        i.hb_op_mask = (1 << N_NODES) - 1
        i.insole_fresh = 1
        i.bus_err_flags = 0
        i.overrun_run = 0
        i.cmd = cmd
        i.level_target = self.level
        for j in range(2):
            ji = i.joints[j]
            ji.angle_rad = self.amp * math.sin(OMEGA * t + j * math.pi)
            ji.theta_hat_rad = ji.angle_rad          # an estimate that follows the angle
            ji.force_n = 0.0
            ji.force_cmd_n = 0.0
            ji.omega_rad_s = OMEGA
            ji.amplitude_rad = self.amp
            ji.angle_fresh = 1
            ji.force_fresh = 1
            ji.converged = 1
        if self.mutate:
            self.mutate(self, i)
        assert lib.gs_supervisor_step(self.s, i, self.out) == lib.GS_OK
        o = self.out
        for e in o.events[0:o.n_events]:
            self.events.append(dict(tick=e.tick, kind=e.kind, fault=e.fault, joint=e.joint,
                                    reaction=e.reaction, to=e.to_state))
        self.history.append((self.k, o.state, o.scale, o.faults))
        self.k += 1
        return o

    def run(self, n: int, cmd_first: int = 0):
        for m in range(n):
            self.step(cmd_first if m == 0 else 0)

    def assisting(self):
        """Walk until learning is done, ask for assistance, finish the ramp."""
        self.run(600)
        assert self.out.state == lib.GS_SUP_LEARNING and self.out.ready
        self.run(int(RAMP_S / TICK) + 5, cmd_first=lib.GS_CMD_ASSIST_ON)
        assert self.out.state == lib.GS_SUP_ASSIST and self.out.scale == 1.0


def max_rate(hist, start):
    scales = [h[2] for h in hist if h[0] >= start]
    return max((abs(b - a) / TICK for a, b in zip(scales, scales[1:])), default=0.0)


def test_bad_params_refused():
    s = ffi.new("gs_supervisor_t *")
    assert lib.gs_supervisor_init(s, params(fade_s=0.0)) == lib.GS_E_PARAM
    assert lib.gs_supervisor_init(s, params(n_joints=3)) == lib.GS_E_RANGE
    assert lib.gs_supervisor_init(s, params(omega_min_rad_s=13.0)) == lib.GS_E_PARAM
    assert lib.gs_supervisor_init(s, params(track_ratio=0.0)) == lib.GS_E_PARAM
    assert lib.gs_supervisor_init(s, params(track_window_ticks=7)) == lib.GS_E_PARAM
    assert lib.gs_supervisor_init(s, params(resume_after_stop=2)) == lib.GS_E_PARAM


def test_waiting_learning_ramp_assist_and_smooth_ramp():
    h = Harness()
    h.step()
    assert h.out.state == lib.GS_SUP_LEARNING    # all heartbeats in the first tick
    h.run(100)
    assert not h.out.ready                        # convergence criterion not yet met
    h.step(lib.GS_CMD_ASSIST_ON)
    h.run(400)
    assert h.out.ready
    start = h.k
    h.run(int(RAMP_S / TICK) + 5)
    assert h.out.state == lib.GS_SUP_ASSIST and h.out.scale == 1.0
    assert max_rate(h.history, start) <= math.pi / (2 * RAMP_S) + 1e-9


def test_waits_for_every_node_and_reports_a_node_never_seen():
    def no_valve_r(h, i):
        i.hb_rx_mask &= ~(1 << 5)
    h = Harness(hb_boot_ticks=300)
    h.mutate = no_valve_r
    h.run(400)
    assert h.out.state == lib.GS_SUP_WAITING
    assert h.out.faults & lib.GS_FAULT_HB_LOST
    ev = [e for e in h.events if e["fault"] == lib.GS_FAULT_HB_LOST]
    assert ev and ev[0]["tick"] == 301           # first tick after the boot grace


def fault_case(name):
    """(mutate(h, i) applied from injection on, expected bit, expected reaction)."""
    def angle(value):
        def m(h, i):
            i.joints[0].angle_rad = value
        return m

    def hold(h, i):
        i.joints[0].angle_rad = 0.123
    cases = {
        "stale": (lambda h, i: setattr(i.joints[0], "angle_fresh", 0), lib.GS_FAULT_STALE,
                  lib.GS_REACT_FADE),
        "nan": (angle(math.nan), lib.GS_FAULT_INVALID, lib.GS_REACT_FADE),
        "range": (angle(1.5), lib.GS_FAULT_RANGE, lib.GS_REACT_SAFE_STOP),
        "stuck": (hold, lib.GS_FAULT_STUCK, lib.GS_REACT_FADE),
        "rate": (lambda h, i: setattr(i.joints[0], "angle_rad", 0.5 if h.k % 2 else -0.5),
                 lib.GS_FAULT_RATE, lib.GS_REACT_FADE),
        "omega": (lambda h, i: setattr(i.joints[1], "omega_rad_s", 20.0),
                  lib.GS_FAULT_EST_OMEGA, lib.GS_REACT_FADE),
        "amplitude": (lambda h, i: setattr(i.joints[1], "amplitude_rad", 0.01),
                      lib.GS_FAULT_EST_AMPL, lib.GS_REACT_FADE),
        "force": (lambda h, i: setattr(i.joints[0], "force_n", 300.0), lib.GS_FAULT_FORCE,
                  lib.GS_REACT_SAFE_STOP),
        "overrun": (lambda h, i: setattr(i, "overrun_run", 5), lib.GS_FAULT_OVERRUN,
                    lib.GS_REACT_FADE),
        "bus_error": (lambda h, i: setattr(i, "bus_err_flags", 2), lib.GS_FAULT_BUS_ERROR,
                      lib.GS_REACT_FADE),
        "bus_off": (lambda h, i: setattr(i, "bus_err_flags", 1), lib.GS_FAULT_BUS_OFF,
                    lib.GS_REACT_SAFE_STOP),
        "hb_encoder": (lambda h, i: setattr(i, "hb_rx_mask", i.hb_rx_mask & ~1),
                       lib.GS_FAULT_HB_LOST, lib.GS_REACT_FADE),
        "hb_valve": (lambda h, i: setattr(i, "hb_rx_mask", i.hb_rx_mask & ~(1 << 4)),
                     lib.GS_FAULT_HB_LOST, lib.GS_REACT_SAFE_STOP),
        # EMCY 0x8250 (RPDO timeout) from node 4, a valve that vented itself; from node 0
        # (an encoder) a fade; both once, as a node sends it
        "emcy_valve": (lambda h, i: (setattr(i, "emcy_mask", 1 << 4 if h.k == h.t_inj else 0),
                                     setattr(i, "emcy_code", 0x8250)),
                       lib.GS_FAULT_EMCY, lib.GS_REACT_SAFE_STOP),
        "emcy_encoder": (lambda h, i: (setattr(i, "emcy_mask", 1 if h.k == h.t_inj else 0),
                                       setattr(i, "emcy_code", 0x5000)),
                         lib.GS_FAULT_EMCY, lib.GS_REACT_FADE),
        # one frame on the controller's own ids (another master, a spoofer)
        "spoof": (lambda h, i: setattr(i, "spoof_rx", 1 if h.k == h.t_inj else 0),
                  lib.GS_FAULT_SPOOF, lib.GS_REACT_SAFE_STOP),
    }
    return cases[name]


@pytest.mark.parametrize("name", ["stale", "nan", "range", "stuck", "rate", "omega",
                                  "amplitude", "force", "overrun", "bus_error", "bus_off",
                                  "hb_encoder", "hb_valve", "emcy_valve", "emcy_encoder",
                                  "spoof"])
def test_fault_detected_within_bound_with_its_reaction(name):
    mutate, bit, reaction = fault_case(name)
    h = Harness()
    h.assisting()
    inject = h.t_inj = h.k
    h.mutate = mutate
    bound = lib.gs_sup_bound_ticks(h.p, bit)
    # heartbeats: the last one arrived at the latest multiple of 100 before injection
    extra = inject % 100 if bit == lib.GS_FAULT_HB_LOST else 0
    h.run(bound + extra + int(FADE_S / TICK) + 10)
    ev = [e for e in h.events if e["kind"] == lib.GS_EV_FAULT and e["fault"] == bit]
    assert ev, f"{name}: not detected"
    detected_after = ev[0]["tick"] - (inject + 1)      # supervisor ticks count from 1
    assert 0 <= detected_after < bound + extra, (name, detected_after, bound)
    assert ev[0]["reaction"] == reaction
    assert bin(h.out.faults_latched).count("1") >= 1
    if reaction == lib.GS_REACT_SAFE_STOP:
        assert h.out.state == lib.GS_SUP_SAFE_STOP and h.out.vent == 1 and h.out.scale == 0
    else:
        assert h.out.state == lib.GS_SUP_TRANSPARENT and h.out.scale == 0
        fade = [t for t, st, sc, f in h.history if st == lib.GS_SUP_FADE_OUT]
        assert fade and len(fade) <= FADE_S / TICK + 1          # ends within the fade time
        assert max_rate(h.history, inject) <= math.pi / (2 * FADE_S) + 1e-9   # smooth


def test_input_faults_switch_the_joint_to_memory():
    h = Harness()
    h.assisting()
    h.mutate = fault_case("stuck")[0]
    h.run(50)
    assert h.out.use_memory[0] == 0                 # not yet detected
    h.run(60)
    assert h.out.use_memory[0] == 1 and h.out.use_memory[1] == 0


def test_wearer_stops_walking():
    h = Harness(stop_ticks=800)
    h.assisting()
    inject = h.k

    def stand(h, i):
        for j in range(2):
            i.joints[j].angle_rad = 0.05 + 0.001 * math.sin(h.k)   # tremor, no gait
    h.mutate = stand
    h.run(800 + 600)
    ev = [e for e in h.events if e["fault"] == lib.GS_FAULT_STOPPED]
    assert ev and ev[0]["tick"] - inject <= 800 + 1
    assert h.out.state == lib.GS_SUP_TRANSPARENT


def _stand(h, i):
    for j in range(2):
        i.joints[j].angle_rad = 0.05 + 0.001 * math.sin(h.k)   # tremor, no gait


def _ramp_ins(h, after):
    return [e["tick"] for e in h.events if e["kind"] == lib.GS_EV_STATE
            and e["to"] == lib.GS_SUP_RAMP_IN and e["tick"] > after]


def test_after_a_stand_assistance_resumes_when_the_wearer_walks():
    """resume_after_stop (gs_supervisor.h): STOPPED's fade keeps the operator's request;
    no ramp-in while the wearer stands (however long), one by itself once the wearer
    walks and the estimate has been in band for converge_ticks; without the key the
    operator has to ask again."""
    for resume in (1, 0):
        h = Harness(stop_ticks=800, resume_after_stop=resume)
        h.assisting()
        stand_at = h.k
        h.mutate = _stand
        h.run(800 + 3000)                             # stopped, faded, then stands on
        assert h.out.state == lib.GS_SUP_TRANSPARENT
        assert not _ramp_ins(h, stand_at)
        assert h.out.assist_requested == resume and h.out.resuming == resume
        walk_at = h.k
        h.mutate = None
        h.run(500 + 50)
        back = _ramp_ins(h, walk_at)
        if resume:
            # converge_ticks of walking, from the first tick that moved by stop_range
            assert back and back[0] - walk_at <= 500 + 2, back
            assert h.out.resuming == 0
        else:
            assert not back


def test_the_estimators_catching_up_does_not_end_the_resumption():
    """A wearer who walks on during the stand's fade moves the joint before the estimate
    has caught up: the estimator's own fault (EST_AMPL here; faultcheck's wearer_stop
    rows raised EST_TRACK 0.6-0.9 s into the fade) only delays the ramp-in, which waits
    for the estimate to be in band for converge_ticks."""
    h = Harness(stop_ticks=800, resume_after_stop=1)
    h.assisting()
    h.mutate = _stand
    h.run(800 + 100)                                  # stopped, fading
    assert h.out.state == lib.GS_SUP_FADE_OUT and h.out.resuming == 1

    def catching_up(h, i):
        for j in range(2):
            i.joints[j].amplitude_rad = 0.01          # walks; the estimate not yet
    h.mutate = catching_up
    at = h.k
    h.run(300)
    assert _faults_raised(h, lib.GS_FAULT_EST_AMPL, at)
    assert h.out.resuming == 1 and h.out.assist_requested == 1
    h.mutate = None
    caught_up = h.k
    h.run(1000 + 500 + 50)
    back = _ramp_ins(h, caught_up)
    # in band for converge_ticks, once EST_TRACK's window (1000 ticks) no longer holds
    # the walk that the estimate did not follow
    assert back and back[0] - caught_up <= 1000 + 500 + 2, back


def test_a_fault_while_resuming_takes_the_request_back():
    """Only the wearer's stand keeps the request: a sensor fault raised after STOPPED's
    fade (STALE), or the operator's assist off, ends the resumption; and a fade that is
    not a stand's (EST_AMPL) never keeps it."""
    def stale(h, i):
        _stand(h, i)
        i.joints[0].angle_fresh = 0
    for during in (stale, "assist_off"):
        h = Harness(stop_ticks=800, resume_after_stop=1)
        h.assisting()
        h.mutate = _stand
        h.run(800 + 1500)
        assert h.out.resuming == 1
        if during == "assist_off":
            h.step(lib.GS_CMD_ASSIST_OFF)
        else:
            h.mutate = during
            h.run(20)
        assert h.out.resuming == 0 and h.out.assist_requested == 0
        walk_at = h.k
        h.mutate = None
        h.run(2000)
        assert not _ramp_ins(h, walk_at), during
    h = Harness(resume_after_stop=1)
    h.assisting()

    def collapse(h, i):
        for j in range(2):
            i.joints[j].amplitude_rad = 0.01
    h.mutate = collapse
    h.run(100)
    assert h.out.state == lib.GS_SUP_FADE_OUT and h.out.assist_requested == 0
    h.mutate = None
    walk_at = h.k
    h.run(2000)
    assert not _ramp_ins(h, walk_at)


def test_operator_stop_latches_until_reset_and_assist_needs_the_operator():
    h = Harness()
    h.assisting()
    h.step(lib.GS_CMD_STOP)
    assert h.out.state == lib.GS_SUP_SAFE_STOP and h.out.vent == 1 and h.out.scale == 0.0
    h.step(lib.GS_CMD_ASSIST_ON)                      # refused while stopped
    assert h.events[-1]["kind"] == lib.GS_EV_REFUSED
    h.run(2000)
    assert h.out.state == lib.GS_SUP_SAFE_STOP        # latched: time does not clear it
    h.step(lib.GS_CMD_RESET)
    h.run(1000)
    assert h.out.state == lib.GS_SUP_LEARNING and h.out.ready
    assert h.out.faults_latched == 0
    h.run(1000)
    assert h.out.state == lib.GS_SUP_LEARNING         # never resumes by itself


def test_term_fades_out_and_refuses_assist():
    h = Harness()
    h.assisting()
    start = h.k
    h.step(lib.GS_CMD_TERM)
    assert h.out.state == lib.GS_SUP_FADE_OUT
    h.run(int(FADE_S / TICK) + 1)
    assert h.out.state == lib.GS_SUP_TRANSPARENT and h.out.scale == 0.0
    assert max_rate(h.history, start) <= math.pi / (2 * FADE_S) + 1e-9
    h.step(lib.GS_CMD_ASSIST_ON)
    assert h.events[-1]["kind"] == lib.GS_EV_REFUSED


def test_fault_fade_needs_operator_to_resume_and_fade_from_partial_ramp():
    h = Harness()
    h.run(600)
    h.run(200, cmd_first=lib.GS_CMD_ASSIST_ON)       # half-way up the ramp
    assert h.out.state == lib.GS_SUP_RAMP_IN and 0 < h.out.scale < 1
    h.mutate = fault_case("overrun")[0]
    h.step()
    assert h.out.state == lib.GS_SUP_FADE_OUT
    h.mutate = None
    h.run(int(FADE_S / TICK) + 2000)
    assert h.out.state == lib.GS_SUP_TRANSPARENT and not h.out.assist_requested
    h.run(int(RAMP_S / TICK) + 2, cmd_first=lib.GS_CMD_ASSIST_ON)
    assert h.out.state == lib.GS_SUP_ASSIST


def test_level_is_rate_limited_and_clamped():
    h = Harness(level_max=0.8)
    h.level = 5.0
    h.run(100)
    assert h.out.level == pytest.approx(0.2, abs=1e-9)   # 2 /s for 0.1 s
    h.run(1000)
    assert h.out.level == 0.8


def _faults_raised(h, bit, after=0):
    return [e for e in h.events if e["kind"] == lib.GS_EV_FAULT and e["fault"] == bit
            and e["tick"] > after]


def test_a_standing_wearer_is_stopped_not_stuck():
    """Both encoders read a bit-identical constant (a real encoder on a still joint
    does) and the oscillators' amplitude decays: STOPPED fires at its bound and fades;
    no STUCK (a sensor fault) and no EST_AMPL (the estimator did not diverge)."""
    h = Harness(stop_ticks=800)
    h.assisting()
    inject = h.k

    def stand(h, i):
        for j in range(2):
            i.joints[j].angle_rad = 0.05
            if h.k > inject + 200:                  # still for more than stuck_ticks
                i.joints[j].amplitude_rad = 0.01
    h.mutate = stand
    h.run(800 + 600)
    assert not _faults_raised(h, lib.GS_FAULT_STUCK)
    assert not _faults_raised(h, lib.GS_FAULT_EST_AMPL)
    ev = _faults_raised(h, lib.GS_FAULT_STOPPED)
    assert ev and ev[0]["tick"] - (inject + 1) < 800 and ev[0]["reaction"] == lib.GS_REACT_FADE
    assert h.out.state == lib.GS_SUP_TRANSPARENT


def test_a_posture_that_creeps_after_a_stop_is_not_motion():
    """What CI logged (tests/integration/test_daemon.py, wearer_stop): the wearer stopped
    with the two ankles 2 deg apart from where they last moved; both then crept back by
    one 14-bit step (0.022 deg) every ~100-300 ms. The right ankle's creep crossed 2 deg
    from its last anchor, which counted as "moving", and the left, bit-identical for
    stuck_ticks between two steps, was raised STUCK (a sensor fault) instead of the wearer
    being STOPPED. Over any stuck_ticks window neither ankle moved by stop_range."""
    lsb = 2 * math.pi / 16384
    h = Harness(stop_ticks=6000)
    h.assisting()
    inject = h.k
    start = [h.inp.joints[j].angle_rad for j in range(2)]

    def creep(h, i):
        n = h.k - inject
        # left: one step every 320 ticks (> stuck_ticks); right: five every 90 ticks, 4.5
        # deg in all (past its anchor, wherever the walk left it within 2 deg)
        i.joints[0].angle_rad = start[0] + (n // 320) * lsb
        i.joints[1].angle_rad = start[1] + min(n // 90, 41) * 5 * lsb
    h.mutate = creep
    h.run(41 * 90 + 400)
    assert h.out.state == lib.GS_SUP_ASSIST
    assert not _faults_raised(h, lib.GS_FAULT_STUCK)


def test_a_frozen_encoder_is_stuck_while_the_other_leg_walks_and_alone_with_one_joint():
    for n_joints in (2, 1):
        h = Harness(n_joints=n_joints)
        h.assisting()
        inject = h.k
        h.mutate = fault_case("stuck")[0]
        h.run(200)
        ev = _faults_raised(h, lib.GS_FAULT_STUCK)
        assert ev and ev[0]["tick"] - (inject + 1) < lib.gs_sup_bound_ticks(h.p, lib.GS_FAULT_STUCK)


def test_invalid_or_missing_samples_are_not_also_stuck():
    """A NaN run is INVALID and a silent encoder STALE; neither turns into STUCK later."""
    for name, bit in (("nan", lib.GS_FAULT_INVALID), ("stale", lib.GS_FAULT_STALE)):
        h = Harness()
        h.assisting()
        h.mutate = fault_case(name)[0]
        h.run(3 * h.p.stuck_ticks)
        assert _faults_raised(h, bit), name
        assert not _faults_raised(h, lib.GS_FAULT_STUCK), name


def test_rate_is_measured_over_the_time_since_the_previous_sample():
    """Every other encoder answer missing: the change over two ticks is not a rate over
    one (the walking ankle, 1.9 rad/s, would read 3.8 rad/s against a 2.5 rad/s bound)."""
    h = Harness(rate_max_rad_s=2.5)
    h.assisting()
    h.mutate = lambda h, i: setattr(i.joints[0], "angle_fresh", h.k % 2)
    h.run(2000)
    assert not _faults_raised(h, lib.GS_FAULT_RATE)


def test_skipped_ticks_are_missed_deadlines():
    """A late wake-up that skipped overrun_ticks (5) ticks raises OVERRUN on the tick the
    loop runs again; fewer skipped ticks do not; skips in consecutive ticks add up; a
    punctual tick starts the count again."""
    def late(skips):
        def m(h, i):
            if h.k - h.start < len(skips):
                i.dt_s = TICK * (1 + skips[h.k - h.start])
        return m
    for skips, raised_at in (([5], 0), ([4], None), ([0, 4], None), ([2, 3], 1),
                             ([3, 0, 3], None)):
        h = Harness()
        h.assisting()
        h.start = h.k
        h.mutate = late(skips)
        h.run(len(skips) + 2)
        ev = _faults_raised(h, lib.GS_FAULT_OVERRUN)
        if raised_at is None:
            assert not ev, skips
        else:
            assert ev and ev[0]["tick"] == h.start + 1 + raised_at, skips
            assert ev[0]["reaction"] == lib.GS_REACT_FADE



def _raised_cosine_run(h, dts, cmd):
    """Step with the given dt's, ``cmd`` on the first step; (dt, state, scale) per step."""
    rows = []
    for m, dt in enumerate(dts):
        def set_dt(h, i, dt=dt):
            i.dt_s = dt
        h.mutate = set_dt
        o = h.step(cmd if m == 0 else 0)
        rows.append((dt, o.state, o.scale))
    h.mutate = None
    return rows


# progress accumulates one dt/duration per tick (<= 2000 additions): rounding stays below
# 2000 * 2**-53 relative, 1e-12 absolute is 4 orders above it and 11 below a linear ramp's
# largest deviation from the raised cosine (0.105 at p = 0.22)
SHAPE_TOL = 1e-12


def _assert_raised_cosine(rows, duration, start, during, after):
    """The README's fade shape, computed here from its definition: progress p = (time since
    the transition) / duration; scale = (1 - cos(pi p)) / 2 on a ramp-in (start 0),
    start * (1 + cos(pi p)) / 2 on a fade; the state ``during`` until p >= 1, where the
    scale is exactly 1 (ramp-in) or 0 (fade) and the state ``after``."""
    rising = during == lib.GS_SUP_RAMP_IN
    p = 0.0
    for k, (dt, state, scale) in enumerate(rows):
        p += dt / duration
        if p >= 1.0:
            assert (state, scale) == (after, 1.0 if rising else 0.0), k
            return
        want = 0.5 * (1.0 - math.cos(math.pi * p)) if rising \
            else start * 0.5 * (1.0 + math.cos(math.pi * p))
        assert state == during and abs(scale - want) <= SHAPE_TOL, (k, scale, want)
    raise AssertionError(f"not over after {len(rows)} steps")


def test_ramp_in_and_fade_out_are_raised_cosines_sample_by_sample():
    """README: fades are raised-cosine. Every sample of a ramp-in, a fade from full
    assistance and a fade from a partial ramp is 0.5 (1 -/+ cos(pi t / T)) of its start,
    with t the time since the transition (dt stretched by skipped ticks included), and the
    transition ends exactly when t reaches T."""
    # dt of 1 ms with a 2- and a 3-tick late wake-up (skipped ticks: dt grows, < overrun_ticks)
    dts = [TICK * (3 if k == 37 else 4 if k == 211 else 1) for k in range(700)]
    h = Harness()
    h.run(600)
    assert h.out.state == lib.GS_SUP_LEARNING and h.out.ready
    ramp = _raised_cosine_run(h, dts[:int(RAMP_S / TICK) + 5], lib.GS_CMD_ASSIST_ON)
    _assert_raised_cosine(ramp, RAMP_S, 0.0, lib.GS_SUP_RAMP_IN, lib.GS_SUP_ASSIST)
    h.run(50)
    fade = _raised_cosine_run(h, dts[:int(FADE_S / TICK) + 5], lib.GS_CMD_ASSIST_OFF)
    _assert_raised_cosine(fade, FADE_S, 1.0, lib.GS_SUP_FADE_OUT, lib.GS_SUP_TRANSPARENT)
    # assistance switched off half-way up the ramp fades from where the ramp was
    h.run(int(RAMP_S / 2 / TICK), cmd_first=lib.GS_CMD_ASSIST_ON)
    start = h.out.scale
    assert h.out.state == lib.GS_SUP_RAMP_IN and 0.3 < start < 0.7
    fade = _raised_cosine_run(h, [TICK] * (int(FADE_S / TICK) + 5), lib.GS_CMD_ASSIST_OFF)
    _assert_raised_cosine(fade, FADE_S, start, lib.GS_SUP_FADE_OUT, lib.GS_SUP_TRANSPARENT)


def test_the_header_lists_every_fault_with_its_bound_and_its_reaction():
    """README: faults, their detection bounds and reactions are listed in
    csrc/gs_supervisor.h. Every GS_FAULT_* has a line in its bounds list and a place in
    its reaction table, and the table is what gs_sup_reaction() does, for sensor and
    valve nodes."""
    import pathlib
    import re
    text = (pathlib.Path(__file__).resolve().parents[2] / "csrc" / "gs_supervisor.h").read_text()
    faults = re.findall(r"(?m)^#define GS_FAULT_(\w+) \d+$", text)
    assert len(faults) == lib.GS_N_FAULTS
    comment = text.split("*/", 1)[0]
    bounds = comment.split("Detection bounds", 1)[1].split("Reactions", 1)[0]
    listed = set(re.findall(r"\b([A-Z][A-Z_]+[A-Z])\s{2,}\S", bounds))
    assert set(faults) <= listed, set(faults) - listed
    said, reaction = {}, None
    for line in comment.split("Per fault", 1)[1].splitlines()[1:]:
        m = re.match(r" \*   (SAFE_STOP|FADE) +(.*)$", line) or re.match(r" \* {14}()(\S.*)$", line)
        if not m:
            if said:
                break
            continue
        reaction = m.group(1) or reaction           # a continued row keeps its reaction
        for token in m.group(2).split():
            name, _, node = token.partition("(")
            for valve in ((0, 1) if not node else (int(node == "valve)"),)):
                said[(name, valve)] = getattr(lib, f"GS_REACT_{reaction}")
    for name in faults:
        for valve in (0, 1):
            assert (name, valve) in said, f"{name}: no reaction listed"
            bit = getattr(lib, f"GS_FAULT_{name}")
            assert lib.gs_sup_reaction(bit, valve) == said[(name, valve)], (name, valve)


def test_an_insole_silent_before_a_reset_is_not_stale_after_it():
    """An outage (the insole silent while safe-stopped, e.g. the bus gone) ends while the
    supervisor waits for the nodes after an operator reset: its staleness counts from
    the new start, not from before the reset (its answers come every
    insole_period_ticks, so the first tick of learning may have none)."""
    h = Harness(insole_used=1)
    h.assisting()
    period = h.p.insole_period_ticks
    h.t_inj = h.k

    def outage(h, i):
        i.insole_fresh = 0 if h.k < h.t_inj + 305 else int(h.k % period == 3)
    h.mutate = outage
    h.run(100)
    h.step(lib.GS_CMD_STOP)
    h.run(200)
    assert h.out.state == lib.GS_SUP_SAFE_STOP
    h.step(lib.GS_CMD_RESET)                  # still silent: the reset comes first
    assert h.out.state == lib.GS_SUP_WAITING
    n0 = len(h.events)
    h.run(600)
    stale = [e for e in h.events[n0:] if e["kind"] == lib.GS_EV_FAULT and
             e["fault"] == lib.GS_FAULT_STALE]
    assert h.out.state == lib.GS_SUP_LEARNING and not stale


# -- EST_TRACK: the angle no longer follows the estimate ------------------------------------
def _sway(h, i):
    """enc_sway on joint 1: the gait is lost and the encoder reads a slow 0.2 Hz sway of 5x
    the gait's amplitude (enc_sway: 20 deg against the emulated ankle's ~6 deg first
    harmonic, whose harmonics and mean the pure sinusoid here lacks); the estimate goes on
    with the gait it learnt."""
    i.joints[1].angle_rad = 5.0 * h.amp * math.sin(2 * math.pi * 0.2 * (h.k - h.t_inj) * TICK)


def _bad_run_start(h, joint, tick):
    """The first supervisor tick (events' numbering) of the run of ticks whose window
    statistic was over track_ratio that ends at tick (the bound counts from there, as
    EST_OMEGA's from the first omega out of band), from the recorded statistic."""
    ratios = dict(h.track_ratio[joint])
    k = tick
    while ratios.get(k - 1, 0.0) > h.p.track_ratio:
        k -= 1
    return k if ratios[tick] > h.p.track_ratio else None


class TrackHarness(Harness):
    """Harness that also records joint j's EST_TRACK statistic each tick."""

    def __init__(self, **over):
        super().__init__(**over)
        self.amp = 0.1
        self.track_ratio = {0: [], 1: []}

    def step(self, cmd: int = 0):
        o = super().step(cmd)
        for j in range(2):
            self.track_ratio[j].append((self.s.tick, self.s.j[j].track.ratio))
        return o


def test_an_angle_that_stops_following_the_estimate_is_est_track():
    """The encoder reads a slow sway instead of the gait while omega and the amplitude
    stay in band (the heel strikes keep omega there: enc_sway at mid-swing on main went
    undetected): EST_TRACK within est_ticks of the first tick its window statistic is over
    track_ratio, a fade, the first and only estimator fault."""
    h = TrackHarness()
    h.assisting()
    h.t_inj = h.k
    h.mutate = _sway
    h.run(h.p.track_window_ticks + int(FADE_S / TICK) + 200)
    ev = _faults_raised(h, lib.GS_FAULT_EST_TRACK)
    assert ev, "not detected"
    first_bad = _bad_run_start(h, 1, ev[0]["tick"])
    assert first_bad is not None and first_bad > h.t_inj
    assert 0 <= ev[0]["tick"] - first_bad < lib.gs_sup_bound_ticks(h.p, lib.GS_FAULT_EST_TRACK)
    assert ev[0]["reaction"] == lib.GS_REACT_FADE and ev[0]["joint"] == 1
    assert ev[0]["tick"] - h.t_inj <= h.p.track_window_ticks   # within the window: ~0.6 s
    assert lib.gs_sup_reaction(lib.GS_FAULT_EST_TRACK, 0) == lib.GS_REACT_FADE
    raised = {e["fault"] for e in h.events if e["kind"] == lib.GS_EV_FAULT}
    assert raised == {lib.GS_FAULT_EST_TRACK}
    assert h.out.state == lib.GS_SUP_TRANSPARENT and h.out.scale == 0


def test_no_ramp_in_while_the_angle_does_not_follow_the_estimate():
    """Ready waits for the angle to follow the estimate as EST_TRACK wants it: a
    "converged" estimate a quarter stride off the joint (ratio 0.71 > track_ratio) is not
    ready; once it follows (from tick 1000 on), ready comes converge_ticks later. (A
    nominal 500 Hz walk ramped in on such an estimate and was faded EST_TRACK 0.2 s later.)"""
    h = TrackHarness()

    def off(h, i):
        if h.k < 1000:
            for j in range(2):
                i.joints[j].theta_hat_rad = h.amp * math.sin(OMEGA * h.k * TICK + j * math.pi
                                                             + math.pi / 2)
    h.mutate = off
    h.run(1000)
    assert h.out.state == lib.GS_SUP_LEARNING and not h.out.ready
    h.run(h.p.track_window_ticks + h.p.converge_ticks + 50)
    assert h.out.ready


@pytest.mark.parametrize("case", ["slipped_strap", "offset", "stop"])
def test_a_scaled_offset_or_stopped_angle_is_not_est_track(case):
    """What EST_TRACK leaves to the others: a strap that slips to 20 % of the motion
    (EST_AMPL's, once the oscillators' amplitude follows), an encoder re-mounted 5 deg off
    (an offset), a wearer who stops (STOPPED's: a still joint moves no unexplained motion,
    and the run holds while it does not move)."""
    h = TrackHarness(stop_ticks=3000)
    h.assisting()
    t0 = h.k

    def mutate(h, i):
        ji = i.joints[0]
        if case == "slipped_strap":
            ji.angle_rad = 0.2 * ji.angle_rad
        elif case == "offset":
            ji.angle_rad += math.radians(5)
        else:                         # both joints: slowing for half a stride, then a tremor
            for ji in i.joints[0:2]:
                ji.angle_rad = 0.3 * ji.angle_rad if h.k < t0 + 500 else \
                    0.05 + 0.0005 * math.sin(h.k)
    h.mutate = mutate
    h.run(2500)
    assert not _faults_raised(h, lib.GS_FAULT_EST_TRACK)
    assert h.out.state == lib.GS_SUP_ASSIST


# -- generated walks through the daemon's estimator -----------------------------------------
def _daemon_supervisor():
    """The example config's supervisor (the insole's staleness not fed here)."""
    from gaitsync import config as cf
    conf = cf.load(pathlib.Path(__file__).parents[2] / "config" / "gaitsync.toml")
    p = cf.sup_params(conf)
    p.insole_used = 0
    from gaitsync.params import EstimatorParams
    est = EstimatorParams.from_dict(cf.joint_estimator(conf["estimator"], "left"))
    return p, est


def _supervise_walk(theta, ev, dt, sway_at=None):
    """One generated ankle walk (gaitsync.signals.gait_input) through the daemon's
    estimator and supervisor as the loop feeds them (both joints the same walk),
    assistance asked for as soon as the supervisor is ready and again after a fade;
    returns the fault events raised while assisting, with their tick, and the ticks
    assisted."""
    from gaitsync.estimator import GaitEstimator
    p, est_params = _daemon_supervisor()
    out = GaitEstimator(est_params).run(theta, ev, dt=dt)
    s = ffi.new("gs_supervisor_t *")
    assert lib.gs_supervisor_init(s, p) == lib.GS_OK
    inp, o = ffi.new("gs_sup_input_t *"), ffi.new("gs_sup_output_t *")
    nodes = (1 << p.n_nodes) - 1
    raised, assisted = [], 0
    omega, amp, hat, conv = (out[k].tolist() for k in ("omega", "alpha1", "theta_hat", "converged"))
    th = theta.tolist()
    for k in range(len(th)):
        inp.dt_s = dt
        inp.hb_rx_mask = nodes if k % 100 == 0 else 0
        inp.hb_op_mask = nodes
        inp.cmd = lib.GS_CMD_ASSIST_ON if o.ready and not o.assist_requested and \
            o.state in (lib.GS_SUP_LEARNING, lib.GS_SUP_TRANSPARENT) else 0
        for j in range(2):
            ji = inp.joints[j]
            ji.angle_rad, ji.angle_fresh = th[k], int(th[k] == th[k])
            ji.force_n = ji.force_cmd_n = 0.0
            ji.force_fresh = 1
            ji.omega_rad_s, ji.amplitude_rad = omega[k], abs(amp[k])
            ji.theta_hat_rad, ji.converged = hat[k], conv[k]
        state = o.state
        assisted += lib.gs_sup_assisting(state)
        assert lib.gs_supervisor_step(s, inp, o) == lib.GS_OK
        for e in o.events[0:o.n_events]:
            if e.kind == lib.GS_EV_FAULT and lib.gs_sup_assisting(state):
                raised.append((k, e.fault))
    return raised, assisted


@pytest.mark.parametrize("cadence,noise_deg,history,seed", [
    ("constant", 0.3, "cold", 0), ("constant", 0.0, "stand1m", 1),
    ("ramps", 0.3, "cold", 0), ("ramps", 0.1, "drift", 2)])
def test_generated_walks_raise_no_estimator_fault(cadence, noise_deg, history, seed):
    """No false positive on walks that are not a fault: the estimator matrix's ankle walks
    (Winter's ankle, insole heel strikes, stride-to-stride variability; constant cadence
    and Yan's speed ramps; encoder noise, an offset drift, a minute standing first), the end a
    stop: nothing but STOPPED while assisting, through most of the walk. (At 0.5 deg of
    noise at 1 kHz, RATE's 1500 deg/s is crossed three samples in a row now and then: the
    emulator's encoder is noise-free; that is RATE's basis, not this test's.)"""
    from gaitsync.signals import gait_input
    g = gait_input("ankle", 1000.0, noise_deg, cadence, history, seed)
    raised, assisted = _supervise_walk(g.theta, g.ev, g.dt)
    assert all(f == lib.GS_FAULT_STOPPED for _, f in raised), raised
    assert assisted * g.dt > 0.8 * (g.walk_end_t - g.events_t[0]) - 10.0


@pytest.mark.parametrize("frac", [0.06, 0.5, 0.8])
def test_generated_walk_with_enc_sway_is_est_track(frac):
    """enc_sway on a generated walk at early stance, push-off and mid-swing: the angle reads
    a 0.2 Hz +-20 deg sway for 5 s (gain 0), the insole keeps stepping; EST_TRACK is the
    first fault, within 1.5 s of the injection (no other detector fired within the 5 s on
    main at mid-swing)."""
    from gaitsync.signals import gait_input
    g = gait_input("ankle", 1000.0, 0.1, "constant", "cold", 1)
    t = np.arange(len(g.theta)) * g.dt
    k_ev = int(np.searchsorted(g.events_t, 20.0))
    t_f = g.events_t[k_ev] + frac * (g.events_t[k_ev + 1] - g.events_t[k_ev])
    theta = g.theta.copy()
    sel = (t >= t_f) & (t < t_f + 5.0)
    theta[sel] = math.radians(20) * np.sin(2 * math.pi * 0.2 * (t[sel] - t_f))
    raised, _ = _supervise_walk(theta, g.ev, g.dt)
    k_inj = int(np.searchsorted(t, t_f))
    after = [(k, f) for k, f in raised if k >= k_inj]
    assert after and after[0][1] == lib.GS_FAULT_EST_TRACK, after
    assert (after[0][0] - k_inj) * g.dt <= 1.5
    assert not [f for k, f in raised if k < k_inj and f != lib.GS_FAULT_STOPPED]
