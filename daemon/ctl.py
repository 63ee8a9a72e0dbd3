"""The daemon's control socket and ``gaitsync ctl``.

Transport: AF_UNIX SOCK_SEQPACKET at ``control.socket``, file mode ``control.mode``.
One request per message, one reply per request, both one JSON object::

    {"cmd": "status"}                      -> {"ok": true, "state": "assist", ...}
    {"cmd": "assist", "arg": "on"|"off"}   -> {"ok": true, "queued": "assist_on"}
    {"cmd": "level", "arg": 0.4}           -> {"ok": true, "level": 0.4}
    {"cmd": "stop"} / {"cmd": "reset"}     -> {"ok": true, "queued": "stop"}
    anything else                          -> {"ok": false, "error": "..."} (changes nothing)

Peer credentials (SO_PEERCRED) are checked on every request: root, the daemon's own
uid and ``control.allowed_uids`` may do everything; any other peer that can open
the socket (its file mode decides that) may still ``stop`` -- a stop is always
accepted -- and ``status``, nothing else. Commands reach the RT loop through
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

MAX_MSG = 4096
COMMANDS = ("status", "assist", "level", "stop", "reset")


class CtlError(ValueError):
    """A malformed control request."""


def parse_words(words: list[str]) -> dict[str, Any]:
    """Command-line words -> request object ("assist on" -> {"cmd": "assist", "arg": "on"})."""
    if not words:
        raise CtlError("missing command (status | assist on|off | level X | stop | reset)")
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
    raise CtlError(f"unknown command {cmd!r} (status | assist on|off | level X | stop | reset)")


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
            if req["cmd"] not in ("stop", "status") and self._peer_uid(conn) not in self.allowed:
                raise CtlError(f"uid {self._peer_uid(conn)} may only 'stop' or 'status'")
            self._reply(conn, {"ok": True, **self.handler(req)})
        except CtlError as exc:
            self._reply(conn, {"ok": False, "error": str(exc)})

    def poll(self) -> None:
        while True:
            try:
                conn, _ = self.sock.accept()
            except (BlockingIOError, InterruptedError):
                break
            conn.setblocking(False)
            self.clients.append(conn)
        for conn in list(self.clients):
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


def request(path: str, req: dict[str, Any], timeout: float = 2.0) -> dict[str, Any]:
    """Send one request to a running daemon and return its reply."""
    s = socket.socket(socket.AF_UNIX, socket.SOCK_SEQPACKET)
    s.settimeout(timeout)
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

examples:
  gaitsync ctl status
  gaitsync ctl --socket /tmp/gs/ctl.sock assist on
  gaitsync ctl --config /etc/gaitsync/gaitsync.toml level 0.4
"""


def register(subparsers: Any) -> None:
    import argparse
    p = subparsers.add_parser("ctl", help="control a running daemon",
                              description="Send one command to gaitsync run's control socket.",
                              epilog=EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--socket", metavar="PATH", help="control socket (default: from --config)")
    p.add_argument("--config", metavar="FILE", default="/etc/gaitsync/gaitsync.toml",
                   help="config whose control.socket to use (default %(default)s)")
    p.add_argument("words", nargs="+", metavar="COMMAND")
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
    if req["cmd"] == "status":
        for k, v in reply.items():
            if k != "ok":
                print(f"{k:<16} {v}")
    else:
        print(" ".join(f"{k}={v}" for k, v in reply.items() if k != "ok"))
    return 0
