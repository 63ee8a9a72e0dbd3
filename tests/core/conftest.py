"""A real userspace CAN hub for the loop tests."""
from __future__ import annotations

import pathlib
import signal
import subprocess
import tempfile
import time

import pytest

from gaitsync.demo import gaitsync_cmd


@pytest.fixture
def hub():
    socks = pathlib.Path(tempfile.mkdtemp(prefix="gsloop-"))
    path = socks / "bus.sock"
    p = subprocess.Popen(gaitsync_cmd() + ["bus", "--socket", str(path)])
    t0 = time.monotonic()
    while not path.exists() and time.monotonic() - t0 < 10:
        time.sleep(0.02)
    yield path
    p.send_signal(signal.SIGTERM)
    p.wait(10)
