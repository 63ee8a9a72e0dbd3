"""C estimators vs the independent NumPy reference (gs_reference.py): agreement to 1e-9."""
from __future__ import annotations

import math

import numpy as np
import pytest

from gaitsync._ffi import ffi, lib
from gaitsync.estimator import AdaptiveOscillators, GaitEstimator, KalmanFilter
from gaitsync.params import EstimatorParams
from gaitsync.signals import hip_treadmill, periodic

from gs_reference import RefAO, RefGait, RefKalman

TOL = 1e-9
FLOAT_FIELDS = ("theta_hat", "dtheta", "ddtheta", "ao_theta_hat", "ao_dtheta", "ao_ddtheta",
                "kf_value", "kf_dvalue", "kf_ddvalue", "q_ref", "dq_ref", "omega", "phi1",
                "alpha0", "alpha1", "amp_sum", "err", "err_rms", "phase", "phase_lenzi",
                "phase_ferris", "phi_e", "pe_tilde", "residual", "t_event", "kalman_pos",
                "kalman_vel", "kalman_acc", "t", "kf_phase", "kf_omega", "kf_err_rms",
                "kernel_weight")
INT_FIELDS = ("event", "locked", "converged", "input_valid", "events")


def circ(a, b):
    """Distance on the circle for phase-like fields (0 and 2pi are the same phase)."""
    return np.abs((a - b + np.pi) % (2 * np.pi) - np.pi)


def compare(c_out, ref, scale_fields=()):
    for f in FLOAT_FIELDS:
        a, b = c_out[f], ref[f]
        if f in ("phase", "phase_lenzi", "phase_ferris", "phi1", "kf_phase"):
            d = circ(a, b)
        else:
            d = np.abs(a - b)
        scale = max(1.0, float(np.max(np.abs(b))))
        assert np.max(d) <= TOL * scale, f"{f}: max |C - ref| = {np.max(d):.3g} (scale {scale:.3g})"
    for f in INT_FIELDS:
        bad = np.where(c_out[f] != ref[f])[0]
        assert len(bad) == 0, f"{f}: first difference at tick {bad[:1]}"


def hip_input(n, dropouts=True, seed=3):
    sig = hip_treadmill(segment_s=6.0, ramp_s=3.0, stand_s=1.0, seed=seed)
    th = sig.theta[:n].copy()
    if dropouts:
        th[3000:3040] = np.nan              # sensor dropout
        th[3500] = np.inf
        th[3900] = 1e9                      # beyond input_max
    return th


WHOLE_KERNEL_SHIFT = 3 * 2 * math.pi / 90     # q_ref reuses the Psi of phi (gs_kernel.h)


@pytest.mark.parametrize("preset,kernel,shift,settled", [
    ("lintzen", True, WHOLE_KERNEL_SHIFT, True), ("lintzen", True, WHOLE_KERNEL_SHIFT, False),
    ("yan_hip", True, 0.3, True), ("yan_hip", True, 0.3, False), ("ronsse", False, 0.3, True),
    ("yan_vgrf", False, 0.0, True)])
def test_gait_pipeline_matches_reference(preset, kernel, shift, settled):
    n = 9000
    params = EstimatorParams({"ao": {"preset": preset, "amp_floor": 0.05},
                              "kernel": {"enabled": kernel, "skip_eps": 0.0, "settled": settled,
                                         "shift_rad": shift},
                              "derivatives": {"source": "kernel" if kernel else "ao"}})
    th = hip_input(n)
    dt = np.full(n, 1e-3)
    dt[7000] = 0.2                                      # a gap longer than dt_max
    c_out = GaitEstimator(params).run(th, dt=dt)
    ref = RefGait(params.to_cdata()).run(th, dt=dt)
    assert c_out["events"][-1] >= 4, "the signal must produce events for this test to bite"
    compare(c_out, ref)


@pytest.mark.parametrize("shift", [WHOLE_KERNEL_SHIFT, 0.3])
def test_skipping_pipeline_stays_within_the_bound_of_the_reference(shift):
    """Default skip_eps: same pipeline, kernels far from phi skipped (error bound in gs_kernel.h)."""
    n = 9000
    params = EstimatorParams({"ao": {"preset": "lintzen"},
                              "kernel": {"shift_rad": shift}, "derivatives": {"source": "kernel"}})
    th = hip_input(n)
    c_out = GaitEstimator(params).run(th, dt=1e-3)
    ref = RefGait(params.to_cdata()).run(th, dt=1e-3)
    h, eps = 144.0, params["kernel.skip_eps"]
    bound = 90 * eps * (1 + np.max(np.abs(th[np.isfinite(th) & (np.abs(th) < 1e6)]))) * \
        (1 + h * np.max(ref["omega"])) ** 2
    for f in ("kf_value", "kf_dvalue", "kf_ddvalue", "q_ref", "dq_ref"):
        assert np.max(np.abs(c_out[f] - ref[f])) <= bound + 1e-9, f


def test_heel_strike_pipeline_matches_reference():
    n = 8000
    rng = np.random.default_rng(0)
    t = np.arange(n) * 1e-3
    ph = 2 * np.pi * t / 1.05
    force = np.maximum(0.0, 700 * np.sin(ph) + 100 * np.sin(2 * ph)) + 5 * rng.standard_normal(n)
    force[4000:4100] = np.nan
    params = EstimatorParams({"ao": {"preset": "yan_vgrf"}, "phase": {"event": "heel-strike"},
                              "kernel": {"skip_eps": 0.0}, "gait": {"amp_min": 1.0}})
    c_out = GaitEstimator(params).run(force, force, dt=1e-3)
    ref = RefGait(params.to_cdata()).run(force, force, dt=1e-3)
    assert c_out["events"][-1] >= 5
    compare(c_out, ref)


def test_bilateral_matches_reference():
    n = 6000
    t = np.arange(n) * 1e-3
    w = 2 * np.pi / 1.1
    left = 0.3 * np.sin(w * t) + 0.05 * np.sin(2 * w * t) + 0.02
    right = 0.3 * np.sin(w * t + np.pi) + 0.05 * np.sin(2 * w * t + 2 * np.pi) + 0.02
    right[2000:2100] = np.nan
    ao = AdaptiveOscillators("yan_hip", amp_floor=0.05)
    ol, orr = ao.run_bilateral(left, right)
    ref = RefAO(3, 1.0, 1.0, 0.4, True, 0.05, ao._p.omega0, ao._p.omega_min, ao._p.omega_max,
                ao._p.dt_max)
    for k in range(n):
        rl, rr = ref.step_bilateral(float(left[k]), float(right[k]), 1e-3)
        for f in ("theta_hat", "dtheta_hat", "ddtheta_hat", "omega", "alpha0", "alpha1"):
            assert abs(ol[f][k] - rl[f]) <= TOL, (k, f)
            assert abs(orr[f][k] - rr[f]) <= TOL, (k, f)


def test_kalman_matches_reference():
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
