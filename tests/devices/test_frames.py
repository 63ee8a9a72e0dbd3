"""The emulator's struct packing equals cantools' encoding of config/orthosis.dbc."""
from __future__ import annotations

import pathlib

import cantools
import pytest
from gaitsync.devices import frames as fr
from hypothesis import given, settings
from hypothesis import strategies as st

DBC = pathlib.Path(__file__).resolve().parents[2] / "config" / "orthosis.dbc"


@pytest.fixture(scope="module")
def db():
    return cantools.database.load_file(str(DBC))


def test_ids_match_dbc(db):
    assert db.get_message_by_name("NMT").frame_id == fr.NMT_ID
    assert db.get_message_by_name("SYNC").frame_id == fr.SYNC_ID
    for name, node in (("ENC_L", 0x11), ("ENC_R", 0x12), ("LOAD_L", 0x21), ("LOAD_R", 0x22)):
        assert db.get_message_by_name(f"{name}_TPDO").frame_id == fr.tpdo_id(node)
        assert db.get_message_by_name(f"EMCY_{name}").frame_id == fr.emcy_id(node)
        assert db.get_message_by_name(f"HB_{name}").frame_id == fr.hb_id(node)
    assert db.get_message_by_name("INSOLE_TPDO").frame_id == fr.tpdo_id(0x40)
    assert db.get_message_by_name("VALVE_L_RPDO").frame_id == fr.rpdo_id(0x31)
    assert db.get_message_by_name("HB_CONTROLLER").frame_id == fr.hb_id(0x01)


@settings(max_examples=200, deadline=None)
@given(st.integers(-32768, 32767))
def test_i16_equals_cantools(db, raw):
    for msg, sig, scale in (("ENC_L_TPDO", "enc_l_angle", 0.01),
                            ("LOAD_R_TPDO", "load_r_force", 0.1)):
        m = db.get_message_by_name(msg)
        ref = m.encode({sig: raw}, scaling=False, strict=False)
        assert fr.pack_i16_raw(raw) == ref
        if raw != -32768:
            assert fr.pack_i16(raw * scale, scale) == ref
        assert m.decode(ref, scaling=False, decode_choices=False)[sig] == fr.unpack_i16(ref)


def test_i16_invalid_and_saturation():
    assert fr.unpack_i16(fr.pack_i16(float("nan"), 0.01)) == fr.I16_INVALID
    assert fr.unpack_i16(fr.pack_i16(1e9, 0.01)) == 32767
    assert fr.unpack_i16(fr.pack_i16(-1e9, 0.01)) == -32767  # never the sentinel
    assert fr.unpack_i16(fr.pack_i16(float("inf"), 0.01)) == 32767
    assert fr.unpack_i16(fr.pack_i16(float("-inf"), 0.1)) == -32767
    assert fr.insole_raw(float("inf"), float("-inf")) == (4094, 0)


@settings(max_examples=300, deadline=None)
@given(st.integers(0, 4095), st.integers(0, 4095), st.integers(0, 1023), st.integers(0, 1023),
       st.integers(0, 1), st.integers(0, 1))
def test_insole_equals_cantools(db, fl, frr, cl, cr, kl, kr):
    m = db.get_message_by_name("INSOLE_TPDO")
    vals = {"insole_force_l": fl, "insole_force_r": frr, "insole_cop_l": cl,
            "insole_cop_r": cr, "insole_contact_l": kl, "insole_contact_r": kr}
    ref = m.encode(vals, scaling=False, strict=False)
    data = fr.pack_insole(fl, frr, cl, cr, kl, kr)
    assert data == ref
    assert fr.unpack_insole(data) == (fl, frr, cl, cr, kl, kr)


@settings(max_examples=200, deadline=None)
@given(st.integers(0, 10000), st.integers(0, 2), st.integers(0, 15))
def test_valve_equals_cantools(db, sp, mode, counter):
    m = db.get_message_by_name("VALVE_R_RPDO")
    ref = m.encode({"valve_r_setpoint": sp, "valve_r_mode": mode, "valve_r_counter": counter})
    assert fr.pack_valve(sp, mode, counter) == ref
    assert fr.unpack_valve(ref) == (sp, mode, counter)


@settings(max_examples=200, deadline=None)
@given(st.integers(0, 65535), st.integers(0, 255), st.integers(0, 2**32 - 1))
def test_emcy_equals_cantools(db, code, reg, detail):
    m = db.get_message_by_name("EMCY_VALVE_L")
    ref = m.encode({"emcy_valve_l_code": code, "emcy_valve_l_register": reg,
                    "emcy_valve_l_detail": detail})
    assert fr.pack_emcy(code, reg, detail) == ref
    assert fr.unpack_emcy(ref) == (code, reg, detail)


def test_insole_raw_sentinels():
    assert fr.insole_raw(float("nan"), float("nan")) == (4095, 1023)
    assert fr.insole_raw(9999.0, 2000.0) == (4094, 1022)
    assert fr.insole_raw(-3.0, 10.4) == (0, 10)
