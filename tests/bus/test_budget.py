"""The per-tick bus budget (config/BUS_BUDGET.md) computed from the DBC."""
from __future__ import annotations

import pytest
from gaitsync._ffi import ffi, lib
from gaitsync.bus.budget import BudgetError, Rates, check, compute, frame_bits


def test_default_config_is_the_documented_55_2_percent():
    b = check()
    # BUS_BUDGET.md's figures, to half their last printed digit
    assert b.bits_per_tick == pytest.approx(551.7, abs=0.05)
    assert b.load == pytest.approx(0.5517, abs=1e-4)
    by_name = {r.message: r for r in b.rows}
    assert by_name["SYNC"].bits == 65 and by_name["ENC_L_TPDO"].bits == 75
    assert by_name["VALVE_R_RPDO"].bits == 85 and by_name["INSOLE_TPDO"].bits == 115
    assert len(b.rows) == 16            # SYNC, 4 sensor TPDOs, insole, 2 RPDOs, 8 heartbeats
    assert "55.2 %" in b.table()


def test_insole_every_sync_exceeds_the_limit_and_is_refused():
    assert compute(Rates(insole_sync_divider=1)).bits_per_tick == pytest.approx(655.2, abs=0.05)
    with pytest.raises(BudgetError, match="65.5 % exceeds the 60 % limit"):
        check(Rates(insole_sync_divider=1))
    check(Rates(insole_sync_divider=2))   # 59.8 %: fits


@pytest.mark.parametrize("rates", [Rates(tick_hz=2000), Rates(bitrate=500_000)])
def test_faster_tick_or_slower_bus_is_refused(rates):
    with pytest.raises(BudgetError):
        check(rates)


def test_config_mapping_errors_name_the_key():
    with pytest.raises(BudgetError, match="insole_divider"):
        Rates.from_mapping({"insole_divider": 5})
    with pytest.raises(BudgetError, match="heartbeat_ms"):
        Rates.from_mapping({"heartbeat_ms": 0})
    assert Rates.from_mapping({"tick_hz": 500}).tick_hz == 500


def test_python_and_hub_frame_lengths_agree():
    f = ffi.new("struct can_frame *")
    for ext in (False, True):
        for rtr in (False, True):
            for n in range(9):
                f.can_id = 0x123 | (0x80000000 if ext else 0) | (0x40000000 if rtr else 0)
                f.len = n
                assert lib.gs_hub_frame_bits(f) == frame_bits(n, ext, rtr)


def test_load_of_a_config_dict():
    from gaitsync import can_budget
    cfg = {"bus": {"bitrate": 1_000_000, "insole_sync_divider": 10, "heartbeat_ms": 100},
           "loop": {"rate_hz": 1000}}
    assert can_budget.load_fraction(cfg) == pytest.approx(0.5517, abs=1e-4)
    cfg["bus"]["insole_sync_divider"] = 1
    assert can_budget.load_fraction(cfg) == pytest.approx(0.6552, abs=1e-4)
