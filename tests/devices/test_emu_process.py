"""`gaitsync emulate` as a real process on the userspace hub, driven from this process."""
from __future__ import annotations

import os
import signal
import statistics
import subprocess
import sys
import time

import pytest
from gaitsync.bus.url import open_bus
from gaitsync.devices import frames as fr
from gaitsync.mcaplog import read_messages

# the console script, not "python -m gaitsync.cli": run as __main__, that module's
# CliError is a different class from gaitsync.cli.CliError and escapes main()
PY = [os.path.join(os.path.dirname(sys.executable), "gaitsync")]
SENSORS = {0x191, 0x192, 0x1A1, 0x1A2}


def wait_path(path, proc, what):
    t_end = time.monotonic() + 10
    while not os.path.exists(path):
        assert proc.poll() is None, f"{what} exited: {proc.stderr.read() if proc.stderr else ''}"
        assert time.monotonic() < t_end, f"{what} did not start"
        time.sleep(0.02)


@pytest.fixture
def hub(tmp_path):
    sock = str(tmp_path / "bus.sock")
    p = subprocess.Popen(PY + ["bus", "--socket", sock], stdout=subprocess.DEVNULL,
                         stderr=subprocess.PIPE, text=True)
    wait_path(sock, p, "hub")
    yield sock
    p.terminate()
    p.wait(5)


_STARTED: list[subprocess.Popen] = []


@pytest.fixture(autouse=True)
def _no_leftover_emulators():
    """A failing test must not leave an emulator process running."""
    yield
    while _STARTED:
        p = _STARTED.pop()
        if p.poll() is None:
            p.kill()
            p.wait(5)


def start_emulator(hub, tmp_path, *extra):
    ctl = str(tmp_path / "emu.ctl")
    p = subprocess.Popen(PY + ["emulate", "--bus", f"unix:{hub}", "--control", ctl,
                               "--truth", str(tmp_path / "truth.mcap"), *extra],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    _STARTED.append(p)
    wait_path(ctl, p, "emulator")
    return p, ctl


def stop(p):
    p.send_signal(signal.SIGTERM)
    out, err = p.communicate(timeout=10)
    assert p.returncode == 0, err
    return err


def lockstep(bus, n, counter0=0, wait_s=0.05):
    """SYNC, then wait (<= wait_s) for the four sensor answers; latencies and data."""
    lat, data = [], []
    c = counter0
    for k in range(n):
        c = c % 240 + 1
        t0 = time.monotonic()
        bus.send(fr_msg(fr.SYNC_ID, bytes((c,))))
        want, got = set(SENSORS), {}
        while want and time.monotonic() - t0 < wait_s:
            m = bus.recv(wait_s)
            if m is not None and m.arbitration_id in want:
                want.discard(m.arbitration_id)
                got[m.arbitration_id] = bytes(m.data)
        assert not want, f"SYNC {k}: no answer from {sorted(map(hex, want))}"
        lat.append(time.monotonic() - t0)
        data.append(got)
    return lat, data, c


def fr_msg(cid, data):
    import can
    return can.Message(arbitration_id=cid, data=data, is_extended_id=False)


def test_answers_every_sync_and_live_fault_and_clean_exit(hub, tmp_path):
    emu, ctl = start_emulator(hub, tmp_path, "--seed", "3", "--scenario", "nominal")
    bus = open_bus(f"unix:{hub}")
    try:
        bus.send(fr_msg(fr.NMT_ID, bytes((fr.NMT_START, 0))))
        time.sleep(0.1)
        lat, data, c = lockstep(bus, 500)
        assert statistics.median(lat) < 0.001  # within the 1 ms tick
        assert len({d[0x191] for d in data}) > 100  # the encoder moves
        r = subprocess.run(PY + ["emulate", "--control", ctl, "--send",
                                 "fault enc_l stuck duration_s=10"],
                           capture_output=True, text=True, timeout=10)
        assert r.returncode == 0 and r.stdout.startswith("ok fault"), r.stdout + r.stderr
        _, data2, c = lockstep(bus, 300, c)
        assert len({d[0x191] for d in data2}) == 1  # stuck, as commanded
        assert len({d[0x192] for d in data2}) > 50
        bad = subprocess.run(PY + ["emulate", "--control", ctl, "--send", "fault enc_l melt"],
                             capture_output=True, text=True, timeout=10)
        assert bad.returncode == 1 and "unknown fault type" in bad.stdout
    finally:
        bus.shutdown()
    stop(emu)
    msgs = list(read_messages(tmp_path / "truth.mcap"))
    joints = [m for t, _, m in msgs if t == "/truth/tick"]
    assert len(joints) == 800 and joints[-1]["tick"] == 800
    faults = [m for t, _, m in msgs if t == "/truth/faults"]
    assert [(f["event"], f["node"], f["type"], f["source"]) for f in faults] == [
        ("start", "enc_l", "stuck", "live")]
    assert faults[0]["t_s"] == pytest.approx(0.5, abs=0.002)


def test_free_run_ticks_on_the_wall_clock(hub, tmp_path):
    bus = open_bus(f"unix:{hub}")
    try:
        emu, _ = start_emulator(hub, tmp_path, "--free-run")
        time.sleep(0.2)
        while bus.recv(0) is not None:
            pass
        t0 = time.monotonic()
        n = 0
        while time.monotonic() - t0 < 1.0:
            m = bus.recv(0.1)
            if m is not None and m.arbitration_id == 0x191:
                n += 1
        stop(emu)
    finally:
        bus.shutdown()
    assert 700 < n <= 1050  # ~1 kHz without any SYNC (loaded 2-core machine: >= 70 %)


def test_bad_config_is_one_clear_error(tmp_path):
    cfg = tmp_path / "bad.toml"
    cfg.write_text("[emulator.valve]\nwatchdog_s = -1\n")
    r = subprocess.run(PY + ["emulate", "--bus", "virtual:x", "--config", str(cfg)],
                       capture_output=True, text=True, timeout=20)
    assert r.returncode == 2
    assert r.stderr.strip().splitlines() == [
        "gaitsync: error: emulator.valve.watchdog_s: -1.0 is below the minimum 0.002"]
    r = subprocess.run(PY + ["emulate", "--bus", "virtual:x", "--scenario", "nope"],
                       capture_output=True, text=True, timeout=20)
    assert r.returncode == 2 and "unknown scenario 'nope'" in r.stderr
    r = subprocess.run(PY + ["emulate", "--bus", "carrier-pigeon:1"],
                       capture_output=True, text=True, timeout=20)
    assert r.returncode == 2 and "--bus carrier-pigeon:1" in r.stderr
    r = subprocess.run(PY + ["emulate", "--list-scenarios"], capture_output=True, text=True,
                       timeout=20)
    assert "enc_stuck" in r.stdout.split()


def test_valve_watchdog_vents_in_real_time(hub, tmp_path):
    """The controller stops sending RPDOs: EMCY RPDO timeout within watchdog_s (+ poll)."""
    emu, _ = start_emulator(hub, tmp_path, "--scenario", "nominal")
    bus = open_bus(f"unix:{hub}")
    try:
        bus.send(fr_msg(fr.NMT_ID, bytes((fr.NMT_START, 0))))
        for k in range(100):
            bus.send(fr_msg(fr.rpdo_id(0x31), fr.pack_valve(6000, 2, k & 0xF)))
            bus.send(fr_msg(fr.hb_id(0x01), bytes((5,))))
            time.sleep(0.001)
        t_last = time.monotonic()
        vent = None
        while time.monotonic() - t_last < 1.0:
            m = bus.recv(0.1)
            if m is not None and m.arbitration_id == fr.emcy_id(0x31):
                vent = time.monotonic()
                code = fr.unpack_emcy(bytes(m.data))[0]
                break
    finally:
        bus.shutdown()
    stop(emu)
    assert vent is not None and code == 0x8250
    # watchdog 50 ms; the emulator checks every <= 2 ms; scheduling on a loaded machine
    assert 0.045 < vent - t_last < 0.050 + 0.020
    ev = [m for t, _, m in read_messages(tmp_path / "truth.mcap") if t == "/truth/nodes"
          and m["event"] == "watchdog"]
    assert ev[0]["node"] == "valve_l" and ev[0]["cause"] == "rpdo_timeout"


def test_hub_going_away_and_back_the_nodes_carry_on_and_rejoin(tmp_path):
    """The nodes outlive their bus, as on a cable unplugged and plugged in: the hub goes
    away, the emulator keeps running (its valves' watchdogs too) and joins a new hub at
    the same path; it stops cleanly on SIGTERM with its truth log kept."""
    import can
    sock = str(tmp_path / "bus.sock")

    def hub():
        h = subprocess.Popen(PY + ["bus", "--socket", sock], stdout=subprocess.DEVNULL,
                             stderr=subprocess.DEVNULL)
        _STARTED.append(h)
        wait_path(sock, h, "hub")
        return h
    hubp = hub()
    emu, _ = start_emulator(sock, tmp_path, "--free-run")
    time.sleep(0.5)
    hubp.kill()
    hubp.wait(5)
    time.sleep(0.5)
    assert emu.poll() is None, "the emulator died with its hub"
    os.unlink(sock)
    hubp = hub()
    with can.Bus(interface="gaitsync", channel=sock) as member:
        t0 = time.monotonic()
        seen = None
        while seen is None and time.monotonic() - t0 < 5:
            m = member.recv(0.5)
            if m is not None and 0x700 < m.arbitration_id < 0x780:
                seen = m                         # a node's heartbeat on the new hub
    assert seen is not None, "the nodes did not join the new hub"
    emu.terminate()
    emu.communicate(timeout=10)
    assert emu.returncode == 0
    ticks = [m for t, _, m in read_messages(tmp_path / "truth.mcap") if t == "/truth/tick"]
    assert len(ticks) > 200


def test_bench_emulator_runs_and_reports_its_keys():
    """Smoke test of the benchmark's plumbing (figures are not asserted: not a timed test)."""
    import json
    r = subprocess.run(PY + ["bench", "emulator", "--ticks", "300", "--repeat", "1", "--json",
                             "--nodes", "7,32"], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    for k in ("cpu_us_per_tick", "cpu_percent", "latency_p50_us", "latency_p99_us",
              "stamp_latency_p50_us", "stamp_latency_p99_us", "within_tick_percent"):
        assert f"emulator.{k}" in out
    # the answer's kernel receive stamp comes after the SYNC's send and before the
    # source read it (the two clocks: realtime for both ends of the stamped figure)
    assert 0 < out["emulator.stamp_latency_p50_us"] <= out["emulator.latency_p50_us"]
    assert out["emulator.cpu_us_per_tick"] > 0 and "7,32 nodes" in out["workload"]
    assert [r["nodes"] for r in out["results"]] == [7, 32]
    assert out["results"][1]["within_tick_percent"] > 0      # 32 nodes answered at all
    assert set(out["fit"]) == {"us_per_tick_fixed", "us_per_tick_per_node", "max_residual_us"}


def test_same_answers_through_c_io_python_can_and_the_reference(hub, tmp_path):
    """One seed, the same SYNCs: the C engine with its own frame I/O (the default on a
    unix: hub), the C engine behind python-can (--io python: any BusABC) and the Python
    reference (--engine python) answer with the same bytes."""
    got = []
    for i, extra in enumerate(([], ["--io", "python"], ["--engine", "python"])):
        d = tmp_path / f"run{i}"
        d.mkdir()
        emu, _ = start_emulator(hub, d, "--seed", "5", "--scenario", "nominal", *extra)
        bus = open_bus(f"unix:{hub}")
        try:
            bus.send(fr_msg(fr.NMT_ID, bytes((fr.NMT_START, 0))))
            time.sleep(0.1)
            # bytes, not timing: wait out host stalls (up to 271 ms seen under other suites)
            _, data, _ = lockstep(bus, 300, wait_s=2.0)
        finally:
            bus.shutdown()
        err = stop(emu)
        assert ("C frame I/O" if not extra else "python-can") in err.splitlines()[0]
        got.append(data)
    assert got[0] == got[1] == got[2]
    assert len({d[0x191] for d in got[0]}) > 50
