"""A walking trial as a lab runs it, with real processes (hub, emulator, daemon at
500 Hz) and real Foxglove-protocol clients on the live view:

the wearer stands (10 s) with a 4 deg encoder mounting offset and 12 N load-cell
offsets (emulator.encoder.zero_offset_deg, emulator.load_cell.offset_n) -> zero both
encoders (the right one at a posture of 2 deg) -> tare both load cells -> walk ->
assist (phase_profile push-off) -> a tare is refused while assisting -> mark 1 ->
``set assist.mode oscillator_impedance`` and ``estimator.phase.kp`` -> mark 2 -> SIGTERM ->
restart: the offsets are applied at start-up and in the new log's metadata.

One viewer reads the live view the whole time; another subscribes and never reads.
"""
from __future__ import annotations

import math
import pathlib
import signal
import subprocess
import time

import numpy as np
import pytest

from gaitsync import logschema as ls
from gaitsync.demo import DEMO_ASSIST, Processes, gaitsync_cmd
from gaitsync.tools.logread import open_log, open_truth

from .foxglove_ws import StuckViewer, Viewer, layout_paths
from .rig import FADE_S, RAMP_S, RATE
from .rig import status as _status
from .rig import wait_assist as _wait_assist

pytestmark = [pytest.mark.slow, pytest.mark.timeout(300)]

ZERO_OFFSET_DEG = 4.0        # emulator.encoder.zero_offset_deg (both encoders)
LOAD_OFFSET_N = 12.0         # emulator.load_cell.offset_n (both load cells)
RIGHT_EXTRA_N = 8.0          # + an 'offset' fault on load_r: the right cell is 20 N off
# muscle pretension above both offsets: a tare that forgot to vent would read the force
# loop's set-point (it closes on the load cell) instead of the unloaded cell
PRETENSION_N = 30.0
RIGHT_POSTURE_DEG = 2.0      # `ctl zero right --angle 2`
STAND_S = 10.0               # the wearer stands this long (two zeros of >= 2 s), then walks
LIVE_TICK_HZ = 250.0         # decimation 2 of RATE; the issue asks >= 100 msg/s
OVERRUN_TICKS = 50           # as test_daemon: host stalls of up to ~35 ms are not the test's
# encoder LSB = 360 / 2**14 deg (emulator.encoder.resolution_bits): a mean over a still
# posture is within half of it; twice it leaves room for the sway of settling
ZERO_TOL_DEG = 2 * 360 / 2**14
KP_NEW = 0.6                 # estimator.phase.kp set live (the demo config's is 0.8)
NEW_MODE = "oscillator_impedance"   # from the demo's phase_profile: both smooth in phase
PUSH_OFF_NM = -6.0           # left commanded torque below this (peak -15 N m at level 0.5)


def _wait_state(procs, states, timeout):
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        if _status(procs).get("state") in states:
            return
        time.sleep(0.05)
    raise AssertionError(f"not in {states} within {timeout} s: {_status(procs)}")


def _retry(req, request, tries=3):
    """What an operator does when a loaded machine's emulator answered too few SYNCs
    in the window, or the posture was still creeping (the refusal says which): ask again.
    Any other refusal is final."""
    for _ in range(tries):
        reply = req(request)
        if reply["ok"] or not ("valid samples" in reply["error"]
                               or "still settling" in reply["error"]):
            break
    return reply


@pytest.fixture(scope="module")
def trial(tmp_path_factory):
    out = tmp_path_factory.mktemp("trial")
    scenario = out / "stand_walk.toml"
    scenario.write_text(f'description = "stand {STAND_S} s, then walk 2.4 km/h"\n[wearer]\n'
                        f'profile = "yan2017"\nstand_s = {STAND_S}\nhold_s = 600.0\n'
                        f'[[fault]]\nnode = "load_r"\ntype = "offset"\nstart_s = 0.0\n'
                        f'value = {RIGHT_EXTRA_N}\n')
    extra = (DEMO_ASSIST + f"[emulator.encoder]\nzero_offset_deg = {ZERO_OFFSET_DEG}\n"
             f"[emulator.load_cell]\noffset_n = {LOAD_OFFSET_N}\n")
    procs = Processes(out, str(scenario), seed=3, rate_hz=RATE, extra_config=extra,
                      overrides={"ramp_s": str(RAMP_S), "fade_s": str(FADE_S),
                                 "overrun_ticks": str(OVERRUN_TICKS), "level": "0.5",
                                 "pretension_n": str(PRETENSION_N),
                                 "enabled": "true", "port": "0", "tick_hz": str(LIVE_TICK_HZ)})
    r: dict = {"out": out, "replies": {}}
    with procs:
        url = None
        for _ in range(100):
            url = _status(procs).get("live")
            if url:
                break
            time.sleep(0.05)
        assert url and url.startswith("ws://127.0.0.1:"), url
        viewer = Viewer(url, [ls.TOPIC_TICK, ls.TOPIC_MARKS, ls.TOPIC_PARAMS, ls.TOPIC_STATUS])
        stuck = StuckViewer(int(url.rsplit(":", 1)[1]))
        try:
            _wait_state(procs, ("learning",), 10.0)
            req = procs.ctl_request
            r["replies"]["zero_left"] = _retry(req, {"cmd": "zero", "arg": {"joint": "left"}})
            r["replies"]["zero_right"] = _retry(req, {"cmd": "zero", "arg": {
                "joint": "right", "angle_deg": RIGHT_POSTURE_DEG}})
            r["replies"]["tare"] = _retry(req, {"cmd": "tare", "arg": "all"})
            _wait_assist(procs, 60.0)
            r["replies"]["tare_assisting"] = req({"cmd": "tare", "arg": "left"})
            r["replies"]["mark1"] = req({"cmd": "mark", "arg": "condition A end"})
            # the mode change, during the left push-off, watched on the live view: a step
            # there would be the largest the change could make. A loaded machine may
            # stall the emulator into a fault and a fade-out during the cross-fade: then
            # assist again and change back (up to 3 times), so that one change is judged
            # on a cross-fade wholly in assist
            modes = ["phase_profile", NEW_MODE]
            for attempt in range(3):
                _wait_assist(procs, 60.0)
                t0 = time.monotonic()
                while time.monotonic() - t0 < 10.0:
                    last = viewer.messages[ls.TOPIC_TICK][-1][2]
                    if last.joints[0].tau_cmd_nm < PUSH_OFF_NM:
                        break
                    time.sleep(0.002)
                change = {"assist.mode": modes[(attempt + 1) % 2]}
                if attempt == 0:                # a gain the config does not have (the
                    change["estimator.phase.kp"] = KP_NEW   # preset's kp is 0.8)
                rep = req({"cmd": "set", "arg": change})
                r["replies"].setdefault("set", rep)
                r["replies"]["set_last"] = rep
                if attempt == 0:
                    r["replies"]["set_busy"] = req({"cmd": "set", "arg": {"assist.kp_stance": -2.0}})
                    r["replies"]["set_bad"] = req({"cmd": "set", "arg": {"assist.mode": "fast"}})
                    r["replies"]["set_fixed"] = req({"cmd": "set",
                                                     "arg": {"assist.tau_max_nm": 10.0}})
                time.sleep(FADE_S + 0.5)
                k = rep["tick"]
                seen = [m[2] for m in viewer.messages[ls.TOPIC_TICK][-2 * RATE:]
                        if k - 40 <= m[2].tick <= k + FADE_S * RATE + 40]
                if seen and all(m.state == ls.STATE_NAMES.index("assist") and m.scale == 1.0
                                for m in seen):
                    break
            time.sleep(0.5)
            r["replies"]["get"] = req({"cmd": "get", "arg": "assist.mode"})
            r["replies"]["mark2"] = req({"cmd": "mark", "arg": "condition B"})
            # a drifting load cell is not tared: fade out, drift, tare -> refused
            req({"cmd": "assist", "arg": "off"})
            # (a host stall may have safe-stopped it: a tare may run there too)
            _wait_state(procs, ("transparent", "safe_stop"), 5.0)
            assert procs.emulator_command("fault load_l offset_drift rate_n_per_s=20")\
                .startswith("ok")
            r["replies"]["tare_drifting"] = req({"cmd": "tare", "arg": "left"})
            # the stuck viewer's outbox fills once the server's socket buffers are full
            # (a few MB, ~20 s of 250 msg/s): wait for the SDK to report it
            t0 = time.monotonic()
            while time.monotonic() - t0 < 30.0:
                r["status"] = _status(procs)
                if r["status"].get("live_client_overflows"):
                    break
                time.sleep(0.2)
        finally:
            viewer.close()
            stuck.close()
        r["viewer"] = viewer
        r["term_rc"] = procs.stop_daemon(signal.SIGTERM)
        # restart on the same bus and calibration file, in its own folder
        (out / "restart").mkdir()
        cfg = (out / "gaitsync.toml").read_text().replace(f'dir = "{out}"',
                                                           f'dir = "{out / "restart"}"')
        (out / "restart" / "gaitsync.toml").write_text(cfg)
        procs.start_daemon(out / "restart" / "gaitsync.toml", name="daemon_restart")
        time.sleep(1.5)
        r["restart_status"] = _status(procs)
        procs.stop_daemon(name="daemon_restart")
    r["log"] = open_log(out / "run.mcap")
    r["truth"] = open_truth(out / "truth.mcap")
    r["restart"] = open_log(out / "restart" / "run.mcap")
    return r


def test_live_view_streams_the_logged_ticks(trial):
    v, dlog = trial["viewer"], trial["log"]
    assert not v.errors, v.errors
    ticks = v.messages[ls.TOPIC_TICK]
    t = np.array([m[0] for m in ticks])
    rate = (len(t) - 1) / (t[-1] - t[0])
    assert rate >= 100.0, rate                      # the floor
    # the decimation: every logged tick whose index is a multiple of RATE / LIVE_TICK_HZ
    # (a tick the loop skipped after a late wake-up has no record), none lost
    idx = np.array([m[2].tick for m in ticks], dtype=np.int64)
    logged = dlog.ticks["tick"].astype(np.int64)
    expect = logged[(logged % round(RATE / LIVE_TICK_HZ) == 0) & (logged >= idx[0]) &
                    (logged <= idx[-1])]
    assert idx.tolist() == expect.tolist()
    # every decoded field equals the log's record of that tick, bit for bit
    by_tick = {int(k): i for i, k in enumerate(dlog.ticks["tick"])}
    checked = 0
    for _, t_ns, m in ticks[::25]:
        rec = dlog.ticks[by_tick[m.tick]]
        assert t_ns == int(rec["t_sched_ns"])
        for name, _u, _d in ls.TICK_FIELDS:
            assert getattr(m, name) == rec[name], name
        for j in range(2):
            for name, _u, _d in ls.JOINT_FIELDS:
                ours = float(rec[f"joints.{j}.{name}"])
                theirs = float(getattr(m.joints[j], name))
                assert theirs == ours or (math.isnan(ours) and math.isnan(theirs)), (j, name)
        checked += 1
    assert checked > 50
    # marks, parameter changes and the status reach the viewer too
    assert [m[2]["n"] for m in v.messages[ls.TOPIC_MARKS]] == [1, 2]
    assert any(m[2]["key"] == "assist.mode" for m in v.messages[ls.TOPIC_PARAMS])
    st = [m[2] for m in v.messages[ls.TOPIC_STATUS]]
    assert st and {"state", "live_dropped", "modes"} <= set(st[-1])
    # the layout's status fields are the ones the daemon sends
    shipped = (pathlib.Path(__file__).resolve().parents[2] / "config" / "foxglove-layout.json")
    fields = {f for t, f in layout_paths(shipped.read_text()) if t == ls.TOPIC_STATUS and f}
    assert fields and fields <= set(st[-1]), fields - set(st[-1])


def test_a_viewer_that_stops_reading_costs_nothing(trial):
    dlog, st = trial["log"], trial["status"]
    tk = dlog.ticks
    # the log is whole: every tick executed is logged, nothing dropped on the way
    steps = np.diff(tk["tick"].astype(np.int64))
    assert (steps == 1 + tk["skipped_now"][1:].astype(np.int64)).all()
    assert int(tk["ring_dropped"][-1]) == 0 and int(tk["frames_dropped"][-1]) == 0
    # the deadlines: no overrun fault (overrun_ticks missed in a row) in the whole run
    assert int(tk["overrun_run"].max()) < OVERRUN_TICKS
    assert not [e for e in dlog.events if e.get("fault") == "overrun"]
    # the good viewer kept getting every decimated tick until it closed
    v = trial["viewer"]
    assert v.messages[ls.TOPIC_TICK][-1][2].tick > int(tk["tick"][-1]) - 2 * RATE
    # the stuck viewer's drops are counted, in ctl status and in the log
    assert st["live_client_overflows"] >= 1, st
    assert any("full" in line.get("message", "") and line["message"].startswith("live view")
               for line in dlog.daemon_log)


def test_zero_sets_the_encoder_offsets_at_the_held_posture(trial):
    rz, rr = trial["replies"]["zero_left"], trial["replies"]["zero_right"]
    assert rz["ok"] and rr["ok"], (rz, rr)
    # the truth of the window each zero averaged (the second before it took effect;
    # the truth log's times are CLOCK_REALTIME, the daemon's CLOCK_MONOTONIC)
    from gaitsync.mcaplog import read_messages
    dlog = trial["log"]
    clock = dlog.metadata["clock"]
    to_real = int(clock["realtime_ns"]) - int(clock["monotonic_ns"])
    truth = [(t, m) for _, t, m in read_messages(trial["out"] / "truth.mcap", {"/truth/tick"})]
    pc = {p["key"]: p for p in dlog.params}
    for name, reply, posture in (("left", rz, 0.0), ("right", rr, RIGHT_POSTURE_DEG)):
        side = name[0]
        t_end = pc[f"calibration.{name}.angle_offset_deg"]["t_ns"] + to_real
        window = [m[f"ankle_{side}_rad"] for t, m in truth if t_end - 1.0e9 <= t <= t_end - 0.1e9]
        assert len(window) > 10
        expect = math.degrees(float(np.mean(window))) + ZERO_OFFSET_DEG - posture
        assert abs(reply[name]["angle_offset_deg"] - expect) <= ZERO_TOL_DEG, (name, reply, expect)
    # from the next tick on the daemon reads the encoder minus the offset: the true angle
    # + mounting offset - offset (the posture may still creep under the pretension)
    k = int(np.searchsorted(dlog.ticks["tick"], pc["calibration.left.angle_offset_deg"]["tick"]))
    after = slice(k + 5, k + 100)
    t0, t1 = (int(dlog.ticks["t_sched_ns"][i]) + to_real for i in (after.start, after.stop))
    true_after = math.degrees(float(np.mean([m["ankle_l_rad"] for t, m in truth if t0 <= t <= t1])))
    meas = float(np.nanmean(np.degrees(dlog.joint(0, "meas_angle_rad")[after])))
    assert abs(meas - (true_after + ZERO_OFFSET_DEG - rz["left"]["angle_offset_deg"])) <= ZERO_TOL_DEG


def test_tare_recovers_the_load_cell_offsets_and_is_refused_while_assisting(trial):
    rt = trial["replies"]["tare"]
    assert rt["ok"], rt
    for name, injected in (("left", LOAD_OFFSET_N), ("right", LOAD_OFFSET_N + RIGHT_EXTRA_N)):
        # the issue: within 1 % of the injected offset
        assert abs(rt[name]["load_offset_n"] - injected) <= 0.01 * abs(injected), rt
    truth = open_truth(trial["out"] / "truth.mcap").joints
    assert set(np.round(truth["load_r_offset_n"], 6)) == {LOAD_OFFSET_N + RIGHT_EXTRA_N}
    refused = trial["replies"]["tare_assisting"]
    assert not refused["ok"] and "(assisting:" in refused["error"], refused
    drifting = trial["replies"]["tare_drifting"]
    assert not drifting["ok"] and "left load cell not still" in drifting["error"], drifting
    # the offsets are in the file, and the restarted daemon applies them at start-up
    text = (trial["out"] / "calibration.toml").read_text()
    assert f"load_offset_n = {rt['left']['load_offset_n']!r}" in text
    meta = trial["restart"].metadata["calibration"]
    assert float(meta["left.load_offset_n"]) == rt["left"]["load_offset_n"]
    assert float(meta["right.angle_offset_deg"]) == \
        trial["replies"]["zero_right"]["right"]["angle_offset_deg"]
    assert f"left load {rt['left']['load_offset_n']:+.3f} N" in trial["restart_status"]["calibration"]


def test_marks_are_logged_listed_and_cut_between(trial, tmp_path):
    dlog = trial["log"]
    m1, m2 = trial["replies"]["mark1"], trial["replies"]["mark2"]
    assert [m["n"] for m in dlog.marks] == [1, 2]
    assert dlog.marks[0]["text"] == "condition A end" and dlog.marks[0]["tick"] == m1["tick"]
    # the two clocks of a mark agree with the log's (monotonic, realtime) pair within
    # 50 ms (NTP slew over a minute is far below that; the pair is read together)
    clock = dlog.metadata["clock"]
    offset = int(clock["realtime_ns"]) - int(clock["monotonic_ns"])
    for m in dlog.marks:
        assert abs(m["realtime_ns"] - m["monotonic_ns"] - offset) < 50_000_000
        k = int(np.searchsorted(dlog.ticks["tick"], m["tick"]))
        assert abs(int(dlog.ticks["t_sched_ns"][k]) - m["monotonic_ns"]) < 50_000_000
    info = subprocess.run(gaitsync_cmd() + ["log", "info", str(dlog.path)], capture_output=True,
                          text=True, timeout=60)
    assert info.returncode == 0, info.stderr
    assert "marks: 2" in info.stdout and "condition A end" in info.stdout
    assert f"assist.mode: 'phase_profile' -> '{NEW_MODE}'" in info.stdout
    csv = tmp_path / "cut.csv"
    ex = subprocess.run(gaitsync_cmd() + ["log", "export", str(dlog.path), "--format", "csv",
                                          "--from-mark", "1", "--to-mark", "condition B",
                                          "-o", str(csv)], capture_output=True, text=True,
                        timeout=60)
    assert ex.returncode == 0, ex.stderr
    rows = csv.read_text().splitlines()[1:]
    col = csv.read_text().splitlines()[0].split(",").index("tick")
    ticks = [int(r.split(",")[col]) for r in rows]
    expect = dlog.ticks["tick"][(dlog.ticks["tick"] >= m1["tick"]) &
                                (dlog.ticks["tick"] <= m2["tick"])]
    assert ticks == expect.tolist() and ticks[0] == m1["tick"] and ticks[-1] == m2["tick"]
    bad = subprocess.run(gaitsync_cmd() + ["log", "export", str(dlog.path), "--format", "csv",
                                           "--from-mark", "7", "-o", str(tmp_path / "x.csv")],
                         capture_output=True, text=True, timeout=60)
    assert bad.returncode != 0 and "mark '7'" in bad.stderr and len(bad.stderr.splitlines()) == 1


def _osc_impedance_torque(p, ai, q_ref, dq_ref):
    """Lintzen eq 1 at support ratio 1 (csrc/gs_assist.h) on a logged tick: the reference
    q_ref, q_ref' is the one the loop logged (the live estimator's look-up, eq 11, which an
    offline replay of the log cannot call), k(phi) and b(phi) from the C tables, times the
    gait-activity factor, which the C gives as the phase_profile torque of a table of ones."""
    from gaitsync._ffi import ffi, lib
    assert p.mode == lib.GS_ASSIST_OSC_IMPEDANCE
    q = ai.theta_hat_rad if math.isnan(ai.angle_rad) else ai.angle_rad
    k = lib.gs_assist_table(p.k_nm_rad, p.table_n, ai.phase_rad)
    b = lib.gs_assist_table(p.b_nm_s_rad, p.table_n, ai.phase_rad)
    ones = ffi.new("gs_assist_params_t *")
    ffi.memmove(ones, p, ffi.sizeof("gs_assist_params_t"))
    ones.mode = lib.GS_ASSIST_PHASE_PROFILE
    for i in range(p.table_n):
        ones.profile_nm[i] = 1.0
    activity = lib.gs_assist_mode_torque(ones, ai)
    return (k * (q_ref - q) + b * (dq_ref - ai.dtheta_hat_rad_s)) * activity


def _mode_torque(p, ai, q_ref, dq_ref):
    """The mode torque of params p on a logged tick: the C black box, or for the oscillator
    impedance Lintzen eq 1 on the logged reference (_osc_impedance_torque)."""
    from gaitsync._ffi import lib
    if p.mode == lib.GS_ASSIST_OSC_IMPEDANCE:
        return _osc_impedance_torque(p, ai, q_ref, dq_ref)
    return lib.gs_assist_mode_torque(p, ai)


def test_set_is_validated_logged_and_bumpless(trial):
    from gaitsync import config as cf
    from gaitsync._ffi import ffi, lib
    rep = trial["replies"]
    assert rep["set"]["ok"] and rep["set"]["assist.mode"] == ["phase_profile", NEW_MODE], rep
    last = rep["set_last"]
    assert rep["get"]["assist.mode"] == last["assist.mode"][1]
    assert not rep["set_busy"]["ok"] and "fading" in rep["set_busy"]["error"], rep["set_busy"]
    assert not rep["set_bad"]["ok"] and rep["set_bad"]["error"].startswith("assist.mode = 'fast'")
    assert not rep["set_fixed"]["ok"] and rep["set_fixed"]["error"].startswith("assist.tau_max_nm")
    dlog = trial["log"]
    first = next(p for p in dlog.params if p["key"] == "assist.mode")
    assert (first["old"], first["new"], first["source"]) == ("phase_profile", NEW_MODE, "ctl set")
    change = next(p for p in dlog.params if p["key"] == "assist.mode" and p["tick"] == last["tick"])
    old_mode, new_mode = last["assist.mode"]
    # the C black box (gs_assist_mode_torque) for the old and the new params on the
    # logged inputs: the logged mode torque is their raised-cosine cross-fade, and the
    # commanded torque's rate stays within the fade bound of csrc/gs_switch.h
    conf_old = cf.loads(dlog.metadata["config"]["toml"])
    tk = dlog.ticks
    k0 = int(np.searchsorted(tk["tick"], change["tick"]))
    n = round(FADE_S * RATE) + 20
    seg = tk[k0 - 20:k0 + n]
    assert (seg["state"] == ls.STATE_NAMES.index("assist")).all()
    import tomllib
    import tomli_w
    doc = tomllib.loads(conf_old.text)
    for j in ("left", "right"):
        doc["assist"][j].pop("mode", None)
    doc["assist"]["mode"] = old_mode
    conf_old = cf.loads(tomli_w.dumps(doc))
    doc["assist"]["mode"] = new_mode
    conf_new = cf.loads(tomli_w.dumps(doc))
    for j, name in enumerate(("left", "right")):
        p_old, p_new = cf.assist_params(conf_old, name), cf.assist_params(conf_new, name)
        ai = ffi.new("gs_assist_input_t *")
        old, new = [], []
        for rec in seg:
            g = lambda f: float(rec[f"joints.{j}.{f}"])        # noqa: E731
            ai.dt_s, ai.angle_rad, ai.force_n = float(rec["dt_s"]), g("meas_angle_rad"), g("force_n")
            ai.contact = int(rec[f"joints.{j}.contact"])
            ai.theta_hat_rad, ai.dtheta_hat_rad_s = g("theta_hat_rad"), g("dtheta_hat_rad_s")
            ai.ddtheta_hat_rad_s2, ai.phase_rad = g("ddtheta_hat_rad_s2"), g("phase_rad")
            ai.omega_rad_s, ai.amplitude_rad = g("omega_rad_s"), g("amplitude_rad")
            ai.gait = ffi.NULL
            # (a retried change goes back: either side may be the oscillator impedance)
            old.append(_mode_torque(p_old, ai, g("q_ref_rad"), g("dq_ref_rad_s")))
            new.append(_mode_torque(p_new, ai, g("q_ref_rad"), g("dq_ref_rad_s")))
        old, new = np.array(old), np.array(new)
        raw = seg[f"joints.{j}.tau_raw_nm"]
        tsw = np.cumsum(seg["dt_s"]) - np.cumsum(seg["dt_s"])[19]   # 0 at the change tick
        w = np.where(tsw <= 0, 0.0, np.where(tsw >= FADE_S, 1.0,
                                             0.5 * (1 - np.cos(np.pi * np.clip(tsw, 0, FADE_S) / FADE_S))))
        np.testing.assert_allclose(raw[:20], old[:20], atol=1e-9)       # before: the old mode
        np.testing.assert_allclose(raw, (1 - w) * old + w * new, atol=1e-9)
        assert np.abs(new - old).max() > 1.0          # the change is a real one (N m)
        # |d tau_cmd| <= level (max(|d tau_old|, |d tau_new|) + |dw| |tau_new - tau_old|)
        level = float(seg["level"][0])
        bound = level * (np.maximum(np.abs(np.diff(old)), np.abs(np.diff(new))) +
                         np.abs(np.diff(w)) * np.abs(new - old)[:-1]) + 1e-9
        step = np.abs(np.diff(seg[f"joints.{j}.tau_cmd_nm"]))
        assert (step <= bound).all(), (step - bound).max()
    # the estimator gain change is applied at a logged tick: replay stays bit-exact
    assert any(p["key"] == "estimator.phase.kp" and p["new"] == KP_NEW for p in dlog.params)
    rp = subprocess.run(gaitsync_cmd() + ["log", "replay", str(dlog.path), "--check"],
                        capture_output=True, text=True, timeout=120)
    assert rp.returncode == 0, rp.stderr
