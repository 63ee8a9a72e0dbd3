"""Bus URLs: one string picks the CAN transport everywhere (C core, devices, tools).

Grammar (``SCHEME:REST``, no spaces)::

    unix:PATH          the gaitsync userspace hub at socket PATH
                       (started by ``gaitsync bus --socket PATH``), e.g.
                       unix:/run/gaitsync/can0.sock, unix:./gs.sock
    socketcan:IFNAME   a SocketCAN interface, e.g. socketcan:can0, socketcan:vcan0
    virtual:CHANNEL    python-can's in-process virtual bus (Python tests only;
                       the C core does not know it), e.g. virtual:test1

``open_bus(url, **kw)`` returns a python-can bus; keyword arguments
(``receive_own_messages``, ``can_filters``, ...) go to python-can.
"""
from __future__ import annotations

from typing import Any

import can

__all__ = ["SCHEMES", "BusUrlError", "open_bus", "parse_url"]

SCHEMES = ("unix", "socketcan", "virtual")
_IFNAMSIZ = 16
_UNIX_PATH_MAX = 107      # sun_path is 108 bytes including the NUL


class BusUrlError(ValueError):
    """A malformed bus URL or an unknown transport."""


def parse_url(url: str) -> tuple[str, str]:
    """Split and check ``url``: returns (scheme, rest) or raises BusUrlError."""
    if not isinstance(url, str) or ":" not in url:
        raise BusUrlError(
            f"bus URL {url!r}: expected SCHEME:REST with SCHEME one of {', '.join(SCHEMES)}"
            " (e.g. unix:/run/gaitsync/can0.sock, socketcan:can0)")
    scheme, rest = url.split(":", 1)
    if scheme not in SCHEMES:
        raise BusUrlError(f"bus URL {url!r}: unknown transport {scheme!r} "
                          f"(known: {', '.join(SCHEMES)})")
    if not rest:
        raise BusUrlError(f"bus URL {url!r}: nothing after '{scheme}:'")
    if scheme == "socketcan" and (len(rest) >= _IFNAMSIZ or "/" in rest or " " in rest):
        raise BusUrlError(f"bus URL {url!r}: {rest!r} is not an interface name")
    if scheme == "unix" and len(rest.encode()) > _UNIX_PATH_MAX:
        raise BusUrlError(f"bus URL {url!r}: socket path longer than {_UNIX_PATH_MAX} bytes")
    return scheme, rest


def open_bus(url: str, **kw: Any) -> can.BusABC:
    """Open the python-can bus named by ``url`` (see the module docstring)."""
    scheme, rest = parse_url(url)
    if scheme == "unix":
        from gaitsync.bus.plugin import GaitsyncBus
        return GaitsyncBus(channel=rest, **kw)
    if scheme == "socketcan":
        return can.Bus(interface="socketcan", channel=rest, **kw)
    return can.Bus(interface="virtual", channel=rest, **kw)
