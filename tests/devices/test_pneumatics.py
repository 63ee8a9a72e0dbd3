"""Valve + muscle: centre closed, finite fill/exhaust rates, one-sided force, torque sign."""
from __future__ import annotations

import math

import pytest
from gaitsync.devices.config import validate_config
from gaitsync.devices.pneumatics import MODE_HOLD, MODE_PROPORTIONAL, MODE_VENT, Actuator

CFG = validate_config({})["emulator.pneumatics"]
DT = 0.001


def settle(a, mode, mv, seconds, q=0.0):
    a.set_command(mode, mv)
    for _ in range(int(seconds / DT)):
        a.step(DT, q)
    return a


def time_to(a, mode, mv, pred, q=0.0, limit=5.0):
    a.set_command(mode, mv)
    t = 0.0
    while t < limit:
        a.step(DT, q)
        t += DT
        if pred(a):
            return t
    return math.inf


def test_centre_closed_holds_pressure():
    a = settle(Actuator(CFG), MODE_PROPORTIONAL, 10000, 0.2)
    settle(a, MODE_PROPORTIONAL, 5000, 0.1)  # the spool closes within its lag
    p = a.p_kpa
    settle(a, MODE_PROPORTIONAL, 5000, 0.5)
    assert a.p_kpa == pytest.approx(p, rel=1e-6)
    settle(a, MODE_HOLD, 0, 0.5)
    assert a.p_kpa == pytest.approx(p, rel=1e-6)
    settle(a, MODE_PROPORTIONAL, 5000 + CFG["deadband_mv"] - 1, 0.5)  # inside the band
    assert a.p_kpa == pytest.approx(p, rel=1e-6)


def test_fill_faster_than_exhaust_and_both_finite():
    a = Actuator(CFG)
    t_fill = time_to(a, MODE_PROPORTIONAL, 10000, lambda a: a.p_kpa > 0.9 * CFG["supply_kpa"])
    t_exh = time_to(a, MODE_VENT, 0, lambda a: a.p_kpa < 0.1 * CFG["supply_kpa"])
    # first order: 90 % in ln(10) time constants (+ spool lag)
    assert t_fill == pytest.approx(math.log(10) * CFG["fill_time_s"], rel=0.15)
    assert t_exh == pytest.approx(math.log(9) * CFG["exhaust_time_s"], rel=0.15)
    assert t_exh > 2 * t_fill  # slow deflation


def test_proportional_opening():
    half = Actuator(CFG)
    full = Actuator(CFG)
    settle(half, MODE_PROPORTIONAL, 7500, 0.02)
    settle(full, MODE_PROPORTIONAL, 10000, 0.02)
    assert 0.3 * full.p_kpa < half.p_kpa < 0.7 * full.p_kpa


def test_force_one_sided_and_tondu_lopez():
    a = Actuator(CFG)
    assert a.force_at(600.0, 0.0) == pytest.approx(
        math.pi * 0.01 ** 2 * 600e3 * (a.a - a.b), rel=1e-12)
    assert 1000 < a.force_at(600.0, 0.0) < 2500  # Festo MAS-20 class: ~1.5 kN at 6 bar
    assert a.force_at(600.0, 0.1) < a.force_at(600.0, 0.0)  # less force when contracted
    assert a.force_at(600.0, a.eps_max + 0.01) == 0.0  # slack: never pushes
    assert a.force_at(0.0, 0.0) == 0.0
    settle(a, MODE_PROPORTIONAL, 10000, 0.3)
    assert a.force_n > 0
    assert a.torque_nm == pytest.approx(CFG["torque_sign"] * CFG["moment_arm_m"] * a.force_n)


def test_contraction_follows_joint_angle():
    a = settle(Actuator(CFG), MODE_PROPORTIONAL, 10000, 0.3, q=0.0)
    f0 = a.force_n
    # torque_sign -1: the muscle plantarflexes, so plantarflexion (q < 0) shortens it
    a.step(DT, math.radians(-15))
    assert a.eps > CFG["rest_contraction"]
    assert a.force_n < f0


def test_slow_valve_and_leak_faults():
    ref = Actuator(CFG)
    slow = Actuator(CFG)
    slow.slow_factor = 20.0
    t_ref = time_to(ref, MODE_PROPORTIONAL, 10000, lambda a: a.p_kpa > 300)
    t_slow = time_to(slow, MODE_PROPORTIONAL, 10000, lambda a: a.p_kpa > 300)
    assert t_slow > t_ref + 0.05
    leak = settle(Actuator(CFG), MODE_PROPORTIONAL, 10000, 0.5)
    leak.leak = 3.0
    p0 = leak.p_kpa
    settle(leak, MODE_HOLD, 0, 0.5)
    assert leak.p_kpa == pytest.approx(p0 * math.exp(-1.5), rel=0.01)
