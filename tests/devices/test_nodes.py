"""The CAN nodes over a python-can bus: NMT, TPDO per SYNC, heartbeats, valve watchdog."""
from __future__ import annotations

import math

import pytest
from emu_rig import Rig
from gaitsync.bus.protocol import NodeIds, Protocol
from gaitsync.devices import frames as fr
from gaitsync.devices.nodes import EMCY_HEARTBEAT, EMCY_PDO_LENGTH, EMCY_RESET, EMCY_RPDO_TIMEOUT

PROTO = Protocol()
SENSOR_TPDOS = {0x191, 0x192, 0x1A1, 0x1A2}
INSOLE = 0x1C0


@pytest.fixture
def rig():
    r = Rig()
    yield r
    r.close()


def ids_of(frames):
    return [m.arbitration_id for m in frames]


def test_bootup_heartbeats_and_no_tpdo_before_start():
    r = Rig(start=False)
    try:
        boot = [(m.arbitration_id, bytes(m.data)) for m in r.boot_frames]
        assert sorted(boot) == sorted((fr.hb_id(n), b"\x00") for n in
                                      (0x11, 0x12, 0x21, 0x22, 0x31, 0x32, 0x40))
        for _ in range(20):
            assert not set(ids_of(r.sync())) & (SENSOR_TPDOS | {INSOLE})
        r.nmt(fr.NMT_START, 0)
        assert SENSOR_TPDOS <= set(ids_of(r.sync()))
    finally:
        r.close()


def test_every_sensor_answers_every_sync_with_the_value_at_that_sync(rig):
    insole_ticks = []
    for k in range(1, 501):
        frames = [m for m in rig.sync() if m.arbitration_id in SENSOR_TPDOS | {INSOLE}]
        got = ids_of(frames)
        assert sorted(i for i in got if i != INSOLE) == sorted(SENSOR_TPDOS), k
        if INSOLE in got:
            insole_ticks.append(k)
        w = rig.emu.wearer
        for m in frames:
            name, sig = PROTO.decode(m, decode_choices=False)
            if name == "ENC_L_TPDO":  # the ankle (emulator.encoder.joint) at this SYNC
                assert sig["enc_l_angle"] == pytest.approx(math.degrees(w.q[0][2]), abs=0.03)
            elif name == "ENC_R_TPDO":
                assert sig["enc_r_angle"] == pytest.approx(math.degrees(w.q[1][2]), abs=0.03)
            elif name == "INSOLE_TPDO":
                assert sig["insole_force_l"] == pytest.approx(w.grf[0], abs=20)
                if w.grf[0] > 40:  # well above the 20 N threshold, noise 3 N
                    assert sig["insole_contact_l"] == 1
                    assert sig["insole_cop_l"] == pytest.approx(w.cop[0], abs=1)
                elif w.grf[0] == 0:
                    assert sig["insole_contact_l"] == 0 and sig["insole_cop_l"] == 1023
    assert insole_ticks == list(range(10, 501, 10))  # every 10th SYNC


def test_configured_node_ids_are_used():
    r = Rig({"nodes": {"enc_l": 0x15, "valve_r": 0x36}})
    try:
        got = set(ids_of(r.sync()))
        assert 0x195 in got and 0x191 not in got
        proto = Protocol(NodeIds.from_mapping({"enc_l": 0x15, "valve_r": 0x36}))
        assert r.emu.valves[1].rpdo == proto.frame_id("VALVE_R_RPDO") == 0x236
    finally:
        r.close()


def test_nmt_state_machine(rig):
    def hb(frames, nid):
        return [m.data[0] for m in frames if m.arbitration_id == fr.hb_id(nid)]
    rig.nmt(fr.NMT_STOP, 0x11)  # addressed: only enc_l stops
    frames = rig.idle(0.2)
    assert set(hb(frames, 0x11)) == {fr.HB_STOPPED}
    assert set(hb(frames, 0x12)) == {fr.HB_OPERATIONAL}
    got = ids_of(rig.sync())
    assert 0x191 not in got and 0x192 in got
    rig.nmt(fr.NMT_PREOP, 0)
    assert set(hb(rig.idle(0.2), 0x21)) == {fr.HB_PREOP}
    assert not set(ids_of(rig.sync())) & SENSOR_TPDOS
    boot = rig.nmt(fr.NMT_RESET_NODE, 0x40)
    assert [(m.arbitration_id, m.data[0]) for m in boot] == [(0x740, fr.HB_BOOTUP)]
    assert rig.emu.insole.state == fr.HB_PREOP
    rig.nmt(fr.NMT_START, 0)
    assert SENSOR_TPDOS <= set(ids_of(rig.sync()))


def test_heartbeats_at_their_period(rig):
    times: dict[int, list[float]] = {}
    for _ in range(2000):  # 2 s of SYNC
        for m in rig.sync():
            if m.arbitration_id >= 0x700:
                times.setdefault(m.arbitration_id, []).append(rig.now)
    assert len(times) == 7
    for cid, ts in times.items():
        assert 19 <= len(ts) <= 21, hex(cid)
        gaps = [b - a for a, b in zip(ts, ts[1:])]
        assert max(abs(g - 0.1) for g in gaps) < 0.0015, hex(cid)
    # and without SYNC (controller gone) they go on, on the node's own clock
    ts = [rig.now for m in rig.idle(1.0) if m.arbitration_id == 0x711]
    assert len(ts) == 10


def emcys(frames, nid):
    return [fr.unpack_emcy(bytes(m.data)) for m in frames if m.arbitration_id == fr.emcy_id(nid)]


def walk_with_valves(rig, seconds, mv=7000, hb=True):
    frames = []
    for k in range(int(seconds / 0.001)):
        frames += rig.sync()
        rig.valves(mv, mv)
        if hb and k % 100 == 0:
            rig.controller_hb()
    return frames


def test_valve_watchdog_vents_within_its_time(rig):
    wd = rig.cfg["emulator.valve"]["watchdog_s"]
    walk_with_valves(rig, 0.3)
    a = rig.emu.actuators[0]
    assert a.command_mv == 7000 and a.p_kpa > 50
    t_last = rig.now
    vent_t = None
    frames = []
    while rig.now < t_last + 3 * wd:
        new = rig.sync()
        frames += new
        if vent_t is None and emcys(new, 0x31):
            vent_t = rig.now
        if rig.now - t_last < 0.02 and rig.now % 0.1 < 0.001:
            rig.controller_hb()
    assert vent_t is not None and wd < vent_t - t_last <= wd + 0.0015
    assert emcys(frames, 0x31)[0][0] == EMCY_RPDO_TIMEOUT
    assert emcys(frames, 0x32)[0][0] == EMCY_RPDO_TIMEOUT
    assert a.command_mv == 0.0 and rig.emu.valves[0].latched == "rpdo_timeout"
    # stays vented: RPDOs are ignored until NMT re-enables
    walk_with_valves(rig, 0.05)
    assert a.command_mv == 0.0
    p = a.p_kpa
    out = rig.nmt(fr.NMT_START, 0x31)
    assert emcys(out, 0x31) == [(EMCY_RESET, 0, 0)]
    walk_with_valves(rig, 0.05)
    assert a.command_mv == 7000 and a.p_kpa > p
    assert rig.emu.actuators[1].command_mv == 0.0  # valve_r was not re-enabled


def test_repeated_counter_is_not_a_valid_rpdo(rig):
    walk_with_valves(rig, 0.05)
    frames = []
    for _ in range(100):
        frames += rig.sync()
        rig.send(fr.rpdo_id(0x31), fr.pack_valve(9000, 2, rig.valve_counter))  # same counter
    assert emcys(frames, 0x31)[0][0] == EMCY_RPDO_TIMEOUT
    assert rig.emu.actuators[0].command_mv == 0.0


def test_controller_heartbeat_loss_vents(rig):
    timeout = rig.cfg["emulator.valve"]["controller_hb_timeout_s"]
    walk_with_valves(rig, 0.2)
    t_hb = rig.now - 0.001 * (199 % 100)  # last controller heartbeat
    frames = []
    vent = None
    while vent is None and rig.now < t_hb + 2 * timeout:
        new = rig.sync()
        rig.valves(7000, 7000)
        frames += new
        if emcys(new, 0x31):
            vent = rig.now
    assert emcys(frames, 0x31)[0][0] == EMCY_HEARTBEAT
    assert timeout < vent - t_hb <= timeout + 0.0015
    assert rig.emu.actuators[0].command_mv == 0.0


def test_wrong_length_rpdo_is_rejected_with_emcy(rig):
    walk_with_valves(rig, 0.01)
    rig.send(fr.rpdo_id(0x32), b"\x10\x27\x02\x00")
    out = rig.collect()
    assert emcys(out, 0x32) == [(EMCY_PDO_LENGTH, 0x11, 4)]
    assert rig.emu.actuators[1].command_mv == 7000


def test_stopped_valve_vents(rig):
    walk_with_valves(rig, 0.05)
    rig.nmt(fr.NMT_STOP, 0x32)
    assert rig.emu.actuators[1].command_mv == 0.0
    assert rig.emu.actuators[0].command_mv == 7000


def test_sync_counter_gap_advances_the_model(rig):
    rig.sync()
    t = rig.emu.t
    rig.counter += 2  # two SYNCs lost
    rig.sync()
    assert rig.emu.t == pytest.approx(t + 3 * rig.emu.tick_s)
    assert rig.emu.stats["sync_gaps"] == 1


def test_deterministic_for_a_seed():
    def run(seed):
        r = Rig(seed=seed)
        try:
            return [(m.arbitration_id, bytes(m.data)) for _ in range(300) for m in r.sync()
                    if m.arbitration_id < 0x700]
        finally:
            r.close()
    assert run(4) == run(4)
    assert run(4) != run(5)


def _acceleration_field(gain, n=3000):
    """Closed loop over the bus: valve_l command from the encoder's double difference
    (an acceleration field without any filter); returns ankle deviation RMS [deg]."""
    r = Rig({"emulator": {"wearer": {"profile": "constant"}}})
    try:
        hist = [0.0, 0.0, 0.0]
        devs = []
        for k in range(n):
            for m in r.sync():
                if m.arbitration_id == 0x191:
                    hist = [hist[1], hist[2], fr.unpack_i16(bytes(m.data)) * 0.01]
            acc = (hist[2] - 2 * hist[1] + hist[0]) / 1e-6  # deg/s^2
            r.valves(int(min(max(5000 + gain * acc, 0), 10000)), 5000)
            if k % 100 == 0:
                r.controller_hb()
            devs.append(math.degrees(r.emu.wearer.e[0]))
        tail = devs[1000:]
        return math.sqrt(sum(d * d for d in tail) / len(tail))
    finally:
        r.close()


def test_zero_torque_walks_nominal_and_high_gain_field_drives_the_gait_off():
    assert _acceleration_field(0.0) == 0.0  # valve closed, muscle empty: nominal pattern
    assert _acceleration_field(0.002) < 1.0
    assert _acceleration_field(0.2) > 5.0  # encoder noise x gain fills the muscle
