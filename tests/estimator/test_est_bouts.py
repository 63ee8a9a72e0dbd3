"""Stop-and-go walking (issue 10, row 8 and "learning in a few strides"): the estimator
reports converged in every walking bout, after every stand, within 5 strides of the bout,
and never on a wrong lock. The walks are gaitsync.signals.gait_input pieces put end to end
(each its own cadence, within the emulator's stop_and_go range, with a stand between: the
same person, since the ankle and the insole curves are Winter's / the wearer model's), so
the truth is exact; each bout fades in over its first second and out over its last, as
gait_input's walks do (the emulated wearer: 0.8 s), and the insole stays loaded while
standing (both feet at half the body weight)."""
from __future__ import annotations

import numpy as np
import pytest

from gaitsync.estimator import GaitEstimator
from gaitsync.params import EstimatorParams, kind_defaults
from gaitsync.signals import gait_input

BOUTS = 6
STRIDES = 8            # per bout: the 5th stride and three after it
WRONG_RAD = 0.5        # the matrix's wrong-lock bounds (gaitsync.bench.matrix WRONG_RAD)
WRONG_OMEGA = 0.25


def walk_stop_walk(kind: str, rate_hz: float, noise_deg: float, seed: int,
                   same_cadence: bool = False):
    """BOUTS walks of STRIDES strides, a stand of 1.5-3 s before each (gait_input's 'cold'
    history: 0.5 s + stand_s, and 1 s after each walk), one cadence per bout: a base stride
    of 1.0-1.4 s per seed times (speed factor 0.85-1.15)^-0.45 (the emulator's stop_and_go
    speeds, devices/profiles.py, through the wearer's cadence law, devices/wearer.py), or
    the base stride in every bout (``same_cadence``)."""
    rng = np.random.default_rng(1000 + seed)
    T0 = float(rng.uniform(1.0, 1.4))
    th, ev, ph, om, events = [], [], [], [], []
    t0 = 0.0
    for b in range(BOUTS):
        f = float(rng.uniform(0.85, 1.15))
        T = T0 if same_cadence else T0 * f ** -0.45
        g = gait_input(kind, rate_hz, noise_deg, "constant", "cold", seed * 100 + b,
                       stand_s=float(rng.uniform(0.0, 1.5)),
                       plan=tuple([(T, "constant")] * STRIDES))
        th.append(g.theta)
        ev.append(g.ev)
        ph.append(g.phase_true)
        om.append(g.omega_true)
        events.append(g.events_t + t0)
        t0 += len(g.theta) * g.dt
    return dict(kind=kind, dt=1.0 / rate_hz, theta=np.concatenate(th),
                ev=None if ev[0] is None else np.concatenate(ev),
                phase=np.concatenate(ph), omega=np.concatenate(om), events=events)


def run(d):
    est = GaitEstimator(EstimatorParams(kind_defaults(d["kind"])))
    return est.run(d["theta"], d["ev"], dt=d["dt"])


def strides_to_converge(d, out):
    """Per bout, the matrix's conv column: the true strides begun when converged starts to
    hold (90 % of the time from there to the bout's second-to-last heel strike; the last
    strides fade out), None if it never does."""
    conv = out["converged"].astype(bool)
    res = []
    for evs in d["events"]:
        k = np.round(evs / d["dt"]).astype(int)
        first = None
        for i in np.flatnonzero(conv[k[0]:k[-2]]) + k[0]:
            if conv[i:k[-2]].mean() >= 0.9:
                first = int(np.searchsorted(k, i, side="right"))
                break
        res.append(first)
    return res


def wrong_converged_s(d, out):
    """Seconds converged while the phase at the latest true heel strike is more than
    WRONG_RAD off or omega more than WRONG_OMEGA off the truth (the matrix's wrong lock)."""
    dt = d["dt"]
    conv = out["converged"].astype(bool)
    k = np.concatenate([np.round(e / dt).astype(int) for e in d["events"]])
    err = np.abs((out["phase"][k] - d["phase"][k] + np.pi) % (2 * np.pi) - np.pi)
    j = np.searchsorted(k, np.arange(len(conv)), side="right") - 1
    bad = np.where(j >= 0, err[np.clip(j, 0, None)] > WRONG_RAD, False)
    w = d["omega"]
    bad |= (w > 0) & (np.abs(out["omega"] / np.where(w > 0, w, 1.0) - 1.0) > WRONG_OMEGA)
    return float((bad & conv).sum() * dt)


KINDS = [("ankle", 1000.0), ("vgrf", 200.0), ("hip", 100.0)]


@pytest.mark.parametrize("kind,rate", KINDS)
def test_every_bout_converges_by_its_fifth_stride(kind, rate):
    """Walking on after each stand at the same cadence: the estimator is converged from
    the 5th stride of the bout on (issue 10: within 5 strides after a stop; the supervisor
    then ramps in), never on a wrong lock. Main (fe3ea12) on these walks (3 seeds, 15 bouts
    after a stand per kind): ankle 4 of 15 bouts within 5 strides and 4 never, vgrf 5 and
    1, hip at 100 Hz 12 and 2: the phase error learnt at the first event of the bout and
    the pool's own re-synchronisation to the input corrected the same free-run drift twice
    (and the strides of the deceleration before the stand had been learnt as the gait)."""
    for seed in (0, 1, 2):
        d = walk_stop_walk(kind, rate, 0.1, seed, same_cadence=True)
        out = run(d)
        conv = strides_to_converge(d, out)
        assert all(c is not None and c <= 5 for c in conv[1:]), (seed, conv)
        assert wrong_converged_s(d, out) == 0.0, (seed, conv)


@pytest.mark.parametrize("kind,rate", KINDS)
def test_a_new_cadence_after_a_stand_costs_at_most_a_stride(kind, rate):
    """Each bout at its own cadence (the emulator's stop_and_go speeds: up to 15 % between
    bouts): the first stride of the bout tells the new cadence (omega is seeded on it), and
    the lock needs two heel strikes after that, so a bout whose cadence changed by more than
    the lock tolerance allows within one stride converges one stride later: from the 6th
    stride on at the latest, and never on a wrong lock. Main: 4, 2 and 3 of the 15 bouts
    never converged (ankle, vgrf, hip)."""
    for seed in (0, 1, 2):
        d = walk_stop_walk(kind, rate, 0.1, seed)
        out = run(d)
        conv = strides_to_converge(d, out)
        assert all(c is not None and c <= 6 for c in conv[1:]), (seed, conv)
        assert wrong_converged_s(d, out) == 0.0, (seed, conv)


def test_the_second_heel_strike_after_a_stand_is_on_time():
    """The mechanism: while the wearer stands the pool free-runs (it keeps the gait's
    waveform and phi_e its phase relation to the heel strikes), so at the first heel strike
    of the next walk the pool's timing is off by whatever it ran meanwhile. Main learnt
    that error into phi_e (kp_first) while the pool, learning again, re-synchronised itself
    to the angle: the same error corrected twice, and the output phase at the next heel
    strike was off by about as much the other way (main, seed 0, the phase error at the
    bout's first and second accepted heel strikes: -2.23 then +1.30, +2.00 then -1.34,
    -3.05 then +1.61 rad; up to 1.61 rad at the second over seeds 0-3). Now the event's
    correction re-times the pool (all harmonics) and phi_e keeps the relation: at the second
    accepted heel strike of every bout after the first (cadence unchanged across the stand,
    so that only the re-timing is judged) the output phase is within 0.3 rad (the default
    lock_tol_rad) of the truth (now at most 0.14)."""
    for seed in (0, 1, 2, 3):
        d = walk_stop_walk("ankle", 1000.0, 0.1, seed, same_cadence=True)
        out = run(d)
        acc = np.flatnonzero(out["event"] == 1)
        for evs in d["events"][1:]:
            k0 = int(round(evs[0] / d["dt"]))
            i = int(acc[acc > k0][1])                           # the bout's second event
            err = (out["phase"][i] - d["phase"][i] + np.pi) % (2 * np.pi) - np.pi
            assert abs(err) < 0.3, (seed, round(float(evs[0]), 2), float(err))


def test_a_standing_wearer_gets_no_torque_and_the_next_bout_does():
    """The estimator holds |alpha1| through a stand (its oscillators learn only their
    offset), so the assistance's amplitude gate alone kept most of the torque on a standing
    wearer until the supervisor's STOPPED, 2.5 s into the stand (the 60-minute soak: push-offs
    of 14 N m on a wearer who stood). The stand gate closes on the estimator's `still`. On
    generated stop-and-go walks through the estimator and the example config's ankle profile
    (C, gs_assist, phase_profile: its torque depends on the phase alone): no torque from
    a stride after each walk's last heel strike (its contact held for a stride: the
    estimator's stop rule, gs_gait.h) plus stand_fade_s to the stand's end, and the bout
    after it gets its push-offs. With the stop at 1.5 strides without a contact onset alone
    (main before the held contact) the gait phase ran on into the stand."""
    import math

    from gaitsync import config as cf
    from gaitsync._ffi import ffi, lib
    from gaitsync.devices.faults import SCENARIO_DIR
    conf = cf.load(SCENARIO_DIR.parent / "gaitsync.toml")
    d = walk_stop_walk("ankle", 1000.0, 0.1, 1)
    out = run(d)
    p = cf.assist_params(conf, "left")
    p.mode = lib.GS_ASSIST_PHASE_PROFILE
    a = ffi.new("gs_assist_t *")
    assert lib.gs_assist_init(a, p) == lib.GS_OK
    i, o = ffi.new("gs_assist_input_t *"), ffi.new("gs_assist_output_t *")
    i.dt_s, i.level, i.scale, i.contact, i.force_n, i.gait = d["dt"], 0.5, 1.0, -1, math.nan, ffi.NULL
    tau = np.zeros(len(d["theta"]))
    for k in range(len(tau)):
        i.phase_rad, i.omega_rad_s = float(out["phase"][k]), float(out["omega"][k])
        i.amplitude_rad, i.still = float(out["alpha1"][k]), int(out["still"][k])
        assert lib.gs_assist_step(a, i, o) == lib.GS_OK
        tau[k] = abs(o.tau_cmd_nm)
    peak = 0.5 * max(abs(v) for v in list(p.profile_nm)[:p.table_n])   # level 0.5
    stand = d["omega"] == 0
    t = np.arange(len(tau)) * d["dt"]
    checked = 0
    for b, ev in enumerate(d["events"][:-1]):
        s0 = int(np.flatnonzero(stand & (t > ev[-1]))[0])           # the stand after bout b
        s1 = int(np.flatnonzero(~stand & (t > t[s0]))[0])           # the next bout begins
        quiet = ev[-1] + float(np.diff(ev).max()) + p.stand_fade_s   # the longest stride
        k0 = int(np.ceil(quiet / d["dt"]))
        if k0 < s1:
            # the insole's 100 Hz samples time the heel strike within ~10 ms of the truth:
            # the gate may close that much after `quiet`, where the profile is ~0 (main: 11 N m)
            assert tau[k0:s1].max() < 0.01, (b, quiet, tau[k0:s1].max())
            checked += 1
        nxt = d["events"][b + 1]
        after = tau[s1:int(nxt[-1] / d["dt"])]
        assert after.max() > 0.9 * peak, (b, after.max(), peak)    # push-offs in the next bout
    assert checked >= 3, checked
