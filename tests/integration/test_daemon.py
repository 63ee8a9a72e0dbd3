"""The daemon with real processes over the userspace bus: hub (gaitsync bus), the
emulated orthosis (gaitsync emulate, constant 3.4 km/h walking, live fault commands)
and gaitsync run, at 500 Hz (rig.RATE) with the example config's safety bounds.

One session, in order: learn then assist (ramp-in within 25 s of start: about 20
strides at ~0.85 Hz); then each fault is injected live into steady assistance (0.5 s of
it; a fade before the injection is allowed only by a fault of a late node, and the row
waits again), must be detected within its bound (wall clock, CLOCK_MONOTONIC in both
processes, plus 30 ms for the emulator's command polling), faded smoothly (|dtau/dt| <=
the torque slew limit, torque 0 within fade_s of the detection) or safe-stopped (valves vented
in the same tick); SIGTERM fades out and exits 0; a SIGKILLed daemon leaves a log
that reads back with at most chunk_ms + the drain period lost; the hub going away is a
bus-off safe stop.
"""
from __future__ import annotations

import math
import os
import pathlib
import signal
import subprocess
import time

import pytest

from gaitsync import config as cf
from gaitsync import logschema as ls
from gaitsync.demo import Processes, gaitsync_cmd, write_config
from gaitsync.tools.logread import open_log

from procinfo import sigkill_after_a_chunk

from .rig import FADE_S, LATE_ANSWER_FAULTS, RAMP_S, RATE, SLEW, NotifyListener
from .rig import status as _status
from .rig import wait_assist as _wait_assist

pytestmark = [pytest.mark.slow, pytest.mark.timeout(400)]

# wall-clock slack: the emulator polls its control socket every 10 ms, and a host stall
# (the daemon's loop was stalled up to 38 ms in 40 s demos on this shared machine) can
# delay a detection by as much
SLACK_S = 0.060
# first bad sample -> detection, in ticks (the example config's supervisor bounds)
TICK_BOUNDS = {"stuck": round(0.300 * RATE) + 1, "invalid": 3, "stale": 5, "range": 2}
JOINT_OF = {"enc_l": 0, "enc_r": 1}
CHUNK_MS = 50            # logging.chunk_ms of the example config

# (node, type, params, expected fault, reaction, bound in s). Faults seen in the
# samples are also checked in ticks from the first bad sample in the daemon's own log.
FAULTS = [
    ("enc_l", "stuck", "", "stuck", "fade", 0.300),
    ("enc_r", "invalid", "", "invalid", "fade", 3 / RATE),
    ("enc_l", "silence", "", "stale", "fade", 5 / RATE),
    ("enc_r", "out_of_range", "", "range", "safe_stop", 2 / RATE),
    ("valve_r", "heartbeat_loss", "", "hb_lost", "safe_stop", 0.300 + 0.100),
    # standing still is STOPPED (not STUCK: a still joint's encoder reads a constant),
    # stop_ms after the last motion; the wearer takes 0.8 s to come to a stand, and while
    # slowing the oscillators' amplitude can collapse below amp_min first (EST_AMPLITUDE,
    # gs_supervisor.h: the same fade): CI saw only that one on a loaded host. The stand
    # lasts STAND_S: longer than both (a shorter one needs no fault: the stand gate takes
    # the torque away, csrc/gs_assist.h)
    ("wearer", "wearer_stop", "", "stopped|est_amplitude", "fade", 2.5 + 0.8),
]
FAULT_S = 3.0            # each fault's duration
STAND_S = 5.0            # the wearer_stop's: 0.8 s to stand + stop_ms 2.5 s + the fade
# the faults that leave a request kept after a stand (csrc/gs_supervisor.c: resuming)
KEEP_REQUEST = {"stopped", "est_omega", "est_amplitude", "est_tracking"}


def _steady_assist(procs, interrupted, row):
    """Assisting, and still assisting 0.5 s later: a row's fault is injected into steady
    assistance. A fade in those 0.5 s (CI once logged no STOPPED after the wearer_stop
    injection and 3 s less assistance than usual: most likely that row began faded) is
    kept as (row, start ns, end ns) for
    test_steady_walking_is_interrupted_only_by_late_answers, and the row waits for
    assistance again (at most twice)."""
    for _ in range(3):
        _wait_assist(procs, 30.0)
        t0 = time.monotonic_ns()
        time.sleep(0.5)
        if _status(procs).get("state") == "assist":
            return
        interrupted.append((row, t0, time.monotonic_ns()))
    raise AssertionError(f"{row}: assistance interrupted three times before the injection")


def _spoiled_by_a_late_answer(log, expect, t_inj, t_end):
    """The row's fault was not detected within its bound, and only late answers' faults
    (rig.LATE_ANSWER_FAULTS: a host stall) were raised in that time: the fade it began
    leaves nothing to detect for the faults only assistance checks (STOPPED and the
    estimator's: csrc/gs_supervisor.c, check_est; CI once saw an OVERRUN 0.2 s into the
    wearer's stand and no STOPPED), so the row is injected again. Read from the live log:
    its chunks close every chunk_ms, well before the row's end."""
    faults = [set(e["fault"].split(",")) for e in open_log(log, need_ticks=False).events
              if e["kind"] == "fault" and t_inj <= e["t_ns"] <= t_end]
    return bool(faults) and all(f <= LATE_ANSWER_FAULTS - set(expect.split("|"))
                                for f in faults)


def _another_daemon(procs, out, name, settle_s):
    """Start one more daemon on the session's bus, logging to out/name; let it run."""
    (out / name).mkdir()
    procs.start_daemon(write_config(out / name, procs.sock_dir, RATE), name=f"daemon_{name}")
    time.sleep(settle_s)
    return procs.procs[f"daemon_{name}"]


@pytest.fixture(scope="module")
def session(tmp_path_factory):
    keep = os.environ.get("GAITSYNC_TEST_OUT")       # keep the logs for a post-mortem
    out = pathlib.Path(keep) if keep else tmp_path_factory.mktemp("daemon")
    out.mkdir(parents=True, exist_ok=True)
    timeline = {"faults": []}
    notify = NotifyListener()
    procs = Processes(out, "nominal", seed=2, rate_hz=RATE,
                      overrides={"ramp_s": str(RAMP_S), "fade_s": str(FADE_S)},
                      daemon_env={"NOTIFY_SOCKET": str(notify.path),
                                  "WATCHDOG_USEC": "200000"})
    with procs:
        t_start = time.monotonic()
        _wait_assist(procs, 40.0)
        timeline["first_assist_s"] = time.monotonic() - t_start
        timeline["interrupted"] = []
        for node, ftype, params, expect, reaction, bound in FAULTS:
            row = f"{node} {ftype}"
            for _ in range(3):
                _steady_assist(procs, timeline["interrupted"], row)
                t_inj = time.monotonic_ns()
                dur = STAND_S if ftype == "wearer_stop" else FAULT_S
                reply = procs.emulator_command(
                    f"fault {node} {ftype} duration_s={dur:g} {params}".strip())
                assert reply.startswith("ok"), reply
                time.sleep(dur + 0.5)
                procs.emulator_command("clear all")
                t_end = t_inj + int((bound + SLACK_S) * 1e9)   # the detection's window
                if not _spoiled_by_a_late_answer(out / "run.mcap", expect, t_inj, t_end):
                    break
                timeline["interrupted"].append((f"{row} (injected)", t_inj, t_end))
            timeline["faults"].append((node, ftype, expect, reaction, bound, t_inj))
        _wait_assist(procs, 30.0)
        time.sleep(0.5)
        timeline["term_ns"] = time.monotonic_ns()
        timeline["term_rc"] = procs.stop_daemon(signal.SIGTERM)
        time.sleep(0.3)
        notify.close()
        timeline["notify"] = notify.texts()

        # SIGKILL: a second daemon on the same bus, killed hard after 3 s, 35 ms past
        # chunk_ms after it closed a chunk (closing them at 1.8 chunk_ms would lose 85 ms)
        kill = _another_daemon(procs, out, "kill", settle_s=3.0)
        timeline["kill"] = sigkill_after_a_chunk(kill, out / "kill" / "run.mcap",
                                                 delay_s=(CHUNK_MS + 35) * 1e-3)
        os.unlink(procs.ctl)

        # bus-off: a third daemon loses its hub
        _another_daemon(procs, out, "busoff", settle_s=1.0)
        timeline["hub_kill_ns"] = time.monotonic_ns()
        procs.procs["hub"].send_signal(signal.SIGKILL)   # the kernel closes its sockets now
        procs.procs["hub"].wait(10)
        time.sleep(0.5)
        timeline["off_state"] = _status(procs).get("state")
        timeline["off_rc"] = procs.stop_daemon(name="daemon_busoff")
    log = _read(out / "run.mcap")
    return {"out": out, "timeline": timeline, "log": log}


def _tick_dicts(dlog):
    """The log's ticks as dicts (``state_name`` added, NaN as None, ``joints`` a list of
    dicts): the shape these tests were written against."""
    names = [f[0] for f in ls.TICK_FIELDS]
    jnames = [f[0] for f in ls.JOINT_FIELDS]
    tk = dlog.ticks

    def col(key):
        v = tk[key].tolist()
        return [None if isinstance(x, float) and x != x else x for x in v] \
            if tk[key].dtype.kind == "f" else v
    cols = {n: col(n) for n in names}
    jcols = [{n: col(f"joints.{j}.{n}") for n in jnames} for j in range(dlog.n_joints)]
    out = []
    for i in range(len(tk)):
        d = {n: cols[n][i] for n in names}
        d["state_name"] = ls.STATE_NAMES[d["state"]]
        d["joints"] = [{n: jc[n][i] for n in jnames} for jc in jcols]
        out.append(d)
    return out


def _read(path):
    dlog = open_log(path)
    return {"ticks": _tick_dicts(dlog), "events": dlog.events, "dlog": dlog}


def _first_event(events, names, after_ns):
    for e in events:
        if e["kind"] == "fault" and e["t_ns"] >= after_ns and \
                any(n in e["fault"].split(",") for n in names):
            return e
    return None


def _first_bad_tick(ticks, kind, joint, t_inj, detected):
    """Tick of the first bad sample of the run that ended in the detection."""
    enc_bit = 1 << joint
    seg = [t for t in ticks if t_inj - 50_000_000 <= t["t_wake_ns"] and t["tick"] <= detected]
    first = None
    prev = None
    for t in seg:
        a = t["joints"][joint]["meas_angle_rad"]
        missing = bool(t["missing_mask"] & enc_bit)
        if kind == "stale":
            bad = missing
        elif kind == "invalid":
            bad = a is None and not missing
        elif kind == "range":
            bad = a is not None and abs(a) > math.radians(45.0)
        else:   # stuck: no change since the previous valid sample (missing ticks count)
            bad = prev is not None and (a is None or a == prev)
            if a is not None and a != prev:
                prev = a
                if first is not None:
                    first = None
                continue
            if a is not None:
                prev = a
        if bad and first is None:
            first = t["tick"]
        elif not bad and kind != "stuck":
            first = None
    return first


def test_learns_then_assists(session):
    # about 20 strides at ~0.85 Hz to learn (24 s) plus start-up: 40 s is a 1.6x margin
    assert session["timeline"]["first_assist_s"] < 40.0
    states = [t["state_name"] for t in session["log"]["ticks"]]
    assert states.index("learning") < states.index("ramp_in") < states.index("assist")
    first = states.index("ramp_in")
    assert all(t["joints"][j]["tau_cmd_nm"] == 0.0 for t in session["log"]["ticks"][:first]
               for j in range(2)), "torque before the ramp-in"


@pytest.mark.parametrize("k", range(len(FAULTS)), ids=[f"{f[0]}-{f[1]}" for f in FAULTS])
def test_fault_detected_and_reacted(session, k):
    node, ftype, expect, reaction, bound, t_inj = session["timeline"]["faults"][k]
    ev = _first_event(session["log"]["events"], expect.split("|"), t_inj)
    seen = [e["fault"] for e in session["log"]["events"] if e["kind"] == "fault"
            and t_inj <= e["t_ns"] <= t_inj + int((bound + 3.0) * 1e9)]
    assert ev is not None, f"{node} {ftype}: no {expect} fault logged (but {seen})"
    delay = (ev["t_ns"] - t_inj) * 1e-9
    assert delay <= bound + SLACK_S, f"{node} {ftype}: detected after {delay:.3f} s > {bound} s"
    assert ev["reaction"] == reaction
    if ftype == "wearer_stop":   # a still joint reading a constant is not a stuck sensor
        assert not [e for e in session["log"]["events"] if e["kind"] == "fault" and
                    "stuck" in e["fault"] and t_inj <= e["t_ns"] <= t_inj + 3_500_000_000]
    if expect in TICK_BOUNDS:
        first = _first_bad_tick(session["log"]["ticks"], expect, JOINT_OF[node], t_inj, ev["tick"])
        assert first is not None, f"{node} {ftype}: no bad sample before the detection"
        # the detectors count the ticks the loop ran; a late wake-up's skipped ticks
        # (skipped_now) are deadline misses, not samples
        tk = session["log"]["ticks"]
        ran = sum(1 for t in tk if first < t["tick"] <= ev["tick"])
        assert ran < TICK_BOUNDS[expect], \
            f"{node} {ftype}: {ran} ticks run from the first bad sample (tick {first})"
    ticks = [t for t in session["log"]["ticks"] if t["t_wake_ns"] >= ev["t_ns"] - 20_000_000]
    after = [t for t in ticks if t["t_wake_ns"] >= ev["t_ns"]]
    if reaction == "safe_stop":
        assert after[0]["state_name"] == "safe_stop"
        assert all(j["valve_mode"] == 0 and j["tau_cmd_nm"] == 0.0 for j in after[0]["joints"])
        return
    window = [t for t in ticks if t["t_wake_ns"] <= ev["t_ns"] + int((FADE_S + 0.05) * 1e9)]
    for j in range(2):
        tau = [t["joints"][j]["tau_cmd_nm"] for t in window]
        rates = [abs(b - a) * RATE for a, b in zip(tau, tau[1:])]
        assert max(rates) <= SLEW + 1e-6, f"joint {j}: |dtau/dt| {max(rates):.1f} > {SLEW}"
    end = [t for t in after if t["t_wake_ns"] >= ev["t_ns"] + int((FADE_S + 2 / RATE) * 1e9)][0]
    assert end["state_name"] == "transparent"
    assert all(abs(j["tau_cmd_nm"]) < 1e-9 for j in end["joints"]), "not zero after fade_s"


def test_steady_walking_is_interrupted_only_by_late_answers(session, capsys):
    """No fault of the session's unfaulted walking but those a host that holds the
    emulator up causes (rig.LATE_ANSWER_FAULTS): a fade of steady assistance by any other
    fault (the estimator's, FORCE, STUCK) is a false alarm on a walking wearer."""
    events = session["log"]["events"]
    for row, t0, t1 in session["timeline"]["interrupted"]:
        faults = [e for e in events if e["kind"] == "fault" and t0 <= e["t_ns"] <= t1]
        with capsys.disabled():
            print(f"\n  daemon session: before {row}, steady assistance faded by "
                  f"{[e['fault'] for e in faults]}; the row waited for it again")
        assert faults, f"before {row}: assistance ended without a fault"
        other = [e["fault"] for e in faults
                 if not set(e["fault"].split(",")) <= LATE_ANSWER_FAULTS]
        assert not other, f"before {row}: unfaulted walking raised {other}"


def test_after_the_stand_assistance_resumes_without_the_operator(session):
    """resume_after_stop (the example config): the stand's fade keeps the operator's
    request; the session's operator asks only when nothing is asked (rig.wait_assist), so
    the ramp-in after the wearer walks again comes with no `assist on` between."""
    k = [f[1] for f in FAULTS].index("wearer_stop")
    t_inj = session["timeline"]["faults"][k][5]
    events = session["log"]["events"]
    stop = _first_event(events, ["stopped", "est_amplitude"], t_inj)
    assert stop is not None, "no fade of the stand"
    if stop["fault"] != "stopped":
        pytest.skip(f"the stand was faded by {stop['fault']} first, whose fade needs the "
                    "operator")
    back = next((e for e in events if e["kind"] == "state" and e["t_ns"] > stop["t_ns"]
                 and e["to_state"] == "ramp_in"), None)
    assert back is not None, "no ramp-in after the stand"
    asked = [e for e in events if e["kind"] == "command" and e["fault"] == "assist_on"
             and stop["t_ns"] <= e["t_ns"] <= back["t_ns"]]
    if asked:
        # any fault but the stand's and the estimator's takes a kept request back (the
        # supervisor's rule, tests/core/test_supervisor.py); a late node's on a loaded host
        # leaves this session nothing to show (make test once saw the operator ask)
        took = [e["fault"] for e in events if e["kind"] == "fault"
                and stop["t_ns"] < e["t_ns"] <= asked[0]["t_ns"]
                and not set(e["fault"].split(",")) <= KEEP_REQUEST]
        if took and all(set(f.split(",")) <= LATE_ANSWER_FAULTS for f in took):
            pytest.skip(f"a late node's {took} took the kept request back while the wearer "
                        "walked again; the operator asked")
        raise AssertionError(f"the operator asked after the stand: {asked[0]}; faults "
                             f"before it: {took}")
    assert back["t_ns"] - t_inj >= STAND_S * 1e9, "ramp-in while the wearer stood"


def test_sigterm_fades_out_and_exits_zero(session):
    tl = session["timeline"]
    assert tl["term_rc"] == 0
    ticks = [t for t in session["log"]["ticks"] if t["t_wake_ns"] >= tl["term_ns"]]
    assert ticks[0]["state_name"] in ("assist", "fade_out")
    assert ticks[-1]["state_name"] == "transparent"
    assert (ticks[-1]["t_wake_ns"] - tl["term_ns"]) * 1e-9 <= FADE_S + 0.2
    for j in range(2):
        tau = [t["joints"][j]["tau_cmd_nm"] for t in ticks]
        assert max(abs(b - a) * RATE for a, b in zip(tau, tau[1:])) <= SLEW + 1e-6
        assert tau[-1] == 0.0
    names = [e["fault"] for e in session["log"]["events"] if e["kind"] == "fault"]
    assert "term" in names


def test_sd_notify_ready_watchdog_status_stopping(session):
    msgs = session["timeline"]["notify"]
    # each start-up phase done extends systemd's start timeout (run.PHASE_S), then READY
    extend = [m for m in msgs[:3] if m == "EXTEND_TIMEOUT_USEC=30000000"]
    assert len(extend) == 3 and msgs[3].startswith("READY=1"), msgs[:4]
    pings = msgs.count("WATCHDOG=1")
    assert pings >= 100, f"only {pings} watchdog pings"      # every 100 ms for > 30 s
    assert any(m.startswith("STATUS=assist") for m in msgs)
    assert "STOPPING=1" in msgs


def test_sigkill_loses_at_most_chunk_ms_plus_the_drain_period(session):
    """README: a SIGKILL loses at most logging.chunk_ms plus the drain period DRAIN_S
    (daemon/run.py). The drain period is the time since the daemon's main thread last
    made a pass of its loop, read from /proc: DRAIN_S when the machine lets it run, more
    when it held it up; the last tick logged is at most one period and its own wake-up
    latency + compute older than the drain that logged it."""
    from gaitsync.run import DRAIN_S
    dlog = open_log(session["out"] / "kill" / "run.mcap")
    assert not dlog.complete and dlog.warning and "truncated" in dlog.warning
    assert len(dlog.ticks)
    assert cf.loads(dlog.metadata["config"]["toml"])["logging"]["chunk_ms"] == CHUNK_MS
    k = session["timeline"]["kill"]
    tk = dlog.ticks
    lost_ns = k["kill_ns"] - int(tk["t_sched_ns"][-1])
    late_ns = k["kill_ns"] - k["last_drain_ns"]
    rt_ns = int((tk["latency_ns"] + tk["compute_ns"]).max())
    bound_ns = (CHUNK_MS * 1_000_000 + max(late_ns, int(DRAIN_S * 1e9))
                + 1_000_000_000 // RATE + rt_ns)
    assert lost_ns <= bound_ns, f"{lost_ns / 1e6:.1f} ms of ticks lost > {bound_ns / 1e6:.1f}" \
                                f" ms (last drain {late_ns / 1e6:.1f} ms before the kill)"


def test_hub_gone_is_a_bus_off_safe_stop(session):
    tl = session["timeline"]
    assert tl["off_state"] == "safe_stop"
    log = _read(session["out"] / "busoff" / "run.mcap")
    ev = _first_event(log["events"], ["bus_off"], tl["hub_kill_ns"])
    assert ev is not None and ev["reaction"] == "safe_stop"
    # bus_off's bound is 1 tick from the read error; 50 ms for the kernel to close the
    # killed hub's sockets (measured 6.7 ms for bus errors, test_faults)
    assert (ev["t_ns"] - tl["hub_kill_ns"]) * 1e-9 < 0.05
    assert tl["off_rc"] == 0


def test_bad_config_is_refused_before_anything_moves(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text(f'[logging]\ndir = "{tmp_path}"\n[supervisor]\nhb_timeout_ms = 50\n')
    r = subprocess.run(gaitsync_cmd() + ["run", "--config", str(bad)], capture_output=True,
                       text=True, timeout=30)
    assert r.returncode == 2
    assert r.stderr.strip().startswith("gaitsync: error: supervisor.hb_timeout_ms = 50")
    assert not (tmp_path / "run.mcap").exists()


def test_demo_summary_of_the_session(session):
    from gaitsync.demo import summarize
    s = summarize(session["out"])
    # the summary's figures are there and sane, not the estimator's accuracy (that is
    # test_demo_phase): the session walks ~75 s (~60 strides per leg) and assists between
    # its faults (0.5 s after each re-assist at least: > 7 x 0.5 s); 45 deg is less than
    # half the 104 deg RMS of a phase unrelated to the truth (uniform error: pi / sqrt 3)
    assert s["strides"]["l"] > 10 and s["strides"]["r"] > 10
    assert s["state_s"]["assist"] > 7 * 0.5
    for joint in ("left", "right"):
        assert s["phase_samples_assist"][joint] > 100
        assert s["phase_error_assist_rms_deg"][joint] < 45.0    # against the emulator's truth
    assert 0.2 < s["bus_load"] < s["bus_budget"]               # 500 Hz: about 28 %
    assert s["faults"].get("term") == 1
    assert s["log_bytes"] > 0 and s["truth_bytes"] > 0


def test_replay_of_the_logged_inputs_is_bit_exact(session):
    """The estimator inputs are logged exactly as fed: replaying them through a fresh
    gs_gait with the logged config reproduces every estimate bit for bit."""
    import numpy as np

    from gaitsync import config as cf
    from gaitsync._ffi import ffi, lib
    dlog = open_log(session["out"] / "run.mcap")
    recs = dlog.ticks
    assert recs["ring_dropped"][-1] == 0
    assert np.array_equal(np.diff(recs["tick"]), 1 + recs["skipped_now"][1:])
    conf = cf.loads(dlog.metadata["config"]["toml"])
    for j in range(2):
        g = ffi.new("gs_gait_t *")
        assert lib.gs_gait_init(g, cf.gait_params(conf["estimator"])) == lib.GS_OK
        n = len(recs)
        theta = np.ascontiguousarray(recs[f"joints.{j}.fed_angle_rad"], dtype=np.float64)
        ev = np.ascontiguousarray(recs[f"joints.{j}.fed_ev"], dtype=np.float64)
        dt = np.ascontiguousarray(recs[f"joints.{j}.fed_dt_s"], dtype=np.float64)
        out = ffi.new("gs_gait_out_t[]", n)
        lib.gs_gait_run(g, ffi.from_buffer("double[]", theta), ffi.from_buffer("double[]", ev),
                        ffi.from_buffer("double[]", dt), 0.0, n, out)
        got = np.array([out[i].phase for i in range(0, n, 7)])
        want = recs[f"joints.{j}.phase_rad"][::7]
        assert np.array_equal(got, want), f"joint {j}: replay differs"
        got = np.array([out[i].theta_hat for i in range(0, n, 7)])
        assert np.array_equal(got, recs[f"joints.{j}.theta_hat_rad"][::7])


def test_a_joint_with_bad_input_runs_on_the_oscillators_memory(session):
    """README: the oscillators keep the phase running on their memory for joints whose
    input is bad (Yan 2017 §4.3). Whenever a joint has an input fault (stale, invalid,
    stuck, rate, range: gs_supervisor.c INPUT_FAULTS) the loop feeds its estimator no
    angle (NaN) in the next tick, whatever the encoder reads; through the longest such
    fault of the session the phase runs on, every step forward, at the learned frequency
    (mean step within 10 % of omega dt: the oscillator free-runs at omega; Yan's phase
    error compensation spreads the residual event error, <= 0.155 rad in the paper, over
    a stride: 2.5 % of 2 pi), while the other joint is fed."""
    import numpy as np
    tk = session["log"]["dlog"].ticks
    bits = sum(1 << ls.FAULT_NAMES.index(n) for n in ("stale", "invalid", "stuck", "rate", "range"))
    longest = (0, np.zeros(0, np.int64))
    for j in range(2):
        faulty = (tk[f"joints.{j}.faults"] & bits) != 0
        bad = faulty[:-1]                                       # the fault of tick i-1 ...
        assert bad.sum() >= 100, f"joint {j}: {bad.sum()} ticks with an input fault"
        fed = tk[f"joints.{j}.fed_angle_rad"][1:]               # ... decides tick i's feed
        assert np.all(np.isnan(fed[bad])), f"joint {j}: fed an angle while its input was bad"
        idx = np.flatnonzero(faulty)
        for run in np.split(idx, np.flatnonzero(np.diff(idx) > 1) + 1):
            if len(run) > len(longest[1]):
                longest = (j, run)
    j, run = longest
    assert len(run) >= 100, f"the longest input fault held {len(run)} ticks"
    win = tk[run[0] + 1:run[-1] + 1]
    assert np.isfinite(win[f"joints.{1 - j}.fed_angle_rad"]).any()      # the other is fed
    step = np.diff(np.unwrap(win[f"joints.{j}.phase_rad"]))
    assert np.all(step > 0)
    expected = (win[f"joints.{j}.omega_rad_s"] * win["dt_s"])[1:]
    assert abs(step.mean() / expected.mean() - 1) < 0.10
