"""Foxglove WebSocket protocol clients for the live view's tests.

``Viewer``: what Foxglove does, with the ``websockets`` package offering the published
subprotocols (``foxglove.sdk.v1``, which foxglove-sdk 0.30 requires, and
``foxglove.websocket.v1``, whose messages it speaks: docs/spec.md of
foxglove/ws-protocol): read
``serverInfo`` and ``advertise``, ``subscribe`` to topics, decode each binary Message
Data frame (opcode 0x01: subscription id u32, log time u64, payload) with the
advertised schema: ``ros2msg`` through mcap-ros2-support's CDR decoder (independent
of our reader), ``json`` with the json module. Runs in a thread, keeps every message.

``StuckViewer``: a client that subscribes and then never reads again (a frozen or
vanished laptop that keeps its TCP connection open), on a raw socket with a small
receive buffer so the server's buffers fill as they would over a slow link.
"""
from __future__ import annotations

import base64
import json
import os
import socket
import struct
import threading
import time
from typing import Any

SUBPROTOCOLS = ["foxglove.sdk.v1", "foxglove.websocket.v1"]


class Viewer:
    def __init__(self, url: str, topics: list[str]):
        self.url = url
        self.topics = topics
        self.channels: dict[int, dict[str, Any]] = {}
        self.server_info: dict[str, Any] = {}
        self.messages: dict[str, list[tuple[float, int, Any]]] = {t: [] for t in topics}
        self.errors: list[str] = []
        self._stop = threading.Event()
        self._ready = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()
        if not self._ready.wait(10):
            raise AssertionError(f"{url}: no advertise within 10 s ({self.errors})")

    def _run(self) -> None:
        from mcap_ros2._dynamic import generate_dynamic
        from websockets.sync.client import connect
        decoders: dict[int, Any] = {}
        subs: dict[int, str] = {}
        try:
            with connect(self.url, subprotocols=SUBPROTOCOLS, max_size=None,
                         open_timeout=10) as ws:
                while not self._stop.is_set():
                    try:
                        frame = ws.recv(timeout=0.2)
                    except TimeoutError:
                        continue
                    if isinstance(frame, str):
                        msg = json.loads(frame)
                        if msg["op"] == "serverInfo":
                            self.server_info = msg
                        elif msg["op"] == "advertise":
                            req = []
                            for ch in msg["channels"]:
                                self.channels[ch["id"]] = ch
                                if ch["topic"] not in self.topics:
                                    continue
                                sid = len(subs) + 1
                                subs[sid] = ch["topic"]
                                if ch["encoding"] == "cdr":
                                    decoders[sid] = generate_dynamic(ch["schemaName"],
                                                                     ch["schema"])[ch["schemaName"]]
                                req.append({"id": sid, "channelId": ch["id"]})
                            ws.send(json.dumps({"op": "subscribe", "subscriptions": req}))
                            self._ready.set()
                        continue
                    op, sid, t_ns = frame[0], *struct.unpack_from("<IQ", frame, 1)
                    if op != 0x01 or sid not in subs:
                        continue
                    payload = frame[13:]
                    dec = decoders.get(sid)
                    obj = dec(payload) if dec else json.loads(payload)
                    self.messages[subs[sid]].append((time.monotonic(), t_ns, obj))
        except Exception as exc:            # reported by the test
            self.errors.append(f"{type(exc).__name__}: {exc}")
            self._ready.set()

    def close(self) -> None:
        self._stop.set()
        self._thread.join(5)


class StuckViewer:
    """Subscribes to ``topic`` and then never reads."""

    def __init__(self, port: int, topic: str = "/tick", rcvbuf: int = 4096):
        self.sock = socket.socket()
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, rcvbuf)
        self.sock.settimeout(5)
        self.sock.connect(("127.0.0.1", port))
        key = base64.b64encode(os.urandom(16)).decode()
        self.sock.sendall((f"GET / HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\nUpgrade: websocket\r\n"
                           f"Connection: Upgrade\r\nSec-WebSocket-Key: {key}\r\n"
                           f"Sec-WebSocket-Version: 13\r\nSec-WebSocket-Protocol: {', '.join(SUBPROTOCOLS)}"
                           f"\r\n\r\n").encode())
        head = b""
        while b"\r\n\r\n" not in head:
            head += self.sock.recv(1)
        assert b" 101 " in head.split(b"\r\n", 1)[0], head
        channel = None
        while channel is None:                   # serverInfo, then advertise
            msg = json.loads(self._read_frame())
            if msg.get("op") == "advertise":
                channel = next(c["id"] for c in msg["channels"] if c["topic"] == topic)
        self._send_text(json.dumps({"op": "subscribe", "subscriptions": [
            {"id": 1, "channelId": channel}]}))

    def _read_exact(self, n: int) -> bytes:
        out = b""
        while len(out) < n:
            chunk = self.sock.recv(n - len(out))
            if not chunk:
                raise ConnectionError("server closed")
            out += chunk
        return out

    def _read_frame(self) -> bytes:
        b0, b1 = self._read_exact(2)
        n = b1 & 0x7F
        if n == 126:
            n = struct.unpack(">H", self._read_exact(2))[0]
        elif n == 127:
            n = struct.unpack(">Q", self._read_exact(8))[0]
        return self._read_exact(n)

    def _send_text(self, text: str) -> None:
        data = text.encode()
        mask = os.urandom(4)
        n = len(data)
        head = bytes([0x81]) + (bytes([0x80 | n]) if n < 126 else bytes([0x80 | 126]) +
                                struct.pack(">H", n))
        self.sock.sendall(head + mask + bytes(b ^ mask[i % 4] for i, b in enumerate(data)))

    def close(self) -> None:
        self.sock.close()


def layout_paths(text):
    """Every message path of a layout file: (topic, field path)."""
    import json
    import re
    found = []

    def walk(x):
        if isinstance(x, dict):
            for k, v in x.items():
                if k in ("value", "topicPath") and isinstance(v, str) and v.startswith("/"):
                    found.append(v)
                walk(v)
        elif isinstance(x, list):
            for v in x:
                walk(v)
    walk(json.loads(text))
    out = []
    for p in found:
        m = re.match(r"^(/tick|/daemon/status|/daemon/params|/marks)(?:\.(.*))?$", p)
        assert m, p
        out.append((m.group(1), m.group(2) or ""))
    return out
