"""Recorded walking (tests/conftest.py real_data): phase locked, events found, phase continuous."""
from __future__ import annotations

import numpy as np
import pytest

from gaitsync.bench.accuracy import TUNED, wrap_pi
from gaitsync.estimate import hold_resample
from gaitsync.estimator import GaitEstimator
from gaitsync.params import EstimatorParams

RATE = 1000.0


def load(path, cols):
    data = np.genfromtxt(path, delimiter=",", names=True)
    return [data[c] for c in cols]


def events(path, who, kind):
    rows = np.genfromtxt(path, delimiter=",", names=True, dtype=None, encoding="utf-8")
    col = "leg" if "leg" in rows.dtype.names else "foot"
    return np.array([r["time_s"] for r in rows if r[col] == who and r["event"] == kind])


def first_load(t, f, t_event, window_s=0.3, margin=5.0):
    """Time of the first sample above the swing level (the lowest force in the window
    before the event, + margin) on the rising flank that leads to the event at t_event."""
    i = int(np.searchsorted(t, t_event))
    a = int(np.searchsorted(t, t_event - window_s))
    base = f[a:i].min()
    k = i
    while k > a and f[k - 1] > base + margin:
        k -= 1
    return t[k]


@pytest.mark.parametrize("trial,side", [("tum_walk_4", "L"), ("tum_walk_4", "R"),
                                        ("tum_walk_5", "L"), ("tum_walk_5", "R")])
def test_thigh_angle_imu(real_data, trial, side):
    t, deg = load(real_data / f"{trial}.csv", ["time_s", f"thigh_angle_{side}_deg"])
    ticks, theta = hold_resample(t, np.deg2rad(deg), RATE)
    out = GaitEstimator(EstimatorParams(TUNED)).run(theta, dt=1 / RATE)
    hs = events(real_data / f"{trial}_events.csv", side, "HS")
    half = ticks > ticks[-1] / 2
    # events: one per stride (the file's heel strikes), within a couple
    n_ev = int(out["event"].sum())
    assert abs(n_ev - len(hs)) <= 3, (n_ev, len(hs))
    # locked and converged over the second half of the trial
    assert out["converged"][half].mean() > 0.9
    # stride frequency agrees with the heel-strike intervals
    w_true = 2 * np.pi / np.median(np.diff(hs))
    assert abs(np.median(out["omega"][half]) / w_true - 1) < 0.02
    # the phase at the file's heel strikes is consistent from stride to stride (the peak of
    # thigh flexion sits at a fixed phase before HS): circular spread < 0.15 rad
    idx = np.searchsorted(ticks, hs[hs > ticks[-1] / 2])
    ph = out["phase"][idx[idx < len(ticks)]]
    spread = np.sqrt(-2 * np.log(np.abs(np.mean(np.exp(1j * ph)))))
    assert spread < 0.15
    # continuous: tick-to-tick change within a few times the nominal rate, no 2pi slips
    dph = wrap_pi(np.diff(out["phase"]))[half[1:]]
    assert np.max(np.abs(dph)) < 0.03 and np.min(dph) > 0.0   # strictly increasing


@pytest.mark.parametrize("trial", ["GaCo01_01", "GaCo02_01"])
def test_insole_heel_strike(real_data, trial):
    t, f = load(real_data / f"{trial}.csv", ["time_s", "Ftot_L_N"])
    ticks, force = hold_resample(t, f, RATE)
    p = EstimatorParams({"ao": {"preset": "yan_vgrf"},
                         "phase": {"event": "heel-strike", "hs_on": 40.0, "hs_off": 20.0},
                         "gait": {"amp_min": 20.0}})
    out = GaitEstimator(p).run(force, force, dt=1 / RATE)
    hs = events(real_data / f"{trial}_events.csv", "L", "HS")
    det = out["t_event"][out["event"] == 1] + ticks[0]
    # every heel strike of the file is found (within 30 ms) by the rho*T-gated detector,
    # except around turns (isolated long strides): at least 90 %
    found = np.array([np.min(np.abs(det - h)) < 0.03 for h in hs])
    assert found.mean() > 0.9
    # phase near 0 at initial contact once locked: the detector times a heel strike at the
    # foot's first load (Yan 2017 section 2.3, csrc/gs_phase.h), so the reference is the
    # first sample above the swing level (+5 N) before each of the file's threshold events.
    # Unbiased: |mean| 0.013 rad measured on both files (0.06 / 0.03 rad late when the
    # event was the 40 N crossing sample)
    contact = np.array([first_load(t, f, h) for h in hs[hs > 30.0]])
    idx = np.searchsorted(ticks, contact)
    ph = wrap_pi(out["phase"][idx[idx < len(ticks)]])
    assert np.median(np.abs(ph)) < 0.12
    assert abs(np.mean(ph)) < 0.03
    assert np.all(np.isfinite(out["omega"]))
