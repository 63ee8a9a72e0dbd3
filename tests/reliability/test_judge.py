"""The faultcheck judge's rules on logs built tick by tick (the daemon's own tick
layout, logschema.tick_dtype), each where the matrix on main judged a row wrongly:
a safe stop that takes over a fade, a silence of the whole emulator, RATE on the
supervisor's clock, an EMCY read in its tick after the wake, an injection into a walk
timed on a wrong harmonic."""
from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest

from gaitsync import config as cf
from gaitsync import logschema as ls
from gaitsync.devices.config import load_config
from gaitsync.devices.faults import SCENARIO_DIR
from gaitsync.reliability import judge as jd

EXAMPLE = SCENARIO_DIR.parent / "gaitsync.toml"
TICK_NS = 1_000_000
ST = {name: i for i, name in enumerate(ls.STATE_NAMES)}


def _ctx() -> jd.Context:
    return jd.Context.of(SimpleNamespace(conf=cf.load(EXAMPLE), emu_conf=load_config(EXAMPLE)))


def _logs(n: int, *, freq_hz: float = 0.9, frames=None, events=()) -> jd.Logs:
    """n ticks of steady assistance at 1 kHz (wake k ms, 50 us of work each)."""
    t = np.zeros(n, ls.tick_dtype(ls.tick_layout()))
    t["tick"] = np.arange(n)
    t["t_wake_ns"] = 10**9 + np.arange(n, dtype=np.int64) * TICK_NS
    t["compute_ns"] = 50_000
    t["dt_s"] = 1e-3
    t["state"] = ST["assist"]
    t["scale"] = 1.0
    for j in range(2):
        t[f"joints.{j}.omega_rad_s"] = 2 * math.pi * freq_hz
        t[f"joints.{j}.valve_mode"] = 2
        t[f"joints.{j}.tau_cmd_nm"] = -10.0
        t[f"joints.{j}.meas_angle_rad"] = 0.1 * np.sin(np.arange(n) * 2 * math.pi * freq_hz * 1e-3)
    lg = SimpleNamespace(ticks=t, events=list(events), frames=frames)
    truth = SimpleNamespace(log_time_ns=t["t_wake_ns"].astype(np.int64).copy(),
                            tick={"freq_hz": np.full(n, freq_hz),
                                  "phase_l_rad": np.zeros(n), "phase_r_rad": np.zeros(n)})
    return jd.Logs(lg, truth, 0, _ctx())


def _fade(L: jd.Logs, d: int, slew: float) -> None:
    """A fade from tick d at the joints' slew bound."""
    t = L.t
    for k in range(d, len(t)):
        t["state"][k] = ST["fade_out"]
        for j in range(2):
            t[f"joints.{j}.tau_cmd_nm"][k] = min(0.0, -10.0 + slew * 1e-3 * (k - d + 1))
        t["scale"][k] = max(0.0, 1.0 - (k - d + 1) * 1e-3)


def test_a_safe_stop_during_a_fade_takes_over():
    """The hub going away: STALE fades, BUS_OFF two ticks later is a safe stop that vents
    and zeroes the torque at once. The step is the safe stop's, not the fade's: the fade
    is judged up to the tick before it (main failed it: |dtau/dt| 14120 N m/s)."""
    L = _logs(400)
    c = L.ctx
    d = 100
    _fade(L, d, min(c.slew))
    t = L.t
    t["state"][d + 2:] = ST["safe_stop"]
    for j in range(2):
        t[f"joints.{j}.tau_cmd_nm"][d + 2:] = 0.0
        t[f"joints.{j}.valve_mode"][d + 2:] = 0
    t["scale"][d + 2:] = 0.0
    res: dict = {"reaction": "fade"}
    why = jd._reaction(L, d, "fade", res)
    assert why == [] and res["reaction"] == "fade, then safe_stop"
    # a safe stop that does not vent is still found
    for j in range(2):
        t[f"joints.{j}.valve_mode"][d + 2] = 2
    assert jd._reaction(L, d, "fade", {"reaction": "fade"}) == \
        ["safe stop during the fade: not vented in its tick"]
    # and a step without a safe stop is a fade beyond its bound
    L2 = _logs(400)
    _fade(L2, d, min(c.slew))
    for j in range(2):
        L2.t[f"joints.{j}.tau_cmd_nm"][d + 2:] = 0.0
    L2.t["state"][d + 2:] = ST["transparent"]
    assert any("|dtau/dt|" in w for w in jd._reaction(L2, d, "fade", {"reaction": "fade"}))


def test_every_sensor_silent_together_is_the_emulator():
    """STALE on the faulted node is the fault's own unless every sensor node missed the
    same SYNCs: then the emulator's process did not answer (late_answers)."""
    L = _logs(100)
    c = L.ctx
    d, n = 60, c.sup.stale_ticks
    bit = {k: 1 << c.node_bits[k] for k in ("enc_l", "enc_r", "load_l", "load_r")}
    L.t["missing_mask"][d - n + 1:d + 1] = bit["enc_l"]
    assert not jd._emulator_silent(L, d)
    L.t["missing_mask"][d - n + 1:d + 1] = sum(bit.values())
    assert jd._emulator_silent(L, d)
    L.t["missing_mask"][d - n + 1] = bit["enc_l"]         # one SYNC answered by the others
    assert not jd._emulator_silent(L, d)


def test_rate_is_judged_on_the_supervisors_clock():
    """The supervisor's rate is the angle step over the sum of the ticks' dt since the
    previous valid sample, not over the wake times: a late wake then an early one do
    not change it (main found 'no run of implausible rates' for noise_burst)."""
    L = _logs(100)
    c = L.ctx
    step = c.sup.rate_max_rad_s * 1e-3 * 1.05            # 5 % over the bound each tick
    a = L.t["joints.0.meas_angle_rad"]
    a[:] = 0.0
    d = 50
    n = c.sup.rate_ticks
    for k in range(d - n + 1, d + 1):
        a[k] = a[k - 1] + step * (1 if k % 2 else -1)
    a[d + 1:] = a[d]
    L.t["t_wake_ns"][d - 1:] += 400_000                  # woke 0.4 ms late once
    L.wake = L.t["t_wake_ns"].astype(np.int64)
    k, note, count = jd.onset(L, "rate", d, 0, "enc_l")
    assert k == d - n + 1 and count == n, note


def test_a_frame_read_in_its_tick_after_the_wake_justifies_it():
    """The loop drains the bus after it wakes: an EMCY received 20 us after tick d's
    wake is read by tick d (main found 'no EMCY frame' for invalid@enc_l)."""
    c = _ctx()
    emcy = c.ids["enc_l"]["emcy"]
    d = 40
    t_rx = 10**9 + d * TICK_NS + 20_000
    rx = np.zeros(1, ls.frame_dtype())
    rx["can_id"], rx["t_ns"], rx["len"] = emcy, t_rx, 8
    L = _logs(100, frames={ls.TOPIC_CAN_RX: rx})
    k, note, _ = jd.onset(L, "emcy", d, 0, "enc_l")
    assert k == d and note == "enc_l"
    assert jd.onset(L, "emcy", d - 1, 0, "enc_l")[0] is None      # not before it arrived


def test_an_injection_into_a_walk_on_a_wrong_harmonic_is_said():
    L = _logs(100, freq_hz=0.9)
    assert jd._on_the_fundamental(L, 50, int(L.wake[50])) == []
    L.t["joints.1.omega_rad_s"][50] = 2 * math.pi * 0.9 * 2.07
    assert jd._on_the_fundamental(L, 50, int(L.wake[50])) == \
        [f"estimator: {L.ctx.joints[1]} omega x2.07 the gait's at the injection"]
    L.truth_mono = None                                    # no truth: nothing to say
    assert jd._on_the_fundamental(L, 50, int(L.wake[50])) == []


def _supervisor():
    """The example config's supervisor params, a supervisor on them, its input and output."""
    from gaitsync._ffi import ffi, lib
    p = _ctx().sup
    s = ffi.new("gs_supervisor_t *")
    assert lib.gs_supervisor_init(s, ffi.addressof(p)) == lib.GS_OK
    return p, s, ffi.new("gs_sup_input_t *"), ffi.new("gs_sup_output_t *")


def test_the_motion_window_is_the_supervisors():
    """EST_* count only the ticks the joint moved (the range over the last stuck_ticks,
    gs_supervisor.c motion_window in blocks): the judge replays the same window and
    agrees with the C supervisor's own j->moving tick for tick, through walking, a stop
    with a creeping posture, dropouts and walking again (main's judge replayed the old
    anchor rule and timed an est_amplitude 283 ms against its 201 ms bound)."""
    from gaitsync._ffi import lib
    p, s, inp, out = _supervisor()
    n = 6000
    k = np.arange(n)
    lsb = 2 * math.pi / 16384
    walk = 0.2 * np.sin(2 * math.pi * 0.9 * k * 1e-3)
    angle = np.where(k < 2000, walk, walk[1999] + ((k - 2000) // 137) * lsb)  # stop, creep
    angle = np.where(k >= 4500, 0.2 * np.sin(2 * math.pi * 0.9 * (k - 4500) * 1e-3) + angle[4499], angle)
    angle[(k % 97) < 3] = np.nan                                              # dropouts
    got = []
    for i in range(n):
        inp.dt_s = p.tick_s
        # the nodes come up in tick 1 (the supervisor looks at no sample while waiting)
        inp.hb_rx_mask = inp.hb_op_mask = (1 << p.n_nodes) - 1 if i else 0
        inp.insole_fresh = 1
        for j in range(p.n_joints):
            ji = inp.joints[j]
            ji.angle_rad = angle[i] if j == 0 else walk[i]
            ji.angle_fresh = int(angle[i] == angle[i]) if j == 0 else 1
            ji.force_fresh, ji.omega_rad_s, ji.amplitude_rad = 1, 2 * math.pi * 0.9, 0.2
        assert lib.gs_supervisor_step(s, inp, out) == lib.GS_OK
        got.append((int(out.state), bool(s.j[0].moving)))
    L = _logs(n)
    L.t["joints.0.meas_angle_rad"] = angle
    L.t["state"] = [st for st, _ in got]
    lo = jd._last_reset(L, n - 1)
    assert lo == 2
    want = np.array([m for _, m in got])[lo:]
    mine = jd._moving(L, 0, lo, n)
    assert want[:2000].any() and not want[3500:4400].any() and want[-500:].any()
    assert np.array_equal(mine, want), np.flatnonzero(mine != want)[:10]


def _track_walk():
    """A walk through the C supervisor for EST_TRACK: walking, dropouts, a slow sway the
    estimate does not follow (ticks 4000-7000), walking again. (params, logs with its
    inputs and states, the C's j->track.ratio and j->moving of joint 0 per tick, its
    fault events)."""
    from gaitsync._ffi import lib
    p, s, inp, out = _supervisor()
    n = 9000
    k = np.arange(n)
    w = 2 * math.pi * 0.9
    hat = -0.05 + 0.1 * np.sin(w * k * 1e-3) + 0.03 * np.sin(2 * w * k * 1e-3 + 0.4)
    amp = 0.1 + 0.02 * np.sin(k * 1e-3)                      # the oscillators' |alpha1|
    angle = hat + 0.002 * np.sin(37.0 * k)                  # follows, with a small error
    sway = (k >= 4000) & (k < 7000)
    angle[sway] = 0.35 * np.sin(2 * math.pi * 0.2 * (k[sway] - 4000) * 1e-3)
    angle[(k % 211) < 4] = np.nan                                             # dropouts
    got, ratios, moving, events = [], [], [], []
    for i in range(n):
        inp.dt_s = p.tick_s
        inp.hb_rx_mask = inp.hb_op_mask = (1 << p.n_nodes) - 1 if i else 0
        inp.insole_fresh = 1
        inp.cmd = lib.GS_CMD_ASSIST_ON if i == 1500 else 0
        for j in range(p.n_joints):
            ji = inp.joints[j]
            ji.angle_rad = angle[i] if j == 0 else hat[i]
            ji.angle_fresh = int(angle[i] == angle[i]) if j == 0 else 1
            ji.theta_hat_rad, ji.amplitude_rad = hat[i], amp[i]
            ji.force_fresh, ji.omega_rad_s, ji.converged = 1, w, 1
        assert lib.gs_supervisor_step(s, inp, out) == lib.GS_OK
        got.append(int(out.state))
        ratios.append(s.j[0].track.ratio)
        moving.append(bool(s.j[0].moving))
        events += [(i, e.fault) for e in out.events[0:out.n_events] if e.kind == lib.GS_EV_FAULT]
    L = _logs(n)
    L.t["joints.0.meas_angle_rad"] = angle
    L.t["joints.0.theta_hat_rad"] = hat
    L.t["joints.0.amplitude_rad"] = amp
    L.t["state"] = got
    return p, L, np.array(ratios), np.array(moving), events


def test_the_tracking_window_is_the_supervisors():
    """EST_TRACK's statistic (gs_supervisor.c track_window: blocks of sums, the window's
    smallest amplitude): the judge's replay equals the C supervisor's j->track.ratio tick
    for tick, bit for bit (a ratio at track_ratio is decided as the C decided it), through
    walking, dropouts, a slow sway the estimate does not follow and walking again; and the
    judge justifies the supervisor's EST_TRACK at its tick with the count it had."""
    from gaitsync._ffi import lib
    p, L, ratios, _, events = _track_walk()
    n = len(L.t)
    lo = jd._last_reset(L, n - 1)
    want = ratios[lo:]
    mine = jd._track_ratios(L, 0, lo, n)
    assert want[2000:4000].max() < p.track_ratio < want[4000:7000].max()
    assert np.array_equal(mine, want), np.flatnonzero(mine != want)[:10]
    det = [i for i, f in events if f == lib.GS_FAULT_EST_TRACK]
    assert det and 4000 < det[0] < 5500, events
    k0, note, count = jd.onset(L, "est_tracking", det[0], 0, "enc_l")
    assert k0 is not None and count == p.est_ticks, (note, count)


def test_a_rotated_log_replays_the_supervisors_windows():
    """The 60-minute soak's log rotated into run.0001.mcap with the supervisor's windows
    running; the judge replayed them from that file's first tick, its blocks out of step
    with the C's, and called an EST_TRACK "without its condition in the log" (174 of 200
    ticks). A file that follows another (follow_rotation) places the blocks where the
    supervisor's tick count puts them: once the window has turned over, the replay of the
    second file equals the C's, bit for bit, for EST_TRACK's window and the motion window."""
    _, L, ratios, moving, _ = _track_walk()
    n, m = len(L.t), 3333                       # the file rotates at tick m
    first = jd.Logs(SimpleNamespace(ticks=L.t[:m], events=[], frames=None), L.tr, 0, L.ctx)
    second = jd.Logs(SimpleNamespace(ticks=L.t[m:], events=[], frames=None), L.tr, 0, L.ctx)
    second.follow_rotation(first)
    assert jd._last_reset(second, n - m - 1) == 0
    settled = L.ctx.sup.track_window_ticks + 1
    mine = jd._track_ratios(second, 0, 0, n - m)
    assert np.array_equal(mine[settled:], ratios[m + settled:])
    assert np.array_equal(jd._moving(second, 0, 0, n - m)[settled:], moving[m + settled:])


def _strides_of_torque(L: jd.Logs, peaks: list[float], stride: int) -> None:
    """Commanded torque: one push-off a stride (a 100-tick pulse) of the given peaks."""
    for j in range(2):
        tau = np.zeros(len(L.t))
        for m, pk in enumerate(peaks):
            tau[m * stride + 400:m * stride + 500] = -pk
        L.t[f"joints.{j}.tau_cmd_nm"] = tau


def test_overshoot_where_nothing_reacts_is_against_the_gaits_own_assistance():
    """The 60-minute soak failed gain@load_l for "torque overshoot 5.9 N m": nothing
    reacts to a load cell's gain (physical row), the assistance goes on for the fault's
    5 s, and its torque follows the gait's first-harmonic amplitude (walk_amp_zero_deg ..
    walk_amp_full_deg): a wearer who starts walking again gets 5 then 14 N m on two
    strides without any fault (the stop_and_go demo). Against the stride before alone
    that is an overshoot; the stride after the fault, fault-free at the same gait, says it
    is the assistance's own. A torque that rises only while the fault lasts still fails,
    and a reaction (a fade) is still held to the stride before."""
    from gaitsync.reliability.matrix import Row
    stride = 1000                                       # 1 Hz gait, 1 kHz ticks
    n = 12 * stride
    L = _logs(n, freq_hz=1.0)
    row = Row("gain@load_l", "emulator", node="load_l", physical=True, duration_s=5.0)
    inj = jd.Injection(row, "push_off", 0.5, 1, 0, int(L.wake[3 * stride]),
                       t_clear=int(L.wake[8 * stride]), truth_q={"freq_hz": 1.0})
    i0, end = 3 * stride, 8 * stride
    # a fade-in: 5, 9, 12, 14, 14, ... N m; the strides after the fault as high
    _strides_of_torque(L, [5, 5, 5, 9, 12, 14, 14, 14, 14, 14, 14, 14], stride)
    assert jd._overshoot(inj, L, i0, end, reacted=False) == (0.0, "the stride after the fault")
    over, ref = jd._overshoot(inj, L, i0, end, reacted=True)
    assert over == 9.0 and ref == "the stride before"
    # torque up only during the fault: the assistance's own would not have done that
    _strides_of_torque(L, [5, 5, 5, 9, 12, 14, 14, 14, 5, 5, 5, 5], stride)
    assert jd._overshoot(inj, L, i0, end, reacted=False) == (9.0, "the stride before")


def test_a_reaction_is_held_to_the_stride_before_its_detection():
    """A fault STOPPED finds 2.5 s after the injection (the stop_and_go wearer): until the
    detection the assistance follows the gait, stride by stride (the 60-minute soak: 133
    of 266 rows failed on strides 0.4-1.9 N m above the one before the injection); from
    the detection on, the reaction must only take torque away: a push-off above the
    stride before the detection is still an overshoot."""
    from gaitsync.reliability.matrix import Row
    stride = 1000
    n = 12 * stride
    L = _logs(n, freq_hz=1.0)
    row = Row("wearer_stops", "emulator", node="wearer", duration_s=5.0)
    inj = jd.Injection(row, "push_off", 0.5, 1, 0, int(L.wake[3 * stride]),
                       t_clear=int(L.wake[9 * stride]), truth_q={"freq_hz": 1.0})
    i0, d, end = 3 * stride, 6 * stride, 8 * stride
    _strides_of_torque(L, [10, 10, 10, 11, 12, 13, 13, 0, 0, 0, 0, 0], stride)
    assert jd._overshoot(inj, L, i0, end, reacted=True, d=d) == \
        (0.0, "the stride before the detection")
    assert jd._overshoot(inj, L, i0, end, reacted=True)[0] == 3.0   # from the injection
    _strides_of_torque(L, [10, 10, 10, 11, 12, 13, 15, 0, 0, 0, 0, 0], stride)
    assert jd._overshoot(inj, L, i0, end, reacted=True, d=d) == \
        (2.0, "the stride before the detection")
    # detected in the injection's own tick (a CPU hog: the first tick after the stall
    # raises OVERRUN): still against the stride before the detection
    assert jd._overshoot(inj, L, d, end, reacted=True, d=d)[1] == "the stride before the detection"


def test_stopped_first_is_the_wearers_only_when_the_truth_says_it_stood():
    """The soak's stop_and_go wearer may stand before an injected fault's own detector
    acts: STOPPED first is then the right reaction (the 60-minute soak counted 3 enc_sway
    and 1 enc_gain rows as failures for it), but only where the truth says the wearer
    stood within STOPPED's window -- a walking wearer's STOPPED stays a failure."""
    n = 9000
    L = _logs(n)
    L.tr.tick["walking"] = np.ones(n)
    d = 5000
    assert not jd._wearer_stood(L, d)
    L.tr.tick["walking"][d - 1500:d - 1000] = 0.0             # stood 1-1.5 s before
    assert jd._wearer_stood(L, d)
    assert not jd._wearer_stood(L, d - 1000 + L.ctx.sup.stop_ticks + 100)   # long before


def test_a_reactions_reference_is_each_joints_own_assistance_stride():
    """The 60-minute soak's chatter@insole: the wearer stood (the truth's gait frequency
    0, so the judge took 1 s) while the oscillators ran on at 0.81 Hz; STOPPED faded after
    2.5 s, and its first push-off was 'an overshoot of 5.98 N m' over a window that missed
    the previous one. The reference is the assistance's own stride (1.5 x 2 pi / omega at
    the detection, the fade's hold in csrc/gs_assist.c), per joint: a joint whose fade pushes
    above its own last stride fails even if the other joint pushed harder."""
    from gaitsync.reliability.matrix import Row
    n = 9000
    L = _logs(n, freq_hz=0.0)
    w = 2 * math.pi * 0.8                     # the oscillators: a 1250-tick stride
    row = Row("chatter@insole", "emulator", node="insole", duration_s=5.0)
    inj = jd.Injection(row, "push_off", 0.5, 1, 0, int(L.wake[1000]),
                       t_clear=int(L.wake[8000]), truth_q={"freq_hz": 0.0})
    d, end = 5000, 7000
    for j in range(2):
        L.t[f"joints.{j}.omega_rad_s"] = w
        L.t[f"joints.{j}.tau_cmd_nm"] = 0.0
    tau0, tau1 = L.t["joints.0.tau_cmd_nm"], L.t["joints.1.tau_cmd_nm"]
    tau0[d - 1150:d - 1050] = -14.0           # 1.1 s before the detection: in its stride
    tau0[d + 100:d + 200] = -13.6             # the fade's push-off
    assert jd._overshoot(inj, L, 1000, end, reacted=True, d=d) == \
        (0.0, "the stride before the detection")
    # the same push-off after a stride in which this joint pushed 7 N m, the other 14
    tau0[d - 1150:d - 1050] = -7.0
    tau1[d - 600:d - 500] = -14.0
    over, _ = jd._overshoot(inj, L, 1000, end, reacted=True, d=d)
    assert over == pytest.approx(6.6)
    # the stride is 1.5 of the oscillators' 1.25 s: a push-off 1.9 s before is outside it
    tau0[d - 1150:d - 1050] = 0.0
    tau0[d - 2000:d - 1900] = -14.0
    assert jd._overshoot(inj, L, 1000, end, reacted=True, d=d)[0] == pytest.approx(13.6)
    from gaitsync._ffi import lib
    assert jd._assist_stride_ticks(w, 1e-3) == 1875
    assert jd._assist_stride_ticks(float("nan"), 1e-3) == lib.GS_ASSIST_HOLD_TICKS


def test_stuck_is_timed_from_when_another_joint_moved():
    """STUCK waits for another joint's motion (gs_supervisor.h): the 60-minute soak's
    load_offset_drift row had a still ankle whose other leg moved again 540 ms after
    both stood, and STUCK came at that move, "837 ms after its first bad sample, bound
    302". Timed from when the supervisor could tell it from a stand, the C's detection
    on the same inputs is within its bound; a joint frozen while the other walks is
    still timed from its last change."""
    from gaitsync._ffi import lib
    p, s, inp, out = _supervisor()
    n = 4000
    k = np.arange(n)
    walk = 0.2 * np.sin(2 * math.pi * 0.9 * k * 1e-3)
    a0 = np.where(k < 1000, walk, walk[999])                 # stands still from tick 1000
    a1 = np.where(k < 1000, walk, walk[999])                 # so does the other leg ...
    a1 = np.where(k >= 1900, walk[999] + 0.1 * np.sin(2 * math.pi * (k - 1900) * 1e-3), a1)
    det = None
    for i in range(n):
        inp.dt_s = p.tick_s
        inp.hb_rx_mask = inp.hb_op_mask = (1 << p.n_nodes) - 1 if i else 0
        inp.insole_fresh = 1
        inp.cmd = lib.GS_CMD_ASSIST_ON if i == 300 else 0
        for j, a in enumerate((a0, a1)):
            ji = inp.joints[j]
            ji.angle_rad, ji.angle_fresh, ji.force_fresh, ji.converged = a[i], 1, 1, 1
            ji.theta_hat_rad, ji.amplitude_rad, ji.omega_rad_s = a[i], 0.1, 2 * math.pi * 0.9
        assert lib.gs_supervisor_step(s, inp, out) == lib.GS_OK
        if det is None and int(out.joint_faults[0]) & lib.GS_FAULT_STUCK:
            det = i
    assert det is not None and 1900 < det < 2000, det        # ... until the other moves
    L = _logs(n)
    L.t["joints.0.meas_angle_rad"], L.t["joints.1.meas_angle_rad"] = a0, a1
    k0, note, count = jd.onset(L, "stuck", det, 0, "enc_l")
    assert note == "unchanged angle" and count <= p.stuck_ticks + 2, (k0, count)
    # frozen while the other walks: from its last change
    L.t["joints.1.meas_angle_rad"] = walk
    k0, note, count = jd.onset(L, "stuck", 1500, 0, "enc_l")
    assert k0 == 1000 and count == 501


def test_a_rows_window_ends_at_the_next_injection():
    """The soak of seed 2 injected a spoof 0.38 s after a flood ended, inside the flood
    row's window (t_clear + fade_s + 0.5 s): its SPOOF was counted as the flood's. A row's
    faults are those up to the next injection when that comes first."""
    from gaitsync.reliability.matrix import Row
    ev = lambda t_ns, fault: {"kind": "fault", "t_ns": t_ns, "fault": fault}   # noqa: E731
    t_clear = 10**9 + 2000 * TICK_NS
    nxt = t_clear + 380 * TICK_NS
    L = _logs(6000, events=[ev(t_clear - 10 * TICK_NS, "stale"),
                            ev(nxt + 2 * TICK_NS, "spoof")])
    inj = jd.Injection(Row("flood", "flood"), "push_off", 0.5, 1, 0, 10**9 + 1000 * TICK_NS,
                       t_clear=t_clear)
    assert [e["fault"] for e in jd._row_faults(L, inj)] == ["stale", "spoof"]
    assert [e["fault"] for e in jd._row_faults(L, inj, until_ns=nxt)] == ["stale"]


def test_after_the_wearers_stand_assistance_resumes_only_once_it_walks():
    """resume_after_stop (gs_supervisor.h): after STOPPED's fade alone a ramp-in without
    the operator is the supervisor's own, and right only once the truth says the wearer
    walks again; after any other fault it is still one that came back by itself."""
    n, d, k = 9000, 3000, 7000
    inj = SimpleNamespace(recovered_s=4.0, extra={})

    def came_back(fault: str, walking_at_k: float, resume: bool = True) -> tuple[list, dict]:
        ev = {"kind": "fault", "t_ns": 10**9 + d * TICK_NS, "fault": fault, "joint": 0,
              "value": 0.0, "reaction": "fade"}
        L = _logs(n, events=[ev])
        L.ctx.sup.resume_after_stop = int(resume)
        L.t["state"][d:k] = ST["transparent"]
        L.t["state"][k:] = ST["ramp_in"]
        L.tr.tick["walking"] = np.zeros(n)
        L.tr.tick["walking"][k - 2000:] = walking_at_k
        res: dict = {}
        return jd._came_back(inj, L, {"d": d, "fault": fault}, res, {fault}), res

    why, res = came_back("stopped", 1.0)
    assert why == [] and res["back"] == "resumed"
    why, res = came_back("stopped", 0.0)
    assert why == ["assistance resumed while the wearer stood"]
    for why, res in (came_back("est_amplitude", 1.0), came_back("stopped", 1.0, resume=False)):
        assert why == ["assistance came back without an operator's assist on"], why
        assert res["back"] == "by itself"
