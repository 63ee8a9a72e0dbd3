"""Gait phase (Yan eqs 6-11) and the accuracy properties of issue 2 on synthetic signals."""
from __future__ import annotations

import math

import numpy as np
import pytest

from gaitsync._ffi import ffi, lib
from gaitsync.bench.accuracy import derivative_study, phase_metrics, wrap_pi
from gaitsync.estimator import GaitEstimator
from gaitsync.params import EstimatorParams
from gaitsync.signals import hip_treadmill


def phase_obj(**kw):
    p = ffi.new("gs_phase_params_t *")
    lib.gs_phase_params_yan(p)
    for k, v in kw.items():
        setattr(p, k, v)
    s = ffi.new("gs_phase_t *")
    assert lib.gs_phase_init(s, p) == 0
    return s


def test_eq9_rewrap_keeps_the_phase_error_continuous():
    """Events arrive with phi_n just below then just above pi: P_e flips from -pi to +pi,
    eq 9 keeps P~_e on the same side (near -pi), and the output phase at events -> 0."""
    s = phase_obj(event_mode=lib.GS_EVENT_HEEL_STRIKE, hs_on=1.0, hs_off=0.5)
    o = ffi.new("gs_phase_out_t *")
    w = 2 * math.pi
    dt = 1e-3
    pe, resid = [], []
    offset = math.pi - 0.02
    for k in range(20000):
        t = (k + 1) * dt
        phi1 = (w * t + offset + 0.03 * math.sin(0.5 * t)) % (2 * math.pi)  # drifts across pi
        ev = 1.0 if (t % 1.0) < 0.3 else 0.0          # contact at every whole second
        lib.gs_phase_step(s, phi1, w, 0.0, 1.0, math.nan, ev, dt, o)
        if o.event:
            pe.append(o.pe_tilde)
            resid.append(o.residual)
    pe = np.array(pe)
    assert np.all(np.abs(np.diff(pe)) < 0.2), "P~_e jumped by 2pi: eq 9 re-wrapping missing"
    assert np.max(np.abs(resid[-5:])) < 0.03


def test_rho_gate_rejects_early_detections():
    s = phase_obj(event_mode=lib.GS_EVENT_HEEL_STRIKE, hs_on=1.0, hs_off=0.5, rho=0.7)
    o = ffi.new("gs_phase_out_t *")
    times = []
    for k in range(5000):
        t = (k + 1) * 1e-3
        # contacts at 0.5, 1.0 (accepted), 1.3 (< 0.7 T after 1.0: rejected), 2.0
        ev = 1.0 if any(a <= t < a + 0.05 for a in (0.5, 1.5, 1.8, 2.5)) else 0.0
        lib.gs_phase_step(s, (2 * math.pi * t) % (2 * math.pi), 2 * math.pi, 0, 1, math.nan, ev,
                          1e-3, o)
        if o.event:
            times.append(round(o.t_k, 3))
    assert times == [0.5, 1.5, 2.5]
    assert s.rejected == 1


def _flank_run(onsets, slope, rate=1000.0, sample_div=10, level=0.0, plateau=None, **kw):
    """Heel strikes on a force sampled every sample_div ticks and held between samples (an
    insole at 100 Hz fed at 1 kHz): force = level + slope (t - t0) from each onset t0 for
    0.3 s (or a plateau at `plateau` once reached), level in swing. Returns t_k per event."""
    s = phase_obj(event_mode=lib.GS_EVENT_HEEL_STRIKE, hs_on=150.0, hs_off=50.0, **kw)
    o = ffi.new("gs_phase_out_t *")
    dt, w = 1.0 / rate, 2 * math.pi / 1.2
    held, out = level, []
    for k in range(int((onsets[-1] + 0.6) * rate)):
        t = (k + 1) * dt
        if k % sample_div == 0:
            held = level
            for t0 in onsets:
                if t0 <= t < t0 + 0.3:
                    f = level + slope * (t - t0)
                    held = min(f, plateau) if plateau is not None else f
        lib.gs_phase_step(s, (w * t) % (2 * math.pi), w, 0.0, 1.0, math.nan, held, dt, o)
        if o.event:
            out.append((o.t_k, o.residual))
    return out


def test_heel_strike_is_timed_at_initial_contact_between_samples():
    """Insole at 100 Hz, onsets at arbitrary sub-sample times, a 4400 N/s flank (75 kg at
    2.4 km/h, devices/wearer.py): reaching hs_on = 150 N takes 34 ms (0.18 rad of a 1.2 s
    stride) plus up to one 10 ms sample. The detector follows the flank back to the swing
    baseline (here 12 N, an insole preload): t_k within 0.1 ms of the onset."""
    onsets = [1.0 + 1.2 * i + 0.00137 * i for i in range(8)]
    got = _flank_run(onsets, 4400.0, level=12.0)
    assert len(got) == len(onsets)
    err = np.array([tk for tk, _ in got]) - np.array(onsets)
    assert np.max(np.abs(err)) < 1e-4, err
    # the output phase is 0 at the onsets once learnt (eq 10)
    assert abs(got[-1][1]) < 0.01


def test_heel_strike_timing_bounds():
    """A flank steeper than one sample (0 -> above hs_on between two samples): no slope to
    follow, t_k is the crossing sample. A flank that stalls just under hs_on (tiny slope
    between the two samples) is not followed back further than 0.1 period."""
    onsets = [1.0033, 2.2033, 3.4033]
    got = _flank_run(onsets, 1e6)                       # a step: crossing at the next sample
    tks = [tk for tk, _ in got]
    assert np.allclose(tks, [1.011, 2.211, 3.411], atol=1e-9)
    # rises at 4400 N/s to 149 N, then 0.5 N per sample: the line would go back ~3 s
    s = phase_obj(event_mode=lib.GS_EVENT_HEEL_STRIKE, hs_on=150.0, hs_off=50.0)
    o = ffi.new("gs_phase_out_t *")
    w = 2 * math.pi / 1.2
    f = [0.0] * 50 + [min(149.0, 44.0 * i) for i in range(1, 5)] + [149.5, 150.0]
    for k, v in enumerate(np.repeat(f, 10)):
        lib.gs_phase_step(s, (w * (k + 1) * 1e-3) % (2 * math.pi), w, 0, 1, math.nan, v, 1e-3, o)
    assert s.events == 1
    assert s.t_k == pytest.approx(0.551 - 0.1 * 1.2, abs=1e-9)


def test_one_event_per_stride_and_a_continuous_phase():
    sig = hip_treadmill(segment_s=30.0, seed=4)
    out = GaitEstimator(EstimatorParams()).run(sig.theta, dt=sig.dt)
    ev = np.where(out["event"] == 1)[0]
    # one accepted event per true stride; the first stride (amplitude fading in) may give none
    assert len(sig.events_t) - 1 <= len(ev) <= len(sig.events_t)
    walk = sig.walking[1:] & sig.walking[:-1]
    walk[: int(sig.events_t[10] / sig.dt)] = False        # after the cold start
    walk[int(sig.events_t[-2] / sig.dt):] = False         # and before the stop
    dphi = wrap_pi(np.diff(out["phase"]))[walk]
    dtrue = wrap_pi(np.diff(sig.phase_true))[walk]
    # no jumps anywhere while walking: issue 10's bound on a jump, 0.01 rad
    assert np.max(np.abs(dphi - dtrue)) < 0.01
    # converged on constant walking: at most one stride (1.1 s) of the last 20 s lost
    assert out["converged"][sig.walking][-20000:].mean() > 1 - 1.1 / 20


@pytest.fixture(scope="module")
def treadmill_runs():
    """Shortened Yan protocol (40 s segments), two seeds, the default parameters."""
    runs = {}
    for seed in (1, 2):
        sig = hip_treadmill(segment_s=40.0, seed=seed)
        runs[seed] = (sig, GaitEstimator(EstimatorParams()).run(sig.theta, dt=sig.dt))
    return runs


@pytest.mark.parametrize("seed", [1, 2])
def test_phase_accuracy_against_true_phase(treadmill_runs, seed):
    sig, out = treadmill_runs[seed]
    m = phase_metrics(sig, out)
    ao, lz, fe = m["phase"], m["phase_lenzi"], m["phase_ferris"]
    assert m["events_transition"] >= 10
    assert ao["rmse_constant_rad"] <= 0.05            # issue 10's target (Yan: 0.067)
    assert ao["rmse_transition_rad"] <= 0.07          # issue 10's target (Yan: 0.090)
    for base in (lz, fe):
        assert ao["rmse_constant_rad"] < base["rmse_constant_rad"]
        assert ao["rmse_transition_rad"] < base["rmse_transition_rad"]
    assert m["max_jump_at_stride_rad"] <= 0.01        # issue 10's bound on a jump
    assert 1 <= m["strides_to_2pct_omega"] <= 7       # Yan 2017 2.2.1: "within 7 strides"


def test_the_paper_preset_reproduces_the_paper_accuracy():
    """Yan's configuration (preset yan2017-hip: nu=1, eta=0.4, the running maximum, the gate
    on 2 pi/omega) on Yan's protocol: the RMSE at events at constant speed lies within Yan's
    reported figure, 0.067 rad (Fig. 8a, the largest of the speeds' means) +- 2 x its SD
    over subjects (<= 0.016 rad): [0.035, 0.099]."""
    sig = hip_treadmill(segment_s=40.0, seed=1)
    out = GaitEstimator(EstimatorParams({"preset": "yan2017-hip"})).run(sig.theta, dt=sig.dt)
    m = phase_metrics(sig, out)
    assert 0.067 - 2 * 0.016 <= m["phase"]["rmse_constant_rad"] <= 0.067 + 2 * 0.016


def test_derivatives_beat_the_kalman_sweep():
    d = derivative_study(duration_s=30.0, skip_s=15.0)
    ao = d["ao"]
    assert abs(ao["vel_lag_ms"]) <= 5 and abs(ao["acc_lag_ms"]) <= 5
    assert ao["acc_mae"] <= 0.5 * d["kalman_best_acc_mae_lag_le_10ms"]
    assert ao["acc_mae"] <= d["kalman_best_acc_mae"]
    assert ao["vel_mae"] <= d["kalman_best_vel_mae"]
    # the Kalman trade-off the oscillators remove: least-error setting lags, fast one is noisy
    best = min(d["kalman"].values(), key=lambda m: m["acc_mae"])
    assert best["acc_lag_ms"] > 5
