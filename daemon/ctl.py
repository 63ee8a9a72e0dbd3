"""The daemon's control socket and ``gaitsync ctl``.

Transport: AF_UNIX SOCK_SEQPACKET at ``control.socket``, file mode ``control.mode``,
file group ``control.group`` (when set). One request per message, one reply per
request, both one JSON object::

    {"cmd": "status"}                      -> {"ok": true, "state": "assist", ...}
    {"cmd": "assist", "arg": "on"|"off"}   -> {"ok": true, "queued": "assist_on"}
    {"cmd": "level", "arg": 0.4}           -> {"ok": true, "level": 0.4}
    {"cmd": "stop"} / {"cmd": "reset"}     -> {"ok": true, "queued": "stop"}
    anything else                          -> {"ok": false, "error": "..."} (changes nothing)

Least privilege, by peer credentials (SO_PEERCRED, SO_PEERGROUPS) on top of the file
mode. A peer is *admitted* when it is root, the daemon's own uid, in
``control.allowed_uids``, or a member (primary or supplementary) of ``control.group``
or ``control.operator_group``; any other peer gets one error reply naming its uid and
is disconnected. Each command in ``COMMANDS`` declares one permission:

- ``observe`` (``status``): any admitted peer;
- ``stop``: any admitted peer -- a stop is always accepted (it only makes things safer);
- ``operate`` (``assist``, ``level``, ``reset``: they move the orthosis or change what
  it does): root, the daemon's uid, ``control.allowed_uids`` and members of
  ``control.operator_group``.

Commands reach the RT loop through atomics and take effect on its next tick; the
supervisor may still refuse ``assist on`` (e.g. in safe stop: ``reset`` first), which
``status`` then shows.
"""
from __future__ import annotations

import errno
import json
import os
import socket
import struct
from dataclasses import dataclass
from typing import Any, Callable

__all__ = ["CtlServer", "request", "parse_words", "register", "run", "CtlError", "COMMANDS",
           "Command", "Access", "Peer", "OBSERVE", "STOP", "OPERATE", "resolve_group"]

MAX_MSG = 4096
MAX_CLIENTS = 32            # connections served at once; more are refused (not a crash)
SO_PEERGROUPS = getattr(socket, "SO_PEERGROUPS", 59)   # Linux >= 4.13

# Permissions a command can declare (see the module docstring).
OBSERVE, STOP, OPERATE = "observe", "stop", "operate"
PERMISSIONS = (OBSERVE, STOP, OPERATE)


class CtlError(ValueError):
    """A malformed or refused control request."""


def _no_arg(cmd: str) -> Callable[[list[str]], Any]:
    def parse(rest: list[str]) -> Any:
        if rest:
            raise CtlError(f"{cmd} takes no argument, got {' '.join(rest)!r}")
        return None
    return parse


def _check_no_arg(cmd: str) -> Callable[[Any, float], Any]:
    def check(arg: Any, level_max: float) -> Any:
        if arg is not None:
            raise CtlError(f"{cmd} takes no argument")
        return arg
    return check


def _parse_assist(rest: list[str]) -> Any:
    if rest not in (["on"], ["off"]):
        raise CtlError("assist needs 'on' or 'off'")
    return rest[0]


def _check_assist(arg: Any, level_max: float) -> Any:
    if arg not in ("on", "off"):
        raise CtlError("assist needs arg 'on' or 'off'")
    return arg


def _parse_level(rest: list[str]) -> Any:
    if len(rest) != 1:
        raise CtlError("level needs one number, e.g. 'level 0.4'")
    try:
        return float(rest[0])
    except ValueError:
        raise CtlError(f"level {rest[0]!r}: not a number") from None


def _check_level(arg: Any, level_max: float) -> Any:
    if isinstance(arg, bool) or not isinstance(arg, (int, float)) or arg != arg:
        raise CtlError("level needs a number")
    if not 0.0 <= arg <= level_max:
        raise CtlError(f"level {arg}: outside 0..{level_max} (assist.level_max)")
    return arg


@dataclass(frozen=True)
class Command:
    """One control command: who may send it, its CLI words and its request check."""

    permission: str                               # OBSERVE, STOP or OPERATE
    usage: str                                    # CLI grammar, e.g. "level X"
    help: str                                     # one line for ``gaitsync ctl --help``
    parse: Callable[[list[str]], Any]             # CLI words after the name -> arg
    check: Callable[[Any, float], Any]            # request arg (and level_max) -> arg


# Every command, its permission declared here and nowhere else.
COMMANDS: dict[str, Command] = {
    "status": Command(OBSERVE, "status", "state, faults, level, loop timing, logging",
                      _no_arg("status"), _check_no_arg("status")),
    "assist": Command(OPERATE, "assist on | off",
                      "ask for assistance (ramp-in once learnt) / fade it out",
                      _parse_assist, _check_assist),
    "level": Command(OPERATE, "level X", "support ratio (kappa / kf), 0..assist.level_max",
                     _parse_level, _check_level),
    "stop": Command(STOP, "stop", "safe stop now: valves vented, latched until reset",
                    _no_arg("stop"), _check_no_arg("stop")),
    "reset": Command(OPERATE, "reset",
                     "clear a safe stop and the latched faults (back to waiting)",
                     _no_arg("reset"), _check_no_arg("reset")),
}
assert all(c.permission in PERMISSIONS for c in COMMANDS.values())


def _usage() -> str:
    return " | ".join(c.usage for c in COMMANDS.values())


def parse_words(words: list[str]) -> dict[str, Any]:
    """Command-line words -> request object ("assist on" -> {"cmd": "assist", "arg": "on"})."""
    if not words:
        raise CtlError(f"missing command ({_usage()})")
    cmd, rest = words[0], words[1:]
    if cmd not in COMMANDS:
        raise CtlError(f"unknown command {cmd!r} ({_usage()})")
    arg = COMMANDS[cmd].parse(rest)
    return {"cmd": cmd} if arg is None else {"cmd": cmd, "arg": arg}


def validate(req: Any, level_max: float) -> dict[str, Any]:
    """Check a decoded request; raises CtlError naming what is wrong."""
    if not isinstance(req, dict):
        raise CtlError("request must be a JSON object")
    unknown = set(req) - {"cmd", "arg"}
    if unknown:
        raise CtlError(f"unknown field {sorted(unknown)[0]!r}")
    cmd = req.get("cmd")
    if not isinstance(cmd, str) or cmd not in COMMANDS:
        raise CtlError(f"unknown command {cmd!r} (known: {', '.join(COMMANDS)})")
    COMMANDS[cmd].check(req.get("arg"), level_max)
    return req


# -- who may connect, who may do what ----------------------------------------------------
def resolve_group(name: str, key: str) -> int | None:
    """A group name or number -> gid (None for ""); CtlError naming ``key`` if unknown."""
    import grp
    if name == "":
        return None
    if name.isdigit():
        return int(name)
    try:
        return grp.getgrnam(name).gr_gid
    except KeyError:
        raise CtlError(f"{key} = {name!r}: no such group") from None


@dataclass(frozen=True)
class Peer:
    """The process at the other end of a connection (from the kernel, not from it)."""

    pid: int
    uid: int
    gid: int
    groups: frozenset[int]

    @classmethod
    def of(cls, conn: socket.socket) -> "Peer":
        creds = conn.getsockopt(socket.SOL_SOCKET, socket.SO_PEERCRED, struct.calcsize("3i"))
        pid, uid, gid = struct.unpack("3i", creds)
        return cls(pid, uid, gid, frozenset(peer_groups(conn)) | {gid})


def peer_groups(conn: socket.socket) -> list[int]:
    """The peer's supplementary groups (SO_PEERGROUPS); [] where the kernel has none."""
    size = 64
    while size <= 65536:
        try:
            raw = conn.getsockopt(socket.SOL_SOCKET, SO_PEERGROUPS, 4 * size)
        except OSError as exc:
            if exc.errno == errno.ERANGE:
                size *= 4
                continue
            return []
        return list(struct.unpack(f"{len(raw) // 4}I", raw[:len(raw) // 4 * 4]))
    return []


@dataclass(frozen=True)
class Access:
    """Who is admitted and who may operate (the module docstring's rules)."""

    owner_uid: int
    allowed_uids: frozenset[int] = frozenset()
    group_gid: int | None = None
    operator_gid: int | None = None
    group_name: str = ""
    operator_name: str = ""

    def _full(self, peer: Peer) -> bool:
        return peer.uid in (0, self.owner_uid) or peer.uid in self.allowed_uids

    def _in(self, gid: int | None, peer: Peer) -> bool:
        return gid is not None and gid in peer.groups

    def admitted(self, peer: Peer) -> bool:
        return (self._full(peer) or self._in(self.group_gid, peer)
                or self._in(self.operator_gid, peer))

    def may(self, peer: Peer, permission: str) -> bool:
        if permission in (OBSERVE, STOP):
            return self.admitted(peer)
        return self._full(peer) or self._in(self.operator_gid, peer)

    def refusal(self, peer: Peer, cmd: str | None = None) -> str:
        """The one-line error for a refused peer (or command)."""
        op = (f"control.operator_group {self.operator_name!r}" if self.operator_name
              else "control.operator_group (not set)")
        if cmd is None:
            grp_ = (f"control.group {self.group_name!r}" if self.group_name
                    else "control.group (not set)")
            return (f"permission denied: uid {peer.uid} is not root, the daemon's uid, in "
                    f"control.allowed_uids, {grp_} or {op}")
        return (f"permission denied: {cmd!r} moves the orthosis; uid {peer.uid} is not root, "
                f"the daemon's uid, in control.allowed_uids or {op} (it may: "
                f"{', '.join(n for n, c in COMMANDS.items() if self.may(peer, c.permission))})")


class CtlServer:
    """Non-blocking SEQPACKET server; ``poll()`` serves pending requests.

    ``access`` decides who is admitted and who may operate (default: root and this
    process's uid only). With ``access.group_gid`` set, the socket file is given that
    group, so that its members can open it (``mode`` 0660)."""

    def __init__(self, path: str, mode: int, access: Access | None,
                 handler: Callable[[dict[str, Any]], dict[str, Any]], level_max: float):
        self.path = path
        self.handler = handler
        self.level_max = level_max
        self.access = access or Access(os.getuid())
        self.clients: list[tuple[socket.socket, Peer, str | None]] = []   # refusal or None
        self.refused = 0          # connections refused (peer not admitted, or too many)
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
        gid = self.access.group_gid if self.access.group_gid is not None \
            else self.access.operator_gid
        if gid is not None:
            os.chown(path, -1, gid)
        os.chmod(path, mode)
        self.sock.listen(8)
        self.sock.setblocking(False)

    def fileno(self) -> int:
        return self.sock.fileno()

    def _reply(self, conn: socket.socket, obj: dict[str, Any]) -> None:
        try:
            conn.send(json.dumps(obj).encode()[:MAX_MSG])
        except OSError:
            pass

    def serve_one(self, conn: socket.socket, peer: Peer, data: bytes) -> None:
        try:
            try:
                req = json.loads(data.decode("utf-8"))
            except (UnicodeDecodeError, json.JSONDecodeError, RecursionError) as exc:
                raise CtlError(f"not a JSON object: {exc}") from None
            req = validate(req, self.level_max)
            if not self.access.may(peer, COMMANDS[req["cmd"]].permission):
                raise CtlError(self.access.refusal(peer, req["cmd"]))
            self._reply(conn, {"ok": True, **self.handler(req)})
        except CtlError as exc:
            self._reply(conn, {"ok": False, "error": str(exc)})

    def _admit(self, conn: socket.socket) -> None:
        """Serve a new connection, or refuse it: a refused peer is answered with the
        reason on its first message, then disconnected (closing with its request unread
        would reset the connection and lose the reply)."""
        conn.setblocking(False)
        try:
            peer = Peer.of(conn)
        except OSError:
            conn.close()
            self.refused += 1
            return
        why = None
        if not self.access.admitted(peer):
            why = self.access.refusal(peer)
        elif sum(1 for c in self.clients if c[2] is None) >= MAX_CLIENTS:
            why = f"too many connections ({MAX_CLIENTS}): try again"
        if why is not None:
            self.refused += 1
            if len(self.clients) >= 2 * MAX_CLIENTS:
                conn.close()
                return
        self.clients.append((conn, peer, why))

    def poll(self) -> None:
        self._serve_clients()         # first: who hung up frees its place
        while True:
            try:
                conn, _ = self.sock.accept()
            except (BlockingIOError, InterruptedError):
                break
            except OSError:       # EMFILE / ENFILE / ENOBUFS: serve who is here, retry later
                break
            self._admit(conn)
        self._serve_clients()

    def _serve_clients(self) -> None:
        for client in list(self.clients):
            conn, peer, why = client
            try:
                data = conn.recv(MAX_MSG)
            except (BlockingIOError, InterruptedError):
                continue
            except OSError:
                data = b""
            if data and why is None:
                self.serve_one(conn, peer, data)
                continue
            if data:
                self._reply(conn, {"ok": False, "error": why})
            conn.close()
            self.clients.remove(client)

    def close(self) -> None:
        for conn, _peer, _why in self.clients:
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
        try:
            s.send(json.dumps(req).encode())
        except (BrokenPipeError, ConnectionResetError):
            pass          # refused on connection: the reason is waiting to be read
        data = s.recv(MAX_MSG)
        if not data:
            raise ConnectionResetError(errno.ECONNRESET, "closed without a reply")
        return json.loads(data.decode())
    finally:
        s.close()


# -- CLI -------------------------------------------------------------------------------
EPILOG = ("commands (permission):\n" + "".join(
    f"  {c.usage:<18} {c.help} ({c.permission})\n" for c in COMMANDS.values()) + """
observe, stop: any peer admitted to the socket (control.group); operate: root, the
daemon's uid, control.allowed_uids, control.operator_group.

examples:
  gaitsync ctl status
  gaitsync ctl --socket /tmp/gs/ctl.sock assist on
  gaitsync ctl --config /etc/gaitsync/gaitsync.toml level 0.4
""")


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
    except PermissionError:
        raise CliError(f"{path}: permission denied by the socket file's mode (its group is "
                       f"control.group: ask to be added to it)") from None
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
