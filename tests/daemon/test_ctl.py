"""The control socket alone (no daemon): malformed requests get an error reply and
reach no handler; peer credentials decide who may do what; stop is always accepted."""
from __future__ import annotations

import json
import os
import socket

import pytest

from gaitsync.ctl import CtlError, CtlServer, parse_words, request


@pytest.fixture
def server(tmp_path):
    calls = []
    srv = CtlServer(str(tmp_path / "ctl.sock"), 0o660, [], lambda req: calls.append(req) or {"done": 1},
                    level_max=0.8)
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


def test_other_uid_may_only_stop_or_read_status(server):
    srv, calls = server
    assert srv._peer_uid.__name__ == "_peer_uid"        # the real SO_PEERCRED read ...
    c = socket.socket(socket.AF_UNIX, socket.SOCK_SEQPACKET)
    c.connect(srv.path)
    srv.poll()
    assert srv._peer_uid(srv.clients[0]) == os.getuid()   # ... sees this process
    c.close()
    srv.poll()
    srv._peer_uid = lambda conn: 65534                     # a peer that is not allowed
    assist = _ask(srv, b'{"cmd": "assist", "arg": "on"}')
    assert assist["ok"] is False and "uid 65534 may only" in assist["error"]
    assert _ask(srv, b'{"cmd": "stop"}')["ok"] is True     # a stop is always accepted
    assert _ask(srv, b'{"cmd": "status"}')["ok"] is True
    assert [c["cmd"] for c in calls] == ["stop", "status"]


def test_parse_words():
    assert parse_words(["assist", "on"]) == {"cmd": "assist", "arg": "on"}
    assert parse_words(["level", "0.4"]) == {"cmd": "level", "arg": 0.4}
    for bad in ([], ["level"], ["assist"], ["stop", "now"], ["fly"], ["level", "x"]):
        with pytest.raises(CtlError):
            parse_words(bad)


def test_request_to_nobody_raises(tmp_path):
    with pytest.raises(FileNotFoundError):
        request(str(tmp_path / "none.sock"), {"cmd": "status"})
