"""A vibrating insole (the emulator's fault ``vibration`` on the insole node: + amplitude
sin(2 pi f t) on the GRF, devices/faults.py) and what it must not do to the ankle's gait
estimator (issue 10: an event detector never fires twice per stride; no harmonic lock; a
wrong lock never counts as converged). The walks are gaitsync.signals.gait_input's ankle
rows (Winter's ankle angle to the oscillators, heel strikes from the 100 Hz insole), the
vibration added to the insole samples like the emulator does, 14-bit ADC over 0..2000 N."""
from __future__ import annotations

import math

import numpy as np
import pytest

from gaitsync._ffi import ffi, lib
from gaitsync.bench.matrix import MATCH_STRIDES
from gaitsync.estimator import GaitEstimator
from gaitsync.params import EstimatorParams, kind_defaults
from gaitsync.signals import FORCE_LSB_N, INSOLE_MAX_HZ, gait_input

VIB_S = 5.0          # the fault matrix's vibration: 5 s
VIB_AT = 20.0        # s after the first step: converged long before (conv within 7 strides)


def vibrating(g, amp_n, freq_hz, t0, dur=VIB_S):
    """g's insole force with amp_n sin(2 pi freq_hz (t - t0)) on its samples in [t0, t0+dur)."""
    ev = g.ev.copy()
    n = len(ev)
    t = np.arange(n) * g.dt
    step = max(1, int(round(g.rate_hz / INSOLE_MAX_HZ)))
    ts = t[(np.arange(n) // step) * step]                   # the insole's own sample times
    on = (ts >= t0) & (ts < t0 + dur)
    v = ev[on] + amp_n * np.sin(2 * math.pi * freq_hz * (ts[on] - t0))
    ev[on] = np.clip(np.round(v / FORCE_LSB_N) * FORCE_LSB_N, 0.0, 2000.0)
    return ev


def run_vibrating(seed, amp_n, freq_hz):
    g = gait_input("ankle", 1000.0, 0.1, "constant", "cold", seed)
    t0 = float(g.events_t[0]) + VIB_AT
    ev = vibrating(g, amp_n, freq_hz, t0)
    est = GaitEstimator(EstimatorParams(kind_defaults("ankle")))
    n0 = g.n_prefix
    est.run_final(g.theta[:n0], ev[:n0], dt=g.dt)
    out = est.run(g.theta[n0:], ev[n0:], dt=g.dt)
    t = (np.arange(len(out)) + n0) * g.dt
    return g, out, t, t0


def spurious_events(g, out, t_from):
    """Accepted events from t_from on without a true heel strike within MATCH_STRIDES of a
    stride (the matrix's criterion)."""
    t_acc = out["t_event"][out["event"] == 1] - g.dt        # gs clock: sample k at (k+1) dt
    t_acc = t_acc[(t_acc >= t_from) & (t_acc < g.events_t[-2])]
    T = float(np.median(np.diff(g.events_t)))
    return [float(ta) for ta in t_acc
            if np.min(np.abs(g.events_t - ta)) > MATCH_STRIDES * T]


def _fundamental_and_phase_after(g, out, t, t0, strides, seed):
    """Omega within 25 % of the truth (the matrix's wrong-lock bound) from the vibration
    on, and the phase at the true heel strikes within 0.5 rad (its wrong-phase bound) from
    ``strides`` strides after the vibration."""
    w = g.omega_true[g.n_prefix:]
    sel = (t >= t0) & (w > 0)
    ratio = out["omega"][sel] / w[sel]
    assert np.all(np.abs(ratio - 1) <= 0.25), (seed, ratio.min(), ratio.max())
    T = float(np.median(np.diff(g.events_t)))
    evs = g.events_t[(g.events_t > t0 + VIB_S + strides * T) & (g.events_t < g.events_t[-2])]
    k = np.round(evs / g.dt).astype(int) - g.n_prefix
    err = np.abs((out["phase"][k] - g.phase_true[g.n_prefix:][k] + np.pi) % (2 * np.pi) - np.pi)
    assert np.max(err) < 0.5, (seed, err)


@pytest.mark.parametrize("freq_hz", [3.0, 4.0, 6.0])
def test_a_vibrating_insole_puts_no_heel_strike_in_swing(freq_hz):
    """500 N at 3-6 Hz: every lobe of the vibration in swing rose through hs_on and, once
    0.4 s after the last detection, counted as a heel strike; its interval (~half a stride)
    then shrank the gate and re-seeded the pool on twice the gait's frequency (main, 4 Hz:
    seed 3 omega 2.0x truth for 6 s, phase RMSE 1.7 rad during the vibration; seed 1 at
    800 N 2.0-2.6x for 18 s). A lobe loads the insole for at most half a vibration period
    (<= 0.17 s at 3 Hz), a stance for more than half a stride (walking: double support):
    no accepted event without a true heel strike, omega within 25 % of the truth (the
    matrix's wrong-lock bound) from the vibration on, and the phase at the true heel
    strikes within 0.5 rad (the matrix's wrong-phase bound) from two strides after it."""
    for seed in (1, 2, 3):
        g, out, t, t0 = run_vibrating(seed, 500.0, freq_hz)
        assert spurious_events(g, out, t0) == [], (seed, freq_hz)
        _fundamental_and_phase_after(g, out, t, t0, strides=2, seed=seed)


def test_real_strides_are_no_stops_to_a_pool_on_a_harmonic():
    """After the vibration the pool sat on 2x the gait's frequency, and the real heel
    strikes, 1.23 s apart, came back. gs_phase took every one of those intervals for a stop
    (a new walk: the stride history cleared), since it was miss_periods = 2 pool periods
    (2 x 2 pi/omega < 1.23 s) or more: the events' stride stayed unknown (main: stride_s 0
    for 12 s of walking), so gs_gait could not see the wrong harmonic and re-seed. On
    gs_phase alone, heel strikes every 1.2 s while omega holds 2.1x their frequency: the
    events' stride is known and consistent from the third interval on, at 1.2 s."""
    p = ffi.new("gs_phase_params_t *")
    lib.gs_phase_params_default(p)
    p.event_mode, p.hs_on, p.hs_off = lib.GS_EVENT_HEEL_STRIKE, 40.0, 20.0
    s = ffi.new("gs_phase_t *")
    assert lib.gs_phase_init(s, p) == 0
    o = ffi.new("gs_phase_out_t *")
    T = 1.2
    onsets = 1.0 + T * np.arange(10)
    w = 2.1 * 2 * np.pi / T                # the pool on the 2nd harmonic (main's: 2.0-2.2x)
    seen = []
    for k in range(int((onsets[-1] + 0.8) / 1e-3)):
        t = (k + 1) * 1e-3
        f = max((min(4400.0 * (t - a), 600.0) for a in onsets if a <= t < a + 0.7),
                default=0.0)                                 # a 0.7 s stance at 600 N
        lib.gs_phase_step(s, (w * t) % (2 * np.pi), w, 0.0, 1.0, np.nan, f, 1e-3, o)
        if o.detected:
            seen.append((o.stride_ok, o.stride_s))
    assert len(seen) == len(onsets)
    assert all(ok and abs(st - T) < 0.01 for ok, st in seen[3:]), seen


@pytest.mark.parametrize("amp_n", [500.0, 800.0])
def test_a_slow_vibration_does_not_re_seed_the_pool_on_a_harmonic(amp_n):
    """At 2 Hz a lobe of the vibration loads the insole for ~0.23 s, as long as the
    shortest stance, so swing lobes still count as heel strikes and the events' stride is
    about half the gait's. gs_gait re-seeded the pool on it (main: seed 3 at 500 N omega
    2.0x truth for 6 s, seed 1 at 800 N 2.0-2.6x for 17 s), remapping its harmonics as if
    it had sat on a sub-harmonic: the ankle's 2nd harmonic is as large as its 1st, so
    gs_ao_reseed's amplitude test cannot tell. The angle can: it does not repeat at half
    its stride (NMD ~1 there, ~0.01 at the stride), so the re-seed is refused. Omega stays
    within 25 % of the truth (the matrix's wrong-lock bound) from the vibration on, and the
    phase at the true heel strikes is within 0.5 rad from three strides after it (issue
    10: the fundamental within 3 strides)."""
    for seed in (1, 2, 3):
        g, out, t, t0 = run_vibrating(seed, amp_n, 2.0)
        _fundamental_and_phase_after(g, out, t, t0, strides=3, seed=seed)


def test_the_residual_at_an_event_is_the_phase_at_its_own_time():
    """A heel strike is accepted after its initial contact (the flank's samples, now also
    hs_stance_s), and phi_e moves meanwhile while an earlier correction is still being
    spread (max_rate). The residual that `locked` judges took phi_n at the event but phi_e
    of the accepting tick: with the stance wait up to 0.2 rad off, enough to call a wrong
    phase locked (ankle, 100 Hz, 0.3 deg, after 25 min standing, seed 3: converged with
    the phase 0.75 rad off at a true event). On gs_phase alone, a pool 30 % fast (phi_e
    always catching up at max_rate = 1 rad/s) and a 100 Hz insole: at every accepted event
    the residual is the output phase at the event's time, within 0.01 rad (main: off by
    the 30 ms of three insole samples at 1 rad/s)."""
    p = ffi.new("gs_phase_params_t *")
    lib.gs_phase_params_default(p)
    p.event_mode, p.hs_on, p.hs_off = lib.GS_EVENT_HEEL_STRIKE, 40.0, 20.0
    s = ffi.new("gs_phase_t *")
    assert lib.gs_phase_init(s, p) == 0
    o = ffi.new("gs_phase_out_t *")
    T, dt = 1.2, 1e-3
    onsets = 1.0 + T * np.arange(12)
    w = 1.3 * 2 * np.pi / T
    n = int((onsets[-1] + 0.8) / dt)
    ts = (np.arange(n) + 1) * dt
    phase = np.zeros(n)
    checks = []
    f = 0.0
    for k in range(n):
        t = ts[k]
        if k % 10 == 0:                                      # a 100 Hz insole, held
            f = max((min(4400.0 * (t - a), 600.0) for a in onsets if a <= t < a + 0.7),
                    default=0.0)
        lib.gs_phase_step(s, (w * t) % (2 * np.pi), w, 0.0, 1.0, np.nan, f, dt, o)
        phase[k] = o.phase
        if o.event:
            checks.append((k, o.t_k, o.residual))
    assert len(checks) >= 8
    un = np.unwrap(phase)
    for k, t_k, res in checks[1:]:
        at = np.interp(t_k, ts[:k + 1], un[:k + 1])
        d = (res - at + np.pi) % (2 * np.pi) - np.pi
        assert abs(d) < 0.01, (t_k, res, at, d)
