"""Seed inputs for the libFuzzer harnesses in csrc/fuzz/.

protocol_decode (default), from config/orthosis.dbc: every DBC message, encoded by
cantools at its signals' minima, maxima and midpoints, as the harness reads it: 8
node-id bytes (the DBC defaults, derived from the message ids), then 16-byte
`struct can_frame` images (can_id LE u32, len, 3 pad bytes, 8 data).

hub_datagram: a flags byte, then what members send: hellos with 0..32 filters and
own echo or not, frames of every length, the hub's welcome and refusal.

mcap_scan: a daemon log written by gaitsync.mcaplog with the daemon's channels (ticks,
frames, events), whole, cut in a chunk and cut after its first chunk.

    python csrc/fuzz/make_seeds.py OUT_DIR [TARGET]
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


def hub_seeds() -> dict[str, bytes]:
    from gaitsync.bus.plugin import REFUSAL_MAGIC, WELCOME_MAGIC, pack_hello
    out: dict[str, bytes] = {}
    for n in (0, 1, 5, 32):
        flt = [{"can_id": 0x100 + i, "can_mask": 0x7FF} for i in range(n)]
        for echo in (False, True):
            out[f"hello-{n}-{int(echo)}"] = b"\0" + pack_hello(flt, echo)
    for dlc in (0, 3, 8, 9, 15):
        out[f"frame-{dlc}"] = b"\0" + frame_image(0x191, bytes(range(8)))[:4] + bytes([dlc]) \
            + bytes(11)
    out["frame-truncated"] = b"\1" + frame_image(0x191, b"\1\2")
    out["welcome"] = b"\0" + struct.pack("=IHHI", WELCOME_MAGIC, 1, 0, 7)
    out["refusal"] = b"\0" + struct.pack("=IHHI", REFUSAL_MAGIC, 1, 1, 61003)
    return out


def mcap_seeds(tmp: pathlib.Path) -> dict[str, bytes]:
    import numpy as np

    from gaitsync import logschema as ls
    from gaitsync.mcaplog import McapLog
    path = tmp / "seed.mcap"
    with McapLog(path, chunk_ms=1e6, chunk_bytes=4096,
                 metadata={"tick_layout": ls.tick_layout(), "config": {"toml": ""}}) as log:
        ch = ls.register_channels(log)
        tick = np.zeros(20, ls.tick_dtype(ls.tick_layout()))
        tick["tick"] = np.arange(20)
        log.write_records(ch[ls.TOPIC_TICK], np.arange(20) * 1_000_000, tick)
        fr = np.zeros(10, ls.frame_dtype())
        log.write_records(ch[ls.TOPIC_CAN_RX], np.arange(10) * 1_000_000, fr)
        log.write(ch[ls.TOPIC_EVENTS], 5, {"tick": 5, "kind": "state"})
    whole = path.read_bytes()
    return {"log-whole": whole, "log-cut-half": whole[:len(whole) // 2],
            "log-cut-early": whole[:300]}


def main(argv: list[str]) -> int:
    if len(argv) not in (2, 3):
        print(__doc__.strip().splitlines()[-1].strip(), file=sys.stderr)
        return 2
    out = pathlib.Path(argv[1])
    target = argv[2] if len(argv) == 3 else "protocol_decode"
    out.mkdir(parents=True, exist_ok=True)
    if target == "protocol_decode":
        made = seeds(cantools.database.load_file(str(DBC)))
    elif target == "hub_datagram":
        made = hub_seeds()
    elif target == "mcap_scan":
        import tempfile
        with tempfile.TemporaryDirectory() as tmp:
            made = mcap_seeds(pathlib.Path(tmp))
    else:
        print(f"make_seeds: unknown target {target!r}", file=sys.stderr)
        return 2
    for name, blob in made.items():
        (out / name).write_bytes(blob)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
