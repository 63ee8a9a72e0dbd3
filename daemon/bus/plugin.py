"""python-can interface ``gaitsync``: a member of the userspace CAN hub.

``can.Bus(interface="gaitsync", channel="/run/gaitsync/can0.sock")`` connects to a
hub started with ``gaitsync bus --socket /run/gaitsync/can0.sock``. It speaks the
hub's wire format (see csrc/gs_hub.h): an optional hello datagram carrying the
receive filters and the own-echo choice (applied by the hub, like kernel filters
on SocketCAN), then one exact ``struct can_frame`` (16 bytes) per datagram.

So python-can's own tools work on the hub::

    python -m can.logger -i gaitsync -c /tmp/gs.sock -f out.log
    python -m can.player -i gaitsync -c /tmp/gs.sock out.log

Errors follow python-can: ``CanInitializationError`` when no hub listens at the
path, ``CanOperationError`` when the hub goes away or the send queue stays full.
"""
from __future__ import annotations

import errno
import os
import select
import socket
import struct
import time
from collections.abc import Sequence
from typing import Any

import can

__all__ = [
    "CAN_MTU",
    "HELLO_MAGIC",
    "HELLO_OWN_ECHO",
    "HELLO_VERSION",
    "WELCOME_MAGIC",
    "REFUSAL_MAGIC",
    "GaitsyncBus",
    "is_welcome",
    "pack_frame",
    "pack_hello",
    "unpack_frame",
]

# linux/can.h
CAN_EFF_FLAG = 0x80000000
CAN_RTR_FLAG = 0x40000000
CAN_ERR_FLAG = 0x20000000
CAN_SFF_MASK = 0x000007FF
CAN_EFF_MASK = 0x1FFFFFFF
CAN_MTU = 16
_FRAME = struct.Struct("=IB3x8s")          # struct can_frame: can_id, len, pad*3, data[8]

# csrc/gs_hub.h (tests/bus/test_wire.py checks these against the C header)
HELLO_MAGIC = 0x42485347                    # "GSHB" little-endian
HELLO_VERSION = 1
HELLO_OWN_ECHO = 1
WELCOME_MAGIC = 0x57485347                  # "GSHW": the hub's answer to a hello
REFUSAL_MAGIC = 0x52485347                  # "GSHR": the hub refuses this peer (gs_hub.h)
WELCOME_TIMEOUT_S = 2.0
REJOIN_S = 0.1                               # rejoin=True: try a gone hub again this often
_HELLO = struct.Struct("=IHHI")
_FILTER = struct.Struct("=II")
_TIMESPEC = struct.Struct("=qq")
SO_TIMESTAMPNS = getattr(socket, "SO_TIMESTAMPNS", 35)
_ANC = socket.CMSG_SPACE(_TIMESPEC.size)
MAX_FILTERS = 32                            # GS_MAX_CAN_FILTERS


def pack_frame(msg: can.Message) -> bytes:
    """The exact struct can_frame bytes of a classic CAN message."""
    if msg.is_fd:
        raise can.CanOperationError("the gaitsync hub carries classic CAN frames only")
    if msg.dlc > 8 or len(msg.data) > 8:
        raise can.CanOperationError(f"data length {len(msg.data)} > 8")
    can_id = msg.arbitration_id & (CAN_EFF_MASK if msg.is_extended_id else CAN_SFF_MASK)
    if msg.is_extended_id:
        can_id |= CAN_EFF_FLAG
    if msg.is_remote_frame:
        can_id |= CAN_RTR_FLAG
    if msg.is_error_frame:
        can_id |= CAN_ERR_FLAG
    return _FRAME.pack(can_id, msg.dlc, bytes(msg.data).ljust(8, b"\0"))


def unpack_frame(raw: bytes, timestamp: float, channel: Any = None) -> can.Message:
    """A can.Message from exact struct can_frame bytes."""
    can_id, length, data = _FRAME.unpack(raw)
    ext = bool(can_id & CAN_EFF_FLAG)
    rtr = bool(can_id & CAN_RTR_FLAG)
    return can.Message(
        timestamp=timestamp,
        arbitration_id=can_id & (CAN_EFF_MASK if ext else CAN_SFF_MASK),
        is_extended_id=ext,
        is_remote_frame=rtr,
        is_error_frame=bool(can_id & CAN_ERR_FLAG),
        dlc=length,
        data=b"" if rtr else data[:length],
        channel=channel,
        is_rx=True,
    )


def pack_hello(filters: Sequence[dict] | None, own_echo: bool) -> bytes:
    """Hello datagram: python-can filter dicts (SocketCAN semantics) and echo flag."""
    pairs = []
    for flt in filters or ():
        can_id = int(flt["can_id"])
        mask = int(flt["can_mask"])
        if "extended" in flt:                  # as python-can's socketcan interface
            if flt["extended"]:
                can_id |= CAN_EFF_FLAG
                mask |= CAN_EFF_FLAG
            else:
                mask |= CAN_EFF_FLAG
        pairs.append((can_id & 0xFFFFFFFF, mask & 0xFFFFFFFF))
    if len(pairs) > MAX_FILTERS:
        raise can.CanInitializationError(f"{len(pairs)} filters > {MAX_FILTERS}")
    head = _HELLO.pack(HELLO_MAGIC, HELLO_VERSION, HELLO_OWN_ECHO if own_echo else 0,
                       len(pairs))
    return head + b"".join(_FILTER.pack(i, m) for i, m in pairs)


def is_welcome(raw: bytes) -> bool:
    """The hub's 12-byte answer to a hello (gs_hub_welcome_t)."""
    return len(raw) == _HELLO.size and _HELLO.unpack(raw)[0] == WELCOME_MAGIC


def refused_uid(raw: bytes) -> int | None:
    """The uid named by the hub's refusal (gs_hub_refusal_t), None if ``raw`` is not one."""
    if len(raw) != _HELLO.size:
        return None
    magic, _version, _reason, uid = _HELLO.unpack(raw)
    return uid if magic == REFUSAL_MAGIC else None


class GaitsyncBus(can.BusABC):
    """A python-can bus on the gaitsync userspace hub (AF_UNIX SOCK_SEQPACKET)."""

    def __init__(self, channel: str, can_filters: Sequence[dict] | None = None,
                 receive_own_messages: bool = False, rejoin: bool = False,
                 **kwargs: Any) -> None:
        """``rejoin``: when the hub goes away, keep going like a node on a cable that
        was unplugged: ``recv`` returns nothing, ``send`` drops (counted in
        ``tx_lost``), and every REJOIN_S the bus tries to join a hub at the same path
        again (``rejoined`` counts the successes). Without it (default) the loss is a
        ``CanOperationError``."""
        if not channel:
            raise can.CanInitializationError(
                "gaitsync interface needs channel=PATH of the hub socket")
        self.channel = self._path = os.fspath(channel)
        self.channel_info = f"gaitsync hub {self._path}"
        self._own_echo = bool(receive_own_messages)
        self.rx_dropped = 0          # frames the hub dropped for this member (its notices)
        self._rejoin = bool(rejoin)
        self._away = False           # rejoin: the hub went away, not joined again yet
        self._next_try = 0.0
        self.tx_lost = 0             # rejoin: frames sent while away
        self.rejoined = 0
        self._hub_filters: Sequence[dict] | None = can_filters
        self._sock: socket.socket | None = None
        self._sock = self._connect()
        super().__init__(channel=channel, can_filters=can_filters, **kwargs)
        self._hello_sent = False
        try:
            self._send_hello()
            self._wait_welcome()
        except can.CanInitializationError:
            self._sock.close()
            self._sock = None
            self._is_shutdown = True        # nothing for BusABC to shut down
            raise

    def _connect(self) -> socket.socket:
        sock = socket.socket(socket.AF_UNIX, socket.SOCK_SEQPACKET)
        try:
            sock.connect(self._path)
        except OSError as exc:
            sock.close()
            raise can.CanInitializationError(
                f"no gaitsync hub at {self._path}: {exc.strerror or exc}",
                error_code=exc.errno) from None
        sock.setblocking(False)
        # kernel receive stamps (when the hub queued the frame), as python-can's
        # socketcan interface does
        sock.setsockopt(socket.SOL_SOCKET, SO_TIMESTAMPNS, 1)
        return sock

    def _send_hello(self) -> None:
        try:
            self._sock.send(pack_hello(self._hub_filters, self._own_echo))
        except OSError as exc:
            raise can.CanInitializationError(
                f"gaitsync hub {self._path} refused the connection (full?): "
                f"{exc.strerror or exc}") from None
        self._hello_sent = True

    def _wait_welcome(self, timeout: float = WELCOME_TIMEOUT_S) -> None:
        # Once the hub answers, this member is subscribed with its filters (as a bound
        # vcan socket is); frames before the answer predate the filters: dropped.
        deadline = time.monotonic() + timeout
        while True:
            remaining = deadline - time.monotonic()
            ready = select.select([self._sock], [], [], max(0.0, remaining))[0]
            if not ready:
                self._sock.close()
                raise can.CanInitializationError(
                    f"gaitsync hub {self._path} did not answer within {timeout} s")
            try:
                raw = self._sock.recv(256)
            except BlockingIOError:
                continue
            except OSError as exc:
                raise can.CanInitializationError(
                    f"gaitsync hub {self._path} refused the connection (full?): "
                    f"{exc.strerror or exc}") from None
            if not raw:
                raise can.CanInitializationError(
                    f"gaitsync hub {self._path} refused the connection (full?)")
            if is_welcome(raw):
                return
            uid = refused_uid(raw)
            if uid is not None:
                raise can.CanInitializationError(
                    f"gaitsync hub {self._path} refused uid {uid}: not root, the hub's uid or "
                    f"in its group (gaitsync bus --group)", error_code=errno.EACCES)

    def _apply_filters(self, filters: Sequence[dict] | None) -> None:
        # The hub filters (kernel-filter semantics); python-can re-checks in software,
        # which is idempotent. Called once by BusABC.__init__ before the hello is sent.
        self._hub_filters = filters
        if self._sock is not None and getattr(self, "_hello_sent", False):
            self._send_hello()

    def fileno(self) -> int:
        return self._sock.fileno() if self._sock is not None else -1

    def _gone(self, what: str) -> can.CanOperationError:
        return can.CanOperationError(f"gaitsync hub {self._path} went away ({what})")

    def _lost(self, what: str) -> None:
        """The hub went away: raise, or (rejoin) carry on without it."""
        if not self._rejoin:
            raise self._gone(what)
        if self._sock is not None:
            self._sock.close()
        self._sock = None
        self._away = True
        self._next_try = time.monotonic()

    def _try_rejoin(self) -> bool:
        """One attempt (at most every REJOIN_S) to join a hub at the path again."""
        now = time.monotonic()
        if now < self._next_try:
            return False
        self._next_try = now + REJOIN_S
        try:
            self._sock = self._connect()
            self._send_hello()
            self._wait_welcome(REJOIN_S)
        except can.CanInitializationError:
            if self._sock is not None:
                self._sock.close()
            self._sock = None
            return False
        self._away = False
        self.rejoined += 1
        return True

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        if self._away and not self._try_rejoin():
            wait = REJOIN_S if timeout is None else min(timeout, REJOIN_S)
            time.sleep(max(0.0, min(wait, self._next_try - time.monotonic())))
            return None, False
        if self._sock is None:
            raise can.CanOperationError("bus is shut down")
        deadline = None if timeout is None else time.monotonic() + timeout
        while True:
            try:
                raw, anc, _flags, _addr = self._sock.recvmsg(256, _ANC)
            except BlockingIOError:
                remaining = None if deadline is None else deadline - time.monotonic()
                if remaining is not None and remaining <= 0:
                    return None, False
                try:
                    ready, _, _ = select.select([self._sock], [], [], remaining)
                except InterruptedError:
                    continue
                if not ready:
                    return None, False
                continue
            except OSError as exc:
                self._lost(exc.strerror or str(exc))
                return None, False
            if not raw:
                self._lost("connection closed")
                return None, False
            if is_welcome(raw):
                continue                     # answer to a later hello (set_filters)
            if len(raw) != CAN_MTU:
                raise can.CanOperationError(
                    f"gaitsync hub {self._path} sent {len(raw)} bytes, not a struct can_frame")
            stamp = None
            for level, kind, data in anc:
                if level == socket.SOL_SOCKET and kind == SO_TIMESTAMPNS:
                    sec, nsec = _TIMESPEC.unpack(data[:_TIMESPEC.size])
                    stamp = sec + nsec * 1e-9
            msg = unpack_frame(raw, stamp if stamp is not None else time.time(), self.channel)
            if (msg.is_error_frame and msg.arbitration_id & 0x04 and len(msg.data) == 8
                    and msg.data[1] & 0x01):     # CAN_ERR_CRTL, CAN_ERR_CRTL_RX_OVERFLOW
                # the hub's overflow notice: frames it dropped for us (gs_hub.h)
                self.rx_dropped += int.from_bytes(msg.data[4:8], "little")
            return msg, False

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        if self._away and not self._try_rejoin():
            self.tx_lost += 1
            return
        if self._sock is None:
            raise can.CanOperationError("bus is shut down")
        raw = pack_frame(msg)
        deadline = None if timeout is None else time.monotonic() + timeout
        while True:
            try:
                self._sock.send(raw)
                return
            except BlockingIOError:
                # timeout None blocks until the hub takes it (python-can semantics)
                remaining = None if deadline is None else deadline - time.monotonic()
                if remaining is not None and remaining <= 0:
                    raise can.CanOperationError(
                        "gaitsync hub send queue full", error_code=errno.EAGAIN) from None
                try:
                    select.select([], [self._sock], [], remaining)
                except InterruptedError:
                    pass
            except OSError as exc:
                self._lost(exc.strerror or str(exc))
                self.tx_lost += 1
                return

    def shutdown(self) -> None:
        super().shutdown()
        self._away = False
        if self._sock is not None:
            self._sock.close()
            self._sock = None

    @staticmethod
    def _detect_available_configs() -> list[dict]:
        return []
