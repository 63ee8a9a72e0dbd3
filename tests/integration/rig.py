"""What the integration tests share to drive the real processes (hub + emulator + daemon
of ``gaitsync.demo.Processes``): the daemon's status, waiting for assistance, and a
systemd NOTIFY_SOCKET listener (an AF_UNIX datagram socket, as systemd's)."""
from __future__ import annotations

import pathlib
import shutil
import socket
import tempfile
import threading
import time

__all__ = ["status", "wait_assist", "NotifyListener", "RATE", "FADE_S", "RAMP_S", "SLEW",
           "LATE_ANSWER_FAULTS", "OverHub", "OverVcan"]

# The runs' config: the example config (its safety bounds too, in ticks) with these
# overrides. 500 Hz, not the example's 1 kHz: the emulated nodes (C node engine) keep up
# at 1 kHz, but at 1 kHz test_faults failed 2 of 4 runs on this machine under other
# suites (load 8-11): host stalls of the loop of 149 ticks and 271 ms, after which the
# oscillators did not re-converge within 30 s; the 1 kHz process test is claims' (#16).
RATE = 500
FADE_S = 0.5
RAMP_S = 0.5
SLEW = 400.0            # assist.tau_slew_nm_s of the example config
# the faults the emulated nodes cause when they answer late (a host that holds the
# emulator's process up): what a shared machine may raise on unfaulted walking
LATE_ANSWER_FAULTS = {"stale", "hb_lost", "emcy", "overrun"}


def status(procs) -> dict:
    """``gaitsync ctl status`` as a dict ({} while the socket does not answer)."""
    try:
        return procs.ctl_request({"cmd": "status"})
    except OSError:
        return {}


def wait_assist(procs, timeout: float) -> float:
    """Reset a safe stop, ask for assistance once ready; seconds until ``assist``."""
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        st = status(procs)
        if st.get("state") == "assist":
            return time.monotonic() - t0
        if st.get("state") == "safe_stop":
            procs.ctl_request({"cmd": "reset"})
        elif st.get("ready") and not st.get("assist_requested") and \
                st.get("state") in ("learning", "transparent"):
            procs.ctl_request({"cmd": "assist", "arg": "on"})
        time.sleep(0.05)
    raise AssertionError(f"not assisting within {timeout} s: {status(procs)}")


class NotifyListener:
    """A NOTIFY_SOCKET that reads continuously (a full datagram queue would drop pings);
    ``messages`` holds (CLOCK_MONOTONIC ns of receipt, text)."""

    def __init__(self) -> None:
        self._dir = pathlib.Path(tempfile.mkdtemp(prefix="gsnotify-"))
        self.path = self._dir / "notify.sock"
        self._sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
        self._sock.bind(str(self.path))
        self._sock.settimeout(0.2)
        self.messages: list[tuple[int, str]] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._listen, daemon=True)
        self._thread.start()

    def _listen(self) -> None:
        while not self._stop.is_set():
            try:
                data = self._sock.recv(4096)
            except (TimeoutError, OSError):
                continue
            self.messages.append((time.monotonic_ns(), data.decode()))

    def texts(self) -> list[str]:
        return [m for _, m in self.messages]

    def close(self) -> None:
        self._stop.set()
        self._thread.join()
        self._sock.close()
        shutil.rmtree(self._dir, ignore_errors=True)


class OverHub:
    """The transport of a test class (python-can's back2back_test.py pattern): ``BUS``
    None is our userspace hub (``gaitsync bus`` on a unix socket, started by the test);
    a subclass sets ``BUS = "socketcan:vcan0"`` to hold the same tests to the kernel's
    vcan (tests/vm's HIL guest, or a host with SocketCAN). ``bus_url(sock_dir)`` starts
    what the transport needs and returns the URL for the daemon and the emulator."""

    BUS: str | None = None

    def bus_url(self, sock_dir: pathlib.Path, stack) -> str:
        import subprocess

        from gaitsync.demo import gaitsync_cmd
        if self.BUS is not None:
            return self.BUS
        path = sock_dir / "bus.sock"
        hub = subprocess.Popen(gaitsync_cmd() + ["bus", "--socket", str(path)])

        def stop() -> None:
            hub.terminate()
            hub.wait(10)
        stack.callback(stop)
        t0 = time.monotonic()
        while not path.exists():
            assert hub.poll() is None and time.monotonic() - t0 < 10, "the hub did not start"
            time.sleep(0.02)
        return f"unix:{path}"


class OverVcan(OverHub):
    """The kernel's vcan0 (skipped where there is none: this machine's kernel has no CAN;
    ``make test-hil-vm`` runs these classes in a guest that has)."""

    BUS = "socketcan:vcan0"

    @staticmethod
    def setup_class() -> None:
        from tests.envskip import vcan0_or_skip
        vcan0_or_skip()
