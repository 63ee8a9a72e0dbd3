"""The daemon's control socket and ``gaitsync ctl``.

Transport: AF_UNIX SOCK_SEQPACKET at ``control.socket``, file mode ``control.mode``,
file group ``control.group`` (default: the daemon's own group). One request per message, one reply per
request, both one JSON object::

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

Least privilege, by peer credentials (SO_PEERCRED, SO_PEERGROUPS) on top of the file
mode. A peer is *admitted* when it is root, the daemon's own uid, in
``control.allowed_uids``, or a member (primary or supplementary) of ``control.group``
(default "": the daemon's own group, which the socket file has) or
``control.operator_group``; any other peer gets one error reply naming its uid and
is disconnected. Each command in ``COMMANDS`` declares one permission:

- ``observe`` (``status``, ``get``, ``mark``: they read, or annotate the log): any
  admitted peer;
- ``stop``: any admitted peer -- a stop is always accepted (it only makes things safer);
- ``operate`` (``assist``, ``level``, ``reset``, ``tare``, ``zero``, ``set``: they move
  the orthosis or change what it does): root, the daemon's uid,
  ``control.allowed_uids`` and members of ``control.operator_group``.

Commands reach the RT loop through atomics and take effect on its next tick; the
supervisor may still refuse ``assist on`` (e.g. in safe stop: ``reset`` first), which
``status`` then shows.
"""
from __future__ import annotations

import errno
import grp
import json
import os
import socket
import struct
from dataclasses import dataclass
from typing import Any, Callable

__all__ = ["CtlServer", "request", "parse_words", "register", "run", "CtlError", "COMMANDS",
           "Command", "Access", "Peer", "OBSERVE", "STOP", "OPERATE", "resolve_group",
           "Pending"]

MAX_MSG = 65536
JOINTS = ("left", "right")
# seconds a client waits for a reply: tare and zero answer after their window
REPLY_TIMEOUT_S = {"tare": 20.0, "zero": 20.0, "set": 5.0}
MAX_CLIENTS = 32            # connections served at once; more are refused (not a crash)
SO_PEERGROUPS = getattr(socket, "SO_PEERGROUPS", 59)   # Linux >= 4.13

# Permissions a command can declare (see the module docstring).
OBSERVE, STOP, OPERATE = "observe", "stop", "operate"
PERMISSIONS = (OBSERVE, STOP, OPERATE)


class CtlError(ValueError):
    """A malformed or refused control request."""


class Pending:
    """A reply that comes later: ``poll()`` returns None until it is ready (tare, zero,
    set: they answer once the RT loop has done them)."""

    def __init__(self, poll: Callable[[], dict[str, Any] | None]):
        self.poll = poll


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


def _parse_mark(rest: list[str]) -> Any:
    return " ".join(rest)


def _check_mark(arg: Any, level_max: float) -> Any:
    if not (arg is None or isinstance(arg, str)):
        raise CtlError("mark takes a text")
    return arg


def _parse_tare(rest: list[str]) -> Any:
    if len(rest) > 1 or (rest and rest[0] not in (*JOINTS, "all")):
        raise CtlError(f"tare takes one of {', '.join(JOINTS)} or all, got {' '.join(rest)!r}")
    return rest[0] if rest else "all"


def _check_tare(arg: Any, level_max: float) -> Any:
    if arg not in (*JOINTS, "all", None):
        raise CtlError(f"tare takes one of {', '.join(JOINTS)} or all")
    return arg


def _parse_zero(rest: list[str]) -> Any:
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
    return arg


def _check_zero(arg: Any, level_max: float) -> Any:
    if not isinstance(arg, dict) or arg.get("joint") not in JOINTS or \
            set(arg) - {"joint", "angle_deg"}:
        raise CtlError("zero needs arg {\"joint\": \"left\"|\"right\", \"angle_deg\": DEG}")
    a = arg.get("angle_deg", 0.0)
    if isinstance(a, bool) or not isinstance(a, (int, float)) or a != a:
        raise CtlError("zero: angle_deg must be a number")
    return arg


def _parse_set(rest: list[str]) -> Any:
    if not rest or len(rest) % 2:
        raise CtlError("set needs KEY VALUE pairs, e.g. 'set assist.mode impedance'")
    from gaitsync.settings import parse_value
    return {k: parse_value(v) for k, v in zip(rest[::2], rest[1::2])}


def _check_set(arg: Any, level_max: float) -> Any:
    if not isinstance(arg, dict) or not arg or not all(isinstance(k, str) for k in arg):
        raise CtlError("set needs arg {\"KEY\": VALUE, ...}")
    return arg


def _parse_get(rest: list[str]) -> Any:
    if len(rest) > 1:
        raise CtlError(f"get takes at most one KEY, got {' '.join(rest)!r}")
    return rest[0] if rest else None


def _check_get(arg: Any, level_max: float) -> Any:
    if not (arg is None or isinstance(arg, str)):
        raise CtlError("get takes a key")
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
    "mark": Command(OBSERVE, "mark [TEXT]",
                    "a timestamped mark (tick, CLOCK_MONOTONIC, CLOCK_REALTIME) in the log "
                    "and the live view, e.g. to line the data up with motion capture",
                    _parse_mark, _check_mark),
    "tare": Command(OPERATE, "tare [JOINT|all]",
                    "vent the valves, average each load cell over calibration.window_s, "
                    "store the offset (not while assisting; the signal must be still)",
                    _parse_tare, _check_tare),
    "zero": Command(OPERATE, "zero JOINT [--angle DEG]",
                    "the encoder reads DEG (default 0) at the posture held now",
                    _parse_zero, _check_zero),
    "set": Command(OPERATE, "set KEY VALUE ...",
                   "change parameters between conditions, bumplessly (validated as "
                   "`gaitsync config check`; `get` lists the settable keys)",
                   _parse_set, _check_set),
    "get": Command(OBSERVE, "get [KEY]", "the value in force (every settable key without KEY)",
                   _parse_get, _check_get),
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
    return {"cmd": cmd} if arg is None and cmd != "get" else {"cmd": cmd, "arg": arg}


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
def daemon_group(name: str) -> tuple[int, str]:
    """``control.group`` -> (gid, name); "" is the daemon's own group (its gid: the socket
    file's group when nothing else is said; under the shipped unit the group `gaitsync`
    whose members the README's install makes the operators' observers)."""
    gid = resolve_group(name, "control.group")
    if gid is not None:
        return gid, name
    gid = os.getgid()
    try:
        label = grp.getgrgid(gid).gr_name
    except KeyError:
        label = str(gid)
    return gid, f"{label} (the daemon's group)"


def resolve_group(name: str, key: str) -> int | None:
    """A group name or number -> gid (None for ""); CtlError naming ``key`` if unknown."""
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
        self.pending: list[tuple[socket.socket, Pending]] = []
        self.refused = 0          # connections refused (peer not admitted, or too many)
        self.handler_errors = 0   # requests whose handler raised (a bug: reported, not fatal)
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
        # only when it differs: the file already has the daemon's group by default, and
        # the shipped unit's SystemCallFilter (~@privileged) kills any chown
        if gid is not None and os.stat(path).st_gid != gid:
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
            try:
                reply = self.handler(req)
            except CtlError:
                raise
            except Exception as exc:   # noqa: BLE001 - a handler's bug must not end the daemon
                self.handler_errors += 1
                import traceback
                traceback.print_exc()
                raise CtlError(f"{req['cmd']}: internal error ({type(exc).__name__}: {exc}); "
                               f"nothing was changed by this request") from None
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
        elif self._served() >= MAX_CLIENTS:
            # peers may have hung up since this poll's first pass (a client that closes
            # its idle connections and connects again at once): free their places first
            self._serve_clients()
            if self._served() >= MAX_CLIENTS:
                why = f"too many connections ({MAX_CLIENTS}): try again"
        if why is not None:
            self.refused += 1
            if len(self.clients) >= 2 * MAX_CLIENTS:
                conn.close()
                return
        self.clients.append((conn, peer, why))

    def _served(self) -> int:
        return sum(1 for c in self.clients if c[2] is None)

    def poll(self) -> None:
        self._poll_pending()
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
        busy = {id(c) for c, _ in self.pending}
        for client in list(self.clients):
            conn, peer, why = client
            if id(conn) in busy:              # one request at a time per connection
                continue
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


def request(path: str, req: dict[str, Any], timeout: float | None = None) -> dict[str, Any]:
    """Send one request to a running daemon and return its reply (tare and zero reply
    after their window: their default timeout is longer)."""
    s = socket.socket(socket.AF_UNIX, socket.SOCK_SEQPACKET)
    s.settimeout(timeout if timeout is not None else REPLY_TIMEOUT_S.get(req.get("cmd"), 2.0))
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
  gaitsync ctl mark "condition B start"
  gaitsync ctl tare all; gaitsync ctl zero left --angle 0
  gaitsync ctl set assist.mode impedance assist.kp_stance -1.5
  gaitsync ctl get assist.mode
""")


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
    except PermissionError:
        raise CliError(f"{path}: permission denied by the socket file's mode (its group is "
                       f"control.group: ask to be added to it)") from None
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
