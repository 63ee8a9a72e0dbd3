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


def ensure_debian(*specs: str) -> None:
    """Install COMMAND:PACKAGE pairs through tests/deps/ensure-debian.sh when missing;
    skip the test (with the script's reason) only when they cannot be had here."""
    import pathlib
    import shutil
    import subprocess
    if all(shutil.which(s.split(":", 1)[0]) for s in specs):
        return
    script = pathlib.Path(__file__).resolve().parent / "deps" / "ensure-debian.sh"
    r = subprocess.run([str(script), *specs], capture_output=True, text=True)
    if r.returncode == 3:
        pytest.skip(r.stderr.strip().splitlines()[-1])
    assert r.returncode == 0, r.stderr
