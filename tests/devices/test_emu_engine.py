"""The C node engine (devices/engine.py, csrc/gs_emu*.c) against the Python reference
(devices/emulator.py): one seed, the same controller traffic, the same frames byte for
byte and the same truth log (the /truth/tick bytes; the fault and node events)."""
from __future__ import annotations

import dataclasses
import math
import random
import struct

import pytest
from gaitsync.devices import frames as fr
from gaitsync.devices.config import validate_config
from gaitsync.devices.emulator import Emulator
from gaitsync.devices.engine import C_FAULT_TYPES, NodeEngine
from gaitsync.devices.faults import FAULT_TYPES, list_scenarios, load_scenario
from gaitsync.devices.layout import bench_layout
from mcap.reader import make_reader

# -- the pieces that must be bit-exact -----------------------------------------------------


def test_json_numbers_are_pythons_repr():
    from gaitsync._ffi import ffi, lib
    buf = ffi.new("char[32]")
    rng = random.Random(7)
    vals = [0.0, -0.0, 1.0, -2.0, 0.5, 5000.0, 1e16, 1e15, 1e-5, 1e-4, 0.1, 1 / 3, 2.0 ** -30,
            1e300, 5e-324, 2.0 ** 53, 123456789012345678.0, math.pi, -2.5e-7, 9.999999999999999e22,
            1.7976931348623157e308]
    vals += [rng.uniform(-1, 1) * 10 ** rng.uniform(-8, 8) for _ in range(40000)]
    vals += [struct.unpack("<d", struct.pack("<Q", rng.getrandbits(64)))[0] for _ in range(20000)]
    vals += [round(rng.uniform(-1000, 1000), rng.randint(0, 6)) for _ in range(10000)]
    for v in vals:
        n = lib.gs_emu_json_double(buf, v)
        assert ffi.string(buf, n).decode() == (repr(v) if math.isfinite(v) else "null"), v
    for v in (math.nan, math.inf, -math.inf):
        n = lib.gs_emu_json_double(buf, v)
        assert ffi.string(buf, n) == b"null"


@pytest.mark.parametrize("seed", [0, 1, 0x5EED ^ 3, 2 ** 63 - 1])
def test_random_numbers_are_pythons(seed):
    from gaitsync._ffi import ffi, lib
    words = []
    s = abs(seed)
    while True:
        words.append(s & 0xFFFFFFFF)
        s >>= 32
        if not s:
            break
    r = ffi.new("gs_emu_rng_t *")
    lib.gs_emu_rng_seed(r, words, len(words))
    py = random.Random(seed)
    for i in range(3000):
        k = i % 3
        if k == 0:
            assert lib.gs_emu_rng_random(r) == py.random()
        elif k == 1:
            assert lib.gs_emu_rng_gauss(r, 0.5, 2.0) == py.gauss(0.5, 2.0)
        else:
            assert lib.gs_emu_rng_bits64(r) == py.getrandbits(64)


def test_fault_numbers_follow_fault_types():
    from gaitsync._ffi import lib
    assert C_FAULT_TYPES == tuple(FAULT_TYPES)
    assert lib.GS_EMU_N_FAULT_TYPES == len(FAULT_TYPES)
    for i, name in enumerate(FAULT_TYPES):
        assert getattr(lib, f"GS_EMU_F_{name.upper()}") == i


# -- replay: old and new path ------------------------------------------------------------------


class Drive:
    """A controller in lock step with one emulator (either path), fake wall clock."""

    def __init__(self, cls, tmp_path, scenario=None, seed=3, doc=None):
        self.now = 0.0
        self.frames: list[tuple[int, int, bytes]] = []   # (tick, can_id | ERR flag, data)
        self.k = 0
        self.path = tmp_path / f"{cls.__name__}.mcap"
        self.emu = cls(validate_config(doc or {}), self, scenario=scenario, seed=seed,
                       truth=str(self.path), clock=lambda: self.now)
        self.emu.flush()

    def send(self, m):     # the emulator's bus
        self.frames.append((self.k, m.arbitration_id | (0x20000000 if m.is_error_frame else 0),
                            bytes(m.data)))

    def rx(self, can_id, data):
        self.emu.handle(can_id, bytes(data), self.now)
        self.emu.flush()

    def run(self, ticks, *, valves=True, lost=(), script=None):
        counter = 0
        for _ in range(ticks):
            self.k += 1
            self.now += 0.001
            counter = counter % 240 + 1
            if script:
                script(self, self.k)
            if self.k not in lost:
                self.rx(fr.SYNC_ID, bytes((counter,)))
            self.emu.housekeeping(self.now)
            self.emu.flush()
            if valves:
                mv = int(5000 + 3000 * math.sin(self.k * 0.004))
                for vid in (0x231, 0x232):
                    self.rx(vid, fr.pack_valve(mv, 2, self.k & 0xF))
                if self.k % 100 == 1:
                    self.rx(0x701, bytes((5,)))

    def close(self):
        self.emu.close()
        out: dict[str, list] = {}
        with open(self.path, "rb") as f:
            for schema, channel, msg in make_reader(f).iter_messages(log_time_order=False):
                out.setdefault(channel.topic, [schema.data]).append(msg.data)
        return out


def compare(a: Drive, b: Drive):
    ta, tb = a.close(), b.close()
    assert len(a.frames) == len(b.frames)
    for fa, fb in zip(a.frames, b.frames):
        assert fa == fb
    assert ta.keys() == tb.keys()
    for topic in ta:
        assert ta[topic] == tb[topic], topic      # JSON schema, then each message's bytes


def _compressed(name: str):
    """The scenario with its faults moved to start at 0.2 s (kept in order and
    overlap) and cut to 0.4 s: every fault type on and off within a short run."""
    sc = load_scenario(name)
    first = min((f.start_s for f in sc.faults), default=0.0)
    faults = [dataclasses.replace(f, start_s=0.2 + (f.start_s - first) / 20,
                                  end_s=0.2 + (f.start_s - first) / 20 +
                                  min(0.4, f.end_s - f.start_s)) for f in sc.faults]
    return dataclasses.replace(sc, faults=faults)


@pytest.mark.parametrize("name", list_scenarios())
def test_every_scenario_same_frames_and_truth(name, tmp_path):
    """Every scenario file (all fault types between them), faults compressed in time."""
    runs = []
    for cls in (Emulator, NodeEngine):
        d = Drive(cls, tmp_path, scenario=_compressed(name))
        d.rx(fr.NMT_ID, bytes((fr.NMT_START, 0)))
        d.run(700)
        d.run(80, valves=False)          # no set-points: the valves' watchdogs vent
        runs.append(d)
    compare(*runs)


def test_protocol_paths_same_frames_and_truth(tmp_path):
    """NMT stop / pre-op / reset of single nodes, lost SYNCs (the counter jumps), a
    bad-length and a repeated RPDO, the controller heartbeat lost and a re-enable, live
    faults and clear, over a walk with the stride variability on (seed 11)."""

    def script(d, k):
        if k == 120:
            d.rx(fr.NMT_ID, bytes((fr.NMT_STOP, 0x11)))
        elif k == 180:
            d.rx(fr.NMT_ID, bytes((fr.NMT_START, 0x11)))
        elif k == 200:
            d.rx(fr.NMT_ID, bytes((fr.NMT_PREOP, 0x22)))
        elif k == 230:
            d.rx(fr.NMT_ID, bytes((fr.NMT_RESET_NODE, 0x22)))
        elif k == 260:
            d.rx(fr.NMT_ID, bytes((fr.NMT_START, 0)))
        elif k == 300:
            d.rx(0x231, b"\x10\x00")                         # bad length: EMCY 0x8210
        elif k == 320:
            assert d.emu.command("fault enc_r spike duration_s=0.3 rate_hz=200").startswith("ok")
            assert d.emu.command("fault load_l offset value=-12").startswith("ok")
            assert d.emu.command("fault insole noise_burst").startswith("ok")
            assert d.emu.command("fault valve_r babbling per_tick=2").startswith("ok")
        elif k == 500:
            assert d.emu.command("clear load_l") == "ok cleared load_l"
            assert d.emu.command("fault wearer wearer_stop duration_s=0.5").startswith("ok")
            assert d.emu.command("fault enc_q stuck").startswith("error")
        elif k == 1100:
            d.rx(fr.NMT_ID, bytes((fr.NMT_RESET_COMM, 0)))
        elif k == 1150:
            d.rx(fr.NMT_ID, bytes((fr.NMT_START, 0)))
    runs = []
    for cls in (Emulator, NodeEngine):
        d = Drive(cls, tmp_path, seed=11, doc={"emulator": {"wearer": {"profile": "stop_and_go"}}})
        d.run(100, valves=False)                              # PRE-OPERATIONAL: no TPDO
        d.rx(fr.NMT_ID, bytes((fr.NMT_START, 0)))
        d.run(700, lost={350, 351, 352, 600}, script=script)
        d.run(400, valves=False, script=script)               # heartbeat lost after 0.35 s
        d.run(300, script=script)
        runs.append(d)
        assert d.emu.stats["sync_gaps"] == 2 and d.emu.stats["bad_commands"] == 1
    compare(*runs)


def test_free_run_ticks_same_frames(tmp_path):
    runs = []
    for cls in (Emulator, NodeEngine):
        d = Drive(cls, tmp_path, scenario=_compressed("combined"))
        d.emu.free_run = True
        if isinstance(d.emu, NodeEngine):
            d.emu.c.free_run = 1
        for _ in range(1500):
            d.k += 1
            d.now += 0.001
            d.emu.tick(0)
            d.rx(fr.SYNC_ID, b"\x01")                         # foreign SYNC: ignored
            d.emu.housekeeping(d.now)
            d.emu.flush()
        runs.append(d)
        assert d.emu.stats["foreign_sync"] == 1500
    compare(*runs)


def test_bench_layout_nodes_answer(tmp_path):
    """32 nodes: every sensor answers each SYNC (insoles every 10th) and every valve's
    muscle follows its RPDO."""
    lay = bench_layout(32)
    assert len(lay.nodes) == 32 and len(lay.muscles) == 12   # flexor + extensor x 6 joints
    emu = NodeEngine(None, None, layout=lay, clock=lambda: 0.0)
    sent: list[tuple[int, bytes]] = []
    every, insole = lay.sensor_tpdos()
    emu.handle(fr.NMT_ID, bytes((fr.NMT_START, 0)), 0.0)
    for k in range(1, 41):
        emu.handle(fr.SYNC_ID, bytes((k,)), k * 1e-3)
        for rpdo in lay.valve_rpdos():
            emu.handle(rpdo, fr.pack_valve(8000, 2, k & 0xF), k * 1e-3)
        got = {can_id for can_id, _ in emu.outbox()}
        sent += emu.outbox()
        emu.c.n_out = 0
        assert every <= got
        assert (insole <= got) == (k % 10 == 0)
    assert all(emu.c.muscle[i].p_kpa > 0 for i in range(len(lay.muscles)))
