"""Property test of the hub's input handling: any datagram a member sends is either
a frame (routed), a hello (answered) or garbage (the member is disconnected and
counted); the hub never stops serving the others."""
from __future__ import annotations

import socket
import struct

import pytest
from gaitsync.bus.cbus import CBus
from gaitsync.bus.plugin import HELLO_MAGIC, is_welcome
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

HEAD = struct.Struct("=IHHI")


def kind_of(raw: bytes) -> str:
    if len(raw) == 16:
        return "frame" if raw[4] <= 8 else "garbage"
    if len(raw) >= 12:
        magic, version, flags, n = HEAD.unpack(raw[:12])
        if (magic == HELLO_MAGIC and version == 1 and not flags & ~1 and n <= 32
                and len(raw) == 12 + 8 * n):
            return "hello"
    return "garbage"


datagrams = st.one_of(
    st.binary(min_size=1, max_size=300),
    st.binary(min_size=16, max_size=16),                               # frame-sized
    st.builds(lambda can_id, n, rest: struct.pack("=IB", can_id, n) + rest,  # frames
              st.integers(0, 2**32 - 1), st.integers(0, 8), st.binary(min_size=11, max_size=11)),
    st.builds(lambda n, flags, version, tail: HEAD.pack(HELLO_MAGIC, version, flags, n) + tail,
              st.integers(0, 40), st.sampled_from([0, 1, 2]), st.sampled_from([1, 1, 2]),
              st.binary(max_size=330)),
    st.builds(lambda n, flags: HEAD.pack(HELLO_MAGIC, 1, flags, n) + bytes(8 * n),
              st.integers(0, 32), st.sampled_from([0, 1])),            # valid hellos
)


@pytest.fixture(scope="module")
def hub_and_watcher(tmp_path_factory):
    import tempfile

    from conftest import InprocHub
    d = tempfile.mkdtemp(prefix="gsprop", dir="/tmp")
    h = InprocHub(f"{d}/p.sock")
    watcher = CBus(f"unix:{h.path}")
    yield h, watcher
    watcher.close()
    h.close()


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(raw=datagrams)
def test_any_datagram_is_a_frame_a_hello_or_a_disconnect(hub_and_watcher, raw):
    h, watcher = hub_and_watcher
    s = socket.socket(socket.AF_UNIX, socket.SOCK_SEQPACKET)
    s.connect(h.path)
    s.settimeout(2.0)
    try:
        s.send(raw)
        kind = kind_of(raw)
        if kind == "garbage":
            assert s.recv(64) == b"", "garbage must disconnect"
        elif kind == "hello":
            assert is_welcome(s.recv(64))
        elif not struct.unpack("=I", raw[:4])[0] & 0x20000000:
            got = watcher.read(2.0)           # error frames are not returned by reads
            assert got is not None and got[0] == struct.unpack("=I", raw[:4])[0]
    finally:
        s.close()
    # the others carry on: a probe goes through
    with CBus(f"unix:{h.path}") as probe:
        probe.write(0x7AB, b"\x01")
        while True:
            got = watcher.read(2.0)
            assert got is not None
            if got[0] == 0x7AB:
                break
