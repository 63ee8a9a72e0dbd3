"""The control socket alone (no daemon): malformed requests get an error reply and
reach no handler; peer credentials (a second and third uid, run as real processes)
decide who is admitted and who may operate; stop is always accepted."""
from __future__ import annotations

import json
import os
import socket

import pytest

from gaitsync.ctl import (COMMANDS, OBSERVE, OPERATE, PERMISSIONS, STOP, Access, CtlError,
                          CtlServer, parse_words, request)


@pytest.fixture
def server(tmp_path):
    calls = []
    srv = CtlServer(str(tmp_path / "ctl.sock"), 0o660, None,
                    lambda req: calls.append(req) or {"done": 1}, level_max=0.8)
    yield srv, calls
    srv.close()


def _ask(srv, payload: bytes) -> dict:
    c = socket.socket(socket.AF_UNIX, socket.SOCK_SEQPACKET)
    c.connect(srv.path)
    c.send(payload)
    srv.poll()
    srv.poll()
    reply = json.loads(c.recv(4096))
    c.close()
    return reply


def test_socket_mode(server):
    srv, _ = server
    assert os.stat(srv.path).st_mode & 0o777 == 0o660


@pytest.mark.parametrize("payload, words", [
    (b"\xff\xfe", "not a JSON object"),
    (b"[1, 2]", "JSON object"),
    (b'{"cmd": "launch"}', "unknown command"),
    (b'{"cmd": "assist", "arg": "maybe"}', "'on' or 'off'"),
    (b'{"cmd": "level", "arg": 2.0}', "outside 0..0.8"),
    (b'{"cmd": "level", "arg": "high"}', "needs a number"),
    (b'{"cmd": "stop", "arg": 1}', "no argument"),
    (b'{"cmd": "status", "extra": 1}', "unknown field"),
])
def test_malformed_requests_change_nothing(server, payload, words):
    srv, calls = server
    reply = _ask(srv, payload)
    assert reply["ok"] is False and words in reply["error"]
    assert calls == []


def test_good_requests_reach_the_handler(server):
    srv, calls = server
    assert _ask(srv, b'{"cmd": "level", "arg": 0.5}') == {"ok": True, "done": 1}
    assert _ask(srv, b'{"cmd": "stop"}')["ok"]
    assert [c["cmd"] for c in calls] == ["level", "stop"]


def test_parse_words():
    assert parse_words(["assist", "on"]) == {"cmd": "assist", "arg": "on"}
    assert parse_words(["level", "0.4"]) == {"cmd": "level", "arg": 0.4}
    for bad in ([], ["level"], ["assist"], ["stop", "now"], ["fly"], ["level", "x"]):
        with pytest.raises(CtlError):
            parse_words(bad)


def test_request_to_nobody_raises(tmp_path):
    with pytest.raises(FileNotFoundError):
        request(str(tmp_path / "none.sock"), {"cmd": "status"})


def test_every_command_declares_one_permission():
    """One table: each command's permission, and exactly the commands that move the
    orthosis or change what it does need ``operate``."""
    assert all(c.permission in PERMISSIONS for c in COMMANDS.values())
    assert {n for n, c in COMMANDS.items() if c.permission == OPERATE} == \
        {"assist", "level", "reset", "tare", "zero", "set"}
    assert COMMANDS["stop"].permission == STOP and COMMANDS["status"].permission == OBSERVE


# -- real peers of other uids --------------------------------------------------------------
from tests.uid_peer import (OPERATOR, OPERATOR_GID, STRANGER, VIEWER,  # noqa: E402
                            VIEWER_GID, as_uid, seqpacket_requests)


@pytest.fixture
def shared_server(tmp_path):
    from tests.envskip import root_or_skip
    root_or_skip("a peer of another uid needs setuid")
    import tempfile
    d = tempfile.mkdtemp(prefix="gsctl-")
    os.chmod(d, 0o755)
    calls = []
    access = Access(os.getuid(), group_gid=VIEWER_GID, operator_gid=OPERATOR_GID,
                    group_name="viewers", operator_name="operators")
    srv = CtlServer(os.path.join(d, "ctl.sock"), 0o660, access,
                    lambda req: calls.append(req) or {"done": 1}, level_max=0.8)
    yield srv, calls
    srv.close()
    os.rmdir(d)


def _ask_as(srv, uid, groups, *reqs):
    return as_uid(uid, groups, lambda: seqpacket_requests(srv.path, [r.encode() for r in reqs]),
                  serve=srv.poll)


def test_socket_file_gets_the_group(shared_server):
    srv, _ = shared_server
    st = os.stat(srv.path)
    assert st.st_gid == VIEWER_GID and st.st_mode & 0o777 == 0o660


def test_viewer_group_may_observe_and_stop_but_not_operate(shared_server):
    srv, calls = shared_server
    status, assist, level, stop = _ask_as(
        srv, VIEWER, [VIEWER_GID], '{"cmd": "status"}', '{"cmd": "assist", "arg": "on"}',
        '{"cmd": "level", "arg": 0.5}', '{"cmd": "stop"}')
    assert status == {"ok": True, "done": 1} and stop["ok"] is True
    for r in (assist, level):
        assert r["ok"] is False and f"uid {VIEWER} is not root" in r["error"]
        assert "'operators'" in r["error"] and "moves the orthosis" in r["error"]
    assert [c["cmd"] for c in calls] == ["status", "stop"]


def test_operator_group_may_operate(shared_server):
    """A supplementary group counts (SO_PEERGROUPS), not only the primary one."""
    srv, calls = shared_server
    replies = _ask_as(srv, OPERATOR, [VIEWER_GID, OPERATOR_GID],
                      '{"cmd": "assist", "arg": "on"}', '{"cmd": "level", "arg": 0.5}',
                      '{"cmd": "reset"}')
    assert all(r["ok"] for r in replies), replies
    assert [c["cmd"] for c in calls] == ["assist", "level", "reset"]


def test_a_stranger_is_refused_by_the_file_mode_and_by_its_credentials(shared_server):
    srv, calls = shared_server
    assert _ask_as(srv, STRANGER, [], '{"cmd": "status"}') == [{"connect": "PermissionError"}]
    os.chmod(srv.path, 0o666)         # a socket file opened up by mistake: the peer check holds
    (reply,) = _ask_as(srv, STRANGER, [], '{"cmd": "stop"}')
    assert reply["ok"] is False and f"uid {STRANGER} is not root" in reply["error"]
    assert "control.group 'viewers'" in reply["error"]
    assert calls == [] and srv.refused == 1 and srv.clients == []


def test_too_many_connections_are_refused_not_fatal(server):
    srv, calls = server
    from gaitsync.ctl import MAX_CLIENTS
    idle = []
    for _ in range(MAX_CLIENTS + 5):
        c = socket.socket(socket.AF_UNIX, socket.SOCK_SEQPACKET)
        c.connect(srv.path)
        idle.append(c)
        srv.poll()                    # the daemon polls every 10 ms while they connect
    assert sum(why is None for *_, why in srv.clients) == MAX_CLIENTS and srv.refused == 5
    idle[-1].send(b'{"cmd": "status"}')
    srv.poll()
    assert "too many connections" in json.loads(idle[-1].recv(4096))["error"]
    for c in idle:
        c.close()
    srv.poll()
    assert srv.clients == []
    assert _ask(srv, b'{"cmd": "status"}')["ok"] is True


def test_places_freed_while_the_server_polls_are_free_for_who_connects_then(server):
    """A client closes its idle connections and connects again at once (CI: the fuzz
    test's 50 idle connections): when that happens between poll()'s first pass over its
    clients and its accept, the new connection must not be refused as one too many --
    the peers that hung up are seen before the count is made."""
    srv, calls = server
    from gaitsync.ctl import MAX_CLIENTS
    idle = []
    for _ in range(MAX_CLIENTS):
        c = socket.socket(socket.AF_UNIX, socket.SOCK_SEQPACKET)
        c.connect(srv.path)
        idle.append(c)
        srv.poll()
    first_pass = srv._serve_clients
    fresh = socket.socket(socket.AF_UNIX, socket.SOCK_SEQPACKET)

    def interleaved():                # the client acts right after the first pass
        first_pass()
        srv._serve_clients = first_pass
        for c in idle:
            c.close()
        fresh.connect(srv.path)
        fresh.send(b'{"cmd": "status"}')
    srv._serve_clients = interleaved
    srv.poll()
    srv.poll()
    assert json.loads(fresh.recv(4096)) == {"ok": True, "done": 1}
    fresh.close()


def test_a_handler_that_raises_is_an_error_reply_not_the_end(tmp_path):
    """A bug in a command's handler (an exception) answers that request with a one-line
    error and is counted; the server, and so the daemon, goes on."""
    def handler(req):
        if req["cmd"] == "level":
            raise KeyError("arg")
        return {"done": 1}
    srv = CtlServer(str(tmp_path / "ctl.sock"), 0o660, None, handler, level_max=0.8)
    try:
        reply = _ask(srv, b'{"cmd": "level", "arg": 0.5}')
        assert reply["ok"] is False and "internal error (KeyError" in reply["error"]
        assert srv.handler_errors == 1
        assert _ask(srv, b'{"cmd": "status"}') == {"ok": True, "done": 1}
    finally:
        srv.close()


def test_an_unset_group_is_the_daemons_own():
    """control.group = "" admits the members of the daemon's own group (the socket file's
    group: what the README's install gives the operators with `usermod -aG gaitsync`),
    for observe and stop only; a config naming a group still wins."""
    from gaitsync.ctl import Access, Peer, daemon_group
    gid, name = daemon_group("")
    assert gid == os.getgid() and name.endswith("(the daemon's group)")
    # as a daemon of another uid and gid (root's gid is 0, which a constant would match)
    from tests.envskip import root_or_skip
    root_or_skip("a process of another uid and gid needs setuid")
    assert as_uid(VIEWER, [VIEWER_GID], lambda: daemon_group("")[0]) == VIEWER_GID
    assert daemon_group(str(VIEWER_GID)) == (VIEWER_GID, str(VIEWER_GID))
    access = Access(os.getuid(), group_gid=gid, group_name=name)
    member = Peer(pid=1, uid=STRANGER, gid=65534, groups=frozenset({65534, gid}))
    other = Peer(pid=1, uid=STRANGER, gid=65534, groups=frozenset({65534}))
    assert access.may(member, "observe") and access.may(member, "stop")
    assert not access.may(member, "operate")
    assert not access.admitted(other) and name in access.refusal(other)
