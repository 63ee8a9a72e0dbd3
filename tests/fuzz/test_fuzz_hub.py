"""The hub's member input, fuzzed (hypothesis) on the real C hub (in a thread of this
process, so its counters can be read): members send any sequence of hellos (valid,
bad magic, wrong size, too many filters), frames (any id, flags, len, padding),
garbage of any length, empty and over-long datagrams (cut by the kernel). The hub
must stay up, disconnect exactly the members that sent garbage (counted), keep
routing between the well-behaved ones, and a garbage member's frames sent before
its garbage are delivered and none after it.

The libFuzzer harness csrc/fuzz/fuzz_hub_datagram.c fuzzes the same classification
(gs_hub_classify) without sockets; make fuzz runs both longer."""
from __future__ import annotations

import os
import shutil
import socket
import struct
import tempfile
import threading
import time

import pytest
from budget import fuzz_settings
from hypothesis import example, given
from hypothesis import strategies as st

from gaitsync._ffi import lib
from gaitsync.bus.plugin import pack_hello

FRAME = struct.Struct("=IB3x8s")
CAN_ERR_FLAG, CAN_ERR_MASK = 0x20000000, 0x1FFFFFFF
# GS_CAN_ERR_CLASSES (csrc/gs_can_transport.h): the error classes a member receives, as a
# gs_can SocketCAN socket subscribes to them (CAN_ERR_TX_TIMEOUT | CRTL | BUSOFF | RESTARTED)
ERR_CLASSES = 0x145


def _delivered(raw: bytes) -> bool:
    """Whether a member without filters receives this frame (gs_hub.h: vcan semantics)."""
    can_id = FRAME.unpack(raw)[0]
    return not can_id & CAN_ERR_FLAG or bool(can_id & CAN_ERR_MASK & ERR_CLASSES)
# how long the hub may take to route a frame or notice a member leave: a liveness bound,
# not a speed figure (`make fuzz` runs at nice 19 beside a 1 kHz soak on 2 CPUs, where
# the 2 s it was failed one example, whose replay passed)
LIVENESS_S = 10.0


class _Hub:
    def __init__(self, path: str):
        from gaitsync.bus.hub import Hub
        self.hub = Hub(path)
        self.path = path
        self.stop = False
        self.t = threading.Thread(target=self._run, daemon=True)
        self.t.start()

    def _run(self):
        while not self.stop:
            self.hub.run(0.05)

    def close(self):
        self.stop = True
        self.t.join(5)
        self.hub.close()


@pytest.fixture(scope="module")
def hub():
    d = tempfile.mkdtemp(prefix="gsfz", dir="/tmp")
    h = _Hub(os.path.join(d, "h.sock"))
    yield h
    h.close()
    shutil.rmtree(d, ignore_errors=True)


def _frame(can_id: int, dlc: int, data: bytes, pad: bytes = b"") -> bytes:
    raw = bytearray(FRAME.pack(can_id & 0xFFFFFFFF, dlc & 0xFF, data.ljust(8, b"\0")[:8]))
    raw[5:8] = (pad + b"\0\0\0")[:3]
    return bytes(raw)


good_frames = st.builds(_frame, st.integers(0, 2**32 - 1), st.integers(0, 8),
                        st.binary(max_size=8), st.binary(max_size=3))
hellos = st.builds(lambda n, echo: pack_hello([{"can_id": i, "can_mask": 0} for i in range(n)],
                                              echo), st.integers(0, lib.GS_MAX_CAN_FILTERS),
                   st.booleans())
garbage = st.one_of(
    st.binary(min_size=1, max_size=15),
    st.binary(min_size=17, max_size=300),                       # neither frame nor hello
    st.builds(_frame, st.integers(0, 2**32 - 1), st.integers(9, 255), st.binary(max_size=8)),
    hellos.map(lambda h: h[:-1] if len(h) > 12 else h + b"\0"),  # a size that lies
    hellos.map(lambda h: b"\xff" + h[1:]),                       # bad magic
    st.just(b"\0" * 1000))                                       # cut by the kernel (> RXBUF)
datagrams = st.lists(st.one_of(good_frames.map(lambda b: ("frame", b)),
                               hellos.map(lambda b: ("hello", b)),
                               garbage.map(lambda b: ("garbage", b))), max_size=12)


def _member(path: str) -> socket.socket:
    s = socket.socket(socket.AF_UNIX, socket.SOCK_SEQPACKET)
    s.connect(path)
    s.settimeout(2)
    return s


def _drain(s: socket.socket, until: bytes | None, timeout: float = 2.0) -> list[bytes]:
    """What s receives until the frame ``until`` (or the timeout)."""
    got, t_end = [], time.monotonic() + timeout
    while time.monotonic() < t_end:
        s.settimeout(max(0.01, t_end - time.monotonic()))
        try:
            d = s.recv(64)
        except (TimeoutError, BlockingIOError):
            break
        got.append(d)
        if d == until:
            break
    return got


@fuzz_settings(120)
@given(datagrams)
@example([("garbage", b"\0" * 1000), ("frame", _frame(0x123, 2, b"ab"))])
# an error frame of a class no member subscribes to is not delivered (found by this test:
# the oracle expected every frame)
@example([("frame", _frame(0x243766B8, 0, b"")), ("frame", _frame(0x20000004, 8, b"\0\4"))])
@example([("hello", pack_hello([], True)), ("garbage", b"\x01"), ("frame", _frame(1, 1, b"x"))])
def test_any_member_input(hub, seq):
    h = hub.hub.hub
    g0, left0 = int(h.garbage), int(h.left)
    socks: list[socket.socket] = []
    try:
        listener = _member(hub.path)
        socks.append(listener)
        listener.send(pack_hello([], False))
        assert listener.recv(64)[:4] == struct.pack("<I", lib.GS_HUB_WELCOME_MAGIC)
        fuzz = _member(hub.path)
        socks.append(fuzz)
        sent, is_garbage = [], False
        for kind, data in seq:
            try:
                fuzz.send(data)
            except OSError:
                break                         # disconnected for earlier garbage
            if kind == "garbage":
                is_garbage = True
                break
            if kind == "frame" and _delivered(data):
                sent.append(data)
        marker = _frame(0x7AB, 3, b"end")
        probe = _member(hub.path)
        socks.append(probe)
        probe.send(marker)
        got = [d for d in _drain(listener, marker, LIVENESS_S) if d != marker and len(d) == 16]
        # frames before any garbage arrive, in order; none came after it (we stopped)
        assert got == sent, (seq, got)
        if is_garbage:
            t0 = time.monotonic()
            while int(h.garbage) == g0 and time.monotonic() - t0 < LIVENESS_S:
                time.sleep(0.005)
            assert int(h.garbage) == g0 + 1
            fuzz.settimeout(LIVENESS_S)
            try:
                while fuzz.recv(64):
                    pass                      # its queue, then EOF: it was disconnected
            except (ConnectionResetError, TimeoutError):
                pass
    finally:
        # closed whatever happened: an example that failed must not leave members behind
        # for the next ones (hypothesis replays it: 12 members seen in `make fuzz`)
        for s in socks:
            s.close()
    t0 = time.monotonic()
    while (int(h.left) < left0 + len(socks) or int(h.n_members) > 0) and \
            time.monotonic() - t0 < LIVENESS_S:
        time.sleep(0.005)
    assert int(h.n_members) == 0
