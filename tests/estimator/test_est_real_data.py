"""Recorded walking (tests/conftest.py real_data): phase locked, events found, phase continuous,
and the leave-one-recording-out figures of `gaitsync bench accuracy --real`."""
from __future__ import annotations

import numpy as np
import pytest

from gaitsync.bench.accuracy import wrap_pi
from gaitsync.bench import realdata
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
    out = GaitEstimator(EstimatorParams()).run(theta, dt=1 / RATE)
    hs = events(real_data / f"{trial}_events.csv", side, "HS")
    half = ticks > ticks[-1] / 2
    # events: one per stride (the file's heel strikes); the first ~2 strides are learning
    n_ev = int(out["event"].sum())
    assert len(hs) - 3 <= n_ev <= len(hs), (n_ev, len(hs))
    # converged over the second half of the trial: at most one stride (~1.2 s of 30) lost
    assert out["converged"][half].mean() > 1 - 1.2 / 30
    # stride frequency agrees with the heel-strike intervals: within their SD (1.1-1.9 %,
    # data README: 1.17 +- 0.02 s, 1.065 +- 0.02 s)
    w_true = 2 * np.pi / np.median(np.diff(hs))
    assert abs(np.median(out["omega"][half]) / w_true - 1) < 0.02
    # the phase at the file's heel strikes is consistent from stride to stride (the peak of
    # thigh flexion sits at a fixed phase before HS): circular spread below the truth's own
    # timing error, 20-40 ms (data README: HS from the shank gyro) = 0.21 rad at 40 ms
    idx = np.searchsorted(ticks, hs[hs > ticks[-1] / 2])
    ph = out["phase"][idx[idx < len(ticks)]]
    spread = np.sqrt(-2 * np.log(np.abs(np.mean(np.exp(1j * ph)))))
    assert spread < 2 * np.pi * 0.040 / np.median(np.diff(hs))
    # continuous: no tick advances by more than 3x the nominal 2 pi dt / T (no 2 pi slip,
    # no jump), and the phase never runs backwards
    dph = wrap_pi(np.diff(out["phase"]))[half[1:]]
    nominal = 2 * np.pi / np.median(np.diff(hs)) / RATE
    assert np.max(np.abs(dph)) < 3 * nominal and np.min(dph) > 0.0


@pytest.mark.parametrize("trial", ["GaCo01_01", "GaCo02_01"])
def test_insole_heel_strike(real_data, trial):
    t, f = load(real_data / f"{trial}.csv", ["time_s", "Ftot_L_N"])
    ticks, force = hold_resample(t, f, RATE)
    p = EstimatorParams({"preset": "gaitsync-vgrf"})
    out = GaitEstimator(p).run(force, force, dt=1 / RATE)
    hs = events(real_data / f"{trial}_events.csv", "L", "HS")
    det = out["t_event"][out["event"] == 1] + ticks[0]
    # every heel strike of the file is found (within 30 ms: 3 samples of the 100 Hz insole)
    # by the gated detector, except around turns (isolated long strides, 3 of ~90 per file,
    # data README): at least 90 %
    found = np.array([np.min(np.abs(det - h)) < 0.03 for h in hs])
    assert found.mean() > 0.9
    # phase near 0 at initial contact once locked: the detector times a heel strike at the
    # foot's first load (Yan 2017 section 2.3, csrc/gs_phase.h), so the reference is the
    # first sample above the swing level (+5 N) before each of the file's threshold events.
    # Bounds: the typical error below Yan's free-walking vGRF figure, 4.4 % of the stride
    # (0.28 rad, section 4.1); the bias below one insole sample (10 ms = 0.05 rad at the
    # files' 1.1-1.2 s strides), i.e. initial contact, not the 40 N crossing
    contact = np.array([first_load(t, f, h) for h in hs[hs > 30.0]])
    idx = np.searchsorted(ticks, contact)
    ph = wrap_pi(out["phase"][idx[idx < len(ticks)]])
    assert np.median(np.abs(ph)) < 2 * np.pi * 0.044
    assert abs(np.mean(ph)) < 2 * np.pi * 0.010 / 1.2
    assert np.all(np.isfinite(out["omega"]))


@pytest.fixture(scope="module")
def loo(real_data):
    return {r["signal"]: r for r in realdata.evaluate(real_data)["rows"]}


def test_leave_one_recording_out(loo):
    """`gaitsync bench accuracy --real`: the defaults (chosen on generated walks only) on
    every recording, the event-convention offset from the other recordings. Bounds: tum_walk
    (thigh peaks against HS from the shank gyro): the truth's own error, 40 ms (data README)
    at the recording's stride; GaCo (insole heel strikes, overground with turns): Yan's
    free-walking vGRF figure, 4.4 % of the stride (0.28 rad), and below Ferris, whose
    ten-stride mean a turn's long stride throws off."""
    assert len(loo) == 8
    for name, r in loo.items():
        if r["kind"] == "hip":
            T = 1.17 if "walk_4" in name else 1.065
            assert r["ao_rmse_rad"] < 2 * np.pi * 0.040 / T, r
        else:
            assert r["ao_rmse_rad"] < 2 * np.pi * 0.044, r
            assert r["ao_rmse_rad"] < r["ferris_rmse_rad"], r
