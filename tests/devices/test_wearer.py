"""The wearer model: ranges, cadence per speed, phase relations, contact vs force, truth."""
from __future__ import annotations

import math

import numpy as np
import pytest
from gaitsync.devices.config import validate_config
from gaitsync.devices.plot import real_strides, stride_stack
from gaitsync.devices.profiles import KMH, SpeedProfile, constant, yan2017
from gaitsync.devices.wearer import Wearer, stance_fraction, stride_frequency

DT = 0.001
WCFG = validate_config({})["emulator.wearer"]


def simulate(profile, seconds, seed=1, cfg=None, torque=None):
    w = Wearer(cfg or WCFG, profile, seed=seed)
    n = int(round(seconds / DT))
    out = {k: np.empty((n, 2)) for k in ("grf", "phase", "cop")}
    q = np.empty((n, 2, 3))
    qd = np.empty((n, 2, 3))
    qdd = np.empty((n, 2, 3))
    for k in range(n):
        tl, tr = torque(w) if torque else (0.0, 0.0)
        w.step(DT, tl, tr)
        q[k], qd[k], qdd[k] = w.q, w.qd, w.qdd
        out["grf"][k] = w.grf
        out["phase"][k] = w.phase
        out["cop"][k] = w.cop
    out.update(q=np.degrees(q), qd=qd, qdd=qdd, t=np.arange(1, n + 1) * DT)
    return out


def heel_strikes(grf_leg):
    c = grf_leg > 0
    return np.flatnonzero(c[1:] & ~c[:-1]) + 1


def toe_offs(grf_leg):
    c = grf_leg > 0
    return np.flatnonzero(~c[1:] & c[:-1]) + 1


@pytest.fixture(scope="module")
def walk12():
    return simulate(constant(1.2), 30.0)


def test_joint_ranges_at_1_2_mps(walk12):
    q = walk12["q"]
    for leg in (0, 1):
        hip, knee, ankle = q[:, leg, 0], q[:, leg, 1], q[:, leg, 2]
        assert -14 < hip.min() < -5 and 27 < hip.max() < 36  # Winter: -10 .. +30 deg
        assert 0 < knee.min() < 8 and 55 < knee.max() < 70  # ~3 .. ~62 deg
        assert -20 < ankle.min() < -12 and 7 < ankle.max() < 13  # ~-16 .. +10 deg


@pytest.mark.parametrize("v", [0.67, 0.94, 1.22, 1.5])
def test_cadence_per_speed(v):
    r = simulate(constant(v), 25.0, seed=2)
    hs = heel_strikes(r["grf"][:, 0])
    period = np.diff(hs) * DT
    assert abs(period.mean() - 1 / stride_frequency(v)) < 0.02 * period.mean()
    # stride-to-stride variability: CV near the configured 1.7 %
    assert 0.005 < period.std() / period.mean() < 0.035


def test_cadence_increases_with_speed():
    f = [stride_frequency(v) for v in (0.67, 0.94, 1.22)]
    assert f[0] < f[1] < f[2]
    assert 1.35 < 1 / f[0] < 1.55 and 1.0 < 1 / f[2] < 1.2  # Yan's 2.4 and 4.4 km/h


def test_left_right_half_a_stride_apart(walk12):
    hl, hr = heel_strikes(walk12["grf"][:, 0]), heel_strikes(walk12["grf"][:, 1])
    for a, b in zip(hl[:-1], hl[1:]):
        rs = hr[(hr > a) & (hr < b)]
        assert len(rs) == 1
        assert abs((rs[0] - a) / (b - a) - 0.5) < 0.03


def test_contact_timing_matches_force_and_stance_fraction(walk12):
    g = walk12["grf"][:, 0]
    hs, to = heel_strikes(g), toe_offs(g)
    s = stance_fraction(1.2)
    for a, b in zip(hs[:-1], hs[1:]):
        t_off = to[(to > a) & (to < b)]
        assert len(t_off) == 1
        assert abs((t_off[0] - a) / (b - a) - s) < 0.02
    # CoP defined exactly while the foot is loaded, NaN in swing
    cop = walk12["cop"][:, 0]
    assert np.array_equal(np.isnan(cop), g <= 0)
    # double support: both feet loaded around each heel strike
    both = (walk12["grf"] > 0).all(axis=1).mean()
    assert abs(both - (2 * s - 1)) < 0.02


def test_grf_double_hump(walk12):
    g, bw = walk12["grf"][:, 0], WCFG["body_mass_kg"] * 9.81
    hs = heel_strikes(g)
    seg = g[hs[3]:hs[4]]
    stance = seg[seg > 0]
    n = len(stance)
    first, mid, second = stance[: n // 2].max(), stance[int(0.4 * n):int(0.6 * n)].min(), \
        stance[n // 2:].max()
    assert 1.0 * bw < first < 1.25 * bw and 1.0 * bw < second < 1.25 * bw
    assert 0.6 * bw < mid < 0.85 * bw


def test_joint_phase_relations(walk12):
    """Events in % of stride from heel strike: knee swing peak after toe off, etc."""
    q, g = walk12["q"], walk12["grf"][:, 0]
    hs = heel_strikes(g)
    s = stance_fraction(1.2)
    for a, b in zip(hs[2:-2], hs[3:-1]):
        n = b - a
        knee_pk = (np.argmax(q[a:b, 0, 1])) / n
        hip_min = (np.argmin(q[a:b, 0, 0])) / n
        ankle_min = (np.argmin(q[a:b, 0, 2])) / n
        hip_max = (np.argmax(q[a:b, 0, 0])) / n
        assert s < knee_pk < s + 0.15  # peak knee flexion in early swing
        assert s - 0.10 < hip_min < s + 0.02  # hip extends most just before toe off
        assert s - 0.02 < ankle_min < s + 0.08  # push-off plantarflexion at toe off
        assert hip_max > 0.8 or hip_max < 0.02  # hip flexes most in late swing


def test_truth_phase_zero_at_heel_strike_and_linear(walk12):
    ph, g = walk12["phase"][:, 0], walk12["grf"][:, 0]
    hs = heel_strikes(g)
    # phase at the tick of heel strike is within one tick of 0 (mod 2 pi)
    at = np.angle(np.exp(1j * ph[hs]))
    assert np.abs(at).max() < 2 * math.pi * 1.5 * DT / 1.0
    d = np.diff(np.unwrap(ph))
    assert (d > 0).all()


def test_truth_derivatives_consistent(walk12):
    q = np.radians(walk12["q"][:, 0, :])
    qd, qdd = walk12["qd"][:, 0, :], walk12["qdd"][:, 0, :]
    num_v = np.gradient(q, DT, axis=0)[5:-5]
    num_a = np.gradient(qd, DT, axis=0)[5:-5]
    assert np.abs(num_v - qd[5:-5]).max() < 0.005 * np.abs(qd).max()
    assert np.abs(num_a - qdd[5:-5]).max() < 0.02 * np.abs(qdd).max()


def test_deterministic_for_a_seed():
    a = simulate(constant(1.0), 3.0, seed=7)
    b = simulate(constant(1.0), 3.0, seed=7)
    c = simulate(constant(1.0), 3.0, seed=8)
    assert np.array_equal(a["q"], b["q"])
    assert not np.array_equal(a["q"], c["q"])


def test_standing_and_stop_and_restart():
    prof = SpeedProfile([(0, 0.0), (2, 0.0), (2, 1.0), (8, 1.0), (8, 0.0), (12, 0.0)])
    r = simulate(prof, 12.0)
    bw = WCFG["body_mass_kg"] * 9.81
    stand = r["t"] < 2.0
    assert np.allclose(r["grf"][stand], bw / 2)
    assert np.ptp(r["q"][stand], axis=0).max() < 1e-9
    walk = (r["t"] > 3.5) & (r["t"] < 8.0)
    assert np.ptp(r["q"][walk][:, 0, 1]) > 45  # walking knee ROM
    end = r["t"] > 9.5  # 0.8 s activation after the stop, then still
    assert np.ptp(r["q"][end], axis=0).max() < 1e-9
    assert np.allclose(r["grf"][end], bw / 2)
    assert np.ptp(r["phase"][end], axis=0).max() == 0  # phase frozen while standing
    # angles stay continuous through stop and start (no jump > 1 deg per tick)
    assert np.abs(np.diff(r["q"], axis=0)).max() < 1.0


def test_zero_torque_walks_nominal_and_torque_deviates():
    a = simulate(constant(1.2), 3.0, seed=3)
    b = simulate(constant(1.2), 3.0, seed=3, torque=lambda w: (0.0, 0.0))
    assert np.array_equal(a["q"], b["q"])
    c = simulate(constant(1.2), 3.0, seed=3, torque=lambda w: (-10.0, 0.0))
    dev = c["q"][-1000:, 0, 2] - a["q"][-1000:, 0, 2]
    # static deviation tau / K on the actuated joint (ankle), left only
    k = validate_config({})["emulator.joint"]["stiffness_nm_per_rad"]
    assert abs(dev.mean() - math.degrees(-10 / k)) < 0.3
    assert np.array_equal(c["q"][:, 1], a["q"][:, 1])
    assert np.array_equal(c["q"][:, 0, :2], a["q"][:, 0, :2])


def test_high_gain_acceleration_feedback_destabilises():
    """Acceleration feedback with one tick of delay: low gain bounded, high gain diverges."""
    def run(gain):
        prev = [0.0, 0.0]

        def torque(w):
            t = (-gain * prev[0], -gain * prev[1])
            prev[:] = [w.qdd[0][2], w.qdd[1][2]]
            return t
        r = simulate(constant(1.2), 3.0, seed=3, torque=torque)
        return np.nanmax(np.abs(r["q"][:, 0, 2]))
    assert run(0.02) < 25
    big = run(0.3)
    assert not np.isfinite(big) or big > 1000


def test_yan2017_profile():
    p = yan2017()
    assert p.duration == pytest.approx(660.0)
    for t, kmh in ((5, 0), (60, 2.4), (135, 2.9), (200, 3.4), (330, 4.4), (460, 3.4),
                   (590, 2.4), (649, 2.4), (650.5, 0), (659, 0)):
        assert p.speed(t) == pytest.approx(kmh * KMH, abs=1e-9), t
    q = yan2017(time_scale=0.05)
    assert q.duration == pytest.approx(33.0)
    assert q.speed(60 * 0.05) == pytest.approx(2.4 * KMH)


def test_resembles_real_thigh_angle(real_data, walk12):
    """Stride-averaged hip angle vs the tum_walk thigh angles (both from heel strike)."""
    hs = heel_strikes(walk12["grf"][:, 0]) * DT
    ours = stride_stack(walk12["t"], walk12["q"][:, 0, 0], hs).mean(axis=0)
    recs = real_strides(real_data)["thigh"]
    assert len(recs) == 2
    for name, arr in recs:
        real = arr.mean(axis=0)
        # The recording's HS labels (from the shank gyro) sit ~8-10 % of a stride after
        # the model's heel strike, and a thigh inclination swings ~50 deg where Winter's
        # hip joint angle swings ~38 deg: compare shape at the best shift within 12 %.
        corr = [np.corrcoef(np.roll(real, k), ours)[0, 1] for k in range(-12, 13)]
        assert max(corr) > 0.95, name
        assert 0.6 < np.ptp(ours) / np.ptp(real) < 1.0, name


def test_resembles_real_insole_force(real_data, walk12):
    hs = heel_strikes(walk12["grf"][:, 0]) * DT
    ours = stride_stack(walk12["t"], walk12["grf"][:, 0], hs).mean(axis=0)
    recs = real_strides(real_data)["grf"]
    assert len(recs) == 2
    for name, arr in recs:
        assert np.corrcoef(arr.mean(axis=0), ours)[0, 1] > 0.85, name


def test_free_and_stop_and_go_profiles():
    from gaitsync.devices.profiles import free, make_profile, stop_and_go
    f = free(seed=3)
    ts = np.arange(0, 600.0, 0.5)
    v = np.array([f.speed(t) for t in ts])
    assert 0.6 <= v.min() and v.max() <= 1.5 and len(np.unique(np.round(v, 6))) > 20
    assert [free(seed=3).speed(t) for t in ts[:50]] == list(v[:50])  # seeded
    s = stop_and_go(seed=2)
    vs = np.array([s.speed(t) for t in np.arange(0, 300.0, 0.1)])
    stand = vs == 0
    assert 0.1 < stand.mean() < 0.5
    assert np.count_nonzero(np.diff(stand.astype(int)) == 1) >= 5  # stops again and again
    assert vs.max() < 1.2
    fast = make_profile("stop_and_go", time_scale=0.1, seed=2)
    assert [fast.speed(0.1 * t) for t in (5.0, 50.0, 250.0)] == [s.speed(t) for t in
                                                                   (5.0, 50.0, 250.0)]
    assert make_profile("constant", speed_kmh=3.6).speed(100.0) == pytest.approx(1.0)
    with pytest.raises(ValueError):
        make_profile("jog")


@pytest.mark.parametrize("scale", [1.0, 0.25])
def test_open_ended_profiles_go_on_for_hours(scale):
    """A soak walks the stop_and_go wearer for an hour or more (compressed or not): the
    wearer keeps stopping and walking and free keeps changing speed, to the end."""
    from gaitsync.devices.profiles import free, stop_and_go
    hours = np.arange(4 * 3600.0, 4 * 3600.0 + 300.0, 0.1)
    s, f = stop_and_go(seed=2, time_scale=scale), free(seed=3, time_scale=scale)
    vs = np.array([s.speed(t) for t in hours])
    assert 0.1 < (vs == 0).mean() < 0.5 and vs.max() > 0.8
    vf = np.array([f.speed(t) for t in hours])
    assert len(np.unique(np.round(vf, 6))) > 20
