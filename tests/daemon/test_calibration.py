"""Calibration file and the tare / zero procedure (gaitsync.calibration) on generated
tick records: offsets from the raw signal, refusals with their reason, bounds."""
from __future__ import annotations

import numpy as np
import pytest

from gaitsync import calibration as cal
from gaitsync import logschema as ls
from gaitsync.config import DEFAULTS

LIMITS = DEFAULTS["calibration"]
HZ = 500.0


def _ticks(n, force, angle, state="learning", start=100):
    tk = np.zeros(n, ls.tick_dtype(ls.tick_layout()))
    tk["tick"] = np.arange(start, start + n)
    tk["state"] = ls.STATE_NAMES.index(state)
    for j in range(2):
        tk[f"joints.{j}.force_n"] = force
        tk[f"joints.{j}.meas_angle_rad"] = angle
    return tk


def _proc(kind, old=0.0, **kw):
    return cal.Procedure(kind=kind, joints=[0, 1], names=["left", "right"], limits=LIMITS,
                         old={"left": old, "right": old}, tick_hz=HZ,
                         settle_s=0.5 if kind == "tare" else 0.0, window_s=1.0, **kw)


def _feed(p, tk, batch=37):
    for a in range(0, len(tk), batch):
        p.feed(tk[a:a + batch], ls.STATE_NAMES)
    return p.result


def test_tare_is_the_mean_raw_force_after_the_settle_time():
    rng = np.random.default_rng(1)
    n = int(2.6 * HZ)
    force = 7.0 + rng.normal(0, 0.5, n)          # samples already corrected by old = 3 N
    force[: int(0.5 * HZ)] += 40.0                # the muscle still emptying: not averaged
    force[::7] = np.nan                           # late answers: no sample that tick
    status, new = _feed(_proc("tare", old=3.0), _ticks(n, force, 0.0))
    assert status == "ok"
    old, value, sd, m = new["left"]
    assert old == 3.0 and abs(value - 10.0) < 0.1 and sd < 0.6 and m < HZ


def test_zero_takes_the_posture_angle_and_the_old_offset_into_account():
    n = int(2.2 * HZ)
    angle = np.full(n, np.radians(5.0))           # read with an old offset of 1 deg
    status, new = _feed(_proc("zero", old=1.0, angle_deg=2.0), _ticks(n, 0.0, angle))
    assert status == "ok" and abs(new["right"][1] - (5.0 + 1.0 - 2.0)) < 1e-9


def test_tare_waits_for_the_muscle_to_empty_and_gives_up_on_one_that_does_not():
    rng = np.random.default_rng(2)
    n = int(5.0 * HZ)
    t = np.arange(n) / HZ
    noise = rng.normal(0, 0.5, n)
    # still emptying after the settle time: 30 N of pretension with a 0.5 s exhaust (the
    # first window's mean is 0.65 N high, the third's 0.012 N)
    decaying = 12.0 + 30.0 * np.exp(-t / 0.5) + noise
    status, new = _feed(_proc("tare"), _ticks(n, decaying, 0.0))
    assert status == "ok" and abs(new["left"][1] - 12.0) < 0.12, new     # the 1 %
    # a slow leak into the cell: 0.4 N/s is still (sd 0.12 N per window), never settled
    leaking = 12.0 + 0.4 * t + noise
    status, why = _feed(_proc("tare"), _ticks(n, leaking, 0.0))
    assert status == "refused" and "left load cell still settling" in why, why


@pytest.mark.parametrize("case, why", [
    ("drift", "left load cell not still: sd"),
    ("assist", "the supervisor is assist (assisting"),
    ("missing", "only"),
    ("beyond", "beyond calibration.load_offset_max_n = 50 N"),
])
def test_tare_refusals_say_why(case, why):
    n = int(2.6 * HZ)
    t = np.arange(n) / HZ
    force = np.full(n, 5.0)
    state = "learning"
    if case == "drift":
        force = 5.0 + 20.0 * t                    # the emulator's offset_drift: 20 N/s
    elif case == "assist":
        state = "assist"
    elif case == "missing":
        force[np.arange(n) % 6 != 0] = np.nan      # 1 in 6: 83 samples in 500 ticks
    elif case == "beyond":
        force = np.full(n, 60.0)
    status, reason = _feed(_proc("tare"), _ticks(n, force, 0.0, state))
    assert status == "refused" and why in reason, reason
    assert reason.startswith("tare refused: ")


def test_the_file_round_trips_and_a_bad_one_names_the_key(tmp_path):
    path = tmp_path / "state" / "calibration.toml"
    assert cal.load(path, ["left", "right"], LIMITS)["left"].load_offset_n == 0.0   # no file
    offs = {"left": cal.Offsets(load_offset_n=12.25, angle_offset_deg=-3.5, load_tared="t1"),
            "right": cal.Offsets(angle_offset_deg=0.1)}
    cal.save(path, offs)
    assert cal.load(path, ["left", "right"], LIMITS) == offs
    assert not list(path.parent.glob("*.tmp"))
    for text, err in (("[left]\nload_offset_n = 80.0\n", "left.load_offset_n = 80 N: beyond"),
                      ("[left]\ncolour = 1\n", "left.colour: unknown key"),
                      ("[middle]\n", "middle: unknown table"),
                      ("[left]\nangle_offset_deg = 'x'\n", "left.angle_offset_deg: expected a number"),
                      ("[left\n", "not valid TOML")):
        path.write_text(text)
        with pytest.raises(cal.CalibrationError, match=err) as exc:
            cal.load(path, ["left"], LIMITS)
        assert str(exc.value).startswith(str(path)) and "\n" not in str(exc.value)
