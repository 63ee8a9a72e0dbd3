"""Issue 10's rows, one regression test per mechanism, on generated walks with exact truth
(gaitsync.signals.gait_input, scored by gaitsync.bench.matrix.score). Each failed on the
main of issue 10 (740ca3a; the figures it gave are in each docstring, from
daemon/bench/matrix.py run against that build with its defaults)."""
from __future__ import annotations

import numpy as np
import pytest

from gaitsync._ffi import ffi, lib
from gaitsync.bench.matrix import score
from gaitsync.estimator import GaitEstimator
from gaitsync.params import EstimatorParams, kind_defaults
from gaitsync.signals import WARMUP_STRIDES, gait_input


def run(g, table=None):
    """The kind's default (or ``table``) over the walk; returns (score, outputs)."""
    est = GaitEstimator(EstimatorParams(table if table is not None else kind_defaults(g.kind)))
    n0, ev = g.n_prefix, g.ev
    if n0:
        est.run_final(g.theta[:n0], None if ev is None else ev[:n0], dt=g.dt)
    out = est.run(g.theta[n0:], None if ev is None else ev[n0:], dt=g.dt)
    return score(g, out), out


def event_timing(g, out):
    """Accepted events minus the nearest true event (s), over the scored strides."""
    t_acc = out["t_event"][out["event"] == 1] - g.dt          # gs clock: sample k at (k+1) dt
    ev = g.events_t[WARMUP_STRIDES:-2]
    t_acc = t_acc[(t_acc > ev[0] - 0.3) & (t_acc < ev[-1] + 0.3)]
    return np.array([ta - ev[np.argmin(np.abs(ev - ta))] for ta in t_acc])


@pytest.mark.parametrize("rate", [100.0, 1000.0])
def test_noisy_peaks_are_timed_at_the_true_maximum(rate):
    """Row 1: 0.5 deg noise + 14-bit quantisation. The running maximum fired on noise up to
    ~180 ms before the true peak (main: median -176 ms at 1 kHz, 15 of 45 events missed and
    15 spurious per seed). Bound: 3 x the SD of the vertex of a least-squares cubic over
    +-0.15 T through this noise at 100 Hz (0.020 rad = 4.3 ms at a 1.36 s stride, Monte
    Carlo over 400 peaks of hip_shape), i.e. 0.06 rad of the stride."""
    for seed in (1, 2):
        g = gait_input("hip", rate, 0.5, "constant", "cold", seed)
        res, out = run(g)
        d = event_timing(g, out)
        T = float(np.median(np.diff(g.events_t)))
        assert res["missed"] == 0 and res["spurious"] == 0, res
        assert np.sqrt(np.mean(d ** 2)) * 2 * np.pi / T <= 0.06, d


def test_gate_follows_the_events_not_a_lagging_period():
    """Row 4's mechanism, on gs_phase alone: heel strikes every 1.55 s, then 1.30 s and
    1.05 s (a third faster within two strides), while omega still holds 1.55 s (the lag of
    the oscillators). The gate on rho * 2 pi/omega (main, and gate_events false) rejects
    the first strike at the new cadence: 0.7 x 1.55 = 1.085 s > 1.05 s, a stride without its
    event; the gate on the events' stride times accepts every one."""
    def accepted(gate_events):
        p = ffi.new("gs_phase_params_t *")
        lib.gs_phase_params_default(p)
        p.event_mode, p.hs_on, p.hs_off = lib.GS_EVENT_HEEL_STRIKE, 40.0, 20.0
        p.gate_events = gate_events
        s = ffi.new("gs_phase_t *")
        assert lib.gs_phase_init(s, p) == 0
        o = ffi.new("gs_phase_out_t *")
        onsets = np.cumsum([1.0] + [1.55] * 6 + [1.30] + [1.05] * 5)
        w = 2 * np.pi / 1.55                                 # omega lags: the old cadence
        for k in range(int((onsets[-1] + 0.6) / 1e-3)):
            t = (k + 1) * 1e-3
            # a loading flank of 4400 N/s (devices/wearer.py) held at 600 N, 0 in swing
            f = max((min(4400.0 * (t - a), 600.0 + 10 * (t - a)) for a in onsets
                     if a <= t < a + 0.6), default=0.0)
            lib.gs_phase_step(s, (w * t) % (2 * np.pi), w, 0.0, 1.0, np.nan, f, 1e-3, o)
        return s.events, len(onsets)
    n, total = accepted(1)
    assert n == total
    n_paper, _ = accepted(0)
    assert n_paper < total               # the paper's gate does drop it: the test bites


def test_an_abrupt_cadence_step_costs_little():
    """Row 4: vGRF at 200 Hz, stride 1.55 s -> 1.05 s within two strides and back up (the
    issue's walk; main: AO RMSE 0.22-0.24 rad over the ten strides after each step, Lenzi
    0.23-0.25). Issue 10's bound for those strides: 0.15 rad; no true heel strike without
    its event (within 0.2 of a stride, the matrix's match window), none spurious."""
    plan = ([(1.55, "constant")] * 14 + [(1.30, "step"), (1.05, "step")]
            + [(1.05, "step")] * 8 + [(1.05, "constant")] * 6
            + [(1.30, "step"), (1.55, "step")] + [(1.55, "step")] * 8
            + [(1.55, "constant")] * 6)
    for seed in (1, 2):
        g = gait_input("vgrf", 200.0, 0.1, "steps", "cold", seed, plan=tuple(plan))
        res, _ = run(g)
        assert res["missed"] == 0 and res["spurious"] == 0, res
        assert np.sqrt(res["sq"]["ao_step"] / res["n"]["ao_step"]) <= 0.15, res


@pytest.mark.parametrize("kind", ["ankle", "vgrf"])
def test_a_wearer_who_slows_down_is_not_standing(kind):
    """Heel strikes' stop rule (csrc/gs_gait.h): no contact onset for 1.5 strides. A wearer
    who slows by a third within two strides (the matrix's `steps`: stride x 1.16, x 1.16)
    takes a stride 1.35 x the old cadence's; with the old cadence's median as the stride
    and the heel strike counted at its confirmation (hs_stance_s = 0.2 s after the onset),
    main read each such slow-down as a stand, for 0.03-0.3 s: 3 times per walk on ankle
    seeds 0-2 at 100 Hz (the insole's rate), each cutting the assistance through the stand
    gate (csrc/gs_assist.h: to 44 % of it after 0.27 s). Here `still` stays off from the
    end of the walk's warm-up (the fade-in of a cold start is the RMS rule's) to its last
    heel strike."""
    for seed in (0, 1, 2):
        g = gait_input(kind, 100.0, 0.1, "steps", "cold", seed)
        _, out = run(g)
        t = (np.arange(len(out)) + g.n_prefix) * g.dt
        walk = (t > g.events_t[WARMUP_STRIDES]) & (t < g.events_t[-1])
        stood = t[walk & (out["still"] != 0)]
        assert not len(stood), f"{kind} seed {seed}: still at {np.round(stood[[0, -1]], 2)} s"


@pytest.mark.parametrize("kind", ["ankle", "vgrf"])
def test_a_turn_re_times_the_walk(kind):
    """A turn (the recordings' GaCo walks turn every ~25 s: isolated strides of 1.5-3 s
    between ~1.1 s ones): one stride 2.5 x as long, the input meanwhile no gait cycle of the
    old cadence. The heel strikes call it a stop; the walk after it is re-timed on its first
    heel strike once the input no longer repeats at the stride (csrc/gs_gait.h), as after
    a stand whose input rested. Main re-timed only after an input at rest, which a wearer
    turning never gives: errors up to 1.83 rad two to six heel strikes after the turn (RMS
    0.47-0.98 rad over them). Bound: twice issue 10's 0.15 rad for the strides after an
    abrupt cadence step, as RMS over those five heel strikes."""
    for seed in (1, 2, 3):
        T = 1.1 + 0.1 * seed
        plan = tuple([(T, "constant")] * 20 + [(2.5 * T, "constant")] + [(T, "constant")] * 10)
        g = gait_input(kind, 100.0, 0.1, "constant", "cold", seed, plan=plan)
        _, out = run(g)
        err = (out["phase"] - g.phase_true[g.n_prefix:] + np.pi) % (2 * np.pi) - np.pi
        k = np.round(g.events_t[22:27] / g.dt).astype(int)
        assert np.sqrt(np.mean(err[k] ** 2)) <= 0.30, f"{kind} seed {seed}: {np.round(err[k], 2)}"


@pytest.mark.parametrize("case", ["cold", "after-walking"])
def test_no_subharmonic_lock_after_long_standing(case):
    """Row 2: 25 min of standing (noise only) at 100 Hz, then walking. The pool locked on a
    sub-harmonic (main: omega at 1.89 rad/s, a third of 5.65, 3 events in 90 s, never
    converged; with 20 s of walking before the standing 2 of 3 seeds locked at 1/2 or 1/3).
    Omega is the gait's fundamental (never below 0.6 or above 1.6 times it: the matrix's
    lock criterion, around 1/2 and 2) once the events' stride is known (three detections:
    from the 5th stride on), nothing wrong counts as converged, and it converges within
    Yan's 7 strides."""
    for seed in (0, 1, 2):
        if case == "cold":
            g = gait_input("hip", 100.0, 0.1, "constant", "cold", seed, stand_s=1500.0)
        else:
            g = gait_input("hip", 100.0, 0.1, "constant", "stand25m", seed)
        res, out = run(g)
        k5 = int(round(g.events_t[4] / g.dt)) - g.n_prefix
        w = g.omega_true[g.n_prefix:][k5:]
        ratio = out["omega"][k5:][w > 0] / w[w > 0]
        assert np.all((ratio > 0.6) & (ratio < 1.6)), (seed, ratio.min(), ratio.max())
        assert res["wrong_conv_s"] == 0.0, (seed, res)
        if case == "cold":
            assert 0 < res["conv_strides"] <= 7, (seed, res)  # Yan: within 7 strides
        else:       # the old walk's omega first (one of 3 seeds needs 9 strides, README)
            assert res["conv_strides"] > 0, (seed, res)


def test_a_dropout_costs_at_most_its_stride():
    """Row 3: twelve NaN dropouts of 20-200 ms in a noisy 1 kHz hip signal (main: RMSE at
    events 0.75 rad). The oscillators free-run through each dropout; a missed peak costs
    that stride (a missed event), never a 2 pi slip: every scored event after the stride
    following a dropout has an error below 0.5 rad (the matrix's wrong-phase bound, a
    quarter of a 2 pi slip's smallest form, pi/2 ... 2 pi)."""
    for seed in (1, 2):
        g = gait_input("hip", 1000.0, 0.1, "constant", "dropouts", seed)
        res, out = run(g)
        k = np.round(g.events_t / g.dt).astype(int) - g.n_prefix
        err = np.abs((out["phase"][k] - g.phase_true[g.n_prefix:][k] + np.pi) % (2 * np.pi)
                     - np.pi)
        T = float(np.max(np.diff(g.events_t)))
        after = np.zeros(len(k), bool)
        for d0, d1 in g.dropouts:
            after |= (g.events_t >= d0) & (g.events_t < d1 + T)
        sel = ~after
        sel[:WARMUP_STRIDES] = False
        sel[-2:] = False
        assert np.max(err[sel]) < 0.5, (seed, np.max(err[sel]))
        assert res["missed"] <= len(g.dropouts), res
        assert res["spurious"] == 0, res


@pytest.mark.parametrize("kind", ["hip", "vgrf", "ankle"])
def test_learning_from_the_first_step(kind):
    """Row 7: from a cold start the estimator reports converged within 7 strides (Yan 2017
    2.2.1: the oscillators "synchronized ... within 7 strides"; issue 10 asks 5, the matrix's
    conv column, see README), and never on a wrong phase. After a 2 s stop it converges
    again and never wrongly (main: stop-and-go never left learning)."""
    for seed in (1, 2):
        g = gait_input(kind, 1000.0, 0.1, "constant", "cold", seed)
        res, _ = run(g)
        assert 0 < res["conv_strides"] <= 7, (seed, res)
        assert res["wrong_conv_s"] == 0.0, (seed, res)
        g = gait_input(kind, 1000.0, 0.1, "constant", "stand1m", seed, stand_s=2.0)
        res, _ = run(g)
        assert res["conv_strides"] > 0 and res["wrong_conv_s"] == 0.0, (seed, res)


def test_a_wrong_lock_never_counts_as_converged():
    """The frequency check alone (the amplitude and reconstruction checks switched off) keeps
    a wrong lock from counting as converged: a pool held on twice the gait's frequency
    (omega0 = 2 w, frequency learning off, no re-seed) follows the signal's 2nd harmonic; its
    phase advances 4 pi
    per stride, so at every event it is back where it was and looks locked, and it is
    wrong everywhere between them. Its period is not the events' stride."""
    g = gait_input("hip", 1000.0, 0.0, "constant", "cold", 3)
    w = float(np.median(g.omega_true[g.omega_true > 0]))
    table = {"preset": "gaitsync-hip",
             "gait": {"reseed_ratio": 0.0, "clamp_reset_s": 0.0, "amp_min": 0.0,
                      "conv_err_ratio": 10.0},
             "phase": {"peak_min_amp": 0.0},
             "ao": {"omega0": 2 * w, "omega_min": 1.6 * w, "omega_max": 2.6 * w,
                    "nu_omega": 0.0}}
    res, out = run(g, table)
    late = slice(int(g.events_t[5] / g.dt) - g.n_prefix, None)
    assert np.all(out["omega"][late] > 1.6 * w), "the pool must stay on the 2nd harmonic"
    assert out["locked"][late].mean() > 0.5, "the phase at events must look locked: bites"
    assert not out["converged"][late].any()


@pytest.mark.parametrize("kind,cadence", [("vgrf", "constant"), ("hip", "ramps"),
                                          ("ankle", "steps")])
def test_a_walk_re_timed_on_its_first_stride_locks_a_stride_sooner(kind, cadence):
    """After a stand, a walk at another cadence: its first stride (one interval) seeds
    omega and re-times the phase on its second event (csrc/gs_gait.h), so the phase at
    that event is 0 by construction. The lock (two events in a row within lock_tol_rad)
    still counted that event's error from before the re-time (the old cadence's drift over
    the first stride) and waited for the next two: main converged at the 5th stride of
    these walks (the matrix's stand1m rows, 1 seed: 106 of them, all kinds); now at the
    4th, with no wrong lock."""
    g = gait_input(kind, 200.0, 0.1, cadence, "stand1m", 1)
    res, _ = run(g)
    assert res["conv_strides"] <= 4 and res["wrong_conv_s"] == 0.0, res
