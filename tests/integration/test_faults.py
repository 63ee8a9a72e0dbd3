"""The faults of issue 5 not covered by test_daemon.py, injected end to end through
real processes (hub, emulator, daemon; one daemon run, 500 Hz, the example config's
bounds) and checked in the
daemon's own log (``gaitsync.tools.logread.open_log``):

- ``rate``: the left encoder chatters (``chatter``: +10 deg on every other sample);
- ``est_amplitude``: the right strap slips (``gain`` 0.2: the oscillator's amplitude
  collapses below ``amp_min_deg`` while the joint still moves);
- ``bus_error``: error-passive error frames on the bus (``bus_error``, as a CAN driver
  sends them; the hub carries CAN_ERR_FLAG frames);
- ``overrun``: a SCHED_FIFO busy loop (priority 90 > the loop's 80) pinned to the RT
  loop's CPU for 150 ms: the loop misses 75 deadlines in a row;
- ``force``: the right valve's spool sticks 5 % open (``stuck_valve``): the muscle fills
  whatever the command (safe stop);
- ``est_tracking``: the left encoder loses the gait (``gain`` 0) and reads a slow 0.2 Hz
  +-20 deg sway (``vibration``): the angle no longer follows the estimate (the heel
  strikes can keep omega in band);
- the systemd watchdog: the same hog for 600 ms; the daemon's main thread (kept on the
  other CPU) keeps running but sends no WATCHDOG=1 while the tick counter stands still.

For each: detected within its bound in ticks from the first bad sample (the bounds of
csrc/gs_supervisor.h with this config), the reaction taken (fade: |dtau/dt| <= the slew
limit and zero torque within fade_s; safe stop: valves vented in the same tick), the
event in /supervisor/events.
"""
from __future__ import annotations

import json
import math
import os
import pathlib
import subprocess
import sys
import time

import numpy as np
import pytest

from gaitsync._ffi import lib
from gaitsync.demo import Processes
from gaitsync.tools.logread import joint_field, open_log

from .rig import FADE_S, RAMP_S, RATE, SLEW, NotifyListener, status, wait_assist

pytestmark = [pytest.mark.slow, pytest.mark.timeout(400)]

HOG = pathlib.Path(__file__).with_name("fifo_hog.py")
OVERRUN_TICKS = 10          # supervisor.overrun_ticks of the example config
HOG_OVERRUN_S = 0.150
HOG_WATCHDOG_S = 0.600
WATCHDOG_USEC = 200000      # the daemon pings every 100 ms while the loop ticks
DEG = math.pi / 180
# the example config's supervisor values (config/gaitsync.toml) at RATE
RATE_MAX = 1500.0 * DEG
RATE_TICKS = 3
EST_TICKS = round(0.200 * RATE)
AMP_MIN = 2.0 * DEG
STOP_RANGE = 2.0 * DEG
STUCK_TICKS = round(0.300 * RATE)
FORCE_ERR = 150.0
FORCE_TICKS = round(0.300 * RATE)
GS_CAN_ERR_CONTROLLER = 2

# name -> (live emulator commands or a hog duration, seconds to let it act, fault, reaction)
STEPS = {
    "rate": (["fault enc_l chatter duration_s=2"], 2.5, "rate", "fade"),
    "est_amplitude": (["fault enc_r gain scale=0.2 duration_s=6"], 6.5, "est_amplitude", "fade"),
    "bus_error": (["fault valve_l bus_error duration_s=0.5"], 1.5, "bus_error", "fade"),
    "overrun": (HOG_OVERRUN_S, 1.5, "overrun", "fade"),
    "force": (["fault valve_r stuck_valve opening=0.05 duration_s=2"], 2.5, "force", "safe_stop"),
    # last: the oscillator may stay locked on a sub-harmonic of the gait afterwards
    "est_tracking": (["fault enc_l gain scale=0 duration_s=5",
                      "fault enc_l vibration amplitude=20 freq_hz=0.2 duration_s=5"], 5.0,
                     "est_tracking", "fade"),
}


# the sway's unexplained motion peaks within ~1 s and the oscillators then learn the sway:
# in some runs it stays above track_ratio too briefly; then the step is repeated
ATTEMPTS = {"est_tracking": 3}


def _watch(procs, seconds: float) -> set[str]:
    """The faults the daemon reports active (ctl status, every 20 ms) for seconds."""
    seen: set[str] = set()
    t_end = time.monotonic() + seconds
    while time.monotonic() < t_end:
        faults = status(procs).get("faults", "-")
        seen |= {f for f in faults.split(",") if f != "-"}
        time.sleep(0.02)
    return seen


def _hog(cpu: int, seconds: float) -> dict:
    r = subprocess.run([sys.executable, str(HOG), "--cpu", str(cpu), "--seconds", str(seconds)],
                       capture_output=True, text=True, timeout=30)
    assert r.returncode == 0, r.stderr
    return json.loads(r.stdout)


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    from tests.envskip import fifo_or_skip
    cpus = fifo_or_skip()
    rt_cpu, main_cpu = cpus[-1], cpus[0]
    keep = os.environ.get("GAITSYNC_TEST_OUT")
    out = pathlib.Path(keep) / "faults" if keep else tmp_path_factory.mktemp("faults")
    out.mkdir(parents=True, exist_ok=True)
    notify = NotifyListener()
    procs = Processes(out, "nominal", seed=3, rate_hz=RATE,
                      overrides={"ramp_s": str(RAMP_S), "fade_s": str(FADE_S),
                                 "cpu": str(rt_cpu)},
                      daemon_env={"NOTIFY_SOCKET": str(notify.path),
                                  "WATCHDOG_USEC": str(WATCHDOG_USEC)})
    timeline: dict = {"inject": {}, "rt_cpu": rt_cpu}
    try:
        with procs:
            # the RT thread pinned itself to rt_cpu; keep the main thread off it so that
            # it runs (and could ping) while the loop is stalled
            os.sched_setaffinity(procs.procs["daemon"].pid, {main_cpu})
            wait_assist(procs, 40.0)
            timeline["sched_fifo"] = status(procs).get("sched_fifo")
            for name, (action, act_s, fault, _r) in STEPS.items():
                for attempt in range(ATTEMPTS.get(name, 1)):
                    wait_assist(procs, 30.0)
                    time.sleep(0.5)
                    t_inj = time.monotonic_ns()
                    if isinstance(action, float):
                        timeline["inject"][name] = (t_inj, _hog(rt_cpu, action))
                        time.sleep(act_s)
                        break
                    for cmd in action:
                        reply = procs.emulator_command(cmd)
                        assert reply.startswith("ok"), reply
                    timeline["inject"][name] = (t_inj, None)
                    timeline.setdefault("tries", {}).setdefault(name, []).append(t_inj)
                    seen = _watch(procs, act_s)
                    procs.emulator_command("clear all")
                    timeline.setdefault("attempts", {})[name] = (attempt + 1, sorted(seen))
                    if fault in seen or attempt + 1 == ATTEMPTS.get(name, 1):
                        break
            # the watchdog: stall the loop for longer than the ping interval
            time.sleep(0.5)
            timeline["ticks_before"] = status(procs).get("ticks")
            mine = os.sched_getaffinity(0)
            os.sched_setaffinity(0, {main_cpu})      # this poller must not wait for the hog
            hog = subprocess.Popen([sys.executable, str(HOG), "--cpu", str(rt_cpu),
                                    "--seconds", str(HOG_WATCHDOG_S)],
                                   stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
            replies = []   # the main thread answers while the loop stands still
            while hog.poll() is None:
                replies.append((time.monotonic_ns(), status(procs).get("ticks")))
                time.sleep(0.02)
            os.sched_setaffinity(0, mine)
            hog_out, hog_err = hog.communicate()
            assert hog.returncode == 0, hog_err
            timeline["stall"] = json.loads(hog_out)
            timeline["replies"] = replies
            time.sleep(0.5)
            timeline["ticks_after"] = status(procs).get("ticks")
            timeline["rc"] = procs.stop_daemon()
    finally:
        notify.close()
    (out / "timeline.json").write_text(json.dumps({"timeline": timeline,
                                                   "notify": notify.messages}))
    return {"log": open_log(out / "run.mcap"), "tl": timeline, "notify": notify.messages,
            "out": out}


def _event(log, fault, after_ns):
    for e in log.events:
        if e["kind"] == "fault" and e["t_ns"] >= after_ns and fault in e["fault"].split(","):
            return e
    raise AssertionError(f"no {fault} fault logged after the injection")


def _rows(log, first_tick, last_tick):
    t = log.ticks
    return t[(t["tick"] >= first_tick) & (t["tick"] <= last_tick)]


def _index(log, tick):
    return int(np.searchsorted(log.ticks["tick"], tick))


def _check_reaction(log, ev, reaction):
    t = log.ticks
    i = _index(log, ev["tick"])
    assert t["tick"][i] == ev["tick"], "the detection tick is not in the log"
    if reaction == "safe_stop":
        assert t["state"][i] == 6, "not in safe stop at the detection tick"
        for j in range(log.n_joints):
            assert t[joint_field(j, "valve_mode")][i] == 0
            assert t[joint_field(j, "tau_cmd_nm")][i] == 0.0
        return
    end = i
    while t["t_sched_ns"][end] < t["t_sched_ns"][i] + (FADE_S + 2.0 / RATE) * 1e9:
        end += 1
    w = slice(max(0, i - 10), end + 1)
    for j in range(log.n_joints):
        tau = t[joint_field(j, "tau_cmd_nm")][w]
        rate = np.abs(np.diff(tau)) / t["dt_s"][w][1:]
        assert rate.max() <= SLEW + 1e-6, f"joint {j}: |dtau/dt| {rate.max():.1f} > {SLEW}"
        assert abs(tau[-1]) < 1e-9, f"joint {j}: {tau[-1]} Nm after fade_s"
    assert t["state"][end] == 5, "not transparent after fade_s"


def _fresh_angles(rows, j):
    """(tick, angle) of the valid encoder samples of joint j in rows."""
    a = rows[joint_field(j, "meas_angle_rad")]
    ok = ~np.isnan(a)
    return rows["tick"][ok], a[ok], rows["t_sched_ns"][ok]


def test_sched_fifo_was_granted(run):
    assert run["tl"]["sched_fifo"] is True


def test_rate_of_change(run):
    """Detected at the rate_ticks-th implausible sample (|change| / time since the
    previous sample > rate_max_deg_s) in a row: missing samples do not count."""
    log, (t_inj, _) = run["log"], run["tl"]["inject"]["rate"]
    ev = _event(log, "rate", t_inj)
    assert ev["joint"] == 0 and ev["reaction"] == "fade"
    rows = log.ticks[(log.ticks["t_wake_ns"] >= t_inj - 50_000_000) &
                     (log.ticks["tick"] <= ev["tick"])]
    ticks, a, t_ns = _fresh_angles(rows, 0)
    rates = np.abs(np.diff(a)) / (np.diff(t_ns) * 1e-9)
    bad = rates > RATE_MAX
    assert bad[-RATE_TICKS:].all(), "the detection did not follow rate_ticks bad samples"
    assert ticks[-1] == ev["tick"]
    _check_reaction(log, ev, "fade")


def _moving(log, j):
    """Per tick, whether joint j moved by stop_range within the last stuck_ticks: the
    range of its fresh samples over the supervisor's motion window (gs_supervisor.h,
    STUCK: GS_SUP_MOVE_BLOCKS blocks of stuck_ticks // blocks ticks, the current one
    partial), as of the start of the tick."""
    t = log.ticks
    a = t[joint_field(j, "meas_angle_rad")]
    n_blk = lib.GS_SUP_MOVE_BLOCKS
    length = max(1, STUCK_TICKS // n_blk)
    out = np.zeros(len(t), dtype=bool)
    lo, hi = [math.inf] * n_blk, [-math.inf] * n_blk
    b, age = 0, 0
    for k, v in enumerate(a):
        out[k] = max(hi) - min(lo) >= STOP_RANGE
        age += 1
        if age > length:
            b, age = (b + 1) % n_blk, 1
            lo[b], hi[b] = math.inf, -math.inf
        if not math.isnan(v):
            lo[b], hi[b] = min(lo[b], v), max(hi[b], v)
    return out


def _check_estimator_fault(run, step, joint, bad_of):
    """Detected est_ms (est_ticks) after the estimator output went out of its band
    (``bad_of(ticks)``), not counting ticks where the joint had been still (held)."""
    log = run["log"]
    # the attempt the fault came from: the last injection before it (an estimator drifted
    # by one attempt's fault can leave its band only after that attempt's watch ended,
    # even after the next attempt's injection)
    tries = run["tl"]["tries"][step]
    ev = _event(log, step, tries[0])
    assert (ev["joint"], ev["reaction"]) == (joint, "fade")
    t = log.ticks
    i_ev = _index(log, ev["tick"])
    bad = bad_of(t)
    i = i_ev
    while i > 0 and bad[i - 1]:
        i -= 1
    assert any(x <= t["t_wake_ns"][i] for x in tries), \
        "already out of band before the first injection"
    moving = _moving(log, joint)[i:i_ev + 1]
    # the motion window's blocks restart at an operator reset, so this replay's block
    # edges can differ from the supervisor's by up to one block (stuck_ticks / blocks)
    block = max(1, STUCK_TICKS // lib.GS_SUP_MOVE_BLOCKS)
    assert moving.sum() <= EST_TICKS + block, f"{moving.sum()} moving ticks out of band"
    # executed ticks (the supervisor counts those; a skipped tick is not a sample)
    assert i_ev - i <= EST_TICKS + block + (~moving).sum(), \
        f"{i_ev - i} ticks out of band, {(~moving).sum()} of them still"
    _check_reaction(log, ev, "fade")


def test_estimator_amplitude_collapse(run):
    _check_estimator_fault(run, "est_amplitude", 1,
                           lambda t: np.abs(t[joint_field(1, "amplitude_rad")]) < AMP_MIN)


def test_angle_not_following_the_estimate(run):
    """EST_TRACK's statistic replayed by the faultcheck judge (its replay is checked bit
    for bit against the C in tests/reliability/test_judge.py) with the run's config."""
    from types import SimpleNamespace

    from gaitsync import config as cf
    from gaitsync import logschema as ls
    from gaitsync.reliability import judge as jd
    sup = cf.sup_params(cf.load(run["out"] / "gaitsync.toml"))

    def bad(t):
        L = SimpleNamespace(t=t, state_names=ls.STATE_NAMES, ctx=SimpleNamespace(sup=sup),
                            jf=lambda j, name: t[joint_field(j, name)])
        lo = jd._last_reset(L, len(t) - 1)
        out = np.zeros(len(t), bool)
        out[lo:] = jd._track_ratios(L, 0, lo, len(t)) > sup.track_ratio
        return out
    _check_estimator_fault(run, "est_tracking", 0, bad)


def test_bus_error_frames(run):
    """The error frame is seen (bus_err_flags) and the fault raised in the same tick."""
    log, (t_inj, _) = run["log"], run["tl"]["inject"]["bus_error"]
    ev = _event(log, "bus_error", t_inj)
    t = log.ticks
    seen = t[(t["t_wake_ns"] >= t_inj) & ((t["bus_err_flags"] & GS_CAN_ERR_CONTROLLER) != 0)]
    assert len(seen) and seen["tick"][0] == ev["tick"]
    # sent within the emulator's 10 ms control-socket poll, detected in that tick: 100 ms
    # leaves 90 ms for a loaded host to run the emulator
    assert (ev["t_ns"] - t_inj) * 1e-9 < 0.1
    _check_reaction(log, ev, "fade")


def test_deadline_overruns_from_a_fifo_hog(run):
    """A 150 ms stall: the first tick the loop runs afterwards has skipped ~75 ticks
    (>= overrun_ticks missed deadlines) and raises overrun, fading out. The valves saw
    no set-point for longer than their 50 ms watchdog: they vented themselves and said
    so (EMCY 0x8250, RPDO timeout); the daemon takes that as a safe stop instead of
    assisting on through vented valves."""
    log, (t_inj, hog) = run["log"], run["tl"]["inject"]["overrun"]
    ev = _event(log, "overrun", hog["t0_ns"])
    t = log.ticks
    i = _index(log, ev["tick"])
    assert t["skipped_now"][i] >= OVERRUN_TICKS or t["overrun_run"][i - 1] >= OVERRUN_TICKS
    stalled_s = (hog["t1_ns"] - hog["t0_ns"]) * 1e-9
    # the late tick woke when the hog ended: it skipped about the stall's length
    assert t["t_wake_ns"][i] >= hog["t1_ns"] - 2_000_000
    assert t["skipped_now"][i] * (1.0 / RATE) >= stalled_s - 0.01
    assert (ev["t_ns"] - hog["t1_ns"]) * 1e-9 < 0.01   # on the first tick after the stall
    assert ev["reaction"] == "fade"
    emcy = _event(log, "emcy", hog["t0_ns"])
    assert emcy["value"] == 0x8250 and emcy["reaction"] == "safe_stop"
    assert (emcy["t_ns"] - hog["t1_ns"]) * 1e-9 < 0.05  # the valves' EMCY, once they run
    _check_reaction(log, emcy, "safe_stop")


def test_force_not_following_command(run):
    """Detected force_ms after |force - previous tick's command| first exceeded
    force_err_n (counting fresh load-cell samples), then a safe stop."""
    log, (t_inj, _) = run["log"], run["tl"]["inject"]["force"]
    ev = _event(log, "force", t_inj)
    assert ev["joint"] == 1 and ev["reaction"] == "safe_stop"
    t = log.ticks
    i_ev = _index(log, ev["tick"])
    f = t[joint_field(1, "force_n")]
    cmd_prev = np.concatenate([[np.nan], t[joint_field(1, "force_cmd_n")][:-1]])
    i = i_ev
    while i > 0 and (np.isnan(f[i - 1]) or abs(f[i - 1] - cmd_prev[i - 1]) > FORCE_ERR):
        i -= 1
    assert t["t_wake_ns"][i] >= t_inj
    fresh = ~np.isnan(f[i:i_ev + 1])
    assert fresh.sum() <= FORCE_TICKS, f"{fresh.sum()} bad force samples before detection"
    _check_reaction(log, ev, "safe_stop")


def test_watchdog_pings_stop_while_the_loop_is_stalled(run):
    """WATCHDOG=1 only while the tick counter advances: during a 600 ms stall of the RT
    loop (the main thread, on the other CPU, kept running) at most the one ping that
    carries the ticks made just before it, then none until the loop runs again."""
    tl, msgs = run["tl"], run["notify"]
    t0, t1 = tl["stall"]["t0_ns"], tl["stall"]["t1_ns"]
    assert (t1 - t0) * 1e-9 >= HOG_WATCHDOG_S - 0.01
    pings = [t for t, m in msgs if m == "WATCHDOG=1"]
    interval = WATCHDOG_USEC / 2 * 1e3
    before = [p for p in pings if p < t0]
    during = [p for p in pings if t0 < p < t1]
    after = [p for p in pings if p > t1]
    assert before and after, "pings before and after the stall"
    assert len(during) <= 1, f"{len(during)} pings while the loop was stalled"
    last = during[-1] if during else before[-1]
    # 50 ms: the main thread's 10 ms drain period plus the listener's receipt on a loaded host
    assert after[0] - last >= (t1 - t0) - interval - 50_000_000, "no gap in the pings"
    assert after[0] - t1 <= 2 * interval + 50_000_000, "pings did not resume"
    # the main thread answered the control socket during the stall, with a tick
    # counter standing still; the loop ran on afterwards
    inside = [ticks for t, ticks in tl["replies"] if t0 + 20_000_000 < t < t1 - 20_000_000]
    # polled every 20 ms over the 560 ms inside the stall: 28 replies if nothing waits, 5
    # if each took 100 ms on a loaded host
    assert len(inside) >= 5 and len(set(inside)) == 1, inside
    assert tl["ticks_after"] > inside[0]
    ev = _event(run["log"], "overrun", t0)
    # raised in the first tick after the stall: the SCHED_FIFO loop runs as soon as the hog
    # leaves its CPU (10 ms: 5 ticks at 500 Hz)
    assert (ev["t_ns"] - t1) * 1e-9 < 0.01
    assert tl["rc"] == 0
