"""Assistance of one joint through cffi: each mode's equation, the one-sided clamp,
the torque slew limit, and the force loop closing on a simple pneumatic-muscle model."""
from __future__ import annotations

import math

import numpy as np
import pytest

from gaitsync._ffi import ffi, lib

DT = 0.001


def params(mode, **over):
    p = ffi.new("gs_assist_params_t *")
    d = dict(mode=mode, table_n=4, weight_kg=70.0, kc_stance=0.1, kp_stance=-1.0,
             ka_stance=0.01, kc_swing=0.0, kp_swing=-0.5, ka_swing=0.0,
             swing_start_rad=math.pi, swing_end_rad=2 * math.pi, pull_sign=1.0,
             tau_max_nm=60.0, tau_slew_nm_s=1e6, lever_m=0.1, pretension_n=5.0,
             force_max_n=800.0, kp_mv_n=5.0, ki_mv_n_s=20.0, mv_closed=5000.0, mv_min=0.0,
             mv_max=10000.0, mv_slew_per_s=1e7, walk_amp_zero_rad=0.035, walk_amp_full_rad=0.07,
             stand_fade_s=0.5)
    d.update(over)
    for k, v in d.items():
        setattr(p, k, v)
    p.profile_nm[0:4] = [0.0, 10.0, 20.0, 10.0]
    p.k_nm_rad[0:4] = [100.0, 100.0, 200.0, 200.0]
    p.b_nm_s_rad[0:4] = [1.0, 1.0, 1.0, 1.0]
    return p


def make(mode, **over):
    a = ffi.new("gs_assist_t *")
    assert lib.gs_assist_init(a, params(mode, **over)) == lib.GS_OK
    return a


def inp(**kw):
    i = ffi.new("gs_assist_input_t *")
    d = dict(dt_s=DT, angle_rad=0.0, force_n=0.0, contact=-1, level=1.0, scale=1.0, vent=0,
             amplitude_rad=1.0)                       # walking: the gait-activity scale is 1
    d.update(kw)
    for k, v in d.items():
        setattr(i, k, v)
    return i


def step(a, i):
    o = ffi.new("gs_assist_output_t *")
    assert lib.gs_assist_step(a, i, o) == lib.GS_OK
    return o


def test_invalid_params():
    a = ffi.new("gs_assist_t *")
    assert lib.gs_assist_init(a, params(7)) == lib.GS_E_PARAM
    assert lib.gs_assist_init(a, params(1, table_n=1)) == lib.GS_E_RANGE
    assert lib.gs_assist_init(a, params(1, pull_sign=0.5)) == lib.GS_E_PARAM
    assert lib.gs_assist_init(a, params(1, mv_min=6000.0)) == lib.GS_E_PARAM


def test_phase_profile_interpolates_periodically_and_scales():
    tbl = ffi.new("double[]", [0.0, 10.0, 20.0, 10.0])
    assert lib.gs_assist_table(tbl, 4, math.pi / 4) == pytest.approx(5.0, abs=1e-12)
    assert lib.gs_assist_table(tbl, 4, 7 * math.pi / 4) == pytest.approx(5.0, abs=1e-12)  # wraps
    assert lib.gs_assist_table(tbl, 4, -math.pi / 2) == pytest.approx(10.0, abs=1e-12)
    a = make(lib.GS_ASSIST_PHASE_PROFILE)
    o = step(a, inp(phase_rad=math.pi, level=0.5, scale=0.8))
    assert o.tau_raw_nm == pytest.approx(20.0, abs=1e-12)
    assert o.tau_cmd_nm == pytest.approx(8.0, abs=1e-12)
    assert o.force_cmd_n == pytest.approx(5.0 + 8.0 / 0.1, abs=1e-9)


def test_impedance_ronsse_eq14_stance_swing():
    a = make(lib.GS_ASSIST_IMPEDANCE)
    o = step(a, inp(theta_hat_rad=-0.2, ddtheta_hat_rad_s2=10.0, contact=1))
    assert o.tau_raw_nm == pytest.approx(70 * (0.1 + 0.2 + 0.1), abs=1e-9)
    o = step(a, inp(theta_hat_rad=-0.2, contact=0))
    assert o.tau_raw_nm == pytest.approx(70 * 0.1, abs=1e-9)
    o = step(a, inp(theta_hat_rad=-0.2, contact=-1, phase_rad=4.0))   # window: swing
    assert o.tau_raw_nm == pytest.approx(70 * 0.1, abs=1e-9)


def test_oscillator_impedance_lintzen_eq1():
    a = make(lib.GS_ASSIST_OSC_IMPEDANCE)
    # no estimator given: the reference is the estimate itself (tests/core/test_assist_modes.py
    # checks the phase-shifted reference of a learnt waveform)
    o = step(a, inp(phase_rad=math.pi, angle_rad=0.1, theta_hat_rad=0.2, dtheta_hat_rad_s=0.5))
    assert o.tau_raw_nm == pytest.approx(200 * 0.1, abs=1e-9)
    assert (o.q_ref_rad, o.dq_ref_rad_s) == (0.2, 0.5)
    o = step(a, inp(phase_rad=math.pi, angle_rad=math.nan, theta_hat_rad=0.15))
    assert o.tau_raw_nm == pytest.approx(0.0, abs=1e-12)   # NaN q -> theta_hat


def test_one_sided_and_clamped():
    a = make(lib.GS_ASSIST_OSC_IMPEDANCE)
    o = step(a, inp(phase_rad=math.pi, angle_rad=0.3, theta_hat_rad=0.0))  # pushes: -60
    assert o.tau_raw_nm < 0 and o.tau_cmd_nm == 0.0 and o.force_cmd_n == 5.0
    o = step(a, inp(phase_rad=math.pi, angle_rad=0.0, theta_hat_rad=1.0))  # 200 > max
    assert o.tau_cmd_nm == 60.0
    b = make(lib.GS_ASSIST_OSC_IMPEDANCE, pull_sign=-1.0)
    o = step(b, inp(phase_rad=math.pi, angle_rad=0.3, theta_hat_rad=0.0))
    assert o.tau_cmd_nm == pytest.approx(-60.0) and o.force_cmd_n == pytest.approx(605.0)


def test_torque_slew_limit():
    a = make(lib.GS_ASSIST_PHASE_PROFILE, tau_slew_nm_s=1000.0)
    taus = [step(a, inp(phase_rad=math.pi)).tau_cmd_nm for _ in range(40)]
    rates = [abs(b - c) / DT for b, c in zip([0.0] + taus, taus)]
    assert max(rates) <= 1000.0 + 1e-6
    assert taus[-1] == pytest.approx(20.0)


def test_force_loop_tracks_on_a_muscle_model_and_respects_limits():
    # muscle: dF/dt = g (u - 5000) / 1000 - leak F, a first-order pneumatic model
    a = make(lib.GS_ASSIST_PHASE_PROFILE, mv_slew_per_s=2e5)
    force, g, leak = 0.0, 400.0, 1.0
    us = []
    for k in range(3000):
        o = step(a, inp(phase_rad=math.pi, force_n=force))
        us.append(o.valve_mv)
        force += DT * (g * (o.valve_mv - 5000.0) / 1000.0 - leak * force)
        force = max(force, 0.0)
    assert o.force_cmd_n == pytest.approx(205.0)
    assert force == pytest.approx(205.0, abs=2.0)                 # tracks within 1 %
    assert all(0.0 <= u <= 10000.0 for u in us)
    assert max(abs(b - c) for b, c in zip(us, us[1:])) <= 2e5 * DT + 1e-9


def test_vent_clears_at_once():
    a = make(lib.GS_ASSIST_PHASE_PROFILE)
    step(a, inp(phase_rad=math.pi, force_n=100.0))
    o = step(a, inp(phase_rad=math.pi, vent=1))
    assert (o.valve_mode, o.tau_cmd_nm, o.force_cmd_n, o.valve_mv) == (0, 0.0, 0.0, 0.0)


def _stride(a, n, **kw):
    """n ticks of a 1 s stride (omega 2 pi rad/s) from phase 0; the commanded torques."""
    out = []
    for k in range(n):
        out.append(step(a, inp(phase_rad=2 * math.pi * k / 1000, omega_rad_s=2 * math.pi,
                               **kw)).tau_cmd_nm)
    return out


def test_a_fade_never_pushes_harder_than_the_stride_before_it():
    # the profile peaks at 20 N m at full gait activity, 10 at half (amplitude 0.0525 rad:
    # smoothstep 0.5 between walk_amp_zero 0.035 and walk_amp_full 0.07)
    a = make(lib.GS_ASSIST_PHASE_PROFILE)
    assert max(_stride(a, 1000, amplitude_rad=1.0)) == pytest.approx(20.0)
    for _ in range(2):
        assert max(_stride(a, 1000, amplitude_rad=0.0525)) == pytest.approx(10.0)
    # (the 20 N m push-off is 2.5 strides before the fade; a stride 1.5 strides before it
    # would be held to: below)
    # the fault's inputs raise the activity as the fade begins (scale still 1): held at the
    # last 1.5 strides' 10 N m, not the 20 of two strides before, nor what the inputs ask
    faded = _stride(a, 1000, amplitude_rad=1.0, fading=1)
    assert max(faded) == pytest.approx(10.0, abs=1e-9)
    assert faded[500] == pytest.approx(10.0, abs=1e-9)       # held, not zeroed
    # the fade over (assistance back after the operator): the hold is gone
    assert max(_stride(a, 1000, amplitude_rad=1.0, fading=0)) == pytest.approx(20.0)
    # a push-off 1.5 strides before the fade is in what it holds to: its 20 N m
    _stride(a, 1000, amplitude_rad=0.0525)
    assert max(_stride(a, 1000, amplitude_rad=1.0, fading=1)) == pytest.approx(20.0)
    # a vent restarts the history: a fade right after it has nothing to hold
    step(a, inp(vent=1))
    assert max(_stride(a, 1000, amplitude_rad=1.0, fading=1)) == 0.0


def test_the_stand_gate_takes_the_torque_away_smoothly_and_gives_it_back():
    """While the estimator says the wearer stands, the torque ramps to 0 over stand_fade_s
    (a smoothstep of a linear ramp: |d gate / dt| <= 1.5 / stand_fade_s), and back when it
    says walking again; the amplitude gate alone held it (|alpha1| is held while still)."""
    a = make(lib.GS_ASSIST_PHASE_PROFILE)                   # stand_fade_s 0.5
    full = step(a, inp(phase_rad=math.pi, still=0)).tau_cmd_nm
    assert full == pytest.approx(20.0)
    down = [step(a, inp(phase_rad=math.pi, still=1)).tau_cmd_nm for _ in range(600)]
    assert down[499] == pytest.approx(0.0, abs=1e-9) and max(down[500:]) == 0.0
    assert 0.0 < down[200] < 20.0                               # on its way, not a step
    steps = np.abs(np.diff([full, *down]))
    assert steps.max() <= 20.0 * 1.5 * DT / 0.5 + 1e-9
    up = [step(a, inp(phase_rad=math.pi, still=0)).tau_cmd_nm for _ in range(600)]
    assert up[499] == pytest.approx(20.0) and np.abs(np.diff(up)).max() <= 20.0 * 1.5 * DT / 0.5 + 1e-9
