"""Seed inputs for csrc/fuzz/fuzz_protocol_decode.c, from config/orthosis.dbc.

Every DBC message, encoded by cantools at its signals' minima, maxima and midpoints,
as the harness reads it: 8 node-id bytes (the DBC defaults, derived from the message
ids), then 16-byte `struct can_frame` images (can_id LE u32, len, 3 pad bytes, 8 data).

    python csrc/fuzz/make_seeds.py OUT_DIR
"""
from __future__ import annotations

import pathlib
import struct
import sys

import cantools

ROOT = pathlib.Path(__file__).resolve().parents[2]
DBC = ROOT / "config" / "orthosis.dbc"
NODE_MESSAGES = ["HB_CONTROLLER", "ENC_L_TPDO", "ENC_R_TPDO", "LOAD_L_TPDO", "LOAD_R_TPDO",
                 "VALVE_L_RPDO", "VALVE_R_RPDO", "INSOLE_TPDO"]


def frame_image(frame_id: int, data: bytes) -> bytes:
    return struct.pack("<IB3x8s", frame_id, len(data), data.ljust(8, b"\0"))


def seeds(db) -> dict[str, bytes]:
    node_ids = bytes(db.get_message_by_name(m).frame_id & 0x7F for m in NODE_MESSAGES)
    out: dict[str, bytes] = {}
    for msg in db.messages:
        for where in ("min", "mid", "max"):
            values = {}
            for sig in msg.signals:
                lo = sig.minimum if sig.minimum is not None else 0
                hi = sig.maximum if sig.maximum is not None else lo
                v = {"min": lo, "max": hi, "mid": (lo + hi) / 2}[where]
                values[sig.name] = round(v / sig.scale) * sig.scale if sig.scale else v
            data = msg.encode(values, strict=False, scaling=True)
            out[f"{msg.name}-{where}"] = node_ids + frame_image(msg.frame_id, data)
    # One input with every message, as one tick of bus traffic would come.
    out["all-messages"] = node_ids + b"".join(s[8:] for s in list(out.values()))
    return out


def main(argv: list[str]) -> int:
    if len(argv) != 2:
        print(__doc__.strip().splitlines()[-1].strip(), file=sys.stderr)
        return 2
    out = pathlib.Path(argv[1])
    out.mkdir(parents=True, exist_ok=True)
    for name, blob in seeds(cantools.database.load_file(str(DBC))).items():
        (out / name).write_bytes(blob)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
