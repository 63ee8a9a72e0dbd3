"""The daemon as users run it, on the real kernel: in the HIL guest (tests/vm/run-hil-vm.sh,
`make test-hil-vm`), a Debian bookworm controller PC booted with systemd as PID 1,
gaitsync installed by the README's commands (tests/vm/hil/install-controller.sh) and
the shipped unit unchanged.

The emulated orthosis runs on vcan0 through python-can's own `socketcan` interface
(`gaitsync emulate --bus socketcan:vcan0`), the daemon on `socketcan:vcan0` through the
C SocketCAN transport, started by `systemctl start gaitsync` as User=gaitsync. The
config is the example's with the two edits the README tells a user to make: the bus
URL and, because Python runs ~20x slower under TCG, the loop rate (RATE).

The tests run in order and share one guest (each step leaves the system as the next
expects): start -> READY, STATUS -> RT thread and hardening -> assist by an operator
-> systemctl stop (fade-out, exit 0, complete log) -> SIGSTOP (watchdog, restart,
valves vented meanwhile, no assistance until asked) -> a bad config (fails with its
error in the journal, no restart beyond StartLimitBurst).
"""
from __future__ import annotations

import json
import os
import pathlib
import re
import shutil
import signal
import subprocess
import time

import numpy as np
import pytest

if not os.environ.get("GS_IN_HIL_VM"):
    pytest.skip("runs inside the HIL guest under systemd: make test-hil-vm",
                allow_module_level=True)

from gaitsync import logschema as ls            # noqa: E402
from gaitsync.ctl import request               # noqa: E402
from gaitsync.tools.logread import open_log    # noqa: E402

SRC = pathlib.Path(__file__).resolve().parents[3]
OUT = pathlib.Path(os.environ.get("GS_HIL_OUT", "/tmp"))
UNIT = "gaitsync.service"
CONF = pathlib.Path("/etc/gaitsync/gaitsync.toml")
CTL = "/run/gaitsync/ctl.sock"
LOG_DIR = pathlib.Path("/var/log/gaitsync")
EMU_CTL = "/run/hil-emulator.ctl"
# The loop rate the guest sustains: under QEMU TCG the Python emulator needs 6.3 ms of
# CPU per tick (`gaitsync bench emulator --rate 200 --no-truth` in the guest; 0.54 ms
# natively): 200 Hz (5 ms) cannot be answered, 100 Hz leaves the vCPU ~35 % for the
# daemon and the tests (tests/vm/README.md, "The HIL guest").
RATE = 100
EMU_CONF = pathlib.Path("/run/hil-emulator.toml")
# The emulated valves' set-point watchdog: 200 ms (real valves and the emulator's
# default: 50 ms). Under TCG the guest's emulator (C engine, python-can on vcan0) and the
# daemon are starved now and then: one run with the default 50 ms (2026-12-24, host load
# ~5) saw RPDO silences of 52-122 ms at the valves (vent events' silent_s), 2709 SYNC gaps
# in 23150 SYNCs, 548 loop overruns, and 5 of 15 tests failed on the vents. The daemon's
# bounds stay the example config's.
EMU_EXTRA = "\n[emulator]\ntruth_every = 5\n[emulator.valve]\nwatchdog_s = 0.2\n"
CAP_SYS_NICE, CAP_IPC_LOCK = 23, 14
FADE_S = 1.0              # supervisor.fade_s of the example config
state: dict = {}          # what one step leaves for the next


def sh(*cmd: str, check: bool = True, timeout: float = 120, **kw) -> subprocess.CompletedProcess:
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, check=False, **kw)
    if check and r.returncode != 0:
        raise AssertionError(f"{' '.join(cmd)} -> {r.returncode}\n{r.stdout}{r.stderr}")
    return r


def show(*props: str) -> dict[str, str]:
    out = sh("systemctl", "show", UNIT, *(f"--property={p}" for p in props)).stdout
    return dict(line.split("=", 1) for line in out.splitlines() if "=" in line)


def cursor() -> str:
    out = sh("journalctl", "-n", "0", "--show-cursor", "--no-pager").stdout
    return out.strip().rsplit("cursor: ", 1)[-1]


def journal(after: str, unit: bool = True) -> str:
    args = ["journalctl", "--no-pager", "-o", "cat", f"--after-cursor={after}"]
    return sh(*args, *(["-u", UNIT] if unit else [])).stdout


def status() -> dict:
    try:
        return request(CTL, {"cmd": "status"})
    except OSError:
        return {}


def wait_for(what: str, cond, timeout: float, poll: float = 0.2):
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        v = cond()
        if v:
            return v
        time.sleep(poll)
    raise AssertionError(f"{what}: not within {timeout} s")


def main_pid() -> int:
    return int(show("MainPID")["MainPID"])


def rt_thread(pid: int) -> tuple[int, int, int]:
    """(tid, policy, rt_priority) of the process's SCHED_FIFO thread, else of its first."""
    found = []
    for task in sorted(pathlib.Path(f"/proc/{pid}/task").iterdir()):
        rest = task.joinpath("stat").read_text().rsplit(")", 1)[1].split()
        found.append((int(task.name), int(rest[38]), int(rest[37])))   # fields 41, 40
    fifo = [t for t in found if t[1] == os.SCHED_FIFO]
    return fifo[0] if fifo else found[0]


def proc_status(pid: int) -> dict[str, str]:
    text = pathlib.Path(f"/proc/{pid}/status").read_text()
    return dict(line.split(":\t", 1) for line in text.splitlines() if ":\t" in line)


# the faults a stalled guest raises by itself (tests/vm/README.md, "Limits of the guest").
# FORCE too: the guest's emulator (Python, python-can) reads the bus late when starved; one
# run (2026-12-25, host load from other jobs) had the emulated valve apply the daemon's
# set-points about a second late, the muscle filled on an old one to 340 N against 5 N
# commanded while the daemon already vented (truth.mcap), and the daemon safe-stopped on
# FORCE, as it must. The force loop itself is make test's (tests/core, tests/integration).
HOST_STALL_FAULTS = {"overrun", "emcy", "hb_lost", "stale", "force"}


def assist_by_operator(timeout: float = 120.0) -> float:
    """As an operator would: `gaitsync ctl assist on` once the estimators are ready;
    seconds until the supervisor assists."""
    t0 = time.monotonic()
    asked = False
    resets = 0
    while time.monotonic() - t0 < timeout:
        st = status()
        if st.get("state") == "assist":
            return time.monotonic() - t0
        # a safe stop that only the guest's own stalls explain (QEMU descheduled: a
        # 226 ms wake-up once, so overrun, the valves' watchdog EMCY, hb_lost): the
        # operator resets, as often as the timeout lets them (CI, host idle: three such
        # stops within 120 s of one session, the valves vented after 0.35 s without the
        # daemon's heartbeat; a cap of two ended the test); a stop with any other latched
        # fault is left alone and the timeout ends the test
        latched = set(st.get("faults_latched", "-").split(",")) - {"-"}
        if st.get("state") == "safe_stop" and latched <= HOST_STALL_FAULTS:
            print(f"operator: reset after a safe stop on {sorted(latched)} "
                  f"(max wake-up latency {st.get('max_latency_us')} us)")
            sh("gaitsync", "ctl", "reset")
            resets += 1
            time.sleep(0.5)                      # the loop takes it at its next tick
            continue
        if st.get("ready") and not st.get("assist_requested") and \
                st.get("state") in ("learning", "transparent"):
            sh("gaitsync", "ctl", "assist", "on")
            asked = True
        time.sleep(0.25)
    raise AssertionError(f"not assisting within {timeout} s (asked: {asked}, resets: "
                         f"{resets}): {status()}")


@pytest.fixture(scope="module")
def edited_config() -> pathlib.Path:
    """The README's edit of the installed example config: the bus URL, and here the
    loop rate; everything else (the supervisor's bounds) stays the example's."""
    text = CONF.read_text()
    text = re.sub(r'(?m)^url = "[^"]*"', 'url = "socketcan:vcan0"', text, count=1)
    text = re.sub(r"(?m)^rate_hz = \d+", f"rate_hz = {RATE}", text, count=1)
    CONF.write_text(text)
    return CONF


@pytest.fixture(scope="module")
def emulator(edited_config):
    """The emulated orthosis on vcan0 through python-can's socketcan interface, for the
    whole module (it keeps walking across daemon restarts, like the real orthosis).

    Started once the daemon is READY (the orthosis switched on after the controller
    booted): it shares the guest's one vCPU, and its idle poll loop alone takes ~3 % of
    a core natively (~50 % under TCG), which the daemon's first start-up (17 s of CPU
    under TCG, ~1.5 s natively) would otherwise share. Not niced: at nice 10 its
    heartbeats came late (hb_lost) whenever the daemon's Python side was busy. Through
    python-can (not the C frame I/O) it needs more CPU than one TCG vCPU leaves it beside
    the daemon (hb_lost, stale and the valves' own watchdog 10 s into learning), and at
    SCHED_FIFO 50 it starved the daemon's main thread past WatchdogSec: the guest has two
    vCPUs (run-hil-vm.sh)."""
    log = open(OUT / "emulator.log", "w")
    EMU_CONF.write_text(CONF.read_text() + EMU_EXTRA)     # the README's edit is step 2
    p = subprocess.Popen(["gaitsync", "emulate", "--bus", "socketcan:vcan0", "--io", "python",
                          "--config", str(EMU_CONF),
                          "--scenario", "nominal", "--seed", "2", "--control", EMU_CTL,
                          "--truth", str(OUT / "truth.mcap")], stdout=log, stderr=subprocess.STDOUT)
    state["emulator"] = p
    try:
        wait_for("the emulator's control socket", lambda: os.path.exists(EMU_CTL), 60)
        yield p
    finally:
        if p.poll() is None:
            p.send_signal(signal.SIGTERM)
            try:
                p.wait(30)
            except subprocess.TimeoutExpired:
                p.kill()
        log.close()


# -- the install ------------------------------------------------------------------------
def test_the_shipped_unit_is_installed_unchanged():
    installed = pathlib.Path("/etc/systemd/system") / UNIT
    assert installed.read_bytes() == (SRC / "config" / "gaitsync.service").read_bytes()
    assert not pathlib.Path(f"/etc/systemd/system/{UNIT}.d").exists(), "no drop-in"
    assert os.path.realpath("/usr/local/bin/gaitsync") == "/opt/gaitsync/bin/gaitsync"


def test_the_edited_config_checks_as_the_daemons_user(edited_config):
    r = sh("runuser", "-u", "gaitsync", "--", "gaitsync", "config", "check", str(CONF), check=False)
    assert r.returncode == 0, r.stdout + r.stderr
    st = os.stat(CONF)
    assert st.st_mode & 0o777 == 0o640 and st.st_uid == 0


# -- start: READY, STATUS, the RT thread and the sandbox ---------------------------------
def test_systemctl_start_reaches_ready(edited_config):
    sh("systemctl", "daemon-reload")
    state["cursor0"] = cursor()
    t0 = time.monotonic()
    sh("systemctl", "start", UNIT, timeout=60)        # Type=notify: returns on READY=1
    state["start_s"] = time.monotonic() - t0
    p = show("ActiveState", "SubState", "MainPID", "NRestarts", "Type")
    assert (p["ActiveState"], p["SubState"], p["Type"]) == ("active", "running", "notify"), p
    assert int(p["MainPID"]) > 0 and p["NRestarts"] == "0"
    print(f"systemctl start -> READY in {state['start_s']:.1f} s")


def test_systemctl_status_shows_the_daemons_status_line(emulator):
    def line():
        out = sh("systemctl", "status", UNIT, "--no-pager", check=False).stdout
        m = re.search(r'Status: "([^"]*)"', out)
        return m and "tick" in m[1] and m[1]
    text = wait_for("a STATUS line with the tick count", line, 15)
    assert re.match(rf"({'|'.join(ls.STATE_NAMES)}), tick \d+, faults \S+, overruns \d+$",
                    text), text


def test_the_rt_thread_is_sched_fifo_with_locked_memory_as_a_non_root_user():
    pid = main_pid()
    ps = proc_status(pid)
    uid = int(ps["Uid"].split()[0])
    assert uid != 0 and uid == int(sh("id", "-u", "gaitsync").stdout)
    tid, policy, prio = rt_thread(pid)
    assert policy == os.SCHED_FIFO and prio == 80, (tid, policy, prio)   # loop.priority
    assert int(ps["VmLck"].split()[0]) > 0, ps["VmLck"]                  # mlockall
    want = (1 << CAP_SYS_NICE) | (1 << CAP_IPC_LOCK)
    assert int(ps["CapEff"], 16) == want and int(ps["CapBnd"], 16) == want
    st = status()
    assert st.get("sched_fifo") is True and st.get("mlock") is True, st
    text = journal(state["cursor0"])
    assert "not permitted" not in text and "refused" not in text, text


def _unit_directives(section_title: str) -> list[tuple[str, str]]:
    """(key, value) of the shipped unit's lines after the comment '# SECTION_TITLE'."""
    out, on = [], False
    for line in (SRC / "config" / "gaitsync.service").read_text().splitlines():
        if line.startswith("#"):
            on = on or line.strip() == f"# {section_title}"
            continue
        if line.startswith("["):
            on = on and line == "[Service]"
        elif on and "=" in line:
            k, v = line.split("=", 1)
            out.append((k, v))
    return out


def test_every_hardening_directive_is_in_force():
    """systemd applied each of the unit's hardening directives to the running daemon, and
    the sandbox is what they promise from inside its namespace."""
    directives = _unit_directives("Hardening")
    assert len(directives) >= 20, directives
    p = show(*{k for k, _ in directives})
    for key, value in directives:
        got = p.get(key, "")
        if key == "SystemCallFilter":
            assert got and not got.startswith("~"), (key, got)        # an allow-list
            continue
        if key == "RestrictAddressFamilies":
            assert set(got.split()) == set(value.split()), (key, got)
            continue
        if key == "IPAddressDeny":
            assert {"0.0.0.0/0", "::/0"} <= set(got.split()), (key, got)
            continue
        if key == "IPAddressAllow":      # systemd shows its own expansion of the names
            names = {"localhost": {"127.0.0.0/8", "::1/128"}, "any": {"0.0.0.0/0", "::/0"}}
            want = set().union(*(names.get(v, {v}) for v in value.split()))
            assert set(got.split()) == want, (key, got)
            continue
        assert got == value, f"{key}: unit says {value!r}, the running unit has {got!r}"
    pid = main_pid()
    ps = proc_status(pid)
    assert ps["NoNewPrivs"].strip() == "1" and ps["Seccomp"].strip() == "2", ps
    assert os.readlink(f"/proc/{pid}/ns/mnt") != os.readlink("/proc/1/ns/mnt")

    def inside(cmd: str) -> subprocess.CompletedProcess:
        return sh("nsenter", f"--target={pid}", "--mount", "--", "sh", "-c", cmd, check=False)
    assert "Read-only file system" in inside("touch /usr/hil-probe").stderr     # ProtectSystem
    assert "Read-only file system" in inside("touch /etc/hil-probe").stderr
    assert inside(f"touch {LOG_DIR}/hil-probe && rm {LOG_DIR}/hil-probe").returncode == 0
    assert inside("ls /home/alice").returncode != 0                          # ProtectHome
    assert inside("test -e /dev/vda").returncode != 0                         # PrivateDevices
    assert inside("test -e /dev/null").returncode == 0
    assert "hidepid=invisible" in inside("grep ' /proc ' /proc/self/mountinfo").stdout
    exposure = sh("systemd-analyze", "security", UNIT, "--no-pager", check=False).stdout
    last = [ln for ln in exposure.splitlines() if "Overall exposure level" in ln]
    assert last, exposure
    (OUT / "exposure.txt").write_text(exposure)
    print(last[0])
    m = re.search(r"exposure level for \S+: ([0-9.]+) (\w+)", last[0])
    assert m and float(m[1]) <= 3.0, last[0]   # systemd rates <= 3.9 as "OK"; ours must stay there


# -- an operator asks for assistance ----------------------------------------------------
def test_the_control_socket_is_in_the_runtime_directory_for_the_group_only():
    run = os.stat("/run/gaitsync")
    assert run.st_mode & 0o777 == 0o750                                   # RuntimeDirectoryMode
    import grp
    assert grp.getgrgid(run.st_gid).gr_name == "gaitsync"
    # alice is in the group (the README's usermod line), bob is not
    r = sh("runuser", "-u", "alice", "--", "gaitsync", "ctl", "status", check=False)
    assert r.returncode == 0 and "state" in r.stdout, r.stdout + r.stderr
    r = sh("runuser", "-u", "bob", "--", "gaitsync", "ctl", "--socket", CTL, "status", check=False)
    assert r.returncode != 0 and "permission denied by the socket file's mode" in r.stderr, \
        r.stdout + r.stderr


def test_the_supervisor_assists_after_ctl_assist_on():
    state["assist_s"] = assist_by_operator()
    print(f"assist {state['assist_s']:.1f} s after the first ready poll")
    st = status()
    assert st["state"] == "assist" and st["sched_fifo"], st


# -- systemctl stop ---------------------------------------------------------------------
def test_systemctl_stop_fades_out_exits_0_and_leaves_a_complete_log():
    log_path = pathlib.Path(status()["log"])
    assert log_path.parent == LOG_DIR
    t_stop = time.monotonic_ns()
    t0 = time.monotonic()
    sh("systemctl", "stop", UNIT, timeout=60)
    stop_s = time.monotonic() - t0
    p = show("ActiveState", "Result", "ExecMainStatus", "ExecMainCode")
    assert (p["ActiveState"], p["Result"], p["ExecMainStatus"]) == ("inactive", "success", "0"), p
    assert stop_s < 10.0                                          # TimeoutStopSec
    dlog = open_log(log_path)
    assert dlog.complete, dlog.warning
    tk = dlog.ticks
    after = tk[tk["t_wake_ns"] >= t_stop]
    states = [ls.STATE_NAMES[s] for s in after["state"]]
    assert states and states[0] in ("assist", "fade_out"), states[:3]
    assert states[-1] == "transparent", states[-5:]
    for j in range(dlog.n_joints):
        tau = after[f"joints.{j}.tau_cmd_nm"]
        assert tau[-1] == 0.0
    # the fade in the loop's own time (the ticks' dt): fade_s from the first fade_out tick
    # to transparent, within two ticks; wall time under TCG stretches with late ticks
    # (measured 1.98 s from `systemctl stop` to the last tick on a 1 s fade)
    st = after["state"]
    k0 = int(np.argmax(st == ls.STATE_NAMES.index("fade_out")))
    k1 = int(np.argmax(st == ls.STATE_NAMES.index("transparent")))
    fade_s = float(np.sum(after["dt_s"][k0 + 1:k1 + 1]))
    assert k1 > k0 and fade_s <= FADE_S + 2 * float(np.median(tk["dt_s"])), fade_s
    text = journal(state["cursor0"])
    assert "fading assistance out" in text and "Deactivated successfully" in journal(
        state["cursor0"], unit=False)
    state["stop_s"] = stop_s
    print(f"systemctl stop: {stop_s:.1f} s; log {log_path}: {len(tk)} ticks, complete")


# -- SIGSTOP: the watchdog ---------------------------------------------------------------
def test_sigstop_fires_the_watchdog_and_systemd_restarts_the_daemon():
    sh("systemctl", "start", UNIT, timeout=60)
    assist_by_operator()
    pid = main_pid()
    state["cursor_wd"] = cursor()
    state["sigstop_ns"] = time.time_ns()
    t0 = time.monotonic()
    os.kill(pid, signal.SIGSTOP)
    # WatchdogSec=2s, then SIGABRT (pending on a stopped process), SIGKILL after
    # TimeoutAbortSec (= TimeoutStopSec 10 s), RestartSec=2s, then READY again.
    wait_for("a restarted daemon", lambda: main_pid() not in (0, pid) and
             show("ActiveState")["ActiveState"] == "active" and status().get("ticks"), 180)
    state["restart_s"] = time.monotonic() - t0
    state["restart_ns"] = time.time_ns()
    p = show("NRestarts")
    assert p["NRestarts"] == "1", p
    text = journal(state["cursor_wd"], unit=False)
    assert "Watchdog timeout" in text, text[-3000:]
    print(f"SIGSTOP -> restarted and ticking in {state['restart_s']:.1f} s")


def test_after_the_restart_assistance_waits_for_an_operator():
    t_end = time.monotonic() + 10.0
    seen = set()
    while time.monotonic() < t_end:
        st = status()
        seen.add(st.get("state"))
        assert st.get("state") not in ("ramp_in", "assist") and not st.get("assist_requested"), st
        time.sleep(0.25)
    assert seen & {"learning", "transparent", "waiting"}, seen
    assist_by_operator()                                   # and it does once asked


def test_the_valves_vented_by_their_own_watchdog_meanwhile():
    """The emulated valves' watchdog (emulator.valve.watchdog_s, no RPDO for that long)
    vented both muscles while the daemon was stopped, before systemd restarted it."""
    from gaitsync.mcaplog import read_messages
    emu = state["emulator"]
    emu.send_signal(signal.SIGTERM)
    emu.wait(30)
    vents = {}
    for topic, t_ns, msg in read_messages(OUT / "truth.mcap"):
        if topic == "/truth/nodes" and msg.get("event") == "watchdog" and \
                msg.get("action") == "vent" and \
                state["sigstop_ns"] <= t_ns <= state["restart_ns"]:
            vents.setdefault(msg["node"], (t_ns - state["sigstop_ns"]) * 1e-9)
    assert set(vents) >= {"valve_l", "valve_r"}, vents
    # watchdog_s (0.2 s, above) after the last set-point, plus the emulator's 1 ms housekeeping
    # and one guest scheduling quantum; far inside the 14 s the restart takes
    assert max(vents.values()) < 1.0, vents
    print(f"valves vented {vents} s after SIGSTOP")


# -- a bad config -------------------------------------------------------------------------
def test_a_bad_config_fails_the_unit_with_its_error_and_no_restart_loop():
    """A config error exits 2, which the unit does not restart (RestartPreventExitStatus=2):
    one failed start, its error line in the journal. (Before, Restart=on-failure retried
    it: StartLimitBurst=3 within StartLimitIntervalSec=60s would have stopped that on a
    PC, but under TCG a failed start takes ~20 s, so 3 never fell in 60 s and the unit
    restarted for ever.)"""
    sh("systemctl", "stop", UNIT, timeout=60)
    bad = pathlib.Path("/etc/gaitsync/bad.toml")
    bad.write_text(CONF.read_text().replace("hb_timeout_ms = 300", "hb_timeout_ms = 50"))
    bad.chmod(0o640)
    shutil.chown(bad, "root", "gaitsync")
    dropin = pathlib.Path(f"/etc/systemd/system/{UNIT}.d")
    dropin.mkdir(exist_ok=True)
    # the only thing a drop-in changes here: the config path
    (dropin / "bad-config.conf").write_text(
        f"[Service]\nExecStart=\nExecStart=/usr/local/bin/gaitsync run --config {bad}\n")
    sh("systemctl", "daemon-reload")
    sh("systemctl", "reset-failed", UNIT, check=False)
    c = cursor()
    try:
        r = sh("systemctl", "start", UNIT, check=False, timeout=120)
        assert r.returncode != 0
        time.sleep(15.0)                    # RestartSec 2 s: a restart would have begun
        p = show("ActiveState", "Result", "ExecMainStatus", "NRestarts")
        assert (p["ActiveState"], p["Result"], p["ExecMainStatus"], p["NRestarts"]) == \
            ("failed", "exit-code", "2", "0"), p
        text = journal(c)
        assert text.count("gaitsync: error: supervisor.hb_timeout_ms = 50") == 1, text[-2000:]
    finally:
        shutil.rmtree(dropin)
        bad.unlink()
        sh("systemctl", "daemon-reload")
        sh("systemctl", "reset-failed", UNIT, check=False)


def test_summary_for_the_report():
    lines = [f"loop rate {RATE} Hz",
             f"systemctl start -> READY {state.get('start_s', float('nan')):.1f} s",
             f"systemctl stop {state.get('stop_s', float('nan')):.1f} s",
             f"SIGSTOP -> restarted {state.get('restart_s', float('nan')):.1f} s"]
    (OUT / "summary.json").write_text(json.dumps(state, default=str, indent=1))
    print("; ".join(lines))
