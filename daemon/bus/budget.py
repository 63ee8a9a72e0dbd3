"""Per-tick CAN bus budget, computed from the DBC and the configured rates.

One classic CAN bus; every cyclic message of config/orthosis.dbc is counted at its
worst-case stuffed length (same formula as the hub's wire mode, gs_hub_frame_bits):
SYNC, the sensor TPDOs and the valve RPDOs once per tick, the insole gateway every
``insole_sync_divider`` ticks, heartbeats every ``heartbeat_ms``. EMCY (event
driven) and NMT (start-up only) are not cyclic. ``check(rates)`` raises
BudgetError when the load exceeds the limit (default 60 %). See config/BUS_BUDGET.md.
"""
from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from typing import Any

__all__ = [
    "LOAD_LIMIT",
    "Budget",
    "BudgetError",
    "Rates",
    "Row",
    "check",
    "compute",
    "frame_bits",
    "load_fraction",
    "rates_of_config",
]

LOAD_LIMIT = 0.60


class BudgetError(ValueError):
    """The configured traffic does not fit the bus."""


def frame_bits(n_bytes: int, extended: bool = False, remote: bool = False) -> int:
    """Worst-case bits of a classic frame on the wire, stuff bits and intermission
    included (remote frames carry no data field)."""
    n = 0 if remote else n_bytes
    if extended:
        return 67 + 8 * n + (54 + 8 * n - 1) // 4
    return 47 + 8 * n + (34 + 8 * n - 1) // 4


@dataclasses.dataclass(frozen=True)
class Rates:
    """The configured rates (config keys of the same names)."""

    tick_hz: float = 1000.0           # SYNC / TPDO / RPDO rate
    insole_sync_divider: int = 10     # insole gateway answers every Nth SYNC
    heartbeat_ms: float = 100.0       # heartbeat period of every node and the controller
    bitrate: int = 1_000_000          # bus bit rate, bit/s

    @classmethod
    def from_mapping(cls, mapping: Mapping[str, Any] | None) -> Rates:
        mapping = dict(mapping or {})
        fields = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(mapping) - fields)
        if unknown:
            raise BudgetError(f"unknown bus key {unknown[0]!r} (known: {', '.join(sorted(fields))})")
        r = cls(**mapping)
        for name in fields:
            value = getattr(r, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or value <= 0:
                raise BudgetError(f"bus key {name} = {value!r}: must be a positive number")
        if int(r.insole_sync_divider) != r.insole_sync_divider:
            raise BudgetError(f"bus key insole_sync_divider = {r.insole_sync_divider!r}: "
                              "must be an integer")
        return r


@dataclasses.dataclass(frozen=True)
class Row:
    message: str
    n_bytes: int
    bits: int
    per_tick: float
    bits_per_tick: float


@dataclasses.dataclass(frozen=True)
class Budget:
    rows: tuple[Row, ...]
    bits_per_tick: float
    tick_bits: float               # bit times in one tick
    load: float                    # fraction of the bus

    def table(self) -> str:
        lines = [f"{'message':<16} {'bytes':>5} {'bits':>5} {'per tick':>9} {'bits/tick':>10}"]
        for r in self.rows:
            lines.append(f"{r.message:<16} {r.n_bytes:>5} {r.bits:>5} {r.per_tick:>9.3f} "
                         f"{r.bits_per_tick:>10.1f}")
        lines.append(f"total {self.bits_per_tick:.1f} of {self.tick_bits:.0f} bit times "
                     f"per tick = {100 * self.load:.1f} % load")
        return "\n".join(lines)


def _per_tick(name: str, rates: Rates) -> float | None:
    if name.startswith("HB_"):
        return 1000.0 / (rates.heartbeat_ms * rates.tick_hz)
    if name == "INSOLE_TPDO":
        return 1.0 / rates.insole_sync_divider
    if name == "SYNC" or name.endswith(("_TPDO", "_RPDO")):
        return 1.0
    return None                    # EMCY, NMT: not cyclic


def compute(rates: Rates | None = None, dbc_path: str | None = None) -> Budget:
    """The per-tick budget of the DBC's cyclic messages at the given rates."""
    from gaitsync.bus.protocol import load_dbc
    rates = rates or Rates()
    rows = []
    for msg in load_dbc(dbc_path).messages:
        per_tick = _per_tick(msg.name, rates)
        if per_tick is None:
            continue
        bits = frame_bits(msg.length, msg.is_extended_frame)
        rows.append(Row(msg.name, msg.length, bits, per_tick, bits * per_tick))
    total = sum(r.bits_per_tick for r in rows)
    tick_bits = rates.bitrate / rates.tick_hz
    return Budget(tuple(rows), total, tick_bits, total / tick_bits)


def check(rates: Rates | None = None, limit: float = LOAD_LIMIT,
          dbc_path: str | None = None) -> Budget:
    """The budget, or BudgetError naming the load and the limit."""
    b = compute(rates, dbc_path)
    if b.load > limit:
        r = rates or Rates()
        raise BudgetError(
            f"CAN bus load {100 * b.load:.1f} % exceeds the {100 * limit:.0f} % limit "
            f"({b.bits_per_tick:.1f} of {b.tick_bits:.0f} bit times per tick at "
            f"tick_hz={r.tick_hz:g}, insole_sync_divider={r.insole_sync_divider}, "
            f"heartbeat_ms={r.heartbeat_ms:g}, bitrate={r.bitrate})")
    return b


def rates_of_config(cfg: Mapping[str, Any]) -> Rates:
    """Rates from a gaitsync config dict (``bus.bitrate``, ``bus.insole_sync_divider``,
    ``bus.heartbeat_ms``, ``loop.rate_hz``; missing keys keep the defaults)."""
    bus = cfg.get("bus", {}) or {}
    loop = cfg.get("loop", {}) or {}
    d = Rates()
    return Rates(tick_hz=loop.get("rate_hz", d.tick_hz),
                 insole_sync_divider=bus.get("insole_sync_divider", d.insole_sync_divider),
                 heartbeat_ms=bus.get("heartbeat_ms", d.heartbeat_ms),
                 bitrate=bus.get("bitrate", d.bitrate))


def load_fraction(cfg: Mapping[str, Any]) -> float:
    """Cyclic bus load (fraction) of a gaitsync config dict."""
    return compute(rates_of_config(cfg)).load
