"""The bumpless parameter switch (csrc/gs_switch.h) through cffi: the raised-cosine
cross-fade of two parameter sets' mode torques, its rate bound, refusals, and the
estimator gains that change without re-learning (and replay the same way)."""
from __future__ import annotations

import math

import numpy as np

from gaitsync._ffi import ffi, lib

from test_assist import inp, make, params

DT = 0.001
FADE_S = 0.5


def _switch(fade_s=FADE_S):
    s = ffi.new("gs_switch_t *")
    assert lib.gs_switch_init(s, fade_s) == lib.GS_OK
    return s


def _run(s, a, n, phase=1.0):
    raw, cmd = [], []
    out = ffi.new("gs_assist_output_t *")
    for _ in range(n):
        assert lib.gs_switch_step(s, a, inp(phase_rad=phase, theta_hat_rad=-0.2), out) \
            == lib.GS_OK
        raw.append(out.tau_raw_nm)
        cmd.append(out.tau_cmd_nm)
    return np.array(raw), np.array(cmd)


def test_a_mode_change_cross_fades_the_two_mode_torques():
    # constant inputs: each mode's torque is constant, so every change of the
    # commanded torque comes from the switch (a step would be the slew limit's 1e6 N m/s)
    a = make(lib.GS_ASSIST_PHASE_PROFILE)
    s = _switch()
    _run(s, a, 50)
    old = lib.gs_assist_mode_torque(params(lib.GS_ASSIST_PHASE_PROFILE), inp(phase_rad=1.0))
    to = params(lib.GS_ASSIST_IMPEDANCE)
    new = lib.gs_assist_mode_torque(to, inp(phase_rad=1.0, theta_hat_rad=-0.2))
    assert abs(new - old) > 5.0
    assert lib.gs_switch_start(s, a, to) == lib.GS_OK
    n = round(FADE_S / DT)
    raw, cmd = _run(s, a, n + 50)
    t = DT * np.arange(1, n + 51)
    w = np.where(t >= FADE_S, 1.0, 0.5 * (1 - np.cos(np.pi * np.minimum(t, FADE_S) / FADE_S)))
    np.testing.assert_allclose(raw, (1 - w) * old + w * new, rtol=0, atol=1e-12)
    # |d tau/dt| <= pi / (2 fade_s) |tau_new - tau_old| (gs_switch.h), and it ends at new
    rate = np.abs(np.diff(np.concatenate([[old], cmd]))) / DT
    assert rate.max() <= math.pi / (2 * FADE_S) * abs(new - old) * (1 + 1e-9)
    assert rate.max() >= 0.99 * math.pi / (2 * FADE_S) * abs(new - old)   # the bound is tight
    assert cmd[-1] == new and not s.active and lib.gs_switch_weight(s) == 1.0


def test_a_switch_refuses_a_second_change_and_bad_params_and_changes_nothing():
    a = make(lib.GS_ASSIST_PHASE_PROFILE)
    s = _switch()
    bad = params(lib.GS_ASSIST_IMPEDANCE, tau_slew_nm_s=0.0)
    assert lib.gs_switch_start(s, a, bad) == lib.GS_E_PARAM
    assert a.p.mode == lib.GS_ASSIST_PHASE_PROFILE and not s.active
    assert lib.gs_switch_start(s, a, params(lib.GS_ASSIST_IMPEDANCE)) == lib.GS_OK
    assert lib.gs_switch_start(s, a, params(lib.GS_ASSIST_TRANSPARENT)) == lib.GS_E_STATE
    assert a.p.mode == lib.GS_ASSIST_IMPEDANCE
    assert lib.gs_switch_init(s, 0.0) == lib.GS_E_PARAM


def _gait(params_ptr):
    g = ffi.new("gs_gait_t *")
    assert lib.gs_gait_init(g, params_ptr) == lib.GS_OK
    return g


def test_estimator_gains_change_without_relearning_and_replay_applies_them_alike():
    from gaitsync.tools.estim import run_chunks
    p0 = ffi.new("gs_gait_params_t *")
    lib.gs_gait_params_default(p0)
    p1 = ffi.new("gs_gait_params_t *")
    p1[0] = p0[0]
    p1.ao.eta, p1.ao.nu_phi, p1.phase.kp = 2.0 * p0.ao.eta, 1.5 * p0.ao.nu_phi, 0.8
    p1.ao.harmonics = p0.ao.harmonics + 1          # not a gain: must not be taken
    n, k = 6000, 3000
    t = np.arange(n) * DT
    theta = 0.3 * np.sin(2 * np.pi * t) + 0.1 * np.sin(4 * np.pi * t + 1)
    g = _gait(p0)
    out = ffi.new("gs_gait_out_t *")
    outs = []
    for i in range(n):
        if i == k:
            before = (g.ao.omega, g.ao.alpha[0], g.ao.phi[0])
            assert lib.gs_switch_gait_gains(g, p1) == lib.GS_OK
            assert (g.ao.omega, g.ao.alpha[0], g.ao.phi[0]) == before      # state kept
            assert g.ao.p.eta == p1.ao.eta and g.phase.p.kp == 0.8
            assert g.ao.p.harmonics == p0.ao.harmonics
        lib.gs_gait_step(g, float(theta[i]), math.nan, DT, out)
        outs.append(out.theta_hat)
    outs = np.array(outs)
    ref = np.concatenate([o["theta_hat"].copy() for _a, _b, o in run_chunks(p0, theta, None, DT)])
    assert (outs[:k] == ref[:k]).all() and not (outs[k:] == ref[k:]).all()
    rep = np.concatenate([o["theta_hat"].copy() for _a, _b, o in
                          run_chunks(p0, theta, None, DT, chunk=1024, changes=[(k, p1)])])
    assert (rep.view(np.uint64) == outs.view(np.uint64)).all()       # bit for bit
    bad = ffi.new("gs_gait_params_t *")
    bad[0] = p1[0]
    bad.phase.kp = 5.0                                 # outside (0, 2]: gs_phase_init refuses
    assert lib.gs_switch_gait_gains(g, bad) == lib.GS_E_PARAM and g.phase.p.kp == 0.8
