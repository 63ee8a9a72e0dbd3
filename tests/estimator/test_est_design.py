"""The C design choices that go beyond the papers, each against a generated signal with a
known truth (the equation-level reference in gs_reference.py has none of them). The heel
strike's back-extrapolated onset: test_est_phase.py (initial contact between samples, the
bounds); fitted peaks, the gate, the re-seed, the standing detector and the convergence
check: test_est_mechanisms.py. Here: the kernel filter's settled weights."""
from __future__ import annotations

import numpy as np

from gaitsync.estimator import KernelFilter
from gaitsync.signals import periodic


def test_settled_kernel_weights_give_the_truer_derivatives():
    """gs_kernel.h: value and derivatives from each kernel's weight of its last complete
    pass, not the weights being updated around the current phase (whose in-pass update
    differentiates the learning, not the signal). On a 3-harmonic signal with exact
    derivatives, fed its exact phase: the settled acceleration error is below half the
    in-pass one (the design's claim: a factor ~7 was measured when it was introduced), and
    the value is as good (within 10 %)."""
    sig = periodic(duration_s=30.0, noise_rad=2e-4)
    phi = np.mod(sig.omega * sig.t, 2 * np.pi)
    omega = np.full(len(sig.t), sig.omega)
    tail = slice(len(sig.t) // 2, None)
    err = {}
    for settled in (1, 0):
        out = KernelFilter("lintzen", settled=settled).run(sig.theta, phi, omega)
        err[settled] = {"value": np.sqrt(np.mean((out["value"] - sig.theta_true)[tail] ** 2)),
                        "acc": np.sqrt(np.mean((out["ddvalue"] - sig.ddtheta_true)[tail] ** 2))}
    assert err[1]["acc"] < 0.5 * err[0]["acc"], err
    assert err[1]["value"] < 1.1 * err[0]["value"], err
