"""Every environment-dependent skip in one place, each with its reason."""
from __future__ import annotations

import socket

import pytest


def _has_af_can() -> bool:
    try:
        s = socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW)
    except (OSError, AttributeError):
        return False
    s.close()
    return True


HAS_AF_CAN = _has_af_can()

needs_af_can = pytest.mark.skipif(
    not HAS_AF_CAN, reason="this kernel has no SocketCAN (AF_CAN socket creation failed)"
)
