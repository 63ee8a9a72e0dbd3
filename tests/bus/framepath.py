"""The frame-path tests, written once and rerun per transport (python-can's
back2back_test style): subclass ``FramePathTests``, give it a ``url`` fixture
returning a bus URL that child processes can open, and set ``impls`` to the
member implementations that work there ("py" = python-can via open_bus, "c" =
the C transport gs_can_* through cffi). tests/bus/test_framepath_unix.py runs it
over the userspace hub; the SocketCAN tests run it on vcan0.

Every test has a member in another process (tests/bus/peer.py).
"""
from __future__ import annotations

import itertools
import time

import pytest
from conftest import Peer
from peer import EFF, Member, fmt, frame

PAIRS = list(itertools.product(("py", "c"), repeat=2))


def send_paced(member: Member, frames, burst: int = 200, pause_s: float = 0.02) -> None:
    """Send in bursts so that a Python receiver keeps up (a real bus drops too)."""
    for k, f in enumerate(frames):
        member.send(*f)
        if k % burst == burst - 1:
            time.sleep(pause_s)


def matches(can_id: int, filters) -> bool:
    return not filters or any((can_id & m) == (i & m) for i, m in filters)


class FramePathTests:
    N = 1500
    impls = ("py", "c")

    @pytest.fixture
    def url(self):  # pragma: no cover - subclasses provide it
        raise NotImplementedError

    def _need(self, *impls):
        for impl in impls:
            if impl not in self.impls:
                pytest.skip(f"member implementation {impl!r} not available on this transport")

    @pytest.mark.parametrize("tx, rx", PAIRS, ids=[f"{a}-to-{b}" for a, b in PAIRS])
    def test_every_frame_arrives_in_order_with_identical_bytes(self, url, tx, rx):
        self._need(tx, rx)
        frames = [frame(i) for i in range(self.N)]
        peer = Peer("recv", rx, url, self.N, "--timeout", 5)
        peer.wait_ready()
        sender = Member(tx, url)
        try:
            send_paced(sender, frames)
        finally:
            sender.close()
        got = peer.result()
        assert got[-1] == "END"
        assert got[:-1] == [fmt(*f) for f in frames]

    @pytest.mark.parametrize("rx", ["py", "c"])
    def test_receive_filters(self, url, rx):
        self._need(rx)
        filters = [(0x100, 0x700), (EFF | 0x1000000, EFF | 0x1F000000)]
        frames = [frame(i) for i in range(self.N)]
        want = [fmt(*f) for f in frames if matches(f[0], filters)]
        assert 10 < len(want) < len(frames) / 2
        peer = Peer("recv", rx, url, len(want), "--timeout", 5,
                    *itertools.chain.from_iterable(("--filter", f"{i:x}:{m:x}")
                                                   for i, m in filters))
        peer.wait_ready()
        sender = Member("c" if "c" in self.impls else "py", url)
        try:
            send_paced(sender, frames)
            sender.send(0x100, 1, b"\x99")      # a last matching frame ends the wait
        finally:
            sender.close()
        got = peer.result()
        assert got[:-1][: len(want)] == want

    def test_own_echo_only_on_request(self, url):
        self._need("py")
        a = Member("py", url, own_echo=True)
        b = Member("py", url)
        try:
            a.send(0x123, 2, b"\x01\x02")
            assert a.recv(2.0) == (0x123, 2, b"\x01\x02")
            assert b.recv(2.0) == (0x123, 2, b"\x01\x02")
            b.send(0x124, 1, b"\x03")
            assert a.recv(2.0) == (0x124, 1, b"\x03")
            assert b.recv(0.2) is None           # no echo without asking
        finally:
            a.close()
            b.close()

    def test_members_joining_and_leaving(self, url):
        impl = "c" if "c" in self.impls else "py"
        early = Peer("recv", impl, url, 300, "--timeout", 5)
        early.wait_ready()
        leaver = Member(impl, url)
        sender = Member(impl, url)
        try:
            send_paced(sender, [frame(i) for i in range(100)])
            late = Peer("recv", impl, url, 200, "--timeout", 5)
            late.wait_ready()
            assert leaver.recv(2.0) == frame(0)
            leaver.close()                      # leaves with 99 frames unread
            send_paced(sender, [frame(i) for i in range(100, 300)])
        finally:
            sender.close()
        assert early.result()[:-1] == [fmt(*frame(i)) for i in range(300)]
        assert late.result()[:-1] == [fmt(*frame(i)) for i in range(100, 300)]
