"""Assistance modes that look the learnt waveform up (issue 11): Lintzen's oscillator-based
impedance with Delta_phi(phi) = a_phi + f(phi) (eqs 1, 11, 12) and Ronsse's predictive mode,
on an estimator (gs_gait) that has learnt a sinusoid, so the reference is known exactly."""
from __future__ import annotations

import math

import numpy as np
import pytest

from gaitsync._ffi import ffi, lib
from gaitsync.params import EstimatorParams

A, W, DT = 0.3, 2 * math.pi / 1.1, 1e-3
N_TABLE = 16


@pytest.fixture(scope="module")
def learnt():
    """gs_gait after 20 s of theta = A sin(W t) (clean): the tick count and the state."""
    p = EstimatorParams({"phase": {"event": "none"}}).to_cdata()
    g = ffi.new("gs_gait_t *")
    assert lib.gs_gait_init(g, p) == lib.GS_OK
    n = 20000
    th = ffi.new("double[]", [A * math.sin(W * (k + 1) * DT) for k in range(n)])
    lib.gs_gait_run(g, th, ffi.NULL, ffi.NULL, DT, n, ffi.NULL)
    assert g.last.kernel_weight == 1.0      # the look-ups below are the kernel filter's
    return n, g


def params(mode, **over):
    p = ffi.new("gs_assist_params_t *")
    d = dict(mode=mode, table_n=N_TABLE, pull_sign=1.0, tau_max_nm=1e3, tau_slew_nm_s=1e9,
             lever_m=0.1, pretension_n=5.0, force_max_n=1e5, kp_mv_n=0.0, ki_mv_n_s=0.0,
             mv_closed=5000.0, mv_min=0.0, mv_max=10000.0, mv_slew_per_s=1e7,
             walk_amp_zero_rad=0.035, walk_amp_full_rad=0.07)
    d.update(over)
    for k, v in d.items():
        setattr(p, k, v)
    return p


def inputs(g, n, phase, angle):
    i = ffi.new("gs_assist_input_t *")
    i.dt_s, i.angle_rad, i.force_n, i.contact = DT, angle, math.nan, -1
    i.theta_hat_rad, i.dtheta_hat_rad_s = g.last.theta_hat, g.last.dtheta
    i.phase_rad, i.omega_rad_s, i.gait = phase, g.last.omega, g
    i.amplitude_rad = g.last.alpha1
    i.level, i.scale, i.vent = 1.0, 1.0, 0
    return i


def tol(dphi, rate=0.0):
    """A x (twice the kernels' smoothing of a sinusoid at h = 144, 2 (1 - exp(-1/(2h))) =
    0.7 %, + 1 % of the look-ahead for a 1 % error of the lock's frequency + ``rate``, the
    relative error allowed on a velocity)."""
    return A * (0.015 + 0.01 * abs(dphi) + rate)


def torque(p, i):
    q, dq = ffi.new("double *"), ffi.new("double *")
    return lib.gs_assist_mode_torque_ref(p, i, q, dq), q[0], dq[0]


def test_lintzen_reference_is_the_learnt_waveform_delta_phi_ahead(learnt):
    """q_ref = A sin(W t + Delta_phi), q_ref' = A W cos(W t + Delta_phi) (eq 11: the same shift
    for both), Delta_phi = a_phi + f(phi) (eq 12) with f read at the gait phase phi: two gait
    phases, one where the table adds 0.5 rad. Tolerance: ``tol`` (velocities: 2 % more for
    the lock's frequency error)."""
    n, g = learnt
    t = n * DT
    p = params(lib.GS_ASSIST_OSC_IMPEDANCE, shift_rad=0.4)
    p.k_nm_rad[0:N_TABLE] = [100.0] * N_TABLE
    p.b_nm_s_rad[0:N_TABLE] = [2.0] * N_TABLE
    table = [0.0] * N_TABLE
    table[8] = 0.5                                   # f = 0.5 rad at phi = pi, 0 at pi/2
    p.shift_table_rad[0:N_TABLE] = table
    for phase, f in ((math.pi / 2, 0.0), (math.pi, 0.5)):
        d = 0.4 + f
        i = inputs(g, n, phase, angle=0.05)
        tau, q_ref, dq_ref = torque(p, i)
        assert q_ref == pytest.approx(A * math.sin(W * t + d), abs=tol(d))
        assert dq_ref == pytest.approx(A * W * math.cos(W * t + d), abs=tol(d, 0.02) * W)
        assert tau == pytest.approx(100.0 * (q_ref - 0.05) + 2.0 * (dq_ref - i.dtheta_hat_rad_s),
                                    rel=1e-12)   # eq 1, kappa = 1 (level scales it in step)


def test_stiffness_and_damping_follow_the_gait_phase(learnt):
    n, g = learnt
    p = params(lib.GS_ASSIST_OSC_IMPEDANCE, shift_rad=0.4)
    p.k_nm_rad[0:N_TABLE] = [float(10 * k) for k in range(N_TABLE)]
    p.b_nm_s_rad[0:N_TABLE] = [float(k) for k in range(N_TABLE)]
    for k in (2, 11):
        phase = 2 * math.pi * k / N_TABLE
        i = inputs(g, n, phase, angle=0.05)
        tau, q_ref, dq_ref = torque(p, i)
        assert tau == pytest.approx(10 * k * (q_ref - 0.05) + k * (dq_ref - i.dtheta_hat_rad_s),
                                    rel=1e-12)


def test_predictive_mode_attracts_to_the_position_predict_s_ahead(learnt):
    """Ronsse et al. 2011: tau = k_pred (q(t + predict_s) - q(t)); the horizon is in time, so
    its phase lead is omega predict_s. Checked over a quarter stride of further ticks."""
    n, g = learnt
    p = params(lib.GS_ASSIST_PREDICTIVE, k_pred_nm_rad=80.0, predict_s=0.1)
    for k in range(n, n + 300, 30):
        th = A * math.sin(W * (k + 1) * DT)
        lib.gs_gait_step(g, th, math.nan, DT, ffi.NULL)
        i = inputs(g, k + 1, 1.0, angle=0.05)
        tau, q_pred, _ = torque(p, i)
        assert q_pred == pytest.approx(A * math.sin(W * ((k + 1) * DT + 0.1)), abs=tol(W * 0.1))
        assert tau == pytest.approx(80.0 * (q_pred - 0.05), rel=1e-12)
        for _ in range(29):
            k += 1
            lib.gs_gait_step(g, A * math.sin(W * (k + 1) * DT), math.nan, DT, ffi.NULL)


def test_the_reference_at_no_look_ahead_is_the_estimate(learnt):
    """One waveform for the estimate and the assistance: gs_gait_predict(0) is theta_hat and
    dtheta (here the kernel filter's, kernel_weight = 1)."""
    n, g = learnt
    v = ffi.new("double[2]")
    lib.gs_gait_predict(g, 0.0, v, v + 1)
    assert v[0] == pytest.approx(g.last.theta_hat, abs=1e-12)
    assert v[1] == pytest.approx(g.last.dtheta, abs=1e-12)


def test_modes_are_pure_and_can_be_evaluated_side_by_side(learnt):
    n, g = learnt
    a = params(lib.GS_ASSIST_OSC_IMPEDANCE, shift_rad=0.4)
    a.k_nm_rad[0:N_TABLE] = [50.0] * N_TABLE
    b = params(lib.GS_ASSIST_PREDICTIVE, k_pred_nm_rad=80.0, predict_s=0.1)
    i = inputs(g, n, 1.0, angle=0.05)
    before = bytes(ffi.buffer(g))
    ta, tb, ta2 = torque(a, i)[0], torque(b, i)[0], torque(a, i)[0]
    assert ta == ta2 and ta != tb
    assert bytes(ffi.buffer(g)) == before              # the estimator is only read


def test_config_refuses_a_shift_table_of_another_length():
    from gaitsync import config as cf
    with pytest.raises(cf.ConfigError, match=r"assist\.shift_table_rad: 3 values"):
        cf.loads('[assist]\nshift_table_rad = [0.0, 0.1, 0.2]\n')
    with pytest.raises(cf.ConfigError, match=r"assist\.right\.predict_s = 5"):
        cf.loads('[assist.right]\npredict_s = 5.0\n')
    conf = cf.loads('[assist]\nmode = "predictive"\n')
    assert conf.joint_assist("left")["mode"] == "predictive"
    assert cf.assist_params(conf, "left").mode == lib.GS_ASSIST_PREDICTIVE
    assert np.isfinite(cf.assist_params(conf, "left").shift_rad)


@pytest.mark.parametrize("mode", ["PHASE_PROFILE", "IMPEDANCE", "OSC_IMPEDANCE", "PREDICTIVE"])
def test_torque_fades_with_the_gait_amplitude(learnt, mode):
    """No torque below walk_amp_zero (a wearer who stopped), all of it above walk_amp_full,
    a smoothstep between: continuous and monotonic in |alpha1|."""
    n, g = learnt
    p = params(getattr(lib, f"GS_ASSIST_{mode}"), shift_rad=0.4, k_pred_nm_rad=80.0,
               predict_s=0.1, weight_kg=70.0, kp_stance=-1.0)
    p.profile_nm[0:N_TABLE] = [20.0] * N_TABLE
    p.k_nm_rad[0:N_TABLE] = [100.0] * N_TABLE
    i = inputs(g, n, 1.0, angle=-0.2)
    full = torque(p, i)[0]
    assert abs(full) > 1.0
    taus = []
    for a in np.linspace(0.0, 0.1, 101):
        i.amplitude_rad = -a if a > 0.05 else a          # the sign of alpha1 does not matter
        taus.append(torque(p, i)[0] / full)
    taus = np.array(taus)
    amp = np.linspace(0.0, 0.1, 101)
    assert np.all(taus[amp <= 0.035] == 0.0) and np.all(taus[amp >= 0.07] == 1.0)
    assert np.all(np.diff(taus) >= -1e-12) and np.max(np.diff(taus)) < 0.05   # no step
