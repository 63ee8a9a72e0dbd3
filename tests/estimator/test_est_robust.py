"""Input histories a wearer can produce: the estimator stays finite and recovers by itself."""
from __future__ import annotations

import math

import numpy as np
from hypothesis import example, given, settings
from hypothesis import strategies as st

from gaitsync.estimator import GAIT_OUT_FIELDS, GaitEstimator
from gaitsync.params import EstimatorParams
from gaitsync.signals import hip_shape

DT = 1e-3
FLOATS = [f for f in GAIT_OUT_FIELDS if f not in ("theta", "ev")]


def walking(seconds, period=1.1, amp=0.3, offset=0.0, t0=0.0):
    t = t0 + np.arange(int(seconds / DT)) * DT
    return offset + amp * hip_shape(2 * np.pi * t / period)


def all_finite(out):
    for f in FLOATS:
        v = out[f]
        if v.dtype.kind == "f":
            assert np.all(np.isfinite(v)), f"{f} became non-finite"


def converged_after(out, start, within_s):
    """First tick >= start from which 'converged' holds for 3 s, within within_s."""
    c = out["converged"][start:start + int(within_s / DT)]
    hold = int(3.0 / DT)
    for k in range(0, len(c) - hold, 100):
        if c[k:k + hold].all():
            return k * DT
    return None


def test_long_standing_still_then_walking_again():
    est = GaitEstimator(EstimatorParams())
    walk1 = walking(30)
    stand = np.full(int(600 / DT), walk1[-1]) + 2e-4 * np.random.default_rng(0).standard_normal(
        int(600 / DT))                                   # ten minutes standing, encoder noise
    walk2 = walking(40, period=1.25)
    out = est.run(np.concatenate([walk1, stand, walk2]), dt=DT)
    all_finite(out)
    n1, n2 = len(walk1), len(walk1) + len(stand)
    assert out["converged"][n1 + int(10 / DT):n2].mean() < 0.01, "standing must not be 'converged'"
    assert out["status"][n2 - 1] & 64, "standing flagged (csrc/gs_gait.h: still)"
    t_rec = converged_after(out, n2, 25.0)
    assert t_rec is not None and t_rec < 20.0
    assert abs(out["omega"][-1] / (2 * np.pi / 1.25) - 1) < 0.02


def test_dropouts_are_skipped_without_poisoning_state():
    th = walking(60)
    ref = GaitEstimator(EstimatorParams()).run(th, dt=DT)
    bad = th.copy()
    rng = np.random.default_rng(1)
    for start in rng.integers(20000, 55000, 30):
        bad[start:start + rng.integers(1, 80)] = np.nan     # up to 80 ms dropouts
    bad[30000:30500] = np.nan                              # one half-second dropout
    out = GaitEstimator(EstimatorParams()).run(bad, dt=DT)
    all_finite(out)
    assert not out["input_valid"][30100] and out["invalid_run"][30100] == 101
    # the oscillators free-run through the dropout: the phase keeps advancing
    assert abs(((out["phase"][30499] - ref["phase"][30499]) + np.pi) % (2 * np.pi) - np.pi) < 0.05
    tail = slice(-5000, None)
    assert np.max(np.abs(out["omega"][tail] - ref["omega"][tail])) < 0.01 * ref["omega"][-1]
    assert out["converged"][tail].all()


def test_sudden_cadence_change():
    th = np.concatenate([walking(30, period=1.1), walking(40, period=0.85, t0=30.0)])
    out = GaitEstimator(EstimatorParams()).run(th, dt=DT)
    all_finite(out)
    # from the 4th stride after the change (the events' stride is known after three
    # detections) the phase at the true peaks (2 pi t / 0.85 = 0 mod 2 pi) is within issue
    # 10's bound for the strides after an abrupt step, 0.15 rad
    peaks = np.arange(np.ceil(30 / 0.85) + 4, np.floor(70 / 0.85)) * 0.85
    k = np.round(peaks / DT).astype(int) - 1              # gs time (k + 1) dt
    err = np.abs((out["phase"][k] + np.pi) % (2 * np.pi) - np.pi)
    assert np.max(err) < 0.15, err
    assert converged_after(out, int(30 / DT), 20.0) is not None


def test_offset_drift():
    n = int(120 / DT)
    drift = np.linspace(0.0, 0.35, n)                      # 20 degrees over two minutes
    th = walking(120) + drift
    out = GaitEstimator(EstimatorParams()).run(th, dt=DT)
    all_finite(out)
    tail = slice(-10000, None)
    assert np.max(np.abs(out["alpha0"][tail] - (drift[tail] + np.mean(hip_shape(
        np.linspace(0, 2 * np.pi, 1000))) * 0.3))) < 0.02
    assert out["converged"][-30000:].mean() > 0.95


@settings(max_examples=25, deadline=None)
@given(st.lists(st.sampled_from(["nan", "inf", "-inf", "big", "zero", "noise", "walk", "step"]),
                min_size=3, max_size=12), st.integers(0, 2**31 - 1))
# found by this test (a helper's run, 2026-12-24): two 5 s gaps (dt = 5) in 2 s of walking
# and 7 s of NaN left the pool at half the gait's frequency; Yan's peak window took its
# amplitude from the pool's first harmonic (~0 there), so no peak counted, no event came
# to reveal the lock, and 40 s of walking never converged (omega 2.89 rad/s for 5.71)
@example(chunks=["nan", "nan", "nan", "walk", "zero", "walk", "walk", "nan", "nan", "nan",
                 "nan", "nan"], seed=1_456_158_672)
def test_arbitrary_garbage_stays_finite(chunks, seed):
    rng = np.random.default_rng(seed)
    parts = []
    for c in chunks:
        n = int(rng.integers(1, 3000))
        parts.append({"nan": np.full(n, np.nan), "inf": np.full(n, np.inf),
                      "-inf": np.full(n, -np.inf), "big": np.full(n, 1e300),
                      "zero": np.zeros(n), "noise": rng.standard_normal(n) * 10,
                      "walk": walking(n * DT), "step": np.where(np.arange(n) % 500 < 250, 2.0, -2.0)
                      }[c])
    th = np.concatenate(parts)
    dts = np.full(len(th), DT)
    dts[rng.integers(0, len(th), 5)] = rng.choice([0.0, -1.0, np.nan, 5.0], 5)
    est = GaitEstimator(EstimatorParams())
    out = est.run(th, dt=dts)
    all_finite(out)
    after = est.run(walking(40), dt=DT)                     # and it recovers afterwards
    assert after["converged"][-5000:].mean() > 0.9
    assert math.isfinite(after["omega"][-1])
