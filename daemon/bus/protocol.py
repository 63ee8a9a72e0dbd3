"""The orthosis CAN protocol, loaded from ``config/orthosis.dbc`` with cantools.

The DBC is the single source of truth for layouts. Identifiers are CANopen-style
function code + node id; the DBC carries the ids of the default node ids, and
``Protocol(node_ids)`` moves every message to the configured node ids::

    proto = Protocol(NodeIds.from_mapping({"enc_l": 0x15}))
    msg = proto.enc_tpdo("l", angle_deg=12.5)        # can.Message, id 0x195
    name, values = proto.decode(msg)                 # ("ENC_L_TPDO", {"enc_l_angle": 12.5})

Roles: ``controller enc_l enc_r load_l load_r valve_l valve_r insole``. Invalid
samples travel as the DBC's choice ``"INVALID"`` (raw -32768 / 4095), "no contact"
centre of pressure as ``"NO_CONTACT"`` (raw 1023); the helpers take ``None`` for
those.
"""
from __future__ import annotations

import dataclasses
import functools
from collections.abc import Mapping
from typing import Any

import can
import cantools

from gaitsync.paths import shipped

__all__ = [
    "DBC_PATH",
    "FUNCTION_CODES",
    "NMT_COMMANDS",
    "NMT_STATES",
    "ROLES",
    "VALVE_MODES",
    "NodeIds",
    "Protocol",
    "ProtocolError",
    "load_dbc",
]

DBC_PATH = shipped("orthosis.dbc")

ROLES = ("controller", "enc_l", "enc_r", "load_l", "load_r", "valve_l", "valve_r", "insole")

# CANopen function codes (11-bit id = function code + node id).
FUNCTION_CODES = {"NMT": 0x000, "SYNC": 0x080, "EMCY": 0x080, "TPDO": 0x180,
                  "RPDO": 0x200, "HB": 0x700}

NMT_COMMANDS = {"START": 1, "STOP": 2, "PRE_OPERATIONAL": 128, "RESET_NODE": 129,
                "RESET_COMMUNICATION": 130}
NMT_STATES = {"BOOTUP": 0, "STOPPED": 4, "OPERATIONAL": 5, "PRE_OPERATIONAL": 127}
VALVE_MODES = {"VENT": 0, "HOLD": 1, "PROPORTIONAL": 2}


class ProtocolError(ValueError):
    """A frame or a node-id configuration does not fit the protocol."""


@dataclasses.dataclass(frozen=True)
class NodeIds:
    """CANopen node ids (1..127) of every node; defaults are the DBC's."""

    controller: int = 0x01
    enc_l: int = 0x11
    enc_r: int = 0x12
    load_l: int = 0x21
    load_r: int = 0x22
    valve_l: int = 0x31
    valve_r: int = 0x32
    insole: int = 0x40

    def __post_init__(self) -> None:
        seen: dict[int, str] = {}
        for role in ROLES:
            value = getattr(self, role)
            if isinstance(value, bool) or not isinstance(value, int) or not 1 <= value <= 127:
                raise ProtocolError(f"node id {role} = {value!r}: must be an integer 1..127")
            if value in seen:
                raise ProtocolError(
                    f"node id {role} = {value:#x} is the same as {seen[value]}")
            seen[value] = role

    @classmethod
    def from_mapping(cls, mapping: Mapping[str, Any] | None) -> NodeIds:
        """From a config table such as ``[nodes]`` (missing roles keep defaults)."""
        mapping = dict(mapping or {})
        unknown = sorted(set(mapping) - set(ROLES))
        if unknown:
            raise ProtocolError(
                f"unknown node role {unknown[0]!r} (known: {', '.join(ROLES)})")
        return cls(**mapping)

    def as_dict(self) -> dict[str, int]:
        return {role: getattr(self, role) for role in ROLES}


@functools.cache
def load_dbc(path: str | None = None) -> cantools.database.can.Database:
    """The parsed DBC (cached); ``path`` defaults to config/orthosis.dbc."""
    return cantools.database.load_file(str(path or DBC_PATH), strict=True)


def _split_name(name: str) -> tuple[str, str | None]:
    """DBC message name -> (function, role): "ENC_L_TPDO" -> ("TPDO", "enc_l")."""
    if name in ("NMT", "SYNC"):
        return name, None
    for func in ("TPDO", "RPDO"):
        if name.endswith("_" + func):
            return func, name[: -len(func) - 1].lower()
    for func in ("EMCY", "HB"):
        if name.startswith(func + "_"):
            return func, name[len(func) + 1:].lower()
    raise ProtocolError(f"DBC message {name!r} does not follow the naming scheme")


class Protocol:
    """Encode and decode the orthosis messages with configured node ids."""

    def __init__(self, node_ids: NodeIds | None = None, dbc_path: str | None = None):
        self.node_ids = node_ids or NodeIds()
        self.db = load_dbc(dbc_path)
        defaults = NodeIds()
        self._by_name: dict[str, tuple[Any, int]] = {}   # name -> (cantools msg, frame id)
        self._by_id: dict[int, Any] = {}
        for msg in self.db.messages:
            func, role = _split_name(msg.name)
            if role is None:
                frame_id = msg.frame_id
            else:
                if role not in ROLES:
                    raise ProtocolError(f"DBC message {msg.name!r}: unknown role {role!r}")
                base = FUNCTION_CODES[func]
                if msg.frame_id != base + getattr(defaults, role):
                    raise ProtocolError(
                        f"DBC message {msg.name!r} id {msg.frame_id:#x} is not "
                        f"{func} {base:#x} + default node id of {role}")
                frame_id = base + getattr(self.node_ids, role)
            if frame_id in self._by_id:
                raise ProtocolError(
                    f"{msg.name} and {self._by_id[frame_id].name} both get id {frame_id:#x}")
            self._by_name[msg.name] = (msg, frame_id)
            self._by_id[frame_id] = msg

    # -- generic -----------------------------------------------------------------

    @property
    def message_names(self) -> list[str]:
        return list(self._by_name)

    def frame_id(self, name: str) -> int:
        """Identifier of message ``name`` under the configured node ids."""
        try:
            return self._by_name[name][1]
        except KeyError:
            raise ProtocolError(f"unknown message {name!r}") from None

    def message(self, name: str):
        """The cantools message object of ``name``."""
        return self._by_name[name][0] if name in self._by_name else self._unknown(name)

    def _unknown(self, name: str):
        raise ProtocolError(f"unknown message {name!r}")

    def encode(self, name: str, signals: Mapping[str, Any]) -> can.Message:
        """A can.Message for ``name`` from physical signal values (choices allowed)."""
        if name not in self._by_name:
            self._unknown(name)
        msg, frame_id = self._by_name[name]
        try:
            data = msg.encode(dict(signals), scaling=True, strict=True)
        except (cantools.database.EncodeError, KeyError, ValueError) as exc:
            raise ProtocolError(f"{name}: {exc}") from None
        return can.Message(arbitration_id=frame_id, is_extended_id=False, data=data)

    def decode(self, frame: can.Message, decode_choices: bool = True
               ) -> tuple[str, dict[str, Any]] | None:
        """(message name, signals) for a protocol frame, None for a foreign id.

        Raises ProtocolError for a known id with the wrong length or an RTR/extended
        frame on a protocol id."""
        if frame.is_extended_id or frame.is_error_frame:
            return None
        msg = self._by_id.get(frame.arbitration_id)
        if msg is None:
            return None
        if frame.is_remote_frame or len(frame.data) != msg.length:
            raise ProtocolError(
                f"{msg.name} (id {frame.arbitration_id:#x}): {len(frame.data)} data bytes, "
                f"expected {msg.length}")
        values = msg.decode(bytes(frame.data), decode_choices=decode_choices, scaling=True)
        return msg.name, dict(values)

    # -- helpers per message --------------------------------------------------------

    def sync(self, counter: int) -> can.Message:
        return self.encode("SYNC", {"sync_counter": counter})

    def nmt(self, command: str | int, node_id: int = 0) -> can.Message:
        """NMT command to ``node_id`` (0 = all nodes)."""
        cmd = NMT_COMMANDS[command] if isinstance(command, str) else command
        return self.encode("NMT", {"nmt_command": cmd, "nmt_node_id": node_id})

    def heartbeat(self, role: str, state: str | int) -> can.Message:
        st = NMT_STATES[state] if isinstance(state, str) else state
        return self.encode(f"HB_{role.upper()}", {f"hb_{role}_state": st})

    def emcy(self, role: str, code: int, register: int = 0, detail: int = 0) -> can.Message:
        return self.encode(f"EMCY_{role.upper()}", {
            f"emcy_{role}_code": code, f"emcy_{role}_register": register,
            f"emcy_{role}_detail": detail})

    def enc_tpdo(self, side: str, angle_deg: float | None) -> can.Message:
        """Encoder TPDO of leg ``side`` ("l"/"r"); None = invalid sample."""
        value = "INVALID" if angle_deg is None else angle_deg
        return self.encode(f"ENC_{side.upper()}_TPDO", {f"enc_{side}_angle": value})

    def load_tpdo(self, side: str, force_n: float | None) -> can.Message:
        value = "INVALID" if force_n is None else force_n
        return self.encode(f"LOAD_{side.upper()}_TPDO", {f"load_{side}_force": value})

    def insole_tpdo(self, force_l_n: float | None, force_r_n: float | None,
                    cop_l_mm: float | None, cop_r_mm: float | None,
                    contact_l: bool, contact_r: bool) -> can.Message:
        """Both feet; force None = invalid (raw 4095, "INVALID"), CoP None = no contact (1023)."""
        return self.encode("INSOLE_TPDO", {
            "insole_force_l": "INVALID" if force_l_n is None else force_l_n,
            "insole_force_r": "INVALID" if force_r_n is None else force_r_n,
            "insole_cop_l": "NO_CONTACT" if cop_l_mm is None else cop_l_mm,
            "insole_cop_r": "NO_CONTACT" if cop_r_mm is None else cop_r_mm,
            "insole_contact_l": int(bool(contact_l)),
            "insole_contact_r": int(bool(contact_r)),
        })

    def valve_rpdo(self, side: str, setpoint_mv: float, mode: str | int,
                   counter: int) -> can.Message:
        md = VALVE_MODES[mode] if isinstance(mode, str) else mode
        return self.encode(f"VALVE_{side.upper()}_RPDO", {
            f"valve_{side}_setpoint": setpoint_mv, f"valve_{side}_mode": md,
            f"valve_{side}_counter": counter & 0xF})
