"""Run a function as another uid: a real second (or third) user of the machine, for
the least-privilege tests of the control socket and the hub. Root only (setuid);
callers skip with tests.envskip.root_or_skip otherwise.

The uids and gids are made up for the test (the kernel checks numbers; a uid needs
no passwd entry), so nothing on the machine is changed."""
from __future__ import annotations

import json
import os
import time
from typing import Any, Callable

VIEWER_GID, OPERATOR_GID = 61101, 61102
VIEWER, OPERATOR, STRANGER = 61001, 61002, 61003


def as_uid(uid: int, groups: list[int], fn: Callable[[], Any],
           serve: Callable[[], None] | None = None, timeout: float = 20.0) -> Any:
    """``fn()`` in a forked process running as ``uid`` with ``groups`` (setgroups,
    setgid, setuid), while ``serve()`` runs here (e.g. a server's poll); what ``fn``
    returned (JSON-able), or {"peer": repr(exception)}."""
    r, w = os.pipe()
    pid = os.fork()
    if pid == 0:                                        # the other user
        try:
            os.close(r)
            os.setgroups(groups)
            os.setgid(groups[0] if groups else uid)
            os.setuid(uid)
            out = fn()
        except BaseException as exc:                    # noqa: BLE001 - reported back
            out = {"peer": repr(exc)}
        try:
            os.write(w, json.dumps(out).encode())
        finally:
            os._exit(0)
    os.close(w)
    t0 = time.monotonic()
    while os.waitpid(pid, os.WNOHANG) == (0, 0):
        if time.monotonic() - t0 > timeout:
            os.kill(pid, 9)
            os.waitpid(pid, 0)
            break
        if serve is not None:
            serve()
        time.sleep(0.002)
    data = b""
    while chunk := os.read(r, 65536):
        data += chunk
    os.close(r)
    return json.loads(data) if data else {"peer": "no answer (killed)"}


def seqpacket_requests(path: str, reqs: list[bytes]) -> list[dict]:
    """Each request on its own SOCK_SEQPACKET connection to ``path``: its JSON reply,
    {"connect": error class} or {"recv": error class}."""
    import socket
    out: list[dict] = []
    for req in reqs:
        s = socket.socket(socket.AF_UNIX, socket.SOCK_SEQPACKET)
        try:
            s.connect(path)
        except OSError as exc:
            out.append({"connect": exc.__class__.__name__})
            continue
        s.settimeout(5)
        try:
            s.send(req)
        except OSError:
            pass
        try:
            data = s.recv(4096)
            out.append(json.loads(data) if data else {"closed": True})
        except OSError as exc:
            out.append({"recv": exc.__class__.__name__})
        s.close()
    return out
