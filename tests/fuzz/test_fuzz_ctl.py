"""The control socket of a running daemon, fuzzed (hypothesis): requests of any bytes,
any JSON, commands known and not with arguments of any type, over-long messages,
connections that send nothing. Every request gets one JSON reply: ``ok`` exactly when
the request is well formed as gaitsync.ctl's docstring says (written here again, an
oracle of its own) -- this test runs as root, which may send everything -- and otherwise a one-line ``error``; nothing but the valid requests
changes the daemon (its level target is the last valid ``level``), and it keeps
running (hub + daemon without nodes: it waits for them)."""
from __future__ import annotations

import json
import pathlib
import shutil
import signal
import socket
import subprocess
import tempfile
import time

import pytest
from budget import fuzz_settings
from hypothesis import example, given
from hypothesis import strategies as st

from gaitsync.ctl import COMMANDS, MAX_MSG
from gaitsync.demo import EXAMPLE, gaitsync_cmd
from gaitsync.reliability.walk import walk_config
from gaitsync.settings import SETTABLE

LEVEL_MAX = 1.0     # assist.level_max of the example config


@pytest.fixture(scope="module")
def daemon(tmp_path_factory):
    out = tmp_path_factory.mktemp("ctlfuzz")
    socks = pathlib.Path(tempfile.mkdtemp(prefix="gsctlfz-"))
    cfg = out / "gaitsync.toml"
    cfg.write_text(walk_config(EXAMPLE, socks, out))
    hub = subprocess.Popen(gaitsync_cmd() + ["bus", "--socket", str(socks / "bus.sock")],
                           stderr=subprocess.DEVNULL)
    t0 = time.monotonic()
    while not (socks / "bus.sock").exists() and time.monotonic() - t0 < 20:
        time.sleep(0.02)
    d = subprocess.Popen(gaitsync_cmd() + ["run", "--config", str(cfg)],
                         stderr=open(out / "daemon.log", "w"))
    while not (socks / "ctl.sock").exists() and time.monotonic() - t0 < 30:
        time.sleep(0.02)
    state = {"level": 0.5, "path": str(socks / "ctl.sock"), "proc": d}
    yield state
    d.send_signal(signal.SIGTERM)
    rc = d.wait(30)
    hub.send_signal(signal.SIGTERM)
    hub.wait(10)
    shutil.rmtree(socks, ignore_errors=True)
    assert rc == 0, (out / "daemon.log").read_text()[-2000:]


def _ask(path: str, payload: bytes) -> dict:
    s = socket.socket(socket.AF_UNIX, socket.SOCK_SEQPACKET)
    s.settimeout(5)
    try:
        s.connect(path)
        s.send(payload)
        data = s.recv(MAX_MSG)
    finally:
        s.close()
    return json.loads(data)


json_values = st.recursive(
    st.one_of(st.none(), st.booleans(), st.integers(), st.floats(), st.text(max_size=12)),
    lambda inner: st.one_of(st.lists(inner, max_size=4),
                            st.dictionaries(st.text(max_size=6), inner, max_size=4)),
    max_leaves=10)
requests = st.one_of(
    st.binary(min_size=1, max_size=64),
    json_values.map(lambda v: json.dumps(v).encode()),
    st.fixed_dictionaries({"cmd": st.sampled_from(sorted(COMMANDS) + ["launch", ""])},
                          optional={"arg": json_values, "x": json_values})
    .map(lambda d: json.dumps(d).encode()),
    st.builds(lambda a: json.dumps({"cmd": "level", "arg": a}).encode(),
              st.one_of(st.floats(-1, 2), st.integers(-2, 2), st.text(max_size=3))),
    st.builds(lambda k: json.dumps({"cmd": "get", "arg": k}).encode(),
              st.sampled_from(SETTABLE + ("", "assist", "assist.level.x"))),
    st.just(b'{"cmd": "status", "arg": "' + b"x" * (MAX_MSG + 100) + b'"}'))


def _sent_is_valid(payload: bytes) -> dict | None:
    """The request as the control socket's docstring specifies it (written here again,
    not gaitsync.ctl.validate: an oracle of its own), or None if it must be refused."""
    try:
        req = json.loads(payload[:MAX_MSG].decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError, RecursionError):
        return None
    if not isinstance(req, dict) or set(req) - {"cmd", "arg"}:
        return None
    cmd, arg = req.get("cmd"), req.get("arg")
    if cmd in ("status", "stop", "reset"):
        return req if arg is None else None
    if cmd == "assist":
        return req if arg in ("on", "off") else None
    if cmd == "level":
        ok = isinstance(arg, (int, float)) and not isinstance(arg, bool) and \
            arg == arg and 0.0 <= arg <= LEVEL_MAX
        return req if ok else None
    if cmd == "mark":
        return req if arg is None or isinstance(arg, str) else None
    if cmd == "get":                 # every key, or one the daemon says it can set
        return req if arg is None or arg in SETTABLE else None
    if cmd == "tare":
        return req if arg in ("left", "right", "all", None) else None
    if cmd == "zero":
        a = arg.get("angle_deg", 0.0) if isinstance(arg, dict) else None
        ok = isinstance(arg, dict) and arg.get("joint") in ("left", "right") and \
            not set(arg) - {"joint", "angle_deg"} and isinstance(a, (int, float)) and \
            not isinstance(a, bool) and a == a
        return req if ok else None
    if cmd == "set":
        ok = isinstance(arg, dict) and arg and all(isinstance(k, str) for k in arg)
        return req if ok else None
    return None


@fuzz_settings(200)
@given(requests)
@example(b"\xff\xfe")
@example(b'{"cmd": "level", "arg": NaN}')
@example(b'{"cmd": "level", "arg": 1e309}')
@example(b"[" * 5000)
@example(b'{"cmd":"get","arg":""}')          # make fuzz: refused, and its error said ": not ..."
def test_any_request_gets_one_clear_reply(daemon, payload):
    want = _sent_is_valid(payload)
    if want is not None and want["cmd"] in ("stop", "reset", "assist", "tare", "zero", "set"):
        return                    # valid state changes are the daemon's tests', not fuzz
    reply = _ask(daemon["path"], payload)
    assert isinstance(reply, dict) and isinstance(reply.get("ok"), bool), reply
    assert reply["ok"] == (want is not None), (payload[:200], reply)
    if not reply["ok"]:
        assert isinstance(reply["error"], str) and "\n" not in reply["error"]
        assert not reply["error"].startswith(":"), reply["error"]     # it names what
    elif want["cmd"] == "level":
        daemon["level"] = float(want["arg"])
    assert daemon["proc"].poll() is None, "the daemon died"


def test_idle_connections_and_the_daemon_after_the_fuzz(daemon):
    idle = []
    for _ in range(50):                # more than it serves at once: refused, not fatal
        s = socket.socket(socket.AF_UNIX, socket.SOCK_SEQPACKET)
        s.connect(daemon["path"])
        idle.append(s)
        time.sleep(0.002)
    st = _ask(daemon["path"], b'{"cmd": "status"}')
    for s in idle:
        s.close()
    st = _ask(daemon["path"], b'{"cmd": "status"}')
    assert st["ok"] and st["level_target"] == daemon["level"]
    assert st["state"] in ("starting", "waiting")


def test_regression_tare_without_an_argument(daemon):
    """Found by this harness: {"cmd": "tare"} (well formed: all joints) raised KeyError
    in the daemon's handler, which ended the daemon (SIGSEGV with the RT loop still
    running). It is answered now, and the daemon runs on."""
    reply = _ask(daemon["path"], b'{"cmd": "tare"}')
    assert isinstance(reply.get("ok"), bool) and (reply["ok"] or "\n" not in reply["error"])
    assert daemon["proc"].poll() is None
    assert _ask(daemon["path"], b'{"cmd": "status"}')["ok"]
