"""replay --check on a real log and on one with a single altered value; export round trips."""
from __future__ import annotations

import csv
import math
import subprocess
import sys

import numpy as np
import pytest

from gaitsync.cli import main
from demo_fixtures import dlog, rewrite, run_logs  # noqa: F401  (fixtures)


def test_replay_check_passes_bit_exact(run_logs, capsys):
    assert main(["log", "replay", str(run_logs["log"]), "--check"]) == 0
    out = capsys.readouterr().out
    assert "bit-exact" in out


def test_replay_check_fails_on_one_altered_value(run_logs, dlog, tmp_path, capsys, rewrite):
    ticks = dlog.ticks.copy()
    i = len(ticks) * 2 // 3
    field = "joints.1.omega_rad_s" if dlog.n_joints > 1 else "joints.0.omega_rad_s"
    ticks[field][i] = np.nextafter(ticks[field][i], np.inf)   # one ulp
    bad = tmp_path / "altered.mcap"
    rewrite(run_logs["log"], bad, ticks)
    rc = main(["log", "replay", str(bad), "--check"])
    err = capsys.readouterr().err
    assert rc == 1
    assert f"tick {int(ticks['tick'][i])}" in err and "omega_rad_s" in err
    assert f"joint {1 if dlog.n_joints > 1 else 0}" in err


def test_replay_with_params_writes_new_log_and_metric_change(run_logs, tmp_path, capsys):
    params = tmp_path / "p.toml"
    params.write_text("[ao]\nnu_phi = 3.0\nnu_omega = 3.0\n")
    out = tmp_path / "new.mcap"
    before = run_logs["log"].read_bytes()
    assert main(["log", "replay", str(run_logs["log"]), "--params", str(params),
                 "-o", str(out)]) == 0
    text = capsys.readouterr().out
    assert "metric change" in text and "converged fraction" in text
    assert run_logs["log"].read_bytes() == before
    # the new log replays bit-exact with its own recorded parameters
    assert main(["log", "replay", str(out), "--check"]) == 0
    # and refuses to write over its input
    assert main(["log", "replay", str(out), "--params", str(params), "-o", str(out)]) == 2


def _assert_csv_is_the_log(log_path, tmp_path):
    """README: `log export --format csv`: every tick, doubles exact. Every tick is a row,
    every field of the tick record a column (joint fields for the joints in use), every
    value equal to the log's: integers exactly, doubles to the bit (the sign of zero
    included), NaN as NaN; t_s first, seconds since the first tick."""
    from gaitsync.tools.logread import open_log
    dlog = open_log(log_path)
    out = tmp_path / "ticks.csv"
    assert main(["log", "export", str(log_path), "--format", "csv", "-o", str(out)]) == 0
    with open(out, newline="") as f:
        header, *rows = list(csv.reader(f))
    tk = dlog.ticks
    fields = [n for n in tk.dtype.names
              if not n.startswith("joints.") or int(n.split(".")[1]) < dlog.n_joints]
    assert header == ["t_s"] + fields
    assert len(rows) == len(tk) and all(len(r) == len(header) for r in rows)
    columns = list(zip(*rows))
    checked = 0
    for name, text in zip(header, columns):
        want = dlog.t_s if name == "t_s" else tk[name]
        if want.dtype.kind == "f":
            got = np.array([float(x) for x in text])
            nan = np.isnan(want)
            assert np.array_equal(np.isnan(got), nan), name
            bad = np.flatnonzero(got[~nan].view(np.uint64) != want[~nan].astype(np.float64).view(np.uint64))
            assert not len(bad), f"{name}: row {np.flatnonzero(~nan)[bad[0]]}: {text[bad[0]]}"
        else:
            assert [int(x) for x in text] == want.tolist(), name
        checked += len(text)
    assert checked == len(tk) * len(header)


def test_csv_export_is_every_value_of_the_log(demo_1khz, tmp_path):
    """The daemon-written log of the 1 kHz demo run: ~28 k ticks, more rows than the
    exporter formats in one block (20 k)."""
    _assert_csv_is_the_log(demo_1khz["log"], tmp_path)


def test_csv_export_keeps_the_doubles_that_print_badly(run_logs, dlog, tmp_path, rewrite):
    """Values a demo never logs: -0.0, subnormals, infinities, the largest double, NaN,
    0.1 + 0.2 (17 digits needed), and the largest integers of their fields."""
    ticks = dlog.ticks[:500].copy()
    edge = [-0.0, 5e-324, -2.2250738585072014e-308, math.inf, -math.inf,
            1.7976931348623157e308, math.nan, 0.1 + 0.2]
    for j, name in enumerate(("joints.0.phase_rad", "scale", "joints.0.tau_cmd_nm")):
        ticks[name][j:j + len(edge)] = edge
    for name in ("faults", "overruns", "latency_ns"):
        ticks[name][3] = np.iinfo(ticks[name].dtype).max
    bad = tmp_path / "edge.mcap"
    rewrite(run_logs["log"], bad, ticks)
    _assert_csv_is_the_log(bad, tmp_path)


def test_candump_export_reads_back_with_python_can(run_logs, dlog, tmp_path):
    import can
    out = tmp_path / "frames.log"
    assert main(["log", "export", str(run_logs["log"]), "--format", "candump",
                 "-o", str(out)]) == 0
    msgs = list(can.CanutilsLogReader(str(out)))
    rx, tx = dlog.frames["/can/rx"], dlog.frames["/can/tx"]
    assert len(msgs) == len(rx) + len(tx) > 0
    got = sorted((m.arbitration_id, bytes(m.data).hex(), m.is_rx) for m in msgs)
    want = sorted([(int(f["can_id"]) & 0x7FF, f["data"][:f["len"]].tobytes().hex(), True)
                   for f in rx] +
                  [(int(f["can_id"]) & 0x7FF, f["data"][:f["len"]].tobytes().hex(), False)
                   for f in tx])
    assert got == want
    ts = [m.timestamp for m in msgs]
    assert ts == sorted(ts)
    # can.player accepts it (dry: to a virtual bus, fast-forwarded)
    head = tmp_path / "head.log"
    head.write_text("".join(out.read_text().splitlines(True)[:50]))
    r = subprocess.run([sys.executable, "-m", "can.player", "-i", "virtual", "-c", "x",
                        "--ignore-timestamps", str(head)], capture_output=True, text=True,
                       timeout=60)
    assert r.returncode == 0, r.stderr


def test_candump_export_decodes_with_cantools(run_logs, tmp_path):
    import pathlib
    out = tmp_path / "rx.log"
    assert main(["log", "export", str(run_logs["log"]), "--format", "candump", "--topics",
                 "/can/tx", "-o", str(out)]) == 0
    head = "".join(out.read_text().splitlines(True)[:20])
    dbc = pathlib.Path(__file__).resolve().parents[2] / "config" / "orthosis.dbc"
    r = subprocess.run([sys.executable, "-m", "cantools", "decode", str(dbc)], input=head,
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    assert "SYNC(" in r.stdout


def test_export_unknown_topic_is_one_clear_error(run_logs, tmp_path, capsys):
    rc = main(["log", "export", str(run_logs["log"]), "--format", "candump", "--topics",
               "/can/nope", "-o", str(tmp_path / "x.log")])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "/can/nope" in err[0]
    assert not (tmp_path / "x.log").exists()
