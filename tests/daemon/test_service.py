"""config/gaitsync.service passes `systemd-analyze verify` and has what the issue
asks: Type=notify, WatchdogSec, Restart=on-failure, real-time limits, hardening."""
from __future__ import annotations

import configparser
import pathlib
import shutil
import subprocess
import sys

from tests.envskip import ensure_debian

UNIT = pathlib.Path(__file__).resolve().parents[2] / "config" / "gaitsync.service"


def _service() -> configparser.SectionProxy:
    cp = configparser.ConfigParser(strict=False, interpolation=None)
    cp.optionxform = str   # type: ignore[assignment]
    cp.read_string(UNIT.read_text())
    return cp["Service"]


def test_unit_has_the_required_settings():
    s = _service()
    assert s["Type"] == "notify"
    assert s["Restart"] == "on-failure"
    assert s["WatchdogSec"] == "2s"
    assert s["LimitRTPRIO"] and s["LimitMEMLOCK"] == "infinity"
    assert s["RestrictRealtime"] == "no"             # the RT thread needs SCHED_FIFO
    for key in ("NoNewPrivileges", "ProtectSystem", "PrivateDevices", "ProtectHome",
                "RestrictAddressFamilies", "SystemCallFilter", "MemoryDenyWriteExecute"):
        assert key in s, key


def test_systemd_analyze_verify(tmp_path):
    ensure_debian("systemd-analyze:systemd")
    unit = tmp_path / "gaitsync.service"
    text = UNIT.read_text()
    installed = pathlib.Path("/usr/local/bin/gaitsync")
    if not installed.exists():
        # verify checks that ExecStart exists: point it at this checkout's entry point
        text = text.replace(str(installed), str(pathlib.Path(sys.executable).with_name("gaitsync")))
    unit.write_text(text)
    r = subprocess.run([shutil.which("systemd-analyze"), "verify", str(unit)],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert "gaitsync.service" not in r.stderr, r.stderr    # no warning about our unit


def test_a_config_error_is_not_restarted_a_bus_error_is(tmp_path):
    """The unit restarts exit 1 (Restart=on-failure) but not exit 2
    (RestartPreventExitStatus=2): the daemon exits 2 for a config error, which a restart
    cannot fix, and 1 when the bus will not open (e.g. can0 not up yet at boot)."""
    assert _service()["RestartPreventExitStatus"] == "2"
    from gaitsync.demo import gaitsync_cmd
    example = (UNIT.parent / "gaitsync.toml").read_text()
    conf = example.replace('url = "unix:/run/gaitsync/can0.sock"',
                           f'url = "unix:{tmp_path}/no-hub.sock"', 1)
    conf = conf.replace('dir = "/var/log/gaitsync"', f'dir = "{tmp_path}"', 1)
    conf = conf.replace('socket = "/run/gaitsync/ctl.sock"', f'socket = "{tmp_path}/ctl.sock"', 1)
    cases = {1: ("no-bus.toml", conf, "gaitsync: error: bus.url = "),
             2: ("bad.toml", conf.replace("hb_timeout_ms = 300", "hb_timeout_ms = 50", 1),
                 "gaitsync: error: supervisor.hb_timeout_ms = 50")}
    for code, (name, text, line) in cases.items():
        (tmp_path / name).write_text(text)
        r = subprocess.run(gaitsync_cmd() + ["run", "--config", str(tmp_path / name)],
                           capture_output=True, text=True, timeout=60)
        assert r.returncode == code, (name, r.returncode, r.stderr)
        assert r.stderr.strip().splitlines()[-1].startswith(line), r.stderr
