"""The C estimator against the papers' equations (gs_reference.py, written from the papers
with the papers' event definitions). Each C module is compared where it implements an
equation: the oscillators (Ronsse eqs 1-6, Yan 1-5, 12-16) and the kernel filter with the
papers' learning weights (Ronsse 7-13) to 1e-9; the gait phase of the paper configuration
(preset yan2017-hip: Yan eqs 6-11 with Yan's peak rule) event for event, its phase within
the one bound the C's design adds (below); the Lenzi and Ferris baselines, Kalman. The C's
own design choices are tested against generated truth in test_est_design.py."""
from __future__ import annotations

import math

import numpy as np
import pytest

from gaitsync._ffi import ffi, lib
from gaitsync.estimator import AdaptiveOscillators, GaitEstimator, KalmanFilter, KernelFilter
from gaitsync.params import EstimatorParams
from gaitsync.signals import hip_shape, hip_treadmill, periodic

from gs_reference import RefAO, RefKalman, RefKernel, paper_pipeline

TOL = 1e-9


def circ(a, b):
    """Distance on the circle for phase-like fields (0 and 2pi are the same phase)."""
    return np.abs((a - b + np.pi) % (2 * np.pi) - np.pi)


def hip_input(n, dropouts=True, seed=3):
    sig = hip_treadmill(segment_s=6.0, ramp_s=3.0, stand_s=1.0, seed=seed)
    th = sig.theta[:n].copy()
    if dropouts:
        th[3000:3040] = np.nan              # sensor dropout
        th[3500] = np.inf
    return th


@pytest.mark.parametrize("preset", ["yan_hip", "yan_vgrf", "ronsse", "lintzen"])
def test_oscillators_match_the_equations(preset):
    n = 9000
    th = hip_input(n)
    dt = np.full(n, 1e-3)
    dt[7000] = 0.2                                       # a gap longer than dt_max: free-run
    ao = AdaptiveOscillators(preset, amp_floor=0.05)
    out = ao.run(th, dt)
    ref = RefAO.from_c(ao._p).run(th, dt)
    for f in ("theta_hat", "dtheta_hat", "ddtheta_hat", "omega", "alpha0", "alpha1", "amp_sum"):
        scale = max(1.0, float(np.max(np.abs(ref[f]))))
        assert np.max(np.abs(out[f] - ref[f])) <= TOL * scale, f
    assert np.max(circ(out["phi1"], ref["phi1"])) <= TOL


@pytest.mark.parametrize("preset,shift", [("lintzen", 3 * 2 * math.pi / 90), ("ronsse", 0.3)])
def test_kernel_filter_matches_the_equations(preset, shift):
    """The kernel filter with the papers' learning weights (settled off, every kernel)
    against Ronsse eqs 7-13, fed the same phase and frequency."""
    n = 6000
    sig = periodic(duration_s=n / 1000.0)
    w = sig.omega
    phi = np.mod(w * sig.t + 0.02 * np.sin(0.7 * sig.t), 2 * np.pi)
    omega = np.full(n, w)
    th = sig.theta.copy()
    th[2000:2030] = np.nan
    kf = KernelFilter(preset, skip_eps=0.0, settled=0, shift_rad=shift)
    out = kf.run(th, phi, omega)
    ref = RefKernel.from_c(kf._p)
    rows = [ref.step(float(th[k]), float(phi[k]), float(omega[k])) for k in range(n)]
    for f in ("value", "dvalue", "ddvalue", "q_ref", "dq_ref"):
        r = np.array([x[f] for x in rows])
        scale = max(1.0, float(np.max(np.abs(r))))
        assert np.max(np.abs(out[f] - r)) <= TOL * scale, f


@pytest.mark.parametrize("shift", [3 * 2 * math.pi / 90, 0.3])
def test_skipped_kernels_stay_within_the_stated_bound(shift):
    """Default skip_eps: kernels far from phi are not evaluated (error bound in gs_kernel.h)."""
    n = 6000
    sig = periodic(duration_s=n / 1000.0)
    phi = np.mod(sig.omega * sig.t, 2 * np.pi)
    omega = np.full(n, sig.omega)
    kf = KernelFilter("lintzen", settled=0, shift_rad=shift)
    out = kf.run(sig.theta, phi, omega)
    ref = RefKernel.from_c(kf._p)
    rows = [ref.step(float(sig.theta[k]), float(phi[k]), float(omega[k])) for k in range(n)]
    h, eps = kf._p.width_h, kf._p.skip_eps
    bound = 90 * eps * (1 + np.max(np.abs(sig.theta))) * (1 + h * sig.omega) ** 2
    for f in ("value", "dvalue", "ddvalue", "q_ref", "dq_ref"):
        r = np.array([x[f] for x in rows])
        assert np.max(np.abs(out[f] - r)) <= bound + 1e-9, f


def test_kernel_phase_lock_matches_its_reference():
    """The phase lock (gs_kernel.h: the 4-state Kalman filter on psi, omega_k, gain, offset,
    a gaitsync design, not a paper's) against its NumPy reference: fed an oscillator phase
    with stride-to-stride timing error, a dropout and an amplitude change, to 1e-9."""
    n = 8000
    dt = 1e-3
    t = np.arange(n) * dt
    w = 2 * np.pi * 0.9
    true = np.mod(w * t, 2 * np.pi)
    phi1 = np.mod(true + 0.05 * np.sin(0.9 * t) + 0.02 * np.sin(7.1 * t), 2 * np.pi)
    omega = np.full(n, w) + 0.05 * np.cos(0.9 * t)
    gain = np.where(t > 5.0, 1.2, 1.0)
    th = 0.05 + gain * (0.3 * np.sin(true) + 0.08 * np.sin(2 * true + 0.4))
    th[2000:2030] = np.nan
    kf = KernelFilter("lintzen", skip_eps=0.0, settled=0, lock=1)
    ref = RefKernel.from_c(kf._p)
    assert ref.lock["on"]
    o = ffi.new("gs_kernel_out_t *")
    got = {f: np.empty(n) for f in ("value", "dvalue", "ddvalue", "q_ref", "dq_ref", "psi",
                                    "omega_k")}
    rows = []
    for k in range(n):
        lib.gs_kernel_step_locked(kf.state, float(th[k]), float(phi1[k]), float(omega[k]), dt, o)
        for f in got:
            got[f][k] = getattr(o, f)
        rows.append(ref.step_locked(float(th[k]), float(phi1[k]), float(omega[k]), dt))
    assert ref.relocks == kf.state.relocks
    for f in got:
        r = np.array([x[f] for x in rows])
        d = circ(got[f], r) if f == "psi" else np.abs(got[f] - r)
        scale = max(1.0, float(np.max(np.abs(r))))
        assert np.max(d) <= TOL * scale, f"{f}: max |C - ref| = {np.max(d):.3g}"
    # the lock did something: its phase is not the oscillators'
    assert np.max(circ(got["psi"][4000:], phi1[4000:])) > 0.01


def smooth_hip(seconds=40.0, dt=1e-3):
    """An unquantised hip angle (Yan's rule needs strict increases and decreases) whose
    cadence drifts, so the phase learning has work to do."""
    t = np.arange(int(seconds / dt)) * dt
    f = 0.85 + 0.1 * np.sin(2 * np.pi * t / 23.0)
    ph = 2 * np.pi * np.cumsum(f) * dt
    return 0.1 + 0.3 * np.clip(t / 2.0, 0, 1) * hip_shape(ph)


def test_paper_phase_matches_the_equations_event_for_event():
    """Preset yan2017-hip through gs_gait against RefAO + Yan's peak rule + eqs 6-11 +
    the baselines. Events: the same samples. The phase: the C starts eq 10 at the tick an
    event is accepted with the full epsilon (the event may lie a fraction of a stride back
    for its fitted peaks, csrc/gs_phase.h); the paper's ODE started at t_k has already lost
    exp(-omega (t_accept - t_k)), one sample here. So phi_e may differ by at most
    |epsilon| omega dt per event, summed over the events while (1 - kp) carries each
    difference into the next: bound = max|eps| omega_max dt / kp."""
    dt = 1e-3
    th = smooth_hip()
    params = EstimatorParams({"preset": "yan2017-hip", "kernel": {"enabled": False},
                              "phase": {"peak_min_amp": 0.0, "peak_hyst": 0.0}})
    c = GaitEstimator(params).run(th, dt=dt)
    p = params.to_cdata()
    ref = paper_pipeline(th, dt, p.ao, p.phase.beta, p.phase.rho, p.phase.kp)
    for f in ("omega", "alpha0", "alpha1", "theta_hat"):
        assert np.max(np.abs(c[f] - ref[f])) <= TOL * max(1.0, float(np.max(np.abs(ref[f])))), f
    assert np.max(circ(c["phi1"], ref["phi1"])) <= TOL
    c_ev = np.flatnonzero(c["event"])
    r_ev = np.array([j for j, _ in ref["accepted"]])
    assert len(r_ev) >= 25, "the signal must produce events for this test to bite"
    assert np.array_equal(c_ev, r_ev)
    assert np.allclose(c["t_event"][c_ev], [te for _, te in ref["accepted"]], atol=1e-12)
    # epsilon of each event: what phi_e learnt by the next event (eq 10 is > 99 % done after
    # a stride, exp(-2 pi)); x 1.1 for the rest
    eps_max = 1.1 * float(np.max(np.abs(np.diff(c["phi_e"][np.concatenate([[0], c_ev])]))))
    bound = eps_max * float(np.max(c["omega"])) * dt / p.phase.kp
    assert np.max(circ(c["phase"], ref["phase"])) <= bound + 1e-12
    assert np.max(np.abs(c["phi_e"] - ref["phi_e"])) <= bound + 1e-12
    for f in ("phase_lenzi", "phase_ferris"):      # same events, same omega: the same phases
        assert np.max(circ(c[f], ref[f])) <= 1e-9, f


def test_paper_heel_strikes_are_the_threshold_crossings():
    """Preset yan2017-vgrf with hs_on = hs_off (no hysteresis) on a force whose flank is a
    step between two samples: the C's initial contact is the crossing sample itself (no
    flank to follow), so its events are Yan's threshold crossings, gated by eq 6."""
    dt = 1e-3
    n = 12000
    t = np.arange(n) * dt
    u = np.mod(t / 1.05, 1.0)
    force = np.where(u < 0.6, 700.0, 0.0)              # a step at initial contact
    params = EstimatorParams({"preset": "yan2017-vgrf", "kernel": {"enabled": False},
                              "phase": {"hs_on": 40.0, "hs_off": 40.0}})
    c = GaitEstimator(params).run(force, force, dt=dt)
    p = params.to_cdata()
    ref = paper_pipeline(force, dt, p.ao, 0.0, p.phase.rho, p.phase.kp, ev=force,
                         threshold=40.0)
    c_ev = np.flatnonzero(c["event"])
    assert len(c_ev) >= 10
    assert np.array_equal(c_ev, [j for j, _ in ref["accepted"]])


def test_bilateral_matches_the_equations():
    n = 6000
    t = np.arange(n) * 1e-3
    w = 2 * np.pi / 1.1
    left = 0.3 * np.sin(w * t) + 0.05 * np.sin(2 * w * t) + 0.02
    right = 0.3 * np.sin(w * t + np.pi) + 0.05 * np.sin(2 * w * t + 2 * np.pi) + 0.02
    right[2000:2100] = np.nan
    ao = AdaptiveOscillators("yan_hip", amp_floor=0.05)
    ol, orr = ao.run_bilateral(left, right)
    ref = RefAO.from_c(ao._p)
    for k in range(n):
        rl, rr = ref.step_bilateral(float(left[k]), float(right[k]), 1e-3)
        for f in ("theta_hat", "dtheta_hat", "ddtheta_hat", "omega", "alpha0", "alpha1"):
            assert abs(ol[f][k] - rl[f]) <= TOL, (k, f)
            assert abs(orr[f][k] - rr[f]) <= TOL, (k, f)


def test_kalman_matches_the_equations():
    sig = periodic(duration_s=5.0)
    z = sig.theta.copy()
    z[1000:1010] = np.nan
    for q in (1e2, 1e5):
        out = KalmanFilter(q).run(z, sig.dt)
        p = ffi.new("gs_kalman_params_t *")
        lib.gs_kalman_params_default(p)
        ref = RefKalman(q, p.r, p.p0)
        r = np.array([list(ref.step(float(v), sig.dt).values()) for v in z])
        for j, f in enumerate(("pos", "vel", "acc")):
            scale = max(1.0, float(np.max(np.abs(r[:, j]))))
            assert np.max(np.abs(out[f] - r[:, j])) <= TOL * scale, (q, f)


def test_step_by_step_equals_batch_bit_for_bit():
    """The daemon logs (theta, ev, dt) per tick; replaying them reproduces every output."""
    n = 4000
    th = hip_input(n)
    est = GaitEstimator()
    batch = est.run(th, dt=1e-3)
    est2 = GaitEstimator()
    rows = [est2.step(float(v), math.nan, 1e-3) for v in th]
    for f in batch.dtype.names:
        a = batch[f]
        b = np.array([r[f] for r in rows], dtype=a.dtype)
        same = (a == b) | (np.isnan(a) & np.isnan(b)) if a.dtype.kind == "f" else a == b
        assert same.all(), f"{f} differs between step and batch"
