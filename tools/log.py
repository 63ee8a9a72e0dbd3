"""``gaitsync log``: inspect a daemon MCAP log (info, metrics, plot, export, replay).

Examples::

    gaitsync log info run.mcap
    gaitsync log metrics run.mcap --truth truth.mcap --json
    gaitsync log plot run.mcap --truth truth.mcap -o run.png
    gaitsync log export run.mcap --format csv -o ticks.csv
    gaitsync log export run.mcap --format candump --topics /can/rx -o rx.log
    gaitsync log export run.mcap --format csv --from-mark 2 --to-mark 3 -o condition_b.csv
    gaitsync log replay run.mcap --check
    gaitsync log replay run.mcap --params tuned.toml -o tuned.mcap
"""
from __future__ import annotations

import argparse
import json
import math
import pathlib
import sys
import time
from typing import Any

__all__ = ["register", "run", "info_text"]


def _open(path: str, **kw: Any):
    from gaitsync.cli import CliError
    from gaitsync.tools.logread import LogError, open_log
    try:
        dlog = open_log(path, **kw)
    except LogError as exc:
        raise CliError(str(exc)) from None
    if dlog.warning:
        print(f"gaitsync: warning: {dlog.warning}", file=sys.stderr)
    return dlog


def _truth(path: str | None):
    if path is None:
        return None
    from gaitsync.cli import CliError
    from gaitsync.tools.logread import LogError, open_truth
    try:
        t = open_truth(path)
    except LogError as exc:
        raise CliError(str(exc)) from None
    if t.warning:
        print(f"gaitsync: warning: {t.warning}", file=sys.stderr)
    return t


def _params(dlog):
    from gaitsync.cli import CliError
    from gaitsync.tools.logread import LogError
    try:
        return dlog.joint_params()
    except LogError as exc:
        raise CliError(str(exc)) from None


# -- info ---------------------------------------------------------------------------------
def info_text(dlog) -> str:
    import numpy as np

    from gaitsync import logschema as ls
    tk = dlog.ticks
    t = dlog.t_s
    lines = [f"file: {dlog.path}" + ("" if dlog.complete else "  (TRUNCATED: no footer)")]
    lines.append(f"duration: {t[-1]:.3f} s, {len(tk)} ticks logged (ticks {int(tk['tick'][0])}"
                 f"..{int(tk['tick'][-1])}), {dlog.tick_hz:g} Hz, joints: "
                 f"{', '.join(dlog.joint_names)}")
    cfg = dlog.metadata.get("config", {})
    lines.append(f"config: {cfg.get('path', '?')} sha256 {cfg.get('sha256', '(no config metadata)')}")
    lines.append("channels:")
    for topic in sorted(dlog.topics):
        lines.append(f"  {topic:<22} {dlog.counts.get(topic, 0):>10} messages")
    # strides: accepted gait events = wraps of the phase while converged
    for j in range(dlog.n_joints):
        ph = dlog.joint(j, "phase_rad")
        conv = dlog.joint(j, "converged").astype(bool)
        wraps = np.flatnonzero((np.diff(ph) < -math.pi) & conv[1:])
        om = dlog.joint(j, "omega_rad_s")[conv]
        freq = f", stride {2 * math.pi / np.median(om):.3f} s median" if len(om) else ""
        lines.append(f"strides {dlog.joint_names[j]}: {len(wraps)} (phase wraps while converged; "
                     f"converged {100 * conv.mean():.1f} % of ticks{freq})")
    # supervisor timeline from the tick states (one line per change)
    st = tk["state"]
    ch = np.flatnonzero(np.diff(st)) + 1
    starts = np.concatenate([[0], ch])
    lines.append("supervisor states:")
    for a_i, a in enumerate(starts[:60]):
        b = starts[a_i + 1] if a_i + 1 < len(starts) else len(st)
        s = int(st[a])
        name = ls.STATE_NAMES[s] if 0 <= s < len(ls.STATE_NAMES) else str(s)
        lines.append(f"  {t[a]:9.3f} s  {name:<12} for {t[b - 1] - t[a] + 1 / dlog.tick_hz:8.3f} s")
    if len(starts) > 60:
        lines.append(f"  ... {len(starts) - 60} more state changes")
    faults = [e for e in dlog.events if e.get("kind") in ("fault", "cleared", "command", "refused")]
    t0 = int(tk["t_sched_ns"][0])

    def rel(e: dict) -> float:
        return (int(e.get("t_ns") or t0) - t0) * 1e-9

    lines.append(f"faults and commands: {len(faults)} events")
    groups: dict[tuple, list[dict]] = {}
    for e in faults:
        groups.setdefault((e.get("kind"), e.get("fault"), e.get("joint"), e.get("reaction")),
                          []).append(e)
    for (kind, what, joint, reaction), es in sorted(groups.items(), key=lambda kv: rel(kv[1][0])):
        js = "" if joint in (-1, None) else f" joint {joint}"
        if len(es) == 1:
            lines.append(f"  {rel(es[0]):9.3f} s  {kind}: {what}{js}, reaction {reaction}, "
                         f"value {es[0].get('value')}")
        else:
            lines.append(f"  {rel(es[0]):9.3f} s  {kind}: {what}{js}, reaction {reaction}: "
                         f"{len(es)} times, last at {rel(es[-1]):.3f} s")
    lines.append(f"marks: {len(dlog.marks)}")
    for m in dlog.marks:
        k = int(np.searchsorted(tk["tick"], int(m.get("tick", 0))))
        at = t[min(k, len(t) - 1)] if len(t) else 0.0
        real = int(m.get("realtime_ns") or 0)
        wall = time.strftime("%Y-%m-%d %H:%M:%S", time.gmtime(real // 10**9)) + \
            f".{(real // 10**6) % 1000:03d}Z"
        lines.append(f"  {m.get('n'):>3}  {at:9.3f} s  tick {m.get('tick')}  {wall}  "
                     f"{m.get('text') or ''}")
    if dlog.params:
        lines.append(f"parameter changes: {len(dlog.params)}")
        for pc in dlog.params[:40]:
            k = int(np.searchsorted(tk["tick"], int(pc.get("tick", 0))))
            at = t[min(k, len(t) - 1)] if len(t) else 0.0
            lines.append(f"  {at:9.3f} s  tick {pc.get('tick')}  {pc.get('key')}: "
                         f"{pc.get('old')!r} -> {pc.get('new')!r} ({pc.get('source')})")
    cal = dlog.metadata.get("calibration")
    if cal:
        lines.append("calibration at start: " + ", ".join(
            f"{k} {float(v):+.4g}" for k, v in cal.items() if k != "file") +
            f" ({cal.get('file', '?')})")
    latched = int(np.bitwise_or.reduce(tk["faults_latched"])) if len(tk) else 0
    if latched:
        lines.append(f"  faults latched during the run: {', '.join(ls.fault_names(latched))}")
    lat = tk["latency_ns"] / 1e3
    comp = tk["compute_ns"] / 1e3
    lines.append("loop timing (us): wake-up latency median %.1f p99 %.1f max %.1f; compute median "
                 "%.1f p99 %.1f max %.1f" % (np.median(lat), np.percentile(lat, 99), lat.max(),
                                            np.median(comp), np.percentile(comp, 99), comp.max()))
    gaps = int(np.count_nonzero(np.diff(tk["tick"].astype(np.int64)) != 1))
    lines.append(f"overruns {int(tk['overruns'][-1])}, skipped ticks {int(tk['skipped'][-1])}, "
                 f"gaps in logged tick numbers {gaps}")
    lines.append(f"dropped records: ticks {int(tk['ring_dropped'][-1])}, frames "
                 f"{int(tk['frames_dropped'][-1])} (ring full)")
    for line in dlog.daemon_log[:20]:
        lines.append(f"daemon {line.get('level')}: {line.get('message')}")
    return "\n".join(lines)


def _cmd_info(args) -> int:
    dlog = _open(args.file)
    print(info_text(dlog))
    return 0


# -- metrics ------------------------------------------------------------------------------
def _cmd_metrics(args) -> int:
    from gaitsync.cli import CliError
    from gaitsync.tools.metrics import format_metrics, log_metrics
    dlog = _open(args.file)
    truth = _truth(args.truth)
    t0 = time.perf_counter()
    try:
        m = log_metrics(dlog, truth, _params(dlog), require_converged=not args.all_strides)
    except ValueError as exc:
        raise CliError(f"{args.file}: {exc}") from None
    m["seconds"] = time.perf_counter() - t0
    if args.json:
        from gaitsync.mcaplog import sanitize
        print(json.dumps(sanitize(m)))             # NaN (no figure) -> null
    else:
        print(format_metrics(m))
    return 0


# -- plot ---------------------------------------------------------------------------------
def _cmd_plot(args) -> int:
    from gaitsync.tools.export import safe_output
    from gaitsync.tools.plot import plot_log
    inputs = [pathlib.Path(args.file)] + ([pathlib.Path(args.truth)] if args.truth else [])
    out = safe_output(args.output, inputs)
    dlog = _open(args.file)
    truth = _truth(args.truth)
    plot_log(dlog, truth, out, _params(dlog))
    print(f"wrote {out}")
    return 0


# -- export -------------------------------------------------------------------------------
def _cmd_export(args) -> int:
    from gaitsync import logschema as ls
    from gaitsync.cli import CliError
    from gaitsync.tools.export import safe_output, write_candump, write_csv
    from gaitsync.tools.logread import FRAME_TOPICS
    out = safe_output(args.output, [pathlib.Path(args.file)])
    topics = args.topics
    if args.format == "csv":
        topics = topics or [ls.TOPIC_TICK]
        bad = [t for t in topics if t != ls.TOPIC_TICK]
        if bad:
            raise CliError(f"--topics {bad[0]}: csv exports the ticks ({ls.TOPIC_TICK}); "
                           f"use --format candump for {', '.join(FRAME_TOPICS)}")
        dlog = _open(args.file)
    else:
        topics = topics or list(FRAME_TOPICS)
        bad = [t for t in topics if t not in FRAME_TOPICS]
        if bad:
            raise CliError(f"--topics {bad[0]}: candump exports CAN frames: "
                           f"{' or '.join(FRAME_TOPICS)}")
        dlog = _open(args.file, frames=True, topics=set(topics),
                     need_ticks=bool(args.from_mark or args.to_mark))
    if args.from_mark or args.to_mark:
        _cut(dlog, args.from_mark, args.to_mark, frames=args.format == "candump")
    tmp = out.with_name(out.name + ".part")
    with open(tmp, "w") as f:
        n = write_csv(dlog, f) if args.format == "csv" else write_candump(dlog, f, topics,
                                                                          args.channel)
    tmp.replace(out)
    print(f"wrote {n} {'rows' if args.format == 'csv' else 'frames'} to {out}")
    return 0


def _cut(dlog, from_mark: str | None, to_mark: str | None, frames: bool) -> None:
    """Keep the ticks (and frames) from mark A's tick to mark B's tick, inclusive."""
    from gaitsync.cli import CliError
    from gaitsync.tools.logread import LogError
    try:
        a = int(dlog.mark(from_mark)["tick"]) if from_mark else None
        b = int(dlog.mark(to_mark)["tick"]) if to_mark else None
    except LogError as exc:
        raise CliError(str(exc)) from None
    if a is not None and b is not None and b < a:
        raise CliError(f"--to-mark {to_mark} (tick {b}) is before --from-mark {from_mark} "
                       f"(tick {a})")
    lo = a if a is not None else -1
    hi = b if b is not None else 2**63

    def keep(ticks):
        k = ticks.astype("int64")
        return (k >= lo) & (k <= hi)
    if len(dlog.ticks):
        dlog.ticks = dlog.ticks[keep(dlog.ticks["tick"])]
    if frames:
        dlog.frames = {t: f[keep(f["tick"])] for t, f in dlog.frames.items()}


# -- replay -------------------------------------------------------------------------------
def _cmd_replay(args) -> int:
    from gaitsync.cli import CliError
    from gaitsync.tools.estim import load_params
    from gaitsync.tools.export import safe_output
    from gaitsync.tools.metrics import log_metrics
    from gaitsync.tools.replay import CHECKED, check, replay_log
    src = pathlib.Path(args.file)
    dlog = _open(args.file, frames=bool(args.params))   # a new log copies the frames
    if args.check or not args.params:
        t0 = time.perf_counter()
        params = _params(dlog)
        mm, n = check(dlog, params)
        dt = time.perf_counter() - t0
        rate = n / dt if dt > 0 else math.inf
        if mm is not None:
            print(f"replay check FAILED: first difference at tick {mm['tick']} (record "
                  f"{mm['index']}), joint {mm['joint']} ({mm['joint_name']}), field "
                  f"{mm['field']}: logged {mm['logged']!r}, replayed {mm['replayed']!r} "
                  f"({mm['count']} ticks differ in that field)", file=sys.stderr)
            return 1
        print(f"replay check OK: {n} ticks x {dlog.n_joints} joints bit-exact "
              f"({', '.join(CHECKED)}) in {dt:.2f} s, {rate / 1e6:.2f} M ticks/s")
        if not args.params:
            return 0
    params, table = load_params(args.params)
    out = pathlib.Path(args.output) if args.output else src.with_name(src.stem + ".replay.mcap")
    inputs = [src, pathlib.Path(args.params)] + ([pathlib.Path(args.truth)] if args.truth else [])
    out = safe_output(out, inputs)
    truth = _truth(args.truth)
    try:
        before = log_metrics(dlog, truth, _params(dlog))
    except ValueError as exc:
        raise CliError(f"{args.file}: {exc}") from None
    replay_log(dlog, params, table, out)
    from gaitsync.tools.logread import open_log
    after = log_metrics(open_log(out), truth, params)
    print(f"wrote {out}")
    print(f"metric change ({before['reference']}):")
    for name, jb in before["joints"].items():
        ja = after["joints"][name]
        print(f"  {name} {'converged fraction':<24} {jb['converged_fraction']:9.3f} -> "
              f"{ja['converged_fraction']:9.3f}; events {jb['events']} -> {ja['events']}")
        gb, ga = jb["phase"]["oscillator"].get("all"), ja["phase"]["oscillator"].get("all")
        if gb is None or ga is None:
            print(f"  {name}: no complete converged stride "
                  f"{'before' if gb is None else ''}{' and ' if gb is None and ga is None else ''}"
                  f"{'after' if ga is None else ''}: no phase figures to compare")
            continue
        for key, label in (("rmse_events_rad", "RMSE at events [rad]"),
                           ("profile_max_abs_rad", "max |mean error| [rad]"),
                           ("jump_max_rad", "largest jump [rad]"),
                           ("linearity_sd_rad_s_mean", "linearity SD [rad/s]")):
            print(f"  {name} {label:<24} {gb[key]:9.4f} -> {ga[key]:9.4f}")
        print(f"  {name} {'strides':<24} {gb['strides']:9d} -> {ga['strides']:9d}")
    return 0


def register(subparsers) -> None:
    p = subparsers.add_parser("log", help="inspect a daemon MCAP log",
                              description=__doc__,
                              formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="log_command", metavar="SUBCOMMAND", required=True)
    i = sub.add_parser("info", help="duration, channels, strides, states, faults, timing")
    i.add_argument("file")
    i.set_defaults(func=_cmd_info)
    m = sub.add_parser("metrics", help="Yan 2017 phase figures (+ derivatives with --truth)")
    m.add_argument("file")
    m.add_argument("--truth", help="the emulator's truth MCAP of the same run")
    m.add_argument("--json", action="store_true", help="one JSON object")
    m.add_argument("--all-strides", action="store_true",
                   help="score every stride, not only those where the estimator had converged")
    m.set_defaults(func=_cmd_metrics)
    pl = sub.add_parser("plot", help="phase, error profile, derivatives, torque, timing (PNG)")
    pl.add_argument("file")
    pl.add_argument("--truth")
    pl.add_argument("-o", "--output", required=True, help="OUT.png")
    pl.set_defaults(func=_cmd_plot)
    e = sub.add_parser("export", help="ticks as CSV, CAN frames as a candump log",
                       epilog="examples: --format csv -o ticks.csv; --format candump "
                              "--topics /can/rx /can/tx -o frames.log")
    e.add_argument("file")
    e.add_argument("--format", choices=["csv", "candump"], required=True)
    e.add_argument("--topics", nargs="+", metavar="TOPIC",
                   help="csv: /tick (default); candump: /can/rx and/or /can/tx (default both)")
    e.add_argument("--channel", default="can0", help="interface name in candump lines")
    e.add_argument("--from-mark", metavar="MARK", help="start at this mark's tick (its number "
                   "in `log info`, or its text)")
    e.add_argument("--to-mark", metavar="MARK", help="end at this mark's tick (inclusive)")
    e.add_argument("-o", "--output", required=True)
    e.set_defaults(func=_cmd_export)
    r = sub.add_parser("replay", help="rerun the logged estimator inputs through the C estimator",
                       epilog="--check: bit-exact comparison, exit 1 on a difference; --params "
                              "P.toml: write a new log (-o) and print the metric change")
    r.add_argument("file")
    r.add_argument("--params", help="estimator params TOML ([estimator] table)")
    r.add_argument("--check", action="store_true")
    r.add_argument("--truth", help="truth MCAP for the metric change")
    r.add_argument("-o", "--output", help="new log (default FILE.replay.mcap)")
    r.set_defaults(func=_cmd_replay)


def run(args) -> int:
    return args.func(args)
