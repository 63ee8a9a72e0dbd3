"""The C loop's per-tick work through cffi, stepped synchronously (gs_loop_run_ticks,
no thread, no sleeping) against a real hub: what it sends each tick (NMT START while
waiting, SYNC counter, valve RPDOs with their counters, controller heartbeat), and
that a sample sent between two ticks is what the next tick decodes and feeds."""
from __future__ import annotations

import math
import pathlib
import signal
import subprocess
import tempfile
import time

import pytest

from gaitsync import config as cf
from gaitsync._ffi import lib
from gaitsync.bus.plugin import GaitsyncBus
from gaitsync.bus.protocol import Protocol
from gaitsync.demo import gaitsync_cmd
from gaitsync.rtloop import RtLoop

pytestmark = pytest.mark.timeout(60)


@pytest.fixture
def hub():
    socks = pathlib.Path(tempfile.mkdtemp(prefix="gsloop-"))
    path = socks / "bus.sock"
    p = subprocess.Popen(gaitsync_cmd() + ["bus", "--socket", str(path)])
    t0 = time.monotonic()
    while not path.exists() and time.monotonic() - t0 < 10:
        time.sleep(0.02)
    yield path
    p.send_signal(signal.SIGTERM)
    p.wait(10)


def _loop(path):
    conf = cf.loads(f'[bus]\nurl = "unix:{path}"\n[logging]\ndir = "/tmp"\n')
    return RtLoop(conf)


def _drain(bus, proto):
    got = []
    while (m := bus.recv(0.05)) is not None:
        got.append(proto.decode(m))
    return got


def _run_reading(loop, bus, proto, ticks: int, chunk: int = 50):
    """Run ``ticks`` ticks, reading the bus every ``chunk`` of them as a node would: the
    hub queues ~280 frames for a member (a CAN_RAW socket's queue), ~3 a tick here."""
    got = []
    for k in range(0, ticks, chunk):
        lib.gs_loop_run_ticks(loop.ptr, min(chunk, ticks - k))
        got += _drain(bus, proto)
    return got


def test_frames_sent_per_tick(hub):
    node = GaitsyncBus(channel=str(hub))
    proto = Protocol()
    loop = _loop(hub)
    try:
        assert lib.gs_loop_run_ticks(loop.ptr, 3) == lib.GS_OK
        got = _drain(node, proto)
        names = [n for n, _ in got]
        assert names[:5] == ["SYNC", "VALVE_L_RPDO", "VALVE_R_RPDO", "HB_CONTROLLER", "NMT"]
        syncs = [v["sync_counter"] for n, v in got if n == "SYNC"]
        assert syncs == [1, 2, 3]
        counters = [v["valve_l_counter"] for n, v in got if n == "VALVE_L_RPDO"]
        assert counters == [1, 2, 3]
        nmt = [v for n, v in got if n == "NMT"][0]
        assert nmt["nmt_command"] in ("START", 1) and nmt["nmt_node_id"] == 0
        buf, n = loop.pop_ticks()
        assert n == 3 and [buf[i].tick for i in range(3)] == [0, 1, 2]
        assert all(buf[i].state == lib.GS_SUP_WAITING and buf[i].tx_count >= 3 for i in range(3))
        assert buf[2].missing_mask == 0b1111                 # no sensor answered
        frames, nf = loop.pop_frames()
        assert nf >= 9 and all(frames[i].dir == 1 for i in range(nf))
    finally:
        loop.close()
        node.shutdown()


def test_a_sample_between_ticks_is_fed_next_tick(hub):
    node = GaitsyncBus(channel=str(hub))
    proto = Protocol()
    loop = _loop(hub)
    try:
        lib.gs_loop_run_ticks(loop.ptr, 1)
        node.send(proto.enc_tpdo("l", angle_deg=12.34))
        node.send(proto.enc_tpdo("r", angle_deg=None))       # the invalid sentinel
        node.send(proto.load_tpdo("l", force_n=42.0))
        time.sleep(0.05)
        lib.gs_loop_run_ticks(loop.ptr, 1)
        buf, n = loop.pop_ticks()
        t = buf[n - 1]
        assert t.rx_count == 3
        assert t.joints[0].meas_angle_rad == pytest.approx(math.radians(12.34), abs=1e-12)
        assert t.joints[0].fed_angle_rad == t.joints[0].meas_angle_rad   # fed as decoded
        assert math.isnan(t.joints[1].meas_angle_rad) and math.isnan(t.joints[1].fed_angle_rad)
        assert t.joints[0].force_n == pytest.approx(42.0)
        assert t.missing_mask == 0b1000                      # only load_r did not answer
        frames, nf = loop.pop_frames()
        rx = [frames[i] for i in range(nf) if frames[i].dir == 0]
        assert len(rx) == 3 and rx[0].t_ns > 0
    finally:
        loop.close()
        node.shutdown()


def test_an_implausible_sample_is_not_fed_before_its_fault_is_raised(hub):
    """RANGE and RATE need range_ticks / rate_ticks bad samples in a row before the
    supervisor sets use_memory, but each such sample is already implausible: the loop
    feeds the estimator NaN for it at once (gs_sup_angle_plausible: outside
    hardware.angle_min/max_deg, or farther from the previous valid sample than
    rate_max_deg_s allows), so it never pulls the phase (faultcheck found 0.134 rad
    a tick from an encoder reading its 300-deg limit for the two ticks before RANGE)."""
    node = GaitsyncBus(channel=str(hub))
    proto = Protocol()
    loop = _loop(hub)
    # (angle sent before the tick, fed as decoded?): example config -45..45 deg;
    # 1500 deg/s = 1.5 deg a tick; the way back from a wild sample is a wild rate too
    seq = [(10.0, True), (10.5, True), (300.0, False), (300.0, False), (10.7, False),
           (10.9, True), (20.0, False), (20.4, True), (-60.0, False), (20.6, False)]
    try:
        lib.gs_loop_run_ticks(loop.ptr, 1)
        for angle, _ in seq:
            node.send(proto.enc_tpdo("l", angle_deg=angle))
            time.sleep(0.01)
            lib.gs_loop_run_ticks(loop.ptr, 1)
        buf, n = loop.pop_ticks()
        ticks = [buf[i] for i in range(n)][1:]
        for t, (angle, fed) in zip(ticks, seq):
            j = t.joints[0]
            assert j.meas_angle_rad == pytest.approx(math.radians(angle), abs=1e-3)
            assert (j.fed_angle_rad == j.meas_angle_rad) if fed else math.isnan(j.fed_angle_rad), \
                f"{angle} deg fed as {j.fed_angle_rad}"
    finally:
        loop.close()
        node.shutdown()


@pytest.mark.parametrize("spoof", ["sync", "valve", "controller_heartbeat", "sensor_only"])
def test_frames_on_the_controllers_own_ids_are_a_spoof(hub, spoof):
    """Another sender on an id the controller sends (a second master, a node spoofing
    it) is SPOOF in the next tick; a sensor's own TPDO is not."""
    node = GaitsyncBus(channel=str(hub))
    proto = Protocol()
    loop = _loop(hub)
    frames = {"sync": proto.sync(5), "valve": proto.valve_rpdo("l", 5000.0, 2, counter=7),
              "controller_heartbeat": proto.heartbeat("controller", "OPERATIONAL"),
              "sensor_only": proto.enc_tpdo("l", angle_deg=1.0)}
    try:
        lib.gs_loop_run_ticks(loop.ptr, 1)
        node.send(frames[spoof])
        time.sleep(0.05)
        lib.gs_loop_run_ticks(loop.ptr, 1)
        buf, n = loop.pop_events()
        raised = [buf[i] for i in range(n) if buf[i].kind == lib.GS_EV_FAULT]
        spoofs = [e for e in raised if e.fault == lib.GS_FAULT_SPOOF]
        if spoof == "sensor_only":
            assert not spoofs
        else:
            assert len(spoofs) == 1 and spoofs[0].tick == 1 and spoofs[0].value == 1
            assert spoofs[0].reaction == lib.GS_REACT_SAFE_STOP
    finally:
        loop.close()
        node.shutdown()


def test_the_loop_rejoins_a_hub_that_came_back(tmp_path):
    """The hub goes away: BUS_OFF (safe stop) in the next tick; the loop ticks on and,
    within GS_LOOP_REJOIN_NS of a new hub on the same path, sends to it again."""
    socks = pathlib.Path(tempfile.mkdtemp(prefix="gsloop-"))
    path = socks / "bus.sock"

    def start_hub():
        p = subprocess.Popen(gaitsync_cmd() + ["bus", "--socket", str(path)])
        t0 = time.monotonic()
        while not path.exists() and time.monotonic() - t0 < 10:
            time.sleep(0.02)
        return p
    hub = start_hub()
    loop = _loop(path)
    try:
        lib.gs_loop_run_ticks(loop.ptr, 2)
        hub.kill()
        hub.wait()
        lib.gs_loop_run_ticks(loop.ptr, 1)
        buf, n = loop.pop_events()
        assert any(buf[i].kind == lib.GS_EV_FAULT and buf[i].fault == lib.GS_FAULT_BUS_OFF
                   for i in range(n))
        path.unlink()
        hub = start_hub()
        node = GaitsyncBus(channel=str(path))
        time.sleep(lib.GS_LOOP_REJOIN_NS * 1e-9 * 1.5)
        lib.gs_loop_run_ticks(loop.ptr, 3)            # rejoin, welcome, SYNC
        names = _drain(node, Protocol())
        assert any(name == "SYNC" for name, _ in names), names
        node.shutdown()
    finally:
        loop.close()
        hub.send_signal(signal.SIGTERM)
        hub.wait(10)


def test_an_operator_reset_sends_nmt_start_at_once(hub):
    """After a safe stop, a reset returns to waiting: NMT START goes out in that very tick
    (a valve that vented itself takes no set-point until started again, and waiting for
    the nodes' heartbeats can end before the next 0.5 s period), not at the next
    multiple of the period."""
    node = GaitsyncBus(channel=str(hub))
    proto = Protocol()
    loop = _loop(hub)
    try:
        lib.gs_loop_run_ticks(loop.ptr, 3)                    # waiting: NMT START at tick 0
        loop.command(lib.GS_CMD_STOP)
        _run_reading(loop, node, proto, 134)                  # safe stop, off the period
        loop.command(lib.GS_CMD_RESET)
        lib.gs_loop_run_ticks(loop.ptr, 2)                    # ticks 137, 138: waiting
        names = [n for n, _ in _drain(node, proto)]
        assert "NMT" in names, names
    finally:
        loop.close()
        node.shutdown()


def test_a_start_whose_wait_ends_at_once_still_starts_the_nodes(hub):
    """Every node's heartbeat already queued when the loop's first tick runs (a daemon
    restarted while the orthosis stayed on): waiting ends in tick 0, and NMT START must
    still go out in it, or valves that vented themselves meanwhile stay vented while the
    new daemon assists (the HIL guest's systemctl restart)."""
    node = GaitsyncBus(channel=str(hub))
    proto = Protocol()
    loop = _loop(hub)
    try:
        for role in ("enc_l", "enc_r", "load_l", "load_r", "valve_l", "valve_r", "insole"):
            node.send(proto.heartbeat(role, "OPERATIONAL"))
        time.sleep(0.1)
        lib.gs_loop_run_ticks(loop.ptr, 1)
        assert loop.status().state != lib.GS_SUP_WAITING, "the wait did not end at tick 0"
        names = [n for n, _ in _drain(node, proto)]
        assert "NMT" in names, names
        got = _run_reading(loop, node, proto, 1000)          # learning: no more NMT
        assert "NMT" not in [n for n, _ in got]
    finally:
        loop.close()
        node.shutdown()
