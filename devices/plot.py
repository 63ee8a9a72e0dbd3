"""One stride of every emulated signal next to the real recordings in shared/data/real/.

    python -m gaitsync.devices.plot -o emu.png [--speed-kmh 3.6] [--real DIR]

The emulator runs in-process (no bus: frames are taken from its outbox) at constant
speed with a simple phase-based valve command (fill at 35–55 % of the stride, exhaust
otherwise);
stride averages (± 1 SD) from heel strike to heel strike, in % of the stride, are
drawn for the model and, where a recording has that signal, for the recording:
thigh angle (tum_walk_4/5, heel strikes from their event files) against the model's
hip angle, shank inclination (tum) against the model's hip − knee, total insole force
(GaCo01/02 left foot) against the insole gateway's force. Knee, ankle, CoP, contact,
valve command, muscle pressure, load cell and the encoder TPDO have no recorded
counterpart and are drawn alone.
"""
from __future__ import annotations

import argparse
import csv
import math
import pathlib
import sys

import numpy as np

REAL = pathlib.Path(__file__).resolve().parents[2] / "shared" / "data" / "real"


def stride_stack(t, x, hs, n=101, lo=0.6, hi=2.0):
    rows = []
    for a, b in zip(hs[:-1], hs[1:]):
        if not lo < b - a < hi:
            continue
        m = (t >= a) & (t <= b)
        if m.sum() < 10:
            continue
        rows.append(np.interp(np.linspace(a, b, n), t[m], x[m]))
    return np.array(rows)


def _csv(path):
    with open(path) as f:
        rows = list(csv.DictReader(f))
    return {k: np.array([float(r[k]) for r in rows]) for k in rows[0]
            if k not in ("leg", "foot", "event")}, rows


# recording -> (event column naming the side, {panel key: signal column})
RECORDINGS = {
    "tum_walk_4": ("leg", {"thigh": "thigh_angle_L_deg", "shank": "shank_angle_L_deg"}),
    "tum_walk_5": ("leg", {"thigh": "thigh_angle_L_deg", "shank": "shank_angle_L_deg"}),
    "GaCo01_01": ("foot", {"grf": "Ftot_L_N"}),
    "GaCo02_01": ("foot", {"grf": "Ftot_L_N"}),
}


def real_strides(real: pathlib.Path) -> dict[str, list[tuple[str, np.ndarray]]]:
    """Left-side strides (heel strike to heel strike) of every recording found."""
    out: dict[str, list[tuple[str, np.ndarray]]] = {"thigh": [], "shank": [], "grf": []}
    for name, (side, columns) in RECORDINGS.items():
        p = real / f"{name}.csv"
        if not p.exists():
            continue
        d, _ = _csv(p)
        _, ev = _csv(real / f"{name}_events.csv")
        hs = np.array([float(r["time_s"]) for r in ev if r[side] == "L" and r["event"] == "HS"])
        for key, col in columns.items():
            out[key].append((name, stride_stack(d["time_s"], d[col], hs)))
    return out


def model_strides(speed_kmh: float, seconds: float = 20.0, seed: int = 1) -> dict:
    from . import frames as fr
    from .emulator import Emulator
    emu = Emulator({"emulator": {"autostart": True, "wearer": {
        "profile": "constant", "speed_kmh": speed_kmh}}}, None, seed=seed)
    emu.outbox.clear()
    n = int(seconds / emu.tick_s)
    sig = {k: np.full(n, np.nan) for k in (
        "hip", "knee", "ankle", "shank", "enc", "grf", "cop", "contact", "cmd", "p",
        "load", "insole_f")}
    w, a, valve = emu.wearer, emu.actuators[0], emu.valves[0]
    enc_id, load_id, ins_id = emu.enc[0].tpdo, emu.load[0].tpdo, emu.insole.tpdo
    last_ins = math.nan
    for k in range(n):
        u = w.phase[0] / (2 * math.pi)  # heel strike = 0
        mv = 9000 if 0.35 < u < 0.55 else 0  # fill for push-off, exhaust otherwise
        counter = k & 0xF
        valve.on_rpdo(fr.pack_valve(mv, 2, counter), emu.clock())
        emu.tick((k % 240) + 1)
        for cid, data in emu.outbox:
            if cid == enc_id:
                sig["enc"][k] = fr.unpack_i16(data) * 0.01
            elif cid == load_id:
                sig["load"][k] = fr.unpack_i16(data) * 0.1
            elif cid == ins_id:
                last_ins = fr.unpack_insole(data)[0]
        emu.outbox.clear()
        sig["insole_f"][k] = last_ins
        q = [math.degrees(x) for x in w.q[0]]
        sig["hip"][k], sig["knee"][k], sig["ankle"][k] = q
        sig["shank"][k] = q[0] - q[1]
        sig["grf"][k], sig["cop"][k] = w.grf[0], w.cop[0]
        sig["contact"][k] = 1.0 if w.contact[0] else 0.0
        sig["cmd"][k], sig["p"][k] = a.command_mv, a.p_kpa
    t = np.arange(1, n + 1) * emu.tick_s
    c = sig["grf"] > 0
    hs = t[1:][c[1:] & ~c[:-1]]
    return {k: stride_stack(t, v, hs) for k, v in sig.items()}


PANELS = [  # (model key, title, unit, real key)
    ("hip", "hip angle (model) / thigh angle (real)", "deg", "thigh"),
    ("shank", "shank inclination: hip − knee (model) / shank angle (real)", "deg", "shank"),
    ("knee", "knee angle", "deg", None),
    ("ankle", "ankle angle (encoder joint)", "deg", None),
    ("enc", "encoder TPDO (left)", "deg", None),
    ("insole_f", "insole force, left (gateway frames, 100 Hz)", "N", "grf"),
    ("grf", "vertical GRF, left (model truth)", "N", "grf"),
    ("cop", "CoP from heel (NaN = no contact)", "mm", None),
    ("contact", "contact flag", "", None),
    ("cmd", "valve command (example controller)", "mV", None),
    ("p", "muscle pressure", "kPa", None),
    ("load", "load cell TPDO (left)", "N", None),
]


def draw(out: str, speed_kmh: float, real: pathlib.Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import warnings

    import matplotlib.pyplot as plt
    warnings.filterwarnings("ignore", "Mean of empty slice")
    warnings.filterwarnings("ignore", "Degrees of freedom")
    model = model_strides(speed_kmh)
    rec = real_strides(real)
    x = np.linspace(0, 100, 101)
    fig, axes = plt.subplots(4, 3, figsize=(15, 13))
    for ax, (key, title, unit, rkey) in zip(axes.flat, PANELS):
        m = model[key]
        mean, sd = np.nanmean(m, axis=0), np.nanstd(m, axis=0)
        ax.plot(x, mean, color="C0", lw=2, label=f"model {speed_kmh:g} km/h (n={len(m)})")
        ax.fill_between(x, mean - sd, mean + sd, color="C0", alpha=0.2)
        for i, (name, arr) in enumerate(rec.get(rkey, []) if rkey else []):
            if len(arr) == 0:
                continue
            rm, rs = arr.mean(axis=0), arr.std(axis=0)
            ax.plot(x, rm, color=f"C{i + 1}", lw=1.5, label=f"{name} (n={len(arr)})")
            ax.fill_between(x, rm - rs, rm + rs, color=f"C{i + 1}", alpha=0.15)
        ax.set_title(title, fontsize=10)
        ax.set_xlabel("% stride from heel strike")
        ax.set_ylabel(unit)
        ax.legend(fontsize=7)
        ax.grid(alpha=0.3)
    fig.suptitle("gaitsync emulator: one stride of every signal (mean ± SD) vs recordings",
                 fontsize=12)
    fig.tight_layout()
    fig.savefig(out, dpi=90)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m gaitsync.devices.plot",
                                 description="Draw one stride of every emulated signal "
                                             "next to the real recordings.")
    ap.add_argument("-o", "--out", required=True, metavar="OUT.png")
    ap.add_argument("--speed-kmh", type=float, default=3.6)
    ap.add_argument("--real", type=pathlib.Path, default=REAL, metavar="DIR")
    args = ap.parse_args(argv)
    if not args.real.is_dir():
        print(f"gaitsync.devices.plot: error: {args.real}: no such folder", file=sys.stderr)
        return 2
    draw(args.out, args.speed_kmh, args.real)
    print(args.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
