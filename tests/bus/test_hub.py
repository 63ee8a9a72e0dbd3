"""The userspace hub itself: restart, permissions, flooding, garbage, wire mode."""
from __future__ import annotations

import os
import signal
import socket
import stat
import struct
import subprocess
import sys
import time

import can
import pytest
from conftest import GAITSYNC, HubProcess, Peer
from gaitsync._ffi import GsError, lib
from gaitsync.bus.cbus import CBus
from gaitsync.bus.plugin import is_welcome, pack_hello
from peer import fmt

FRAME = struct.Struct("=IB3x8s")


def raw_member(path: str) -> socket.socket:
    s = socket.socket(socket.AF_UNIX, socket.SOCK_SEQPACKET)
    s.connect(path)
    s.settimeout(2.0)
    return s


def test_hub_restart_members_see_a_clean_error_and_reconnect(sock_dir):
    path = os.path.join(sock_dir, "r.sock")
    hub = HubProcess(path)
    py = can.Bus(interface="gaitsync", channel=path)
    c = CBus(f"unix:{path}")
    rc, _, err = hub.stop(signal.SIGTERM)
    assert rc == 0 and "stopped" in err
    assert not os.path.exists(path), "the hub removes its socket file"
    with pytest.raises(can.CanOperationError, match="went away"):
        py.recv(1.0)
    with pytest.raises(GsError, match="GS_E_CLOSED"):
        c.read(1.0)
    assert c.counters["err_flags"] & lib.GS_CAN_ERR_PEER_GONE
    py.shutdown()
    c.close()
    with pytest.raises(can.CanInitializationError, match="no gaitsync hub"):
        can.Bus(interface="gaitsync", channel=path)
    # a hub killed hard leaves a stale socket file; the next one replaces it
    hub = HubProcess(path)
    hub.proc.kill()
    hub.proc.wait()
    assert os.path.exists(path)
    hub = HubProcess(path)                           # replaces the stale file
    c = CBus(f"unix:{path}", filters=[(0x321, 0x7FF)], own_echo=True)
    hub.proc.kill()
    hub.proc.wait()
    with pytest.raises(GsError, match="GS_E_CLOSED"):
        c.read(1.0)
    with pytest.raises(GsError, match="GS_E_IO"):
        c.reopen()                                   # nobody listens (stale file)
    hub = HubProcess(path)
    try:
        c.reopen()                                   # same URL, filters, echo
        with can.Bus(interface="gaitsync", channel=path) as py:
            c.write(0x321, b"\x05")
            msg = py.recv(2.0)
            assert (msg.arbitration_id, bytes(msg.data)) == (0x321, b"\x05")
            assert c.read(2.0)[:3] == (0x321, 1, b"\x05")      # own echo kept
            py.send(can.Message(arbitration_id=0x322, is_extended_id=False, data=b"\x01"))
            py.send(can.Message(arbitration_id=0x321, is_extended_id=False, data=b"\x02"))
            assert c.read(2.0)[:3] == (0x321, 1, b"\x02")      # filter kept
    finally:
        c.close()
        assert hub.stop(signal.SIGINT)[0] == 0


def test_second_hub_on_a_live_socket_is_refused(hub):
    proc = subprocess.run(check=False, args=[*GAITSYNC, "bus", "--socket", hub.path], capture_output=True,
                          text=True, timeout=20)
    assert proc.returncode == 2
    assert "another hub is running" in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1


@pytest.mark.parametrize("extra, mode", [((), 0o660), (("--mode", "0600"), 0o600)])
def test_socket_permissions_come_from_config(sock_dir, extra, mode):
    h = HubProcess(os.path.join(sock_dir, "m.sock"), *extra)
    try:
        assert stat.S_IMODE(os.stat(h.path).st_mode) == mode
    finally:
        h.stop()


def test_bad_arguments_are_one_line_errors(sock_dir):
    for args, word in ((["--mode", "999"], "octal"), (["--bitrate", "-5"], "bit rate"),
                       (["--socket", "x" * 200], "socket path")):
        argv = ["--socket", os.path.join(sock_dir, "b.sock")] + args if args[0] != "--socket" \
            else args
        proc = subprocess.run(check=False, args=[*GAITSYNC, "bus", *argv], capture_output=True, text=True,
                              timeout=20)
        assert proc.returncode == 2, proc.stderr
        assert word in proc.stderr


def test_help_documents_the_url_grammar():
    proc = subprocess.run(check=False, args=[*GAITSYNC, "bus", "--help"], capture_output=True, text=True,
                          timeout=20)
    for word in ("unix:PATH", "socketcan:IFNAME", "virtual:CHANNEL", "examples:"):
        assert word in proc.stdout


def test_flooding_member_does_not_starve_the_others(inproc_hub):
    h = inproc_hub()
    url = f"unix:{h.path}"
    # the receiver only wants the controller's ids (hub-side filter); a silent member
    # wants everything and never reads until the end
    rx = Peer("recv", "c", url, 500, "--timeout", 5, "--filter", "080:7ff")
    rx.wait_ready()
    silent = CBus(url)
    flood = Peer("flood", "c", url, 2.0)
    time.sleep(0.3)
    with CBus(url) as tx:
        t0 = time.monotonic()
        for i in range(500):
            while tx.write(0x080, bytes([i % 256])) != 0:
                time.sleep(0.0001)
            time.sleep(0.001)
        elapsed = time.monotonic() - t0
        got = rx.result()
        flood_out = flood.result()[-1]
        # the silent member now reads what the hub could queue for it; the next frame
        # it is sent comes after an overflow error frame with the drop count
        while silent.read(0.2) is not None:
            pass
        tx.write(0x081, b"\x01")
        last = silent.read(2.0)
    stats = h.stop()
    sent = int(flood_out.split("sent=")[1].split()[0])
    assert got[:-1] == [fmt(0x080, 1, bytes([i % 256])) for i in range(500)]
    # the flood lasts 2 s: a sender it starved would wait that long (500 paced writes took
    # 0.75-0.87 s beside it, measured)
    assert elapsed < 2.0
    # far more than the silent member's socket holds (a CAN_RAW socket's queue,
    # net.core.rmem_default: ~280 datagrams of ~768 B truesize), so it overflowed
    # (measured: 270-360 k in 2 s)
    assert sent > 10_000, flood_out
    assert last[0] == 0x081
    silent_stats = next(m for m in stats["per_member"] if m["serial"] == 2)
    assert silent_stats["dropped"] > 0
    assert stats["dropped"] >= silent_stats["dropped"]
    assert silent.counters["rx_error_frames"] == 1
    assert silent.counters["err_flags"] & lib.GS_CAN_ERR_CONTROLLER
    assert silent.counters["rx_dropped"] == silent_stats["dropped"]
    silent.close()


def test_a_member_that_never_reads_holds_what_a_can_raw_socket_would(inproc_hub):
    """vcan semantics for the queue too: by default the hub queues for a member what the
    kernel gives a CAN_RAW socket (net.core.rmem_default bytes of ~768 B datagrams), then
    drops for it. The bound matters beyond memory: the kernel frees a closing member's queue
    without a preemption point -- 8 MiB of it (10923 frames) took 6.3 ms on this VM and left
    the RT threads on that CPU waiting (the faultcheck's flood row: stale); `gaitsync bench
    bus` prints the close time."""
    with open("/proc/sys/net/core/rmem_default") as f:
        rmem = int(f.read())
    h = inproc_hub()
    tx, silent = CBus(f"unix:{h.path}"), CBus(f"unix:{h.path}")
    from gaitsync.bench.bus import fill_queues
    fill_queues(tx, 4 * rmem // 512)           # more than any queue of rmem bytes can hold
    held = 0
    while (got := silent.read(0)) is not None:
        held += got[0] == 0x7F0
    stats = h.stop()
    # a datagram charges its truesize (>= 512 B for a 16-byte frame) against the queue
    assert 0 < held <= rmem // 512, held
    assert next(m for m in stats["per_member"] if m["serial"] == 2)["dropped"] > 0
    tx.close()
    silent.close()


def test_garbage_disconnects_the_sender_and_is_counted(inproc_hub):
    h = inproc_hub()
    good_a, good_b = CBus(f"unix:{h.path}"), CBus(f"unix:{h.path}")
    bad_inputs = [
        b"\x01" * 7,                                        # wrong size
        FRAME.pack(0x123, 9, b"\0" * 8),                    # DLC 9
        pack_hello([], False)[:-4] + b"\0\0\0\1",           # hello claiming 1 filter
        struct.pack("=IHHI", 0xDEADBEEF, 1, 0, 0),          # wrong magic
        b"\0" * 300,                                        # too long
    ]
    for k, raw in enumerate(bad_inputs):
        s = raw_member(h.path)
        s.send(raw)
        assert s.recv(64) == b"", f"input {k} did not disconnect"
        s.close()
        good_a.write(0x200 + k, b"\x01")
        got = good_b.read(2.0)
        assert got[0] == 0x200 + k, "the others carry on"
    stats = h.stop()
    assert stats["garbage"] == len(bad_inputs)
    assert stats["members"] == 2
    good_a.close()
    good_b.close()


def test_exact_struct_can_frame_bytes_are_forwarded(inproc_hub):
    h = inproc_hub()
    a, b = raw_member(h.path), raw_member(h.path)
    # padding and data beyond len are not touched
    raw = struct.pack("=IBBBB8s", 0x80000000 | 0x1ABCDEF, 3, 0, 0, 0, b"ABCDEFGH")
    time.sleep(0.1)
    a.send(raw)
    assert b.recv(64) == raw
    # a hello later changes the member's filters
    b.send(pack_hello([{"can_id": 0x10, "can_mask": 0x7F0}], False))
    assert is_welcome(b.recv(64)), "the hub answers a hello"
    a.send(FRAME.pack(0x20, 1, b"x" + b"\0" * 7))
    a.send(FRAME.pack(0x15, 1, b"y" + b"\0" * 7))
    assert FRAME.unpack(b.recv(64))[0] == 0x15
    a.close()
    b.close()


def test_error_frames_reach_members_only_in_the_subscribed_classes(inproc_hub):
    # as CAN_RAW_ERR_FILTER = GS_CAN_ERR_CLASSES on a gs_can SocketCAN socket
    h = inproc_hub()
    a, rx = raw_member(h.path), CBus(f"unix:{h.path}")
    time.sleep(0.1)
    a.send(FRAME.pack(0x20000000 | 0x008, 8, bytes(8)))     # CAN_ERR_PROT: not subscribed
    a.send(FRAME.pack(0x20000000 | 0x040, 8, bytes(8)))     # CAN_ERR_BUSOFF
    a.send(FRAME.pack(0x123, 0, bytes(8)))
    assert rx.read(2.0)[0] == 0x123
    assert rx.counters["rx_error_frames"] == 1
    assert rx.counters["err_flags"] == lib.GS_CAN_ERR_BUSOFF
    a.close()
    rx.close()


def test_c_transport_errors():
    bus = lib  # noqa: F841  (keep the module loaded)
    # README: virtual:CHANNEL is python-can's in-process bus; the C core refuses it
    for url, code in (("tcp:1.2.3.4", "GS_E_URL"), ("unix:", "GS_E_URL"),
                      ("virtual:ch0", "GS_E_URL"), ("unix:/nonexistent/x.sock", "GS_E_IO")):
        with pytest.raises(GsError, match=code):
            CBus(url)


def test_wire_mode_arbitration_order_timing_and_load(inproc_hub):
    bitrate = 125_000
    h = inproc_hub(bitrate=bitrate)
    url = f"unix:{h.path}"
    rx = CBus(url)
    a, b = CBus(url), CBus(url)
    for _ in range(10):
        a.write(0x300, b"\xaa" * 8)
    for _ in range(10):
        b.write(0x100, b"\x55" * 8)
    got = [rx.read(2.0) for _ in range(20)]
    ids = [g[0] for g in got]
    # the low id wins every arbitration once queued: B's frames are contiguous and
    # at most the one A frame already on the wire precedes them
    first_b = ids.index(0x100)
    assert first_b <= 1 and ids[first_b:first_b + 10] == [0x100] * 10, ids
    gaps = sorted(got[i + 1][3] - got[i][3] for i in range(19))
    frame_ns = 135 * 1e9 / bitrate                     # 8 data bytes, worst-case stuffing
    assert gaps[9] == pytest.approx(frame_ns, rel=0.4)   # median; timer wake-ups jitter
    stats = h.stop()
    assert stats["wire_frames"] == 20 and stats["wire_bits"] == 20 * 135
    assert stats["wire_busy_ns"] == pytest.approx(20 * frame_ns, abs=20)   # 1 ns rounding/frame
    for bus in (rx, a, b):
        bus.close()


def test_wire_mode_overload_drops_and_is_counted(inproc_hub):
    h = inproc_hub(bitrate=125_000)
    with CBus(f"unix:{h.path}") as tx:
        for i in range(500):
            tx.write(0x100, b"\0" * 8)
        time.sleep(0.2)
    stats = h.stop()
    assert stats["wire_dropped"] > 0
    # every frame sent, dropped or still in the sender's wire queue (GS_HUB_QUEUE = 64) at stop
    assert stats["wire_frames"] + stats["wire_dropped"] + 64 >= 500


def _wire_hub_report(path: str, seconds: float, period_s: float) -> str:
    """Run `gaitsync bus` in wire mode at 125 kbit/s, send one 8-byte frame (1.08 ms
    on that wire) every period_s for `seconds`, return its report lines."""
    h = HubProcess(path, "--bitrate", "125000", "--report", "0.4")
    try:
        with CBus(f"unix:{h.path}") as tx:
            end = time.monotonic() + seconds
            while time.monotonic() < end:
                tx.write(0x100, b"\0" * 8)
                time.sleep(period_s)
    finally:
        rc, out, _ = h.stop()
    assert rc == 0
    return out


def test_cli_reports_bus_load(sock_dir):
    out = _wire_hub_report(os.path.join(sock_dir, "w.sock"), 1.6, 0.002)
    loads = [float(line.split("load ")[1].split(" %")[0]) for line in out.splitlines()
             if "load" in line]
    # one 1.08 ms frame per ~2.1 ms (a 2 ms sleep + the write): 51 %; a loaded machine
    # stretches the sleep (to 4 ms: 27 %), so 25 points either side
    assert loads and max(loads) == pytest.approx(100 * 1.08 / 2.1, abs=25)


def test_cli_flags_overload(sock_dir):
    out = _wire_hub_report(os.path.join(sock_dir, "o.sock"), 1.0, 0.0002)
    assert "OVER 60 %" in out
    assert "queue drops 0)" not in out.splitlines()[-1]


def test_frame_bits_match_the_budget_formula():
    from gaitsync._ffi import ffi
    f = ffi.new("struct can_frame *")
    for n, bits in ((0, 55), (1, 65), (2, 75), (3, 85), (6, 115), (8, 135)):
        f.can_id, f.len = 0x100, n
        assert lib.gs_hub_frame_bits(f) == bits
    f.can_id, f.len = 0x80000000 | 0x100, 8
    assert lib.gs_hub_frame_bits(f) == 67 + 64 + (54 + 64 - 1) // 4
    f.can_id, f.len = 0x40000000 | 0x100, 8                 # remote: no data field
    assert lib.gs_hub_frame_bits(f) == 55


def test_plugin_constants_match_the_c_header():
    from gaitsync.bus import plugin
    assert plugin.HELLO_MAGIC == lib.GS_HUB_HELLO_MAGIC
    assert plugin.HELLO_VERSION == lib.GS_HUB_HELLO_VERSION
    assert plugin.HELLO_OWN_ECHO == lib.GS_HUB_HELLO_OWN_ECHO
    assert plugin.MAX_FILTERS == lib.GS_MAX_CAN_FILTERS
    assert plugin.WELCOME_MAGIC == lib.GS_HUB_WELCOME_MAGIC
    assert plugin.REFUSAL_MAGIC == lib.GS_HUB_REFUSAL_MAGIC
    assert len(pack_hello([], False)) == lib.GS_HUB_HELLO_HEAD


if __name__ == "__main__":
    sys.exit(pytest.main([__file__]))


def test_receive_stamps_are_when_the_hub_queued_the_frame(inproc_hub):
    h = inproc_hub()
    url = f"unix:{h.path}"
    with CBus(url) as tx, CBus(url) as rx, can.Bus(interface="gaitsync", channel=h.path) as py:
        t0, w0 = lib.gs_can_now_ns(), time.time()
        tx.write(0x55, b"\x01")
        time.sleep(0.05)                       # the frames wait in the queues
        t1, w1 = lib.gs_can_now_ns(), time.time()
        got = rx.read(1.0)
        msg = py.recv(1.0)
    assert t0 <= got[3] <= t1, "stamp is the queueing time, not the (later) read"
    assert w0 - 0.002 <= msg.timestamp <= w1


def test_default_tick_traffic_on_the_wire_is_the_budget(inproc_hub):
    """The protocol's cyclic traffic through the hub in wire mode occupies exactly the
    bits per tick that gaitsync.bus.budget computes (same worst-case length)."""
    from gaitsync.bus.budget import compute
    from gaitsync.bus.protocol import Protocol
    proto = Protocol()
    h = inproc_hub(bitrate=1_000_000)
    ticks = 200
    with can.Bus(interface="gaitsync", channel=h.path) as bus:
        for k in range(ticks):
            frames = [proto.sync(k % 240 + 1), proto.enc_tpdo("l", 1.0), proto.enc_tpdo("r", 2.0),
                      proto.load_tpdo("l", 3.0), proto.load_tpdo("r", 4.0),
                      proto.valve_rpdo("l", 5000, "HOLD", k), proto.valve_rpdo("r", 5000, "HOLD", k)]
            if k % 10 == 0:
                frames.append(proto.insole_tpdo(1, 2, 3, 4, True, True))
            if k % 100 == 0:
                frames += [proto.heartbeat(r, 5) for r in (
                    "controller", "enc_l", "enc_r", "load_l", "load_r", "valve_l", "valve_r",
                    "insole")]
            for f in frames:
                bus.send(f)
            time.sleep(0.001)
        time.sleep(0.2)
    stats = h.stop()
    assert stats["wire_dropped"] == 0
    assert stats["wire_bits"] / ticks == pytest.approx(compute().bits_per_tick, abs=1e-9)


def test_a_path_that_is_not_a_socket_is_refused(sock_dir):
    path = os.path.join(sock_dir, "file")
    open(path, "w").close()
    proc = subprocess.run(check=False, args=[*GAITSYNC, "bus", "--socket", path], capture_output=True, text=True,
                          timeout=20)
    assert proc.returncode == 2 and "not a socket" in proc.stderr
    assert os.path.isfile(path), "nothing is lost"


def test_a_full_hub_refuses_the_next_member_cleanly(inproc_hub):
    h = inproc_hub()
    members = [CBus(f"unix:{h.path}") for _ in range(lib.GS_MAX_HUB_MEMBERS)]
    try:
        with pytest.raises(GsError, match="GS_E_IO"):
            CBus(f"unix:{h.path}")
        with pytest.raises(can.CanInitializationError, match="refused the connection"):
            can.Bus(interface="gaitsync", channel=h.path)
        members[0].write(0x42, b"\x01")
        assert members[-1].read(2.0)[0] == 0x42
    finally:
        for m in members:
            m.close()
    stats = h.stop()
    assert stats["rejected"] == 2


def test_python_member_learns_its_drops(inproc_hub):
    h = inproc_hub(sndbuf=4096)                  # a tiny queue: drops come quickly
    with can.Bus(interface="gaitsync", channel=h.path) as slow, CBus(f"unix:{h.path}") as tx:
        for i in range(300):
            tx.write(0x100, bytes([i % 256]))
        time.sleep(0.2)
        while slow.recv(0.1) is not None:
            pass
        tx.write(0x101, b"\x01")                  # comes after the overflow notice
        got = [slow.recv(1.0), slow.recv(1.0)]
        stats = h.stop()
    dropped = next(m for m in stats["per_member"] if m["serial"] == 1)["dropped"]
    assert dropped > 0
    assert got[0].is_error_frame and got[1].arbitration_id == 0x101
    assert slow.rx_dropped == dropped


# -- who may join: peer credentials of real other uids -----------------------------------
def _join_as(h, uid, groups, send_first=None):
    """A member of ``uid`` joins ``h`` (C transport, then the python-can plugin) and
    sends one frame; what each said."""
    from tests.uid_peer import as_uid

    def member():
        out = {}
        try:
            c = CBus(f"unix:{h.path}")
            c.write(0x123, b"\x07")
            c.close()
            out["c"] = "joined"
        except GsError as exc:
            out["c"] = str(exc)
        try:
            b = can.Bus(interface="gaitsync", channel=h.path)
            b.shutdown()
            out["py"] = "joined"
        except can.CanInitializationError as exc:
            out["py"] = str(exc)
        if send_first is not None:                  # a frame before any hello
            s = socket.socket(socket.AF_UNIX, socket.SOCK_SEQPACKET)
            try:
                s.connect(h.path)
                s.settimeout(2)
                s.send(send_first)
                out["raw"] = s.recv(64).hex()
            except OSError as exc:
                out["raw"] = exc.__class__.__name__
        return out
    return as_uid(uid, groups, member)


@pytest.fixture
def group_hub(inproc_hub):
    from tests.envskip import root_or_skip
    from tests.uid_peer import VIEWER_GID
    root_or_skip("a member of another uid needs setuid")
    h = inproc_hub(group_gid=VIEWER_GID)
    os.chmod(os.path.dirname(h.path), 0o755)
    listener = CBus(f"unix:{h.path}")
    yield h, listener
    listener.close()


def test_group_socket_file(group_hub):
    from tests.uid_peer import VIEWER_GID
    h, _ = group_hub
    st = os.stat(h.path)
    assert st.st_gid == VIEWER_GID and stat.S_IMODE(st.st_mode) == 0o660


def test_a_member_of_the_group_joins(group_hub):
    """A supplementary group counts (SO_PEERGROUPS)."""
    from tests.uid_peer import OPERATOR, VIEWER_GID
    h, listener = group_hub
    assert _join_as(h, OPERATOR, [OPERATOR + 100, VIEWER_GID]) == {"c": "joined", "py": "joined"}
    assert listener.read(2.0)[0::2] == (0x123, b"\x07")
    assert h.stop()["refused"] == 0


def test_a_stranger_is_refused_by_mode_then_by_credentials(group_hub):
    from tests.uid_peer import STRANGER
    h, listener = group_hub
    out = _join_as(h, STRANGER, [])
    assert "Permission denied" in out["c"] and "Permission denied" in out["py"]
    os.chmod(h.path, 0o666)                 # opened up by mistake: the peer check holds
    frame = FRAME.pack(0x321, 1, b"\x01" + bytes(7))
    out = _join_as(h, STRANGER, [], send_first=frame)
    assert "GS_E_IO" in out["c"] and "Permission denied" in out["c"]     # errno EACCES
    assert f"refused uid {STRANGER}" in out["py"]
    raw = bytes.fromhex(out["raw"])         # the refusal (gs_hub_refusal_t) names the uid
    magic, _v, reason, uid = struct.unpack("=IHHI", raw)
    assert (magic, reason, uid) == (lib.GS_HUB_REFUSAL_MAGIC, lib.GS_HUB_REFUSED_CREDENTIALS,
                                    STRANGER)
    assert listener.read(0.3) is None       # its frames reached nobody
    assert h.stop()["refused"] == 3


def test_members_that_rejoin_carry_on_across_a_hub_restart(sock_dir):
    """rejoin (the emulated nodes): recv gives nothing and sends are lost (counted)
    while the hub is gone, then the member is on the new hub at the same path."""
    path = os.path.join(sock_dir, "j.sock")
    hub = HubProcess(path)
    node = can.Bus(interface="gaitsync", channel=path, rejoin=True)
    try:
        hub.proc.kill()
        hub.proc.wait()
        assert node.recv(0.3) is None
        node.send(can.Message(arbitration_id=0x181, is_extended_id=False, data=b"\x01"))
        assert node.tx_lost == 1 and node.rejoined == 0
        hub = HubProcess(path)
        with can.Bus(interface="gaitsync", channel=path) as other:
            t0 = time.monotonic()
            while node.rejoined == 0 and time.monotonic() - t0 < 3:
                node.recv(0.05)
            assert node.rejoined == 1
            node.send(can.Message(arbitration_id=0x182, is_extended_id=False, data=b"\x02"))
            msg = other.recv(2.0)
            assert (msg.arbitration_id, bytes(msg.data)) == (0x182, b"\x02")
    finally:
        node.shutdown()
        hub.stop()


def test_c_rejoin_never_waits_then_joins_the_new_hub(sock_dir):
    """gs_can_rejoin (the RT loop's slow path): GS_E_IO at once while no hub listens;
    with one, joining until the welcome, then frames."""
    from conftest import InprocHub
    path = os.path.join(sock_dir, "rj.sock")
    h = InprocHub(path)
    c = CBus(f"unix:{path}")
    other = CBus(f"unix:{path}")
    try:
        h.close()
        with pytest.raises(GsError, match="GS_E_CLOSED"):
            c.read(0.5)
        t0 = time.monotonic()
        assert lib.gs_can_rejoin(c.bus) == lib.GS_E_IO           # nobody listens
        assert time.monotonic() - t0 < 0.05
        h = InprocHub(path)                                      # a new hub, same path
        assert lib.gs_can_rejoin(c.bus) == lib.GS_OK
        assert c.bus.joining == 1
        other.close()
        other = CBus(f"unix:{h.path}")
        t0 = time.monotonic()
        got = None
        while got is None and time.monotonic() - t0 < 2:
            other.write(0x321, b"\x09")
            got = c.read(0.05)
        assert got[0::2] == (0x321, b"\x09") and c.bus.joining == 0
    finally:
        c.close()
        other.close()
        h.close()
