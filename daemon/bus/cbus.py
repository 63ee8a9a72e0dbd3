"""Python handle on the C transport (csrc/gs_can.h) for tools, tests and benchmarks.

The RT loop uses gs_can_* directly in C; this class is for everything else that
wants the very same frame path from Python::

    with CBus("unix:/tmp/gs.sock", filters=[(0x180, 0x780)], own_echo=False) as bus:
        bus.write(0x080, b"\\x01")
        got = bus.read(timeout_s=0.1)       # (can_id, dlc, data, t_ns) or None
"""
from __future__ import annotations

import os
import socket
from collections.abc import Sequence

from gaitsync._ffi import GsError, ffi, lib

__all__ = ["CBus", "GsError"]


class CBus:
    """An open gs_can bus (owns its gs_can_bus_t)."""

    def __init__(self, url: str, filters: Sequence[tuple[int, int]] = (), own_echo: bool = False):
        self.bus = ffi.new("gs_can_bus_t *")
        self._rx = ffi.new("gs_can_rx_t *")
        self._tx = ffi.new("struct can_frame *")
        flt = ffi.new("gs_can_filter_t[]", max(1, len(filters)))
        for i, (can_id, mask) in enumerate(filters):
            flt[i].can_id = can_id
            flt[i].can_mask = mask
        rc = lib.gs_can_open(self.bus, url.encode(), flt if filters else ffi.NULL,
                             len(filters), 1 if own_echo else 0)
        if rc != 0:
            err = ffi.errno
            raise GsError(rc, f"gs_can_open({url!r})"
                          + (f": {os.strerror(err)}" if rc == lib.GS_E_IO and err else ""))
        self.url = url

    @classmethod
    def adopt_fd(cls, fd: int, name: str = "fd") -> CBus:
        """A bus on an already connected socket that carries struct can_frame
        datagrams (a bare socketpair, for benchmarks). The fd is owned from now on."""
        self = cls.__new__(cls)
        self.bus = ffi.new("gs_can_bus_t *")
        self._rx = ffi.new("gs_can_rx_t *")
        self._tx = ffi.new("struct can_frame *")
        os.set_blocking(fd, False)
        sock = socket.socket(fileno=fd)
        sock.setsockopt(socket.SOL_SOCKET, 35, 1)       # SO_TIMESTAMPNS, as gs_can_unix_open
        sock.detach()
        self.bus.fd = fd
        self.bus.kind = lib.GS_CAN_KIND_UNIX
        self.url = name
        return self

    def write(self, can_id: int, data: bytes = b"", dlc: int | None = None) -> int:
        """Write one frame (can_id may carry CAN_EFF/RTR flags). Returns the gs_err_t:
        0, GS_E_AGAIN (full, counted) or raises on GS_E_CLOSED / GS_E_IO / GS_E_FRAME."""
        f = self._tx
        f.can_id = can_id
        f.len = len(data) if dlc is None else dlc
        ffi.memmove(f.data, data.ljust(8, b"\0")[:8], 8)
        rc = lib.gs_can_write(self.bus, f)
        if rc not in (0, lib.GS_E_AGAIN):
            raise GsError(rc, f"gs_can_write on {self.url}")
        return rc

    def read(self, timeout_s: float = 0.0) -> tuple[int, int, bytes, int] | None:
        """(can_id, dlc, data, t_ns) of the next frame (data empty for remote frames),
        None after timeout_s without one."""
        rc = lib.gs_can_read(self.bus, self._rx)
        if rc == 0 and timeout_s > 0:
            # readable may mean an error frame only (counted, not returned): wait on
            deadline = lib.gs_can_now_ns() + int(timeout_s * 1e9)
            while rc == 0:
                left = deadline - lib.gs_can_now_ns()
                if left <= 0 or lib.gs_can_wait(self.bus, left) <= 0:
                    break
                rc = lib.gs_can_read(self.bus, self._rx)
        if rc < 0:
            raise GsError(rc, f"gs_can_read on {self.url}")
        if rc == 0:
            return None
        f = self._rx.frame
        data = b"" if f.can_id & 0x40000000 else bytes(ffi.buffer(f.data, 8))[: f.len]
        return f.can_id, f.len, data, self._rx.t_ns

    def reopen(self) -> None:
        """Open the same URL again (after the hub went away); raises GsError."""
        rc = lib.gs_can_reopen(self.bus)
        if rc != 0:
            raise GsError(rc, f"gs_can_reopen({self.url!r})")

    def fileno(self) -> int:
        return self.bus.fd

    @property
    def counters(self) -> dict[str, int]:
        b = self.bus
        return {k: getattr(b, k) for k in ("rx_frames", "tx_frames", "rx_dropped", "tx_dropped",
                                           "rx_error_frames", "rx_malformed", "err_flags")}

    def close(self) -> None:
        lib.gs_can_close(self.bus)

    def __enter__(self) -> CBus:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
