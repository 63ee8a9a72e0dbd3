"""Signals with a real hub and daemon (no nodes: it waits for them): a second SIGTERM
right after the first is an immediate safe stop, exit 0, recorded in the log."""
from __future__ import annotations

import pathlib
import signal
import subprocess
import tempfile
import time

import pytest

from gaitsync import logschema as ls
from gaitsync.demo import gaitsync_cmd, write_config
from gaitsync.mcaplog import read_messages

pytestmark = pytest.mark.timeout(120)


def test_second_sigterm_is_an_immediate_safe_stop(tmp_path):
    socks = pathlib.Path(tempfile.mkdtemp(prefix="gssig-"))
    hub = subprocess.Popen(gaitsync_cmd() + ["bus", "--socket", str(socks / "bus.sock")])
    try:
        t0 = time.monotonic()
        while not (socks / "bus.sock").exists() and time.monotonic() - t0 < 10:
            time.sleep(0.02)
        cfg = write_config(tmp_path, socks, 500)
        d = subprocess.Popen(gaitsync_cmd() + ["run", "--config", str(cfg)],
                             stderr=subprocess.PIPE, text=True)
        while not (socks / "ctl.sock").exists() and time.monotonic() - t0 < 20:
            time.sleep(0.02)
        time.sleep(0.5)
        d.send_signal(signal.SIGTERM)
        time.sleep(0.002)
        d.send_signal(signal.SIGTERM)
        rc = d.wait(20)
        err = d.stderr.read()
    finally:
        hub.send_signal(signal.SIGTERM)
        hub.wait(10)
    assert rc == 0
    assert "second signal: immediate safe stop" in err
    ticks = [m for t, _, m in read_messages(tmp_path / "run.mcap", {ls.TOPIC_TICK})]
    assert ticks[-1]["state_name"] == "safe_stop"
    assert all(j["valve_mode"] == 0 for j in ticks[-1]["joints"])
    events = [m for t, _, m in read_messages(tmp_path / "run.mcap", {ls.TOPIC_EVENTS})]
    assert any(e["kind"] == "fault" and e["fault"] == "op_stop" for e in events)
