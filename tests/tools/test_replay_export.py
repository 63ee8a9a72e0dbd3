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


def test_csv_export_equals_the_log(run_logs, dlog, tmp_path):
    out = tmp_path / "ticks.csv"
    assert main(["log", "export", str(run_logs["log"]), "--format", "csv", "-o", str(out)]) == 0
    with open(out) as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == len(dlog.ticks)
    for i in (0, len(rows) // 2, len(rows) - 1):
        for name in ("tick", "t_sched_ns", "state", "joints.0.phase_rad", "joints.0.fed_angle_rad",
                     "joints.0.dtheta_hat_rad_s", f"joints.{dlog.n_joints - 1}.tau_cmd_nm"):
            want = dlog.ticks[name][i]
            got = float(rows[i][name]) if dlog.ticks.dtype[name].kind == "f" else int(rows[i][name])
            if isinstance(got, float) and math.isnan(got):
                assert math.isnan(want)
            else:
                assert got == want, (name, i)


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
