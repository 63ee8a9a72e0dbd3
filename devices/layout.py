"""Which CAN nodes the emulated orthosis has, what each measures or drives, and its truth.

``standard_layout(cfg)`` is the orthosis of config/orthosis.dbc and the ``[nodes]``
table: an encoder on each leg's ``emulator.encoder.joint`` (the ankle), one muscle per
leg on that joint (``emulator.pneumatics.torque_sign``) with its load cell and valve,
and the insole gateway (both feet in one frame): 7 nodes. The controller and every
test use it.

``bench_layout(n)`` (``gaitsync bench emulator --nodes N``, ``gaitsync emulate --nodes
N``, 7 <= N <= 32) adds, in this order, to the standard 7: the ankle's antagonist
muscles (dorsiflexors: load cell + valve per leg, 4 nodes), the knees (encoder, flexor
and extensor muscles with load cells and valves, per leg: 10), the hips (the same: 10)
and a second insole gateway (1): at 32, hip, knee and ankle encoders on both legs,
flexor and extensor muscles on each joint with their load cells and valves, and two
insole gateways. The extra nodes use the standard nodes' frame layouts (encoder and
load-cell TPDO 2 bytes, valve RPDO 3 bytes, insole 6 bytes) with CANopen ids from the
free ranges next to them (encoders 0x13-0x16, load cells 0x23-0x2C, valves 0x33-0x3C,
insole 0x41). They are a workload for the emulator's cost; the DBC and the daemon
know the standard 7 only (and 32 nodes at 1 kHz need about 2460 bit times per tick,
worst-case stuffing as in config/BUS_BUDGET.md: 18 sensor TPDOs x 75 + 12 RPDOs x 85 +
SYNC + insoles, 2.5 classic CAN buses at 1 Mbit/s; the hub in vcan mode carries them).
"""
from __future__ import annotations

from dataclasses import dataclass, field

from . import frames as fr

__all__ = ["Layout", "NodeSpec", "MuscleSpec", "standard_layout", "bench_layout", "MAX_NODES"]

MAX_NODES = 32
LEG_NAMES = ("l", "r")
_JOINT_KEYS = ("hip", "knee", "ankle")


@dataclass
class NodeSpec:
    name: str
    kind: str                      # encoder | load_cell | insole | valve
    node_id: int
    leg: int = 0
    joint: str = ""                # encoder: the joint it measures
    muscle: str = ""               # load cell, valve: its muscle
    ids: dict[str, int] = field(default_factory=dict)


@dataclass
class MuscleSpec:
    name: str                      # truth suffix: cmd_{name}_mv ...
    leg: int
    joint: str
    sign: int                      # torque_sign: +1 pull flexes, -1 extends
    valve: str                     # its valve node


@dataclass
class Layout:
    nodes: list[NodeSpec]          # sensors first, then valves (the tick's order)
    muscles: list[MuscleSpec]

    def __post_init__(self) -> None:
        self.names = [n.name for n in self.nodes]

    def index(self, name: str) -> int:
        return self.names.index(name)

    def muscle_index(self, name: str) -> int:
        return [m.name for m in self.muscles].index(name)

    def actuated_joints(self) -> set[str]:
        return {m.joint for m in self.muscles}

    def check(self) -> None:
        ids = [n.node_id for n in self.nodes]
        if len(set(ids)) != len(ids):
            raise ValueError("layout: node ids are not unique")
        kinds = [n.kind for n in self.nodes]
        if "valve" in kinds and kinds.index("valve") < max(
                i for i, k in enumerate(kinds) if k != "valve"):
            raise ValueError("layout: sensors must come before the valves")
        for m in self.muscles:
            if m.valve not in self.names:
                raise ValueError(f"layout: muscle {m.name}: no valve {m.valve!r}")

    def sensor_tpdos(self) -> tuple[set[int], set[int]]:
        """(TPDO ids answered every SYNC, insole TPDO ids answered every divider-th)."""
        every = {n.ids["tpdo"] for n in self.nodes if n.kind in ("encoder", "load_cell")}
        insole = {n.ids["tpdo"] for n in self.nodes if n.kind == "insole"}
        return every, insole

    def valve_rpdos(self) -> list[int]:
        return [n.ids["rpdo"] for n in self.nodes if n.kind == "valve"]

    def truth_fields(self) -> list[tuple[str, int, int, int]]:
        """(key, gs_emu.h GS_EMU_T_* source, leg, index) of /truth/tick, in the
        reference's order (emulator.py: t_s, tick, joints, phase, muscles, offsets,
        sync)."""
        out: list[tuple[str, int, int, int]] = [("t_s", 1, 0, 0), ("tick", 2, 0, 0)]
        for leg, ln in enumerate(LEG_NAMES):
            for j, joint in enumerate(_JOINT_KEYS):
                out += [(f"{joint}_{ln}_rad", 4, leg, j), (f"{joint}_{ln}_rad_s", 5, leg, j),
                        (f"{joint}_{ln}_rad_s2", 6, leg, j)]
        out += [("phase_l_rad", 7, 0, 0), ("phase_r_rad", 7, 1, 0), ("stride_l", 8, 0, 0),
                ("stride_r", 8, 1, 0), ("freq_hz", 9, 0, 0), ("speed_mps", 10, 0, 0),
                ("walking", 11, 0, 0), ("stance_fraction", 12, 0, 0), ("grf_l_n", 13, 0, 0),
                ("grf_r_n", 13, 1, 0), ("cop_l_mm", 14, 0, 0), ("cop_r_mm", 14, 1, 0),
                ("contact_l", 15, 0, 0), ("contact_r", 15, 1, 0)]
        for i, m in enumerate(self.muscles):
            s = m.name
            out += [(f"cmd_{s}_mv", 16, 0, i), (f"spool_{s}", 17, 0, i),
                    (f"pressure_{s}_kpa", 18, 0, i), (f"force_{s}_n", 19, 0, i),
                    (f"torque_{s}_nm", 20, 0, i), (f"dev_{s}_rad", 21, 0, i),
                    (f"vented_{s}", 22, 0, i)]
        for kind, unit in (("encoder", "deg"), ("load_cell", "n")):
            for i, n in enumerate(self.nodes):
                if n.kind == kind:
                    out.append((f"{n.name}_offset_{unit}", 23, 0, i))
        out.append(("sync", 3, 0, 0))
        return out


def _ids(kind: str, node_id: int) -> dict[str, int]:
    ids = {"hb": fr.hb_id(node_id), "emcy": fr.emcy_id(node_id)}
    if kind == "valve":
        ids["rpdo"] = fr.rpdo_id(node_id)
    else:
        ids["tpdo"] = fr.tpdo_id(node_id)
    return ids


def standard_layout(cfg: dict) -> Layout:
    """The 7 nodes of the DBC, with the ``[nodes]`` ids and frame ids of
    ``gaitsync.bus.protocol`` (the Emulator's)."""
    from .emulator import protocol_ids
    ids = cfg["nodes"]
    fids = protocol_ids(ids)
    joint = cfg["emulator.encoder"]["joint"]
    sign = cfg["emulator.pneumatics"]["torque_sign"]
    nodes = [NodeSpec(f"enc_{ln}", "encoder", ids[f"enc_{ln}"], leg=i, joint=joint,
                      ids=fids[f"enc_{ln}"]) for i, ln in enumerate(LEG_NAMES)]
    nodes += [NodeSpec(f"load_{ln}", "load_cell", ids[f"load_{ln}"], leg=i, muscle=ln,
                       ids=fids[f"load_{ln}"]) for i, ln in enumerate(LEG_NAMES)]
    nodes.append(NodeSpec("insole", "insole", ids["insole"], ids=fids["insole"]))
    nodes += [NodeSpec(f"valve_{ln}", "valve", ids[f"valve_{ln}"], leg=i, muscle=ln,
                       ids=fids[f"valve_{ln}"]) for i, ln in enumerate(LEG_NAMES)]
    muscles = [MuscleSpec(ln, i, joint, sign, f"valve_{ln}") for i, ln in enumerate(LEG_NAMES)]
    return Layout(nodes, muscles)


def _extras() -> list[tuple[str, NodeSpec | None, MuscleSpec | None]]:
    """The 25 nodes added after the standard 7, in order; each with the muscle it
    brings (a muscle comes with its valve, its load cell follows)."""
    out: list = []
    load_id, valve_id = iter(range(0x23, 0x2D)), iter(range(0x33, 0x3D))

    def muscle(joint: str, role: str, sign: int) -> None:
        for leg, ln in enumerate(LEG_NAMES):
            name = f"{joint}_{role}_{ln}"
            v = NodeSpec(f"valve_{name}", "valve", next(valve_id), leg=leg, muscle=name)
            m = MuscleSpec(name, leg, joint, sign, v.name)
            ld = NodeSpec(f"load_{name}", "load_cell", next(load_id), leg=leg, muscle=name)
            out.append(("valve", v, m))
            out.append(("load", ld, None))
    muscle("ankle", "df", +1)                     # dorsiflexors, against the plantarflexor
    enc_ids = iter(range(0x13, 0x17))
    for joint in ("knee", "hip"):
        for leg, ln in enumerate(LEG_NAMES):
            out.append(("enc", NodeSpec(f"enc_{joint}_{ln}", "encoder", next(enc_ids),
                                        leg=leg, joint=joint), None))
        muscle(joint, "flex", +1)
        muscle(joint, "ext", -1)
    out.append(("insole", NodeSpec("insole_2", "insole", 0x41), None))
    return out


def bench_layout(n: int, cfg: dict | None = None) -> Layout:
    """The standard 7 nodes plus the first n - 7 of the extra ones (module docstring)."""
    if not 7 <= n <= MAX_NODES:
        raise ValueError(f"--nodes {n}: expected 7..{MAX_NODES}")
    if cfg is None:
        from .config import validate_config
        cfg = validate_config({})
    base = standard_layout(cfg)
    sensors = [nd for nd in base.nodes if nd.kind != "valve"]
    valves = [nd for nd in base.nodes if nd.kind == "valve"]
    muscles = list(base.muscles)
    for _role, nd, m in _extras()[: n - 7]:
        nd.ids = _ids(nd.kind, nd.node_id)
        (valves if nd.kind == "valve" else sensors).append(nd)
        if m is not None:
            muscles.append(m)
    # a load cell whose muscle's valve is not in yet measures a muscle that is vented
    names = {nd.name for nd in valves}
    for nd in sensors:
        if nd.kind == "load_cell" and nd.muscle not in {m.name for m in muscles}:
            raise AssertionError(nd.name)
    assert all(m.valve in names for m in muscles)
    return Layout(sensors + valves, muscles)
