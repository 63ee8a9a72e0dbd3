"""The faultcheck judge's rules on logs built tick by tick (the daemon's own tick
layout, logschema.tick_dtype), each where the matrix on main judged a row wrongly:
a safe stop that takes over a fade, a silence of the whole emulator, RATE on the
supervisor's clock, an EMCY read in its tick after the wake, an injection into a walk
timed on a wrong harmonic."""
from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np

from gaitsync import config as cf
from gaitsync import logschema as ls
from gaitsync.devices.config import load_config
from gaitsync.devices.faults import SCENARIO_DIR
from gaitsync.reliability import judge as jd

EXAMPLE = SCENARIO_DIR.parent / "gaitsync.toml"
TICK_NS = 1_000_000
ST = {name: i for i, name in enumerate(ls.STATE_NAMES)}


def _ctx() -> jd.Context:
    return jd.Context.of(SimpleNamespace(conf=cf.load(EXAMPLE), emu_conf=load_config(EXAMPLE)))


def _logs(n: int, *, freq_hz: float = 0.9, frames=None, events=()) -> jd.Logs:
    """n ticks of steady assistance at 1 kHz (wake k ms, 50 us of work each)."""
    t = np.zeros(n, ls.tick_dtype(ls.tick_layout()))
    t["tick"] = np.arange(n)
    t["t_wake_ns"] = 10**9 + np.arange(n, dtype=np.int64) * TICK_NS
    t["compute_ns"] = 50_000
    t["dt_s"] = 1e-3
    t["state"] = ST["assist"]
    t["scale"] = 1.0
    for j in range(2):
        t[f"joints.{j}.omega_rad_s"] = 2 * math.pi * freq_hz
        t[f"joints.{j}.valve_mode"] = 2
        t[f"joints.{j}.tau_cmd_nm"] = -10.0
        t[f"joints.{j}.meas_angle_rad"] = 0.1 * np.sin(np.arange(n) * 2 * math.pi * freq_hz * 1e-3)
    lg = SimpleNamespace(ticks=t, events=list(events), frames=frames)
    truth = SimpleNamespace(log_time_ns=t["t_wake_ns"].astype(np.int64).copy(),
                            tick={"freq_hz": np.full(n, freq_hz),
                                  "phase_l_rad": np.zeros(n), "phase_r_rad": np.zeros(n)})
    return jd.Logs(lg, truth, 0, _ctx())


def _fade(L: jd.Logs, d: int, slew: float) -> None:
    """A fade from tick d at the joints' slew bound."""
    t = L.t
    for k in range(d, len(t)):
        t["state"][k] = ST["fade_out"]
        for j in range(2):
            t[f"joints.{j}.tau_cmd_nm"][k] = min(0.0, -10.0 + slew * 1e-3 * (k - d + 1))
        t["scale"][k] = max(0.0, 1.0 - (k - d + 1) * 1e-3)


def test_a_safe_stop_during_a_fade_takes_over():
    """The hub going away: STALE fades, BUS_OFF two ticks later is a safe stop that vents
    and zeroes the torque at once. The step is the safe stop's, not the fade's: the fade
    is judged up to the tick before it (main failed it: |dtau/dt| 14120 N m/s)."""
    L = _logs(400)
    c = L.ctx
    d = 100
    _fade(L, d, min(c.slew))
    t = L.t
    t["state"][d + 2:] = ST["safe_stop"]
    for j in range(2):
        t[f"joints.{j}.tau_cmd_nm"][d + 2:] = 0.0
        t[f"joints.{j}.valve_mode"][d + 2:] = 0
    t["scale"][d + 2:] = 0.0
    res: dict = {"reaction": "fade"}
    why = jd._reaction(L, d, "fade", res)
    assert why == [] and res["reaction"] == "fade, then safe_stop"
    # a safe stop that does not vent is still found
    for j in range(2):
        t[f"joints.{j}.valve_mode"][d + 2] = 2
    assert jd._reaction(L, d, "fade", {"reaction": "fade"}) == \
        ["safe stop during the fade: not vented in its tick"]
    # and a step without a safe stop is a fade beyond its bound
    L2 = _logs(400)
    _fade(L2, d, min(c.slew))
    for j in range(2):
        L2.t[f"joints.{j}.tau_cmd_nm"][d + 2:] = 0.0
    L2.t["state"][d + 2:] = ST["transparent"]
    assert any("|dtau/dt|" in w for w in jd._reaction(L2, d, "fade", {"reaction": "fade"}))


def test_every_sensor_silent_together_is_the_emulator():
    """STALE on the faulted node is the fault's own unless every sensor node missed the
    same SYNCs: then the emulator's process did not answer (late_answers)."""
    L = _logs(100)
    c = L.ctx
    d, n = 60, c.sup.stale_ticks
    bit = {k: 1 << c.node_bits[k] for k in ("enc_l", "enc_r", "load_l", "load_r")}
    L.t["missing_mask"][d - n + 1:d + 1] = bit["enc_l"]
    assert not jd._emulator_silent(L, d)
    L.t["missing_mask"][d - n + 1:d + 1] = sum(bit.values())
    assert jd._emulator_silent(L, d)
    L.t["missing_mask"][d - n + 1] = bit["enc_l"]         # one SYNC answered by the others
    assert not jd._emulator_silent(L, d)


def test_rate_is_judged_on_the_supervisors_clock():
    """The supervisor's rate is the angle step over the sum of the ticks' dt since the
    previous valid sample, not over the wake times: a late wake then an early one do
    not change it (main found 'no run of implausible rates' for noise_burst)."""
    L = _logs(100)
    c = L.ctx
    step = c.sup.rate_max_rad_s * 1e-3 * 1.05            # 5 % over the bound each tick
    a = L.t["joints.0.meas_angle_rad"]
    a[:] = 0.0
    d = 50
    n = c.sup.rate_ticks
    for k in range(d - n + 1, d + 1):
        a[k] = a[k - 1] + step * (1 if k % 2 else -1)
    a[d + 1:] = a[d]
    L.t["t_wake_ns"][d - 1:] += 400_000                  # woke 0.4 ms late once
    L.wake = L.t["t_wake_ns"].astype(np.int64)
    k, note, count = jd.onset(L, "rate", d, 0, "enc_l")
    assert k == d - n + 1 and count == n, note


def test_a_frame_read_in_its_tick_after_the_wake_justifies_it():
    """The loop drains the bus after it wakes: an EMCY received 20 us after tick d's
    wake is read by tick d (main found 'no EMCY frame' for invalid@enc_l)."""
    c = _ctx()
    emcy = c.ids["enc_l"]["emcy"]
    d = 40
    t_rx = 10**9 + d * TICK_NS + 20_000
    rx = np.zeros(1, ls.frame_dtype())
    rx["can_id"], rx["t_ns"], rx["len"] = emcy, t_rx, 8
    L = _logs(100, frames={ls.TOPIC_CAN_RX: rx})
    k, note, _ = jd.onset(L, "emcy", d, 0, "enc_l")
    assert k == d and note == "enc_l"
    assert jd.onset(L, "emcy", d - 1, 0, "enc_l")[0] is None      # not before it arrived


def test_an_injection_into_a_walk_on_a_wrong_harmonic_is_said():
    L = _logs(100, freq_hz=0.9)
    assert jd._on_the_fundamental(L, 50, int(L.wake[50])) == []
    L.t["joints.1.omega_rad_s"][50] = 2 * math.pi * 0.9 * 2.07
    assert jd._on_the_fundamental(L, 50, int(L.wake[50])) == \
        [f"estimator: {L.ctx.joints[1]} omega x2.07 the gait's at the injection"]
    L.truth_mono = None                                    # no truth: nothing to say
    assert jd._on_the_fundamental(L, 50, int(L.wake[50])) == []
