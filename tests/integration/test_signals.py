"""Signals with a real bus and daemon (no nodes: it waits for them): a second SIGTERM
right after the first is an immediate safe stop, exit 0, recorded in the log. Over the
userspace hub here, over the kernel's vcan0 in tests/vm's HIL guest (rig.OverVcan)."""
from __future__ import annotations

import contextlib
import pathlib
import signal
import subprocess
import tempfile
import time

import pytest

from gaitsync import logschema as ls
from gaitsync.demo import gaitsync_cmd, write_config
from gaitsync.tools.logread import open_log

from .rig import OverHub, OverVcan

pytestmark = pytest.mark.timeout(120)


class TestSignalsOverHub(OverHub):
    def test_second_sigterm_is_an_immediate_safe_stop(self, tmp_path):
        socks = pathlib.Path(tempfile.mkdtemp(prefix="gssig-"))
        with contextlib.ExitStack() as stack:
            url = self.bus_url(socks, stack)
            t0 = time.monotonic()
            cfg = write_config(tmp_path, socks, 500, overrides={"url": f'"{url}"'})
            d = subprocess.Popen(gaitsync_cmd() + ["run", "--config", str(cfg)],
                                 stderr=subprocess.PIPE, text=True)
            while not (socks / "ctl.sock").exists() and time.monotonic() - t0 < 60:
                time.sleep(0.02)
            time.sleep(0.5)
            d.send_signal(signal.SIGTERM)
            # the second once the first is taken (a signal still pending merges with the
            # next: under QEMU TCG two SIGTERMs 2 ms apart reached the daemon as one)
            err = ""
            while "fading assistance out" not in err and time.monotonic() - t0 < 90:
                line = d.stderr.readline()
                if not line:
                    break
                err += line
            d.send_signal(signal.SIGTERM)
            rc = d.wait(20)
            err += d.stderr.read()
        assert rc == 0
        assert "second signal: immediate safe stop" in err
        dlog = open_log(tmp_path / "run.mcap")
        assert ls.STATE_NAMES[dlog.ticks["state"][-1]] == "safe_stop"
        assert all(dlog.ticks[f"joints.{j}.valve_mode"][-1] == 0 for j in range(dlog.n_joints))
        events = dlog.events
        assert any(e["kind"] == "fault" and e["fault"] == "op_stop" for e in events)


class TestSignalsOverVcan(OverVcan, TestSignalsOverHub):
    """The same test on the kernel's vcan0."""
