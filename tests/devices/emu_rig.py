"""A lock-step test rig: a python-can 'controller' and an Emulator on one virtual bus.

The test drives the emulator directly (handle / housekeeping / flush) with a clock
it controls, so timing checks are exact and nothing runs in a background thread.
"""
from __future__ import annotations

import itertools

import can
from gaitsync.devices import frames as fr
from gaitsync.devices.config import validate_config
from gaitsync.devices.emulator import Emulator

_chan = itertools.count()


class Rig:
    def __init__(self, doc: dict | None = None, *, scenario=None, seed: int = 1,
                 truth=None, start: bool = True):
        ch = f"rig{next(_chan)}"
        self.ctl = can.Bus(interface="virtual", channel=ch, receive_own_messages=False)
        self.ebus = can.Bus(interface="virtual", channel=ch, receive_own_messages=False)
        self.now = 0.0
        self.cfg = validate_config(doc or {})
        self.emu = Emulator(self.cfg, self.ebus, scenario=scenario, seed=seed,
                            truth=truth, clock=lambda: self.now)
        self.emu.flush()
        self.counter = 0
        self.valve_counter = 0
        self.boot_frames = self.collect()
        if start:
            self.nmt(fr.NMT_START, 0)

    def send(self, can_id: int, data: bytes) -> None:
        self.emu.handle(can_id, bytes(data), self.now)
        self.emu.flush()

    def nmt(self, cmd: int, node: int = 0) -> list[can.Message]:
        self.send(fr.NMT_ID, bytes((cmd, node)))
        return self.collect()

    def sync(self, dt: float | None = None) -> list[can.Message]:
        """One SYNC (time advances by tick_s), then housekeeping; the frames it caused."""
        self.now += self.emu.tick_s if dt is None else dt
        self.counter = self.counter % 240 + 1
        self.send(fr.SYNC_ID, bytes((self.counter,)))
        self.emu.housekeeping(self.now)
        self.emu.flush()
        return self.collect()

    def valves(self, mv_l: int, mv_r: int, mode: int = 2) -> None:
        self.valve_counter = (self.valve_counter + 1) & 0xF
        ids = self.cfg["nodes"]
        for node, mv in (("valve_l", mv_l), ("valve_r", mv_r)):
            self.send(fr.rpdo_id(ids[node]), fr.pack_valve(mv, mode, self.valve_counter))

    def controller_hb(self) -> None:
        self.send(fr.hb_id(self.cfg["nodes"]["controller"]), bytes((5,)))

    def idle(self, seconds: float) -> list[can.Message]:
        """Wall time passes without SYNC (housekeeping every ms)."""
        out = []
        for _ in range(int(round(seconds / 0.001))):
            self.now += 0.001
            self.emu.housekeeping(self.now)
            self.emu.flush()
            out += self.collect()
        return out

    def collect(self) -> list[can.Message]:
        out = []
        while True:
            m = self.ctl.recv(0)
            if m is None:
                return out
            out.append(m)

    def close(self) -> None:
        self.emu.close()
        self.ctl.shutdown()
        self.ebus.shutdown()
