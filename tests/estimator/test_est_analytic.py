"""Analytic cases: pure sinusoids, kernel derivatives, the private exp, the skip bound."""
from __future__ import annotations

import math

import numpy as np
import pytest

from gaitsync._ffi import ffi, lib
from gaitsync.estimator import AdaptiveOscillators, KernelFilter


def test_exp_matches_libm():
    x = np.concatenate([np.linspace(-700, 700, 200001), -np.logspace(-12, 2.8, 2001)])
    e = np.array([lib.gs_math_exp(v) for v in x])
    rel = np.abs(e / np.exp(x) - 1)
    assert rel.max() < 5e-16


@pytest.mark.parametrize("preset,tol_w", [("yan_hip", 1e-3), ("ronsse", 1e-3), ("lintzen", 1e-3)])
def test_pure_sinusoid_frequency_amplitude_phase(preset, tol_w):
    """theta = A sin(w t + p) + c: omega -> w, alpha1 -> A, alpha0 -> c, phi1 -> w t + p."""
    A, w, p, c = 0.3, 2 * math.pi / 1.2, 0.7, 0.04
    t = np.arange(0, 60, 1e-3)
    th = A * np.sin(w * t + p) + c
    ao = AdaptiveOscillators(preset, omega0=2 * math.pi / 1.0)
    o = ao.run(th)
    tail = slice(-5000, None)
    assert np.max(np.abs(o["omega"][tail] / w - 1)) < tol_w
    assert np.max(np.abs(np.abs(o["alpha1"][tail]) / A - 1)) < 5e-3
    assert np.max(np.abs(o["alpha0"][tail] - c)) < 2e-3
    # the output refers to the updated state, i.e. one tick ahead of the sample
    true_phase = w * (t[tail] + 1e-3) + p
    d = (o["phi1"][tail] - true_phase + np.pi) % (2 * np.pi) - np.pi
    if np.mean(o["alpha1"][tail]) < 0:
        d = (d + 2 * np.pi) % (2 * np.pi) - np.pi
    assert np.max(np.abs(d)) < 0.01
    # analytic derivatives (Ronsse eq 6) of the learnt sinusoid
    tt = t[tail] + 1e-3
    assert np.max(np.abs(o["dtheta_hat"][tail] - A * w * np.cos(w * tt + p))) < 0.01 * A * w
    assert np.max(np.abs(o["ddtheta_hat"][tail] + A * w * w * np.sin(w * tt + p))) < 0.02 * A * w * w


def learnt_kernel(skip_eps, h=144.0, shift=0.0, seconds=20):
    w = 2 * math.pi / 1.1
    t = np.arange(0, seconds, 1e-3)
    ph = np.mod(w * t, 2 * math.pi)
    th = 0.35 * np.sin(ph) + 0.08 * np.sin(2 * ph + 0.6) + 0.05
    kf = KernelFilter("lintzen", skip_eps=skip_eps, width_h=h, shift_rad=shift)
    out = kf.run(th, ph, np.full(len(t), w))
    return kf, out, w


def test_kernel_derivatives_are_the_exact_quotient_rule():
    """dvalue and ddvalue equal numerical time derivatives of value(phi(t)) at any phase."""
    kf, _, w = learnt_kernel(0.0)
    hph = 1e-4
    for phi in np.linspace(0.05, 6.2, 17):
        v0, d0, dd0 = kf.eval(phi, w)
        vp, dp, _ = kf.eval(phi + hph, w)
        vm, dm, _ = kf.eval(phi - hph, w)
        assert d0 == pytest.approx((vp - vm) / (2 * hph) * w, rel=1e-6, abs=1e-8)
        assert dd0 == pytest.approx((dp - dm) / (2 * hph) * w, rel=1e-6, abs=1e-6)


def test_kernel_learns_the_signal_and_reference_is_shifted():
    shift = 0.4
    kf, out, w = learnt_kernel(1e-12, shift=shift)
    ph = np.mod(w * np.arange(0, 20, 1e-3), 2 * math.pi)[-3000:]
    truth = 0.35 * np.sin(ph) + 0.08 * np.sin(2 * ph + 0.6) + 0.05
    # local-constant kernel regression has a curvature bias of about |theta''| / h
    assert np.max(np.abs(out["value"][-3000:] - truth)) < 0.012
    shifted = 0.35 * np.sin(ph + shift) + 0.08 * np.sin(2 * (ph + shift) + 0.6) + 0.05
    assert np.max(np.abs(out["q_ref"][-3000:] - shifted)) < 0.012
    v, dv, _ = kf.eval(ph[-1] + shift, w)
    assert out["q_ref"][-1] == pytest.approx(v, abs=1e-12)
    assert out["dq_ref"][-1] == pytest.approx(dv, abs=1e-9)


@pytest.mark.parametrize("h", [36.0, 144.0])
def test_kernel_skip_error_bound(h):
    """Skipping kernels with Psi < eps changes value and derivatives by less than the bound
    of gs_kernel.h: N eps (1 + max|w|) (1 + h omega)^2, for a whole learning run."""
    eps = 1e-12
    kf_full, full, w = learnt_kernel(0.0, h=h)
    kf_skip, skip, _ = learnt_kernel(eps, h=h)
    n_eval = skip["n_eval"][-1]
    assert n_eval < 90, "skipping must evaluate fewer kernels than N"
    wmax = float(np.max(np.abs([kf_full.state.w[i] for i in range(90)])))
    bound = 90 * eps * (1 + wmax) * (1 + h * w) ** 2
    for f in ("value", "dvalue", "ddvalue"):
        err = np.max(np.abs(full[f] - skip[f]))
        assert err <= bound, f"{f}: {err:.3g} > bound {bound:.3g}"
    # and the bound is tight enough to mean something
    assert bound < 1e-4


def test_kernel_standing_still_keeps_p_bounded():
    """While standing (phase frozen), unvisited kernels forget: P grows but stays <= p_max,
    and learning resumes when walking does."""
    kf = KernelFilter("lintzen", p_max=1.0)
    n = 200000
    phi = np.full(n, 1.0)
    th = np.full(n, 0.1)
    kf.run(th, phi, np.full(n, 5.0))
    w = 2 * math.pi / 1.1
    t = np.arange(0, 20, 1e-3)
    ph = np.mod(w * t, 2 * math.pi)
    truth = 0.3 * np.sin(ph)
    out = kf.run(truth, ph, np.full(len(t), w))
    P = np.array([kf.state.P[i] for i in range(90)])
    assert np.all(np.isfinite(P)) and P.max() <= 1.0
    assert np.max(np.abs(out["value"][-2000:] - truth[-2000:])) < 0.01


def test_invalid_parameters_are_rejected():
    p = ffi.new("gs_ao_params_t *")
    lib.gs_ao_params_yan_hip(p)
    s = ffi.new("gs_ao_t *")
    p.harmonics = 0
    assert lib.gs_ao_init(s, p) == lib.GS_E_RANGE
    lib.gs_ao_params_yan_hip(p)
    p.omega_min = -1
    assert lib.gs_ao_init(s, p) == lib.GS_E_PARAM
    k = ffi.new("gs_kernel_params_t *")
    lib.gs_kernel_params_lintzen(k)
    setattr(k, "lambda", 1.5)
    assert lib.gs_kernel_init(ffi.new("gs_kernel_t *"), k) == lib.GS_E_PARAM


def test_settled_weights_remove_the_in_pass_bias_of_the_derivatives():
    """With the learning weights (papers) the kernels ahead of the phase hold only the past
    half of the current pass; evaluating with settled weights removes that bias."""
    w = 2 * math.pi / 1.1
    t = np.arange(0, 30, 1e-3)
    ph = np.mod(w * t, 2 * math.pi)
    th = 0.35 * np.sin(ph) + 0.08 * np.sin(2 * ph + 0.6) + 0.05
    dd = -0.35 * w * w * np.sin(ph) - 0.32 * w * w * np.sin(2 * ph + 0.6)
    err = {}
    for settled in (0, 1):
        out = KernelFilter("lintzen", settled=settled).run(th, ph, np.full(len(t), w))
        err[settled] = np.mean(np.abs(out["ddvalue"][-10000:] - dd[-10000:]))
    assert err[1] < 0.5 and err[0] > 5 * err[1]
