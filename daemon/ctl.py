"""The daemon's control socket and ``gaitsync ctl``.

Transport: AF_UNIX SOCK_SEQPACKET at ``control.socket``, file mode ``control.mode``.
One request per message, one reply per request, both one JSON object::

    {"cmd": "status"}                      -> {"ok": true, "state": "assist", ...}
    {"cmd": "assist", "arg": "on"|"off"}   -> {"ok": true, "queued": "assist_on"}
    {"cmd": "level", "arg": 0.4}           -> {"ok": true, "level": 0.4}
    {"cmd": "stop"} / {"cmd": "reset"}     -> {"ok": true, "queued": "stop"}
    {"cmd": "mark", "arg": "TEXT"}         -> {"ok": true, "n": 3, "tick": ..., "monotonic_ns": ...}
    {"cmd": "tare", "arg": "all"|JOINT}    -> after the window: {"ok": true, "left": {...}}
    {"cmd": "zero", "arg": {"joint": "left", "angle_deg": 0.0}}   -> likewise
    {"cmd": "set", "arg": {"KEY": VALUE, ...}}   -> {"ok": true, "KEY": [old, new], "tick": ...}
    {"cmd": "get", "arg": "KEY"|null}     -> {"ok": true, "KEY": value, ...}
    anything else                          -> {"ok": false, "error": "..."} (changes nothing)

Permissions: ``PERMISSIONS`` declares, per command, who may send it: ``READER`` (any
peer that can open the socket: its file mode decides that) or ``OPERATOR``. Peer
credentials (SO_PEERCRED) are checked on every request: root, the daemon's own uid
and ``control.allowed_uids`` are operators. A stop is always accepted. Commands reach the RT loop through
atomics and take effect on its next tick; the supervisor may still refuse
``assist on`` (e.g. in safe stop: ``reset`` first), which ``status`` then shows.
"""
from __future__ import annotations

import json
import os
import socket
import struct
from typing import Any, Callable

__all__ = ["CtlServer", "request", "parse_words", "register", "run", "CtlError"]

MAX_MSG = 65536
READER, OPERATOR = "reader", "operator"
# who may send each command: the one place a command's permission is declared
PERMISSIONS = {
    "status": READER, "stop": READER, "mark": READER, "get": READER,
    "assist": OPERATOR, "level": OPERATOR, "reset": OPERATOR,
    "tare": OPERATOR, "zero": OPERATOR, "set": OPERATOR,
}
COMMANDS = tuple(PERMISSIONS)
USAGE = ("status | assist on|off | level X | stop | reset | mark [TEXT] | tare [JOINT|all] | "
         "zero JOINT [--angle DEG] | set KEY VALUE [KEY VALUE ...] | get [KEY]")
JOINTS = ("left", "right")
# seconds a client waits for a reply: tare and zero answer after their window
REPLY_TIMEOUT_S = {"tare": 20.0, "zero": 20.0, "set": 5.0}


class Pending:
    """A reply that comes later: ``poll()`` returns None until it is ready (tare, zero,
    set: they answer once the RT loop has done them)."""

    def __init__(self, poll: Callable[[], dict[str, Any] | None]):
        self.poll = poll


class CtlError(ValueError):
    """A malformed control request."""


def parse_words(words: list[str]) -> dict[str, Any]:
    """Command-line words -> request object ("assist on" -> {"cmd": "assist", "arg": "on"})."""
    if not words:
        raise CtlError(f"missing command ({USAGE})")
    cmd, rest = words[0], words[1:]
    if cmd in ("status", "stop", "reset"):
        if rest:
            raise CtlError(f"{cmd} takes no argument, got {' '.join(rest)!r}")
        return {"cmd": cmd}
    if cmd == "assist":
        if rest not in (["on"], ["off"]):
            raise CtlError("assist needs 'on' or 'off'")
        return {"cmd": "assist", "arg": rest[0]}
    if cmd == "level":
        if len(rest) != 1:
            raise CtlError("level needs one number, e.g. 'level 0.4'")
        try:
            value = float(rest[0])
        except ValueError:
            raise CtlError(f"level {rest[0]!r}: not a number") from None
        return {"cmd": "level", "arg": value}
    if cmd == "mark":
        return {"cmd": "mark", "arg": " ".join(rest)}
    if cmd == "tare":
        if len(rest) > 1 or (rest and rest[0] not in (*JOINTS, "all")):
            raise CtlError(f"tare takes one of {', '.join(JOINTS)} or all, got {' '.join(rest)!r}")
        return {"cmd": "tare", "arg": rest[0] if rest else "all"}
    if cmd == "zero":
        if not rest or rest[0] not in JOINTS:
            raise CtlError(f"zero needs a joint ({' or '.join(JOINTS)}), e.g. 'zero left --angle 0'")
        arg: dict[str, Any] = {"joint": rest[0], "angle_deg": 0.0}
        more = rest[1:]
        if more:
            if len(more) != 2 or more[0] != "--angle":
                raise CtlError(f"zero {rest[0]}: expected '--angle DEG', got {' '.join(more)!r}")
            try:
                arg["angle_deg"] = float(more[1])
            except ValueError:
                raise CtlError(f"zero --angle {more[1]!r}: not a number") from None
        return {"cmd": "zero", "arg": arg}
    if cmd == "set":
        if not rest or len(rest) % 2:
            raise CtlError("set needs KEY VALUE pairs, e.g. 'set assist.mode impedance'")
        from gaitsync.settings import parse_value
        return {"cmd": "set", "arg": {k: parse_value(v) for k, v in zip(rest[::2], rest[1::2])}}
    if cmd == "get":
        if len(rest) > 1:
            raise CtlError(f"get takes at most one KEY, got {' '.join(rest)!r}")
        return {"cmd": "get", "arg": rest[0] if rest else None}
    raise CtlError(f"unknown command {cmd!r} ({USAGE})")


def validate(req: Any, level_max: float) -> dict[str, Any]:
    """Check a decoded request; raises CtlError naming what is wrong."""
    if not isinstance(req, dict):
        raise CtlError("request must be a JSON object")
    unknown = set(req) - {"cmd", "arg"}
    if unknown:
        raise CtlError(f"unknown field {sorted(unknown)[0]!r}")
    cmd = req.get("cmd")
    if cmd not in COMMANDS:
        raise CtlError(f"unknown command {cmd!r} (known: {', '.join(COMMANDS)})")
    arg = req.get("arg")
    if cmd == "assist" and arg not in ("on", "off"):
        raise CtlError("assist needs arg 'on' or 'off'")
    if cmd == "level":
        if isinstance(arg, bool) or not isinstance(arg, (int, float)) or arg != arg:
            raise CtlError("level needs a number")
        if not 0.0 <= arg <= level_max:
            raise CtlError(f"level {arg}: outside 0..{level_max} (assist.level_max)")
    if cmd in ("status", "stop", "reset") and arg is not None:
        raise CtlError(f"{cmd} takes no argument")
    if cmd == "mark" and not (arg is None or isinstance(arg, str)):
        raise CtlError("mark takes a text")
    if cmd == "tare" and arg not in (*JOINTS, "all", None):
        raise CtlError(f"tare takes one of {', '.join(JOINTS)} or all")
    if cmd == "zero":
        if not isinstance(arg, dict) or arg.get("joint") not in JOINTS or \
                set(arg) - {"joint", "angle_deg"}:
            raise CtlError("zero needs arg {\"joint\": \"left\"|\"right\", \"angle_deg\": DEG}")
        a = arg.get("angle_deg", 0.0)
        if isinstance(a, bool) or not isinstance(a, (int, float)) or a != a:
            raise CtlError("zero: angle_deg must be a number")
    if cmd == "set" and (not isinstance(arg, dict) or not arg or
                         not all(isinstance(k, str) for k in arg)):
        raise CtlError("set needs arg {\"KEY\": VALUE, ...}")
    if cmd == "get" and not (arg is None or isinstance(arg, str)):
        raise CtlError("get takes a key")
    return req


class CtlServer:
    """Non-blocking SEQPACKET server; ``poll()`` serves pending requests."""

    def __init__(self, path: str, mode: int, allowed_uids: list[int],
                 handler: Callable[[dict[str, Any]], dict[str, Any]], level_max: float):
        self.path = path
        self.handler = handler
        self.level_max = level_max
        self.allowed = {0, os.getuid(), *allowed_uids}
        self.clients: list[socket.socket] = []
        self.pending: list[tuple[socket.socket, Pending]] = []
        try:
            os.unlink(path)
        except FileNotFoundError:
            pass
        os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
        self.sock = socket.socket(socket.AF_UNIX, socket.SOCK_SEQPACKET)
        old = os.umask(0o777 & ~mode)
        try:
            self.sock.bind(path)
        finally:
            os.umask(old)
        os.chmod(path, mode)
        self.sock.listen(8)
        self.sock.setblocking(False)

    def fileno(self) -> int:
        return self.sock.fileno()

    def _peer_uid(self, conn: socket.socket) -> int:
        creds = conn.getsockopt(socket.SOL_SOCKET, socket.SO_PEERCRED, struct.calcsize("3i"))
        _pid, uid, _gid = struct.unpack("3i", creds)
        return uid

    def _reply(self, conn: socket.socket, obj: dict[str, Any]) -> None:
        try:
            conn.send(json.dumps(obj).encode()[:MAX_MSG])
        except OSError:
            pass

    def serve_one(self, conn: socket.socket, data: bytes) -> None:
        try:
            try:
                req = json.loads(data.decode("utf-8"))
            except (UnicodeDecodeError, json.JSONDecodeError) as exc:
                raise CtlError(f"not a JSON object: {exc}") from None
            req = validate(req, self.level_max)
            if PERMISSIONS[req["cmd"]] == OPERATOR and self._peer_uid(conn) not in self.allowed:
                readers = ", ".join(c for c, p in PERMISSIONS.items() if p == READER)
                raise CtlError(f"uid {self._peer_uid(conn)} may only {readers} (the others need "
                               f"an operator)")
            reply = self.handler(req)
            if isinstance(reply, Pending):
                self.pending.append((conn, reply))
                return
            self._reply(conn, {"ok": True, **reply})
        except CtlError as exc:
            self._reply(conn, {"ok": False, "error": str(exc)})

    def _poll_pending(self) -> None:
        for item in list(self.pending):
            conn, pend = item
            try:
                reply = pend.poll()
            except CtlError as exc:
                reply = {"ok": False, "error": str(exc)}
            if reply is not None:
                self.pending.remove(item)
                self._reply(conn, reply if "ok" in reply else {"ok": True, **reply})

    def poll(self) -> None:
        self._poll_pending()
        while True:
            try:
                conn, _ = self.sock.accept()
            except (BlockingIOError, InterruptedError):
                break
            conn.setblocking(False)
            self.clients.append(conn)
        busy = {id(c) for c, _ in self.pending}
        for conn in list(self.clients):
            if id(conn) in busy:              # one request at a time per connection
                continue
            try:
                data = conn.recv(MAX_MSG)
            except (BlockingIOError, InterruptedError):
                continue
            except OSError:
                data = b""
            if not data:
                conn.close()
                self.clients.remove(conn)
                continue
            self.serve_one(conn, data)

    def close(self) -> None:
        for conn in self.clients:
            conn.close()
        self.sock.close()
        try:
            os.unlink(self.path)
        except FileNotFoundError:
            pass


def request(path: str, req: dict[str, Any], timeout: float | None = None) -> dict[str, Any]:
    """Send one request to a running daemon and return its reply (tare and zero reply
    after their window: their default timeout is longer)."""
    s = socket.socket(socket.AF_UNIX, socket.SOCK_SEQPACKET)
    s.settimeout(timeout if timeout is not None else REPLY_TIMEOUT_S.get(req.get("cmd"), 2.0))
    try:
        s.connect(path)
        s.send(json.dumps(req).encode())
        return json.loads(s.recv(MAX_MSG).decode())
    finally:
        s.close()


# -- CLI -------------------------------------------------------------------------------
EPILOG = """\
commands:
  status             state, faults, level, loop timing
  assist on | off    ask for assistance (ramp-in once learnt) / fade it out
  level X            support ratio (kappa / kf), 0..assist.level_max
  stop               safe stop now: valves vented, latched until reset
  reset              clear a safe stop and the latched faults (back to waiting)
  mark [TEXT]        a timestamped mark (tick, CLOCK_MONOTONIC, CLOCK_REALTIME) in the
                     log and the live view, e.g. to line the data up with motion capture
  tare [JOINT|all]   vent the valves, average each load cell over calibration.window_s,
                     store the offset (not while assisting; the signal must be still)
  zero JOINT [--angle DEG]
                     the encoder reads DEG (default 0) at the posture held now
  set KEY VALUE ...  change parameters between conditions, bumplessly (validated as
                     `gaitsync config check`; `get` lists the settable keys)
  get [KEY]          the value in force (every settable key without KEY)

examples:
  gaitsync ctl status
  gaitsync ctl --socket /tmp/gs/ctl.sock assist on
  gaitsync ctl --config /etc/gaitsync/gaitsync.toml level 0.4
  gaitsync ctl mark "condition B start"
  gaitsync ctl tare all; gaitsync ctl zero left --angle 0
  gaitsync ctl set assist.mode impedance assist.kp_stance -1.5
  gaitsync ctl get assist.mode
"""


def register(subparsers: Any) -> None:
    import argparse
    p = subparsers.add_parser("ctl", help="control a running daemon",
                              description="Send one command to gaitsync run's control socket.",
                              epilog=EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--socket", metavar="PATH", help="control socket (default: from --config)")
    p.add_argument("--config", metavar="FILE", default="/etc/gaitsync/gaitsync.toml",
                   help="config whose control.socket to use (default %(default)s)")
    # REMAINDER: a command's own options ("zero left --angle 0") are its words, not ctl's
    p.add_argument("words", nargs=argparse.REMAINDER, metavar="COMMAND")
    p.set_defaults(func=run)


def run(args: Any) -> int:
    from gaitsync.cli import CliError
    try:
        req = parse_words(args.words)
    except CtlError as exc:
        raise CliError(str(exc)) from None
    path = args.socket
    if path is None:
        from gaitsync import config as cf
        try:
            path = cf.load(args.config)["control"]["socket"]
        except cf.ConfigError as exc:
            raise CliError(str(exc)) from None
    try:
        reply = request(path, req)
    except (FileNotFoundError, ConnectionRefusedError):
        raise CliError(f"{path}: no daemon listening") from None
    except (TimeoutError, OSError) as exc:
        raise CliError(f"{path}: {exc}") from None
    if not reply.get("ok"):
        raise CliError(reply.get("error", "request refused"))
    if req["cmd"] in ("status", "get", "tare", "zero", "set", "mark"):
        width = max([16] + [len(k) + 1 for k in reply])
        for k, v in reply.items():
            if k != "ok":
                print(f"{k:<{width}} {json.dumps(v) if isinstance(v, (list, dict)) else v}")
    else:
        print(" ".join(f"{k}={v}" for k, v in reply.items() if k != "ok"))
    return 0
