"""Fixtures for the bus tests: a hub process, an in-process hub, peer processes."""
from __future__ import annotations

import os
import pathlib
import select
import shutil
import signal
import subprocess
import sys
import tempfile
import threading

import pytest

HERE = pathlib.Path(__file__).resolve().parent
PEER = HERE / "peer.py"
GAITSYNC = [str(pathlib.Path(sys.executable).with_name("gaitsync"))]


class HubProcess:
    """``gaitsync bus --socket PATH`` in a child process."""

    def __init__(self, path: str, *extra: str):
        self.path = path
        self.proc = subprocess.Popen([*GAITSYNC, "bus", "--socket", path, *extra],
                                     stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        line = _readline(self.proc.stderr, 10.0)
        if "hub on" not in line:
            self.proc.kill()
            raise RuntimeError(f"hub did not start: {line!r} {self.proc.stderr.read()}")

    def stop(self, sig=signal.SIGTERM) -> tuple[int, str, str]:
        if self.proc.poll() is None:
            self.proc.send_signal(sig)
        out, err = self.proc.communicate(timeout=10)
        return self.proc.returncode, out, err


def _readline(stream, timeout: float) -> str:
    ready, _, _ = select.select([stream], [], [], timeout)
    return stream.readline() if ready else ""


class Peer:
    """tests/bus/peer.py in a child process."""

    def __init__(self, *args: str):
        self.proc = subprocess.Popen([sys.executable, str(PEER), *map(str, args)],
                                     stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)

    def wait_ready(self, timeout: float = 10.0) -> None:
        line = _readline(self.proc.stdout, timeout)
        if line.strip() != "READY":
            self.proc.kill()
            raise RuntimeError(f"peer not ready: {line!r} {self.proc.stderr.read()}")

    def result(self, timeout: float = 60.0) -> list[str]:
        out, err = self.proc.communicate(timeout=timeout)
        assert self.proc.returncode == 0, err
        return out.splitlines()


@pytest.fixture
def sock_dir():
    # AF_UNIX paths are limited to 107 bytes: keep them short
    d = tempfile.mkdtemp(prefix="gsbus", dir="/tmp")
    yield d
    shutil.rmtree(d, ignore_errors=True)


@pytest.fixture
def hub(sock_dir):
    h = HubProcess(os.path.join(sock_dir, "hub.sock"))
    yield h
    h.stop()


class InprocHub:
    """The C hub in a thread of this process (GIL released while it waits), so a
    test can read its counters; members may still be other processes."""

    def __init__(self, path: str, **kw):
        from gaitsync.bus.hub import Hub
        self.hub = Hub(path, **kw)
        self.path = path
        self._thread = threading.Thread(target=self._loop, daemon=True)
        self._thread.start()

    def _loop(self):
        while self.hub.run(0.2) != 1:
            pass

    def stop(self) -> dict:
        if self._thread.is_alive():
            self.hub.stop()
            self._thread.join(5)
        return self.hub.stats()

    def close(self):
        self.stop()
        self.hub.close()


@pytest.fixture
def inproc_hub(sock_dir):
    hubs = []

    def make(**kw):
        h = InprocHub(os.path.join(sock_dir, f"in{len(hubs)}.sock"), **kw)
        hubs.append(h)
        return h

    yield make
    for h in hubs:
        h.close()
