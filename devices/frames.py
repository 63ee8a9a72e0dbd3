"""Fast struct packing of the orthosis frames for the emulated nodes.

cantools' ``encode_message`` costs tens of µs per frame; at 1 kHz with 7 nodes the
emulator packs the few fixed layouts of config/orthosis.dbc by hand instead. The
layouts are checked equal to cantools' encoding of the DBC for every message by
tests/devices/test_frames.py (so the DBC stays the single source of truth: change it
and that test fails until this file follows).

Identifiers: CANopen function code + node id (TPDO1 0x180, RPDO1 0x200, EMCY 0x080,
heartbeat 0x700; NMT 0x000 and SYNC 0x080 fixed), node ids from the ``[nodes]`` table.
"""
from __future__ import annotations

import math
import struct

__all__ = ["NMT_ID", "SYNC_ID", "tpdo_id", "rpdo_id", "emcy_id", "hb_id",
           "pack_i16", "pack_insole", "unpack_insole", "pack_emcy", "unpack_valve",
           "pack_valve", "I16_INVALID", "INSOLE_FORCE_INVALID", "INSOLE_COP_NO_CONTACT",
           "NMT_START", "NMT_STOP", "NMT_PREOP", "NMT_RESET_NODE", "NMT_RESET_COMM",
           "HB_BOOTUP", "HB_STOPPED", "HB_OPERATIONAL", "HB_PREOP"]

NMT_ID = 0x000
SYNC_ID = 0x080
NMT_START, NMT_STOP, NMT_PREOP, NMT_RESET_NODE, NMT_RESET_COMM = 1, 2, 128, 129, 130
HB_BOOTUP, HB_STOPPED, HB_OPERATIONAL, HB_PREOP = 0, 4, 5, 127

I16_INVALID = -32768  # enc/load raw sentinel
INSOLE_FORCE_INVALID = 4095
INSOLE_FORCE_MAX = 4094
INSOLE_COP_NO_CONTACT = 1023
INSOLE_COP_MAX = 1022


def tpdo_id(node: int) -> int:
    return 0x180 + node


def rpdo_id(node: int) -> int:
    return 0x200 + node


def emcy_id(node: int) -> int:
    return 0x080 + node


def hb_id(node: int) -> int:
    return 0x700 + node


_H = struct.Struct("<h")
_EMCY = struct.Struct("<HBIx")
_VALVE = struct.Struct("<HB")


def pack_i16(value: float, scale: float) -> bytes:
    """Physical value -> int16 raw (value / scale, rounded, saturated); NaN -> invalid."""
    if value != value:
        return _H.pack(I16_INVALID)
    x = value / scale
    if x >= 32767.0:  # also +inf
        return _H.pack(32767)
    if x <= -32767.0:
        return _H.pack(-32767)
    return _H.pack(round(x))


def pack_i16_raw(raw: int) -> bytes:
    return _H.pack(raw)


def unpack_i16(data: bytes) -> int:
    return _H.unpack_from(data)[0]


def insole_raw(force_n: float, cop_mm: float) -> tuple[int, int]:
    """(force raw, cop raw) of one foot: NaN force -> 4095, NaN CoP -> 1023 (no contact)."""
    if force_n != force_n:
        f = INSOLE_FORCE_INVALID
    else:
        f = int(min(max(force_n + 0.5, 0.0), INSOLE_FORCE_MAX))
    if cop_mm != cop_mm:
        c = INSOLE_COP_NO_CONTACT
    else:
        c = int(min(max(cop_mm + 0.5, 0.0), INSOLE_COP_MAX))
    return f, c


def pack_insole(fl: int, fr: int, cl: int, cr: int, kl: int, kr: int) -> bytes:
    """Raw fields -> the 6-byte INSOLE_TPDO (little-endian bit layout of the DBC)."""
    v = ((fl & 0xFFF) | (fr & 0xFFF) << 12 | (cl & 0x3FF) << 24 | (cr & 0x3FF) << 34
         | (kl & 1) << 44 | (kr & 1) << 45)
    return v.to_bytes(6, "little")


def unpack_insole(data: bytes) -> tuple[int, int, int, int, int, int]:
    v = int.from_bytes(data[:6], "little")
    return (v & 0xFFF, v >> 12 & 0xFFF, v >> 24 & 0x3FF, v >> 34 & 0x3FF, v >> 44 & 1,
            v >> 45 & 1)


def pack_emcy(code: int, register: int, detail: int = 0) -> bytes:
    return _EMCY.pack(code & 0xFFFF, register & 0xFF, detail & 0xFFFFFFFF)


def unpack_emcy(data: bytes) -> tuple[int, int, int]:
    return _EMCY.unpack(bytes(data[:8]).ljust(8, b"\0"))


def pack_valve(setpoint_mv: int, mode: int, counter: int) -> bytes:
    return _VALVE.pack(setpoint_mv & 0xFFFF, (mode & 0xF) | (counter & 0xF) << 4)


def unpack_valve(data: bytes) -> tuple[int, int, int]:
    """(setpoint mV, mode, counter) of a 3-byte valve RPDO."""
    sp, b = _VALVE.unpack_from(data)
    return sp, b & 0xF, b >> 4


def isfinite(x: float) -> bool:
    return math.isfinite(x)
