"""Each fault type, from its scenario file: on the bus as specified and in the truth log."""
from __future__ import annotations

import math
import statistics

import numpy as np
import pytest
from emu_rig import Rig
from gaitsync.bus.protocol import Protocol
from gaitsync.devices import frames as fr
from gaitsync.devices.faults import load_scenario
from gaitsync.devices.nodes import EMCY_HARDWARE, EMCY_RESET
from gaitsync.mcaplog import read_messages

PROTO = Protocol()


class Run:
    """A scenario run: per tick (t, frames, truth snapshot) and the truth log."""

    def __init__(self, name, tmp_path, seconds, valve_mv=None, valve_fn=None):
        self.sc = load_scenario(name)
        self.truth_path = tmp_path / f"{name}.mcap"
        r = Rig(scenario=self.sc, truth=str(self.truth_path))
        self.ticks = []
        try:
            for k in range(int(round(seconds / 0.001))):
                frames = r.sync()
                w, a = r.emu.wearer, r.emu.actuators
                snap = {"ankle": [math.degrees(w.q[i][2]) for i in (0, 1)],
                        "force": [a[i].force_n for i in (0, 1)],
                        "p": [a[i].p_kpa for i in (0, 1)], "speed": w.speed}
                self.ticks.append((r.emu.t, frames, snap))
                mv = valve_fn(r.emu.t) if valve_fn else valve_mv
                if mv is not None:
                    r.valves(mv, mv)
                    if k % 100 == 0:
                        r.controller_hb()
        finally:
            r.close()
        self.truth = list(read_messages(self.truth_path))
        self.fault = self.sc.faults[0]

    def window(self, inside=True, margin=0.01):
        f = self.fault
        for t, frames, snap in self.ticks:
            ins = f.start_s + margin <= t <= f.end_s - margin
            out = t < f.start_s - margin or t > f.end_s + margin
            if (inside and ins) or (not inside and out):
                yield t, frames, snap

    def frames_of(self, can_id, inside=True):
        return [(t, m, s) for t, frames, s in self.window(inside) for m in frames
                if m.arbitration_id == can_id]

    def check_truth_log(self):
        recs = [m for topic, _, m in self.truth if topic == "/truth/faults"]
        f = self.fault
        ended = self.ticks[-1][0] >= f.end_s  # the run may stop before the fault ends
        assert [r["event"] for r in recs] == (["start", "end"] if ended else ["start"])
        for r in recs:
            assert (r["node"], r["type"], r["source"]) == (f.node, f.type, "scenario")
            assert r["start_s"] == pytest.approx(f.start_s) and r["end_s"] == pytest.approx(f.end_s)
        assert recs[0]["t_s"] == pytest.approx(f.start_s, abs=0.0011)
        if ended:
            assert recs[1]["t_s"] == pytest.approx(f.end_s, abs=0.0011)
        joints = [m for topic, _, m in self.truth if topic == "/truth/tick"]
        assert len(joints) == len(self.ticks)


def value(m):
    return next(iter(PROTO.decode(m, decode_choices=False)[1].values()))


def test_silence(tmp_path):
    r = Run("enc_silence", tmp_path, 6.0)
    assert not r.frames_of(0x191) and not r.frames_of(0x711)
    assert r.frames_of(0x191, inside=False) and r.frames_of(0x711, inside=False)
    assert len(r.frames_of(0x192)) > 1900  # the other leg goes on
    r.check_truth_log()


def test_heartbeat_loss(tmp_path):
    r = Run("valve_heartbeat_loss", tmp_path, 6.0, valve_mv=6000)
    assert not r.frames_of(0x732)
    assert len(r.frames_of(0x732, inside=False)) >= 35
    assert len(r.frames_of(0x731)) >= 19
    r.check_truth_log()


def test_stuck(tmp_path):
    r = Run("enc_stuck", tmp_path, 6.0)
    inside = {bytes(m.data) for _, m, _ in r.frames_of(0x191)}
    assert len(inside) == 1 and len(r.frames_of(0x191)) > 1900
    assert len({bytes(m.data) for _, m, _ in r.frames_of(0x191, inside=False)}) > 500
    r.check_truth_log()


def test_invalid_with_emcy(tmp_path):
    r = Run("load_invalid", tmp_path, 5.0)
    vals = [fr.unpack_i16(bytes(m.data)) for _, m, _ in r.frames_of(0x1A2)]
    assert vals and set(vals) == {fr.I16_INVALID}
    assert fr.I16_INVALID not in [fr.unpack_i16(bytes(m.data))
                                  for _, m, _ in r.frames_of(0x1A2, inside=False)]
    em = [(t, fr.unpack_emcy(bytes(m.data))[0]) for t, frames, _ in r.ticks for m in frames
          if m.arbitration_id == 0xA2]
    assert [c for _, c in em] == [EMCY_HARDWARE, EMCY_RESET]
    assert em[0][0] == pytest.approx(r.fault.start_s, abs=0.0011)
    r.check_truth_log()


def test_out_of_range(tmp_path):
    r = Run("enc_out_of_range", tmp_path, 4.0)
    assert {value(m) for _, m, _ in r.frames_of(0x192)} == {300.0}
    assert max(abs(value(m)) for _, m, _ in r.frames_of(0x192, inside=False)) < 30
    r.check_truth_log()


def test_spikes(tmp_path):
    r = Run("enc_spikes", tmp_path, 7.0)
    err = [value(m) - s["ankle"][0] for _, m, s in r.frames_of(0x191)]
    spikes = [e for e in err if abs(e - 25.0) < 0.1]
    assert 12 <= len(spikes) <= 50  # 10 Hz x 3 s = 30 expected
    assert all(abs(e) < 0.03 or abs(e - 25) < 0.1 for e in err)
    assert max(abs(value(m) - s["ankle"][0]) for _, m, s in r.frames_of(0x191, inside=False)) \
        < 0.03
    r.check_truth_log()


def test_noise_burst(tmp_path):
    r = Run("load_noise_burst", tmp_path, 5.0)
    inside = [value(m) - s["force"][0] for _, m, s in r.frames_of(0x1A1)]
    outside = [value(m) - s["force"][0] for _, m, s in r.frames_of(0x1A1, inside=False)]
    assert statistics.pstdev(inside) == pytest.approx(80.0, rel=0.1)
    assert statistics.pstdev(outside) == pytest.approx(0.5, rel=0.2)  # load_cell.noise_n
    r.check_truth_log()


def test_drop(tmp_path):
    r = Run("enc_drop", tmp_path, 7.0)
    ticks = list(r.window())
    answered = sum(any(m.arbitration_id == 0x192 for m in f) for _, f, _ in ticks)
    assert 1 - answered / len(ticks) == pytest.approx(0.20, abs=0.03)
    assert all(any(m.arbitration_id == 0x192 for m in f) for _, f, _ in r.window(False))
    r.check_truth_log()


def test_late(tmp_path):
    r = Run("load_late", tmp_path, 7.0)
    ticks = list(r.window())
    counts = [sum(m.arbitration_id == 0x1A1 for m in f) for _, f, _ in ticks]
    assert 0.15 < counts.count(0) / len(counts) < 0.35  # held back this tick
    assert counts.count(2) > 0.1 * len(counts)  # arrives with the next tick's answer
    assert sum(counts) == pytest.approx(len(counts), abs=2)  # late, not lost
    r.check_truth_log()


def test_wrong_dlc(tmp_path):
    r = Run("insole_wrong_dlc", tmp_path, 5.0)
    assert {len(m.data) for _, m, _ in r.frames_of(0x1C0)} == {8}
    assert {len(m.data) for _, m, _ in r.frames_of(0x1C0, inside=False)} == {6}
    with pytest.raises(Exception, match="8 data bytes, expected 6"):
        PROTO.decode(r.frames_of(0x1C0)[0][1])
    r.check_truth_log()


def test_babbling(tmp_path):
    r = Run("enc_babbling", tmp_path, 4.0)
    per_tick = [sum(m.arbitration_id == 0x191 for m in f) for _, f, _ in r.window()]
    assert set(per_tick) == {9}  # its answer + 8 babbled frames
    assert {sum(m.arbitration_id == 0x191 for m in f) for _, f, _ in r.window(False)} == {1}
    r.check_truth_log()


def test_slow_valve(tmp_path):
    # fill both muscles from 2.5 s (slow_valve on valve_l from 2 to 7 s)
    r = Run("valve_slow", tmp_path, 3.0, valve_fn=lambda t: 10000 if t >= 2.5 else 3000)
    at = [s for t, _, s in r.ticks if abs(t - 2.55) < 0.0005][0]
    assert at["p"][0] < 0.5 * at["p"][1]
    lc = [(value(m), t) for t, m, _ in r.frames_of(0x1A1) if abs(t - 2.55) < 0.0005]
    rc = [(value(m), t) for t, m, _ in r.frames_of(0x1A2) if abs(t - 2.55) < 0.0005]
    assert lc[0][0] < 0.5 * rc[0][0]  # the left load cell sees it
    r.check_truth_log()


def test_leak(tmp_path):
    # fill both, then hold (closed valve) from 3 s: the right muscle (leak 2..7 s) deflates
    r = Run("muscle_leak", tmp_path, 4.0, valve_fn=lambda t: 10000 if t < 3.0 else 5000)
    s0 = [s for t, _, s in r.ticks if abs(t - 3.05) < 0.0005][0]
    s1 = [s for t, _, s in r.ticks if abs(t - 3.95) < 0.0005][0]
    assert s1["p"][0] == pytest.approx(s0["p"][0], rel=1e-3)
    assert s1["p"][1] == pytest.approx(s0["p"][1] * math.exp(-3.0 * 0.9), rel=0.02)
    r.check_truth_log()


def test_offset_drift(tmp_path):
    r = Run("load_offset_drift", tmp_path, 8.0)
    f = r.fault
    for t, m, s in r.frames_of(0x1A1):
        expect = 2.0 + 20.0 * (t - f.start_s)  # offset_n + drift
        assert value(m) - s["force"][0] == pytest.approx(expect, abs=3)
    last = r.frames_of(0x1A1, inside=False)[-1]
    assert value(last[1]) - last[2]["force"][0] == pytest.approx(2.0 + 100.0, abs=3)
    r.check_truth_log()


def test_offset_drift_params_follow_the_node():
    sc = load_scenario("sensor_offsets")
    drift = [f for f in sc.faults if f.type == "offset_drift"][0]
    assert drift.params == {"rate_deg_per_s": 2.0}          # no load-cell key on an encoder
    assert load_scenario("load_offset_drift").faults[0].params == {"rate_n_per_s": 20.0}


def test_sensor_offsets_on_the_bus_and_in_the_truth(tmp_path):
    """offset (enc_l +4 deg, load_l +30 N, 2..5 s) and offset_drift (enc_r 2 deg/s,
    2..4 s, stays): each frame carries the truth plus the offset the truth log says is
    in force, and the truth's offsets step / ramp exactly as the scenario says."""
    r = Run("sensor_offsets", tmp_path, 6.0)
    ticks = [m for topic, _, m in r.truth if topic == "/truth/tick"]
    by_t = {round(m["t_s"], 6): m for m in ticks}

    def offsets(t):
        return by_t[round(t, 6)]

    lsb = 360.0 / (1 << 14)
    for can_id, key, ang in ((0x191, "enc_l_offset_deg", 0), (0x192, "enc_r_offset_deg", 1)):
        for t, frames, snap in r.ticks:
            m = [f for f in frames if f.arbitration_id == can_id]
            off = offsets(t)[key]
            # the frame: true angle + offset in force, quantised to the LSB and 0.01 deg
            assert value(m[0]) == pytest.approx(snap["ankle"][ang] + off, abs=lsb + 0.006)
    for t, frames, snap in r.ticks:
        m = [f for f in frames if f.arbitration_id == 0x1A1][0]
        off = offsets(t)["load_l_offset_n"]
        assert value(m) - snap["force"][0] == pytest.approx(off, abs=3)   # 6 sigma of 0.5 N
    assert offsets(1.0)["enc_l_offset_deg"] == 0.0 and offsets(3.0)["enc_l_offset_deg"] == 4.0
    assert offsets(5.5)["enc_l_offset_deg"] == 0.0                       # ended: gone
    assert offsets(1.0)["load_l_offset_n"] == 2.0                        # offset_n
    assert offsets(3.0)["load_l_offset_n"] == 32.0 and offsets(5.5)["load_l_offset_n"] == 2.0
    # 2 deg/s x 1 s; tolerance: the drift integrates per sample, one tick (2 mdeg) either way
    assert offsets(3.0)["enc_r_offset_deg"] == pytest.approx(2.0, abs=0.003)
    assert offsets(5.5)["enc_r_offset_deg"] == pytest.approx(4.0, abs=0.003)   # drift stays
    assert offsets(1.0)["load_r_offset_n"] == 2.0


def test_live_offset_until_cleared(tmp_path):
    r = Rig(truth=str(tmp_path / "t.mcap"))
    try:
        for _ in range(100):
            r.sync()
        assert r.emu.command("fault load_r offset value=-15").startswith("ok")
        for _ in range(100):
            r.sync()
        assert r.emu.load[1].offset_in_force() == -13.0
        assert r.emu.command("clear load_r").startswith("ok")
        r.sync()
        assert r.emu.load[1].offset_in_force() == 2.0
    finally:
        r.close()
    ticks = [m for topic, _, m in read_messages(tmp_path / "t.mcap") if topic == "/truth/tick"]
    assert [m["load_r_offset_n"] for m in ticks[99:102]] == [2.0, -13.0, -13.0]
    assert ticks[-1]["load_r_offset_n"] == 2.0


def test_wearer_stop(tmp_path):
    r = Run("wearer_stops", tmp_path, 8.0)
    speeds = {s["speed"] for _, _, s in r.window()}
    assert speeds == {0.0}
    late = [value(m) for t, m, _ in r.frames_of(0x191) if t > r.fault.start_s + 1.0]
    assert max(late) - min(late) < 0.05  # standing still
    before = [value(m) for t, m, _ in r.frames_of(0x191, inside=False) if t < r.fault.start_s]
    assert max(before) - min(before) > 15
    ph = [m for topic, _, m in r.truth if topic == "/truth/tick"]
    assert not ph[int(r.fault.start_s * 1000) + 1500]["walking"]
    assert ph[-1]["walking"]
    r.check_truth_log()


def test_out_of_range_raw(tmp_path):
    r = Run("insole_raw_out_of_range", tmp_path, 4.0)
    inside = [fr.unpack_insole(bytes(m.data)) for _, m, _ in r.frames_of(0x1C0)]
    assert len(inside) >= 45 and {(f[0], f[1]) for f in inside} == {(4095, 4095)}
    dec = PROTO.decode(r.frames_of(0x1C0)[0][1])[1]
    assert dec["insole_force_l"] == "INVALID"
    outside = [fr.unpack_insole(bytes(m.data)) for _, m, _ in r.frames_of(0x1C0, inside=False)]
    assert max(max(f[0], f[1]) for f in outside) < 2000
    r.check_truth_log()


def test_read_truth(tmp_path):
    from gaitsync.devices.truth import read_truth
    r = Run("wearer_stops", tmp_path, 7.5)
    tr = read_truth(r.truth_path)
    assert len(tr.tick["t_s"]) == 7500 and tr.tick["walking"].dtype == bool
    assert np.isnan(tr.tick["cop_l_mm"]).any() and not np.isnan(tr.tick["grf_l_n"]).any()
    assert tr.fault_windows() == [("wearer", "wearer_stop", 4.0, 7.0)]
    assert tr.metadata["emulator"]["scenario"] == "wearer_stops.toml"
    assert tr.warning is None


def test_chatter(tmp_path):
    r = Run("enc_chatter", tmp_path, 6.0)
    err = [value(m) - s["ankle"][0] for _, m, s in r.frames_of(0x191)]
    assert len(err) > 1900
    # +10 deg on every other sample exactly (the encoder's 0.022 deg quantisation aside)
    assert all(abs(e - (10.0 if k % 2 == 0 else 0.0)) < 0.03 for k, e in enumerate(err))
    assert max(abs(value(m) - s["ankle"][0]) for _, m, s in r.frames_of(0x191, inside=False)) \
        < 0.03
    r.check_truth_log()


def test_gain_and_vibration_sway(tmp_path):
    """enc_sway: the gait is gone (gain 0) and a 0.2 Hz +-20 deg sway is all it reads."""
    r = Run("enc_sway", tmp_path, 8.5)
    f = r.fault
    got = [(t, value(m)) for t, m, _ in r.frames_of(0x192)]
    assert len(got) > 4900
    for t, v in got:
        assert v == pytest.approx(20.0 * math.sin(2 * math.pi * 0.2 * (t - f.start_s)), abs=0.15)
    assert max(abs(value(m) - s["ankle"][1]) for _, m, s in r.frames_of(0x192, inside=False)) \
        < 0.03


def test_gain(tmp_path):
    r = Run("enc_gain", tmp_path, 5.0)
    for _, m, s in r.frames_of(0x191):
        assert value(m) == pytest.approx(0.2 * s["ankle"][0], abs=0.03)
    r.check_truth_log()


def test_stuck_valve_fills_whatever_the_command(tmp_path):
    """valve_stuck (valve_r 5 % open from 3 to 6 s): the right muscle fills although the
    controller commands venting; the left one follows the command."""
    r = Run("valve_stuck", tmp_path, 5.0, valve_fn=lambda t: 0)
    s = [s for t, _, s in r.ticks if abs(t - 4.9) < 0.0005][0]
    assert s["p"][0] == 0.0 and s["p"][1] > 200.0
    before = [s for t, _, s in r.ticks if abs(t - 2.9) < 0.0005][0]
    assert before["p"][1] == 0.0
    r.check_truth_log()


def test_bus_error_frames(tmp_path):
    """bus_error (valve_l, 3 to 5 s, every 500 ticks): error frames as a SocketCAN driver
    sends them on error passive: CAN_ERR_FLAG | CAN_ERR_CRTL | CAN_ERR_CNT, data[1] RX|TX
    passive, data[6..7] the error counters; 4 of them (3.0, 3.5, 4.0, 4.5 s)."""
    r = Run("bus_error", tmp_path, 6.0)
    errs = [(t, m) for t, frames, _ in r.ticks for m in frames if m.is_error_frame]
    assert [round(t, 3) for t, _ in errs] == [3.0, 3.5, 4.0, 4.5]
    for _, m in errs:
        assert m.arbitration_id == 0x204 and not m.is_extended_id
        assert bytes(m.data) == bytes((0, 0x30, 0, 0, 0, 0, 128, 128))
    r.check_truth_log()
