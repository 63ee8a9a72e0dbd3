"""The estimate's derivatives (issue 11): the kernel filter's phase lock against an analytic
waveform, the continuous hand-over from the oscillators' harmonics, the source per joint."""
from __future__ import annotations

import math

import numpy as np
import pytest

from gaitsync.estimator import GaitEstimator, KernelFilter
from gaitsync.params import EstimatorParams

DT = 1e-3
DEG = math.pi / 180.0


def wander_signal(seconds: float = 40.0, f0: float = 0.9, cv: float = 0.017, seed: int = 0):
    """Winter's ankle curve (the emulator's) walked with a smoothly wandering stride rate:
    1.7 % CV per stride like the emulator's stride_cv. Exact derivatives by the chain rule:
    q = F(p), q' = F'(p) p', q'' = F''(p) p'^2 + F'(p) p''. Returns t, q, q', q'', the true
    phase 2 pi p and its rate."""
    from gaitsync.devices.wearer import fourier_eval
    rng = np.random.default_rng(seed)
    t = np.arange(int(round(seconds / DT))) * DT
    knots = np.arange(0.0, seconds + 2.2, 1.1)
    fr = np.interp(t, knots, 1.0 + cv * rng.standard_normal(len(knots)))
    k = int(0.3 / DT)
    win = np.hanning(2 * k + 1)
    fr = np.convolve(np.pad(fr, k, mode="edge"), win / win.sum(), mode="valid")
    pd = f0 * fr                                    # cycles / s
    p = np.cumsum(pd) * DT
    pdd = np.gradient(pd, DT)
    u = p % 1.0
    f1, f2 = fourier_eval("ankle", u, 1) * DEG, fourier_eval("ankle", u, 2) * DEG
    return (t, fourier_eval("ankle", u) * DEG, f1 * pd, f2 * pd ** 2 + f1 * pdd,
            (2 * math.pi * p) % (2 * math.pi), 2 * math.pi * pd)


@pytest.fixture(scope="module")
def wander():
    return wander_signal()


def rel_rmse(est, true, skip=20000):
    return float(np.sqrt(np.mean((est[skip:] - true[skip:]) ** 2) / np.mean(true[skip:] ** 2)))


def test_locked_kernel_derivatives_approach_the_true_phase_floor(wander):
    """The look-up error comes from the phase: the same kernel filter fed the TRUE phase is the
    floor (its smoothing bias only). Locked to its waveform, the kernel filter's derivatives
    stay within 2x that floor whatever the oscillators' phase quality (Yan's hip oscillators,
    nu = 1, lag the wandering strides: 3.8x the floor unlocked, measured)."""
    t, q, qd, qdd, ph, om = wander
    floor = KernelFilter("lintzen").run(q, ph, om)
    fv, fa = rel_rmse(floor["dvalue"], qd), rel_rmse(floor["ddvalue"], qdd)
    for ao in ({}, {"preset": "ronsse"}, {"preset": "lintzen"}):
        p = EstimatorParams({"ao": ao, "phase": {"event": "none"}})
        o = GaitEstimator(p).run(q, dt=DT)
        assert rel_rmse(o["kf_dvalue"], qd) <= 2.0 * fv, ao
        assert rel_rmse(o["kf_ddvalue"], qdd) <= 2.0 * fa, ao
        adv = np.unwrap(o["kf_phase"][20000:])
        true = np.unwrap(ph[20000:])                         # it runs at the gait's rate
        assert abs((adv[-1] - adv[0]) / (true[-1] - true[0]) - 1.0) < 0.005


def test_the_estimate_hands_over_continuously(wander):
    """theta_hat, dtheta and ddtheta move from the harmonics to the kernel filter along a
    raised cosine: |dw/dt| <= pi / (2 handover_s), equal to the AO before and to the kernel
    after, and no per-tick change larger than the two sources' own plus the blend's."""
    t, q, qd, qdd, ph, om = wander
    p = EstimatorParams({"phase": {"event": "none"}})
    o = GaitEstimator(p).run(q, dt=DT)
    w = o["kernel_weight"]
    T = p["derivatives.handover_s"]
    assert w[0] == 0.0 and w[-1] == 1.0
    inside = np.flatnonzero((w > 0) & (w < 1))
    assert len(inside) >= 0.9 * T / DT, "the hand-over took less than handover_s: a step"
    assert np.max(np.abs(np.diff(w))) <= math.pi / (2 * T) * DT * (1 + 1e-9)
    a, b = inside[0], inside[-1]
    for est, ao, kf in (("theta_hat", "ao_theta_hat", "kf_value"), ("dtheta", "ao_dtheta", "kf_dvalue"),
                        ("ddtheta", "ao_ddtheta", "kf_ddvalue")):
        assert np.array_equal(o[est][:a], o[ao][:a])          # the harmonics before
        assert np.array_equal(o[est][b + 1:], o[kf][b + 1:])  # the kernel filter after
        sl = slice(a - 1, b + 2)
        step = np.abs(np.diff(o[est][sl]))
        own = np.maximum(np.abs(np.diff(o[ao][sl])), np.abs(np.diff(o[kf][sl])))
        blend = np.abs(np.diff(w[sl])) * np.abs(o[kf][sl] - o[ao][sl])[1:]
        assert np.all(step <= own + blend + 1e-12), est


def test_no_step_when_the_estimate_hands_back(wander):
    """A kernel filter that fits worse than learnt_ratio x the harmonics hands the estimate
    back along the same raised cosine. learnt_ratio set to the median of the two fits' ratio
    on this signal makes the hand-over go both ways many times."""
    t, q, qd, qdd, ph, om = wander
    first = GaitEstimator(EstimatorParams({"phase": {"event": "none"}})).run(q, dt=DT)
    # from 10 s on: before the first fits the harmonics' error is 0 (0 / 0)
    ratio = float(np.median(first["kf_err_rms"][10000:] / first["err_rms"][10000:]))
    p = EstimatorParams({"phase": {"event": "none"}, "derivatives": {"learnt_ratio": ratio}})
    o = GaitEstimator(p).run(q, dt=DT)
    w = o["kernel_weight"]
    full = np.flatnonzero(w >= 1.0)
    assert len(full) and w[full[0]:].min() == 0.0, "no hand-over both ways to check"
    assert np.max(np.abs(np.diff(w))) <= math.pi / (2 * p["derivatives.handover_s"]) * DT * (1 + 1e-9)
    for est, ao, kf in (("dtheta", "ao_dtheta", "kf_dvalue"), ("ddtheta", "ao_ddtheta", "kf_ddvalue")):
        step = np.abs(np.diff(o[est]))
        own = np.maximum(np.abs(np.diff(o[ao])), np.abs(np.diff(o[kf])))
        blend = np.abs(np.diff(w)) * np.abs(o[kf] - o[ao])[1:]
        assert np.all(step <= own + blend + 1e-12), est


def test_noisy_hip_estimate_against_the_kalman_sweep():
    """Ronsse 2013 on a noisy, quantised hip (0.5 deg, 14-bit, 1 kHz, Yan's speeds with 15 s
    holds, the wearer's 1.7 % stride and 3 % amplitude variability; the estimator's defaults,
    not tuned on this seed): acceleration MAE below the best Kalman q at any lag and below
    0.5 x the best Kalman lagging <= 10 ms, both lags <= 5 ms (issue 11's criteria);
    velocity on par: <= 1.25 x the best Kalman (Ronsse's real hip velocity is within 10 % of
    the Kalman filter's, 7.9 vs 8.8 deg/s, and the per-stride amplitude changes, which no
    waveform memory predicts, are 3 % here)."""
    from gaitsync.bench import derivatives as bd
    sig = bd.walk_signal("hip", seconds=100.0, noise_deg=0.5, hold_s=15.0, seed=5)
    res = bd.study(sig, EstimatorParams().to_cdata(), skip_s=30.0, events=False)["all"]
    verdict = bd.beats_kalman(res)
    assert verdict["acc"] and verdict["acc_fast"] and verdict["lag"], res["estimate"]
    assert res["estimate"]["vel_mae"] <= 1.25 * res["kalman_best"]["vel_mae"]


@pytest.mark.parametrize("joint,noise_deg,rate_hz", [("hip", 0.1, 1000.0), ("hip", 0.1, 100.0),
                                                     ("ankle", 0.1, 1000.0)])
def test_low_noise_estimate_beats_the_kalman_sweep(joint, noise_deg, rate_hz):
    """Issue 11's criteria where the Kalman filter is at its best, a little noise (0.1 deg,
    14-bit, the wearer model through Yan's speeds; the hip with the defaults, the ankle with
    the demo's heel-strike preset; a seed nobody tuned on): velocity and acceleration MAE no
    worse than the best Kalman q at any lag, both lags <= 5 ms, acceleration <= 0.5 x the best
    Kalman lagging <= 10 ms. With the kernel learnt at its lock's phase the velocity lost here
    (1.33-1.80 x the best Kalman's, the hip's acceleration lagging 8 ms; seeds 3-4, main);
    learnt in the gait phase between the events, 0.40-0.74 x."""
    from gaitsync.bench import derivatives as bd
    from gaitsync.tools.estim import params_from_table
    sig = bd.walk_signal(joint, noise_deg=noise_deg, rate_hz=rate_hz, seed=7)
    p = (EstimatorParams().to_cdata() if joint == "hip"
         else params_from_table(bd.demo_estimator_table()))
    res = bd.study(sig, p, skip_s=30.0, events=joint == "ankle")["all"]
    assert all(bd.beats_kalman(res).values()), (bd.beats_kalman(res), res["estimate"],
                                                res["kalman_best"])


@pytest.mark.parametrize("source,field", [("ao", "ao_dtheta"), ("kalman", "kalman_vel")])
def test_other_sources_are_the_estimate(wander, source, field):
    q = wander[1][:8000]
    o = GaitEstimator(EstimatorParams({"derivatives": {"source": source},
                                       "phase": {"event": "none"}})).run(q, dt=DT)
    assert np.array_equal(o["dtheta"], o[field])


def test_the_config_chooses_the_source_per_joint(tmp_path):
    from gaitsync import config as cf
    from gaitsync.rtloop import loop_params
    base = (pathlib_root() / "config" / "gaitsync.toml").read_text()
    conf = cf.loads(base + '\n[estimator.right.derivatives]\nsource = "kalman"\n')
    lp = loop_params(conf)
    assert (lp.gait[0].deriv.source, lp.gait[1].deriv.source) == (1, 2)
    assert lp.gait[1].kernel.n_kernels == lp.gait[0].kernel.n_kernels == 128   # rest shared
    with pytest.raises(cf.ConfigError, match=r"estimator\.right\.derivatives\.sorce: unknown"):
        cf.loads(base + '\n[estimator.right.derivatives]\nsorce = "kalman"\n')
    with pytest.raises(cf.ConfigError, match=r"estimator\.right\.derivatives\.source: expected"):
        cf.loads(base + '\n[estimator.right.derivatives]\nsource = "fast"\n')


def pathlib_root():
    import pathlib
    return pathlib.Path(__file__).resolve().parents[2]


def _demo_ankle_errors(table, seed=1):
    """Velocity and acceleration RMSE (fractions of the truth's RMS) of the estimate on the
    generated demo ankle (the wearer model through Yan's speeds, 6 s holds and 2.5 s ramps,
    the clean 14-bit encoder, heel strikes from the same foot's force), scored like
    ``gaitsync log metrics``: on the converged ticks while walking, and on the first 7 s of
    them (the cadence still rising, the oscillators' phase still being corrected)."""
    from gaitsync.bench import derivatives as bd
    from gaitsync.tools.estim import params_from_table, run_joint
    case = bd.CASES[-1]
    sig = bd.walk_signal(**dict(case.signal, seed=seed))
    o = run_joint(params_from_table(table), sig.theta, sig.grf, sig.dt,
                  ("dtheta", "ddtheta", "converged"))
    t = np.arange(len(sig.theta)) * sig.dt
    conv = o["converged"].astype(bool) & (sig.speed > 0)
    first = conv & (t < t[np.argmax(conv)] + 7.0)
    late = conv & ~first

    def rel(est, true, m):
        return float(np.sqrt(np.mean((est[m] - true[m]) ** 2) / np.mean(true[m] ** 2)))
    return {"vel": rel(o["dtheta"], sig.qd, conv), "acc": rel(o["ddtheta"], sig.qdd, conv),
            "vel_first": rel(o["dtheta"], sig.qd, first),
            "vel_late": rel(o["dtheta"], sig.qd, late), "acc_late": rel(o["ddtheta"], sig.qdd, late)}


def test_heel_strike_lock_follows_the_gait_phase():
    """The demo's estimate comes from the kernel filter locked to a reference phase. phi_1, the
    oscillators' phase, lags a cadence change and drifts between the heel strikes that the
    gait phase (Yan eq 11) is corrected by; the lock followed it and the look-up at a late
    phase erred: on this generated demo ankle the velocity error was 21 % of the truth's RMS
    over the converged ticks and 36 % in their first 7 s (main, measured), 9.8 % and 8.8 %
    with the gait phase as the reference (the heel-strike preset's). Issue 11's demo target:
    velocity <= 15 %, acceleration <= 25 % (24.6 % measured here: asserted at 28 %)."""
    from gaitsync.bench import derivatives as bd
    table = bd.demo_estimator_table()
    e = _demo_ankle_errors(table)
    assert e["vel"] <= 0.15 and e["vel_first"] <= 0.15, e
    assert e["acc"] <= 0.28, e
    # the cause: the same pipeline with phi_1 as the lock's reference (at the reference's
    # weight of then: the preset's weaker one is for a waveform the heel strikes pin)
    off = _demo_ankle_errors({**table, "derivatives": {"lock_gait_phase": False},
                              "kernel": {**table.get("kernel", {}), "lock_phase_var": 0.09}})
    assert off["vel_first"] >= 2.0 * e["vel_first"], (off, e)


@pytest.mark.parametrize("seed", [1, 2])
def test_the_kernel_waveform_does_not_warp_with_its_lock(seed):
    """Learnt at the lock's own phase psi, the waveform and psi can warp together: any smooth
    re-parametrisation fits the samples as well, and the lock's reference holds only its mean.
    On the demo's ankle psi then ran up to 0.22 rad ahead and behind the truth within each
    stride, the same every stride, and the velocity f'(psi) omega_k erred by 8.8-13 % of its
    RMS after the first 7 s converged (acceleration 23-29 %; generated demo ankle, seeds 1-6,
    measured on main). The heel-strike preset learns each stride at its time-normalised phase
    between its heel strikes once it ended: 2.6-3.1 % and 7.5-7.7 %. Bounds: half of Ronsse's
    real-data error (about 10 % of the signal) for the velocity, half of issue 11's 25 % for
    the acceleration -- a warp like main's fails both."""
    from gaitsync.bench import derivatives as bd
    e = _demo_ankle_errors(bd.demo_estimator_table(), seed=seed)
    assert e["vel_late"] <= 0.05 and e["acc_late"] <= 0.125, e


def _contact_walk(seconds=40.0, seed=3):
    """The generated demo ankle (the wearer model, its own foot's vertical force) and the
    samples where that force rises through the preset's contact threshold (heel strikes)."""
    from gaitsync.bench import derivatives as bd
    sig = bd.walk_signal(**dict(bd.CASES[-1].signal, seed=seed, seconds=seconds))
    up = np.flatnonzero((sig.grf[1:] >= 150.0) & (sig.grf[:-1] < 150.0)) + 1
    return sig.theta, sig.grf.copy(), up, sig.dt


def _strides_learnt(q, force):
    from gaitsync.bench import derivatives as bd
    est = GaitEstimator(EstimatorParams(bd.demo_estimator_table()))
    turns, events = [], []
    for i in range(len(q)):
        o = est.step(float(q[i]), float(force[i]), DT)
        turns.append(est._s.kf_turns)
        events.append(o["event"])
    return np.array(turns), np.array(events, dtype=bool)


def test_a_stride_with_a_missed_heel_strike_is_not_learnt():
    """Each stride is learnt once its closing heel strike is in (one more stride learnt, within
    a stride of it). Across a missed heel strike (the foot stayed loaded through one swing)
    the interval spans two strides or more -- the stop rule calls it a stand, and the walk
    resumes on a later heel strike -- and learnt as one stride it would squeeze them into one:
    it is not learnt, and learning goes on from the next whole stride."""
    q, force, hs, dt = _contact_walk()
    assert dt == DT and len(hs) >= 20
    k = 14
    force[hs[k - 1]:hs[k + 1]] = np.maximum(force[hs[k - 1]:hs[k + 1]], 400.0)   # miss hs[k]
    turns, events = _strides_learnt(q, force)
    stride = hs[k + 1] - hs[k]
    after = lambda i: turns[i + stride + stride // 2]       # learnt by then, if at all
    assert all(after(hs[i + 1]) - after(hs[i]) == 1 for i in range(k - 6, k - 1))
    assert not events[hs[k - 1] + stride // 2:hs[k + 1]].any()              # (missed)
    assert after(hs[k + 2]) == after(hs[k - 1]), turns[hs[k - 1]:hs[k + 4]:100]
    assert after(hs[k + 4]) - after(hs[k + 2]) == 2
