"""``gaitsync estimate``: run the C gait estimator over a recorded signal, offline.

The input is fed as the 1 kHz loop would see it: the recorded samples are held
(sample-and-hold) on a uniform tick grid at ``--rate`` Hz, so irregular timestamps are
handled the same way as a slower sensor on the CAN bus. One output row per tick.
"""
from __future__ import annotations

import argparse
import csv
import math
import pathlib
import sys

from gaitsync.cli import CliError

EXAMPLES = """\
examples:
  gaitsync estimate walk.csv --time-col time_s --signal-col thigh_angle_L_deg --units deg -o out.csv
  gaitsync estimate insole.csv --time-col time_s --signal-col Ftot_L_N --units raw \\
      --event heel-strike --params config/estimator.example.toml -o out.csv

Output columns (angles in rad, rates in rad/s, rad/s^2; with --units raw the signal's own
unit): t, theta, theta_hat, dtheta, ddtheta, omega, phase, phase_lenzi, phase_ferris, event,
converged, q_ref, dq_ref, kalman_vel, kalman_acc; --all-columns adds every field of
gs_gait_out_t.
"""

COLUMNS = ("t", "theta", "theta_hat", "dtheta", "ddtheta", "omega", "phase", "phase_lenzi",
           "phase_ferris", "event", "converged", "q_ref", "dq_ref", "kalman_vel", "kalman_acc")


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "estimate", help="run the gait estimator over a recorded signal (CSV in, CSV out)",
        description=__doc__, epilog=EXAMPLES, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("input", metavar="INPUT.csv", help="CSV file with a header row")
    p.add_argument("--time-col", required=True, metavar="T", help="time column, seconds")
    p.add_argument("--signal-col", required=True, metavar="S", help="signal column")
    p.add_argument("--units", choices=("deg", "rad", "raw"), default="rad",
                   help="unit of the signal column: deg is converted to rad; raw (e.g. force in "
                        "N) is used as is (default rad)")
    p.add_argument("--event", choices=("peak", "heel-strike", "none"), default=None,
                   help="gait event detector (default: the params file's, else peak)")
    p.add_argument("--event-col", metavar="E", default=None,
                   help="heel-strike signal column (default: the signal column)")
    p.add_argument("--params", metavar="PARAMS.toml", default=None,
                   help="estimator parameters (see config/estimator.example.toml); applied "
                        "on top of --preset")
    p.add_argument("--preset", metavar="NAME", default=None,
                   help="a named configuration: the papers' (yan2017-hip, yan2017-vgrf, "
                        "ronsse2013, lintzen) or the defaults per input (gaitsync-hip, "
                        "gaitsync-vgrf, gaitsync-heel-strike). Without it and --params: "
                        "gaitsync-hip for peaks; for heel strikes gaitsync-vgrf when the "
                        "event column is the signal column, else gaitsync-heel-strike")
    p.add_argument("--rate", type=float, default=1000.0, metavar="HZ",
                   help="tick rate the samples are held at (default 1000)")
    p.add_argument("--all-columns", action="store_true", help="write every output field")
    p.add_argument("-o", "--output", required=True, metavar="OUT.csv", help="output CSV")
    p.set_defaults(func=run)


def params_with_preset(preset: str | None, params_path: str | None):
    """EstimatorParams of a named preset with a params file's tables on top (either may be
    None). ParamError naming the preset or the file's key."""
    from gaitsync.params import PRESETS, EstimatorParams, ParamError
    from gaitsync.tomlfile import read_toml
    if preset is not None and preset not in PRESETS:
        raise ParamError(f"--preset {preset}: unknown (known: {', '.join(PRESETS)})")
    table: dict = {}
    if params_path is not None:
        path = pathlib.Path(params_path)
        table = read_toml(path, "params", ParamError)
        if preset is not None and "preset" not in table:
            table = {"preset": preset, **table}
        try:
            return EstimatorParams(table)
        except ParamError as exc:
            raise ParamError(f"{path}: {exc}") from None
    return EstimatorParams({"preset": preset} if preset else {})


def read_columns(path: pathlib.Path, names: list[str]) -> dict[str, list[float]]:
    """Read the named numeric columns; CliError on a missing column or a bad cell."""
    try:
        fh = path.open(newline="")
    except OSError as exc:
        raise CliError(f"{path}: cannot open ({exc.strerror})") from None
    with fh:
        reader = csv.reader(fh)
        try:
            header = next(reader)
        except StopIteration:
            raise CliError(f"{path}: empty file (no header row)") from None
        except csv.Error as exc:
            raise CliError(f"{path}: not a CSV file ({exc})") from None
        header = [h.strip() for h in header]
        idx = {}
        for n in names:
            if n not in header:
                raise CliError(f"{path}: no column {n!r} (columns: {', '.join(header)})")
            idx[n] = header.index(n)
        cols: dict[str, list[float]] = {n: [] for n in names}
        try:
            for row_no, row in enumerate(reader, start=2):
                if not row or all(not c.strip() for c in row):
                    continue
                for n, i in idx.items():
                    cell = row[i].strip() if i < len(row) else ""
                    try:
                        v = float(cell) if cell else math.nan
                    except ValueError:
                        raise CliError(f"{path}: line {row_no}, column {n!r}: not a number: "
                                       f"{cell!r}") from None
                    cols[n].append(v)
        except csv.Error as exc:
            raise CliError(f"{path}: malformed CSV ({exc})") from None
    if not cols[names[0]]:
        raise CliError(f"{path}: no data rows")
    return cols


def hold_resample(t, x, rate_hz: float):
    """Sample-and-hold x(t) onto ticks t0 + k/rate; returns (ticks, held values)."""
    import numpy as np
    t = np.asarray(t, dtype=float)
    x = np.asarray(x, dtype=float)
    n = int(math.floor((t[-1] - t[0]) * rate_hz + 1e-9)) + 1
    ticks = t[0] + np.arange(n) / rate_hz
    idx = np.searchsorted(t, ticks + 1e-12, side="right") - 1
    return ticks, x[np.clip(idx, 0, len(x) - 1)]


def check_time(path: pathlib.Path, name: str, t) -> None:
    import numpy as np
    t = np.asarray(t)
    bad = np.where(~np.isfinite(t))[0]
    if len(bad):
        raise CliError(f"{path}: time column {name!r} is empty or not finite at data row "
                       f"{bad[0] + 1}")
    dec = np.where(np.diff(t) <= 0)[0]
    if len(dec):
        k = dec[0]
        raise CliError(f"{path}: time column {name!r} is not increasing at data row {k + 2} "
                       f"({t[k]!r} then {t[k + 1]!r})")


def run(args) -> int:
    import numpy as np

    from gaitsync.estimator import GAIT_OUT_FIELDS, GaitEstimator
    from gaitsync.params import EstimatorParams, ParamError

    if not (math.isfinite(args.rate) and 1.0 <= args.rate <= 100000.0):
        raise CliError(f"--rate: must be within 1..100000 Hz, got {args.rate:g}")
    path = pathlib.Path(args.input)
    preset = args.preset
    if preset is None and args.params is None:
        if args.event == "heel-strike":
            same = args.event_col is None or args.event_col == args.signal_col
            preset = "gaitsync-vgrf" if same else "gaitsync-heel-strike"
        else:
            preset = "gaitsync-hip"
    try:
        params = params_with_preset(preset, args.params)
        if args.event:
            params = params.replace(**{"phase.event": args.event})
    except ParamError as exc:
        raise CliError(str(exc)) from None
    names = [args.time_col, args.signal_col]
    if args.event_col and args.event_col not in names:
        names.append(args.event_col)
    cols = read_columns(path, names)
    t = np.array(cols[args.time_col])
    check_time(path, args.time_col, t)
    x = np.array(cols[args.signal_col])
    if args.units == "deg":
        x = np.deg2rad(x)
    ev_src = np.array(cols[args.event_col]) if args.event_col else x
    ticks, theta = hold_resample(t, x, args.rate)
    _, ev = hold_resample(t, ev_src, args.rate)
    if params["phase.event"] != "heel-strike":
        ev = None
    out = GaitEstimator(params).run(theta, ev, dt=1.0 / args.rate)
    fields = list(GAIT_OUT_FIELDS) if args.all_columns else list(COLUMNS)
    data = {f: out[f] for f in fields if f in out.dtype.names}
    data["t"] = ticks
    data["theta"] = theta
    out_path = pathlib.Path(args.output)
    try:
        with out_path.open("w", newline="") as fh:
            ints = [f in out.dtype.names and f not in ("t", "theta") and out.dtype[f].kind in "iu"
                    for f in fields]
            table = np.column_stack([np.asarray(data[f], dtype=float) for f in fields])
            np.savetxt(fh, table, fmt=["%d" if i else "%.17g" for i in ints], delimiter=",",
                       header=",".join(fields), comments="")
    except OSError as exc:
        raise CliError(f"{out_path}: cannot write ({exc.strerror})") from None
    n_ev = int(out["event"].sum())
    conv = float(out["converged"].mean()) if len(out) else 0.0
    print(f"gaitsync estimate: {len(ticks)} ticks at {args.rate:g} Hz, {n_ev} events, "
          f"converged {100 * conv:.0f} % of ticks -> {out_path}", file=sys.stderr)
    return 0
