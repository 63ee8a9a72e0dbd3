"""Bad input: one clear error line, non-zero exit, nothing written over an input; a
truncated log is read as far as it goes with a warning."""
from __future__ import annotations

import numpy as np
import pytest

from gaitsync.cli import main
from demo_fixtures import dlog, run_logs  # noqa: F401  (fixtures)


def _one_error(capsys, *words):
    err = [line for line in capsys.readouterr().err.strip().splitlines() if line]
    assert len(err) == 1, err
    for w in words:
        assert w in err[0], err[0]
    return err[0]


@pytest.mark.parametrize("sub", [["info"], ["metrics"], ["replay", "--check"]])
def test_not_mcap(tmp_path, capsys, sub):
    f = tmp_path / "notes.mcap"
    f.write_text("this is not a log\n")
    assert main(["log", sub[0], str(f), *sub[1:]]) == 2
    _one_error(capsys, "not an MCAP file", str(f))


def test_missing_file_and_directory(tmp_path, capsys):
    assert main(["log", "info", str(tmp_path / "nope.mcap")]) == 2
    _one_error(capsys, "no such file")
    assert main(["log", "info", str(tmp_path)]) == 2
    _one_error(capsys, "directory")


def test_log_without_tick_channels(run_logs, capsys):
    if run_logs["truth"] is None:
        pytest.skip("no truth log to use as a wrong input")
    assert main(["log", "metrics", str(run_logs["truth"])]) == 2
    _one_error(capsys, "not a gaitsync daemon log", "/tick")


def test_truth_that_is_not_a_truth_log(run_logs, capsys):
    assert main(["log", "metrics", str(run_logs["log"]), "--truth", str(run_logs["log"])]) == 2
    _one_error(capsys, "not an emulator truth log")


def test_truncated_log_is_read_with_a_warning(run_logs, dlog, tmp_path, capsys):
    data = run_logs["log"].read_bytes()
    cut = tmp_path / "crashed.mcap"
    cut.write_bytes(data[: int(len(data) * 0.6)])
    assert main(["log", "info", str(cut)]) == 0
    cap = capsys.readouterr()
    assert "truncated" in cap.err and "warning" in cap.err
    assert "TRUNCATED" in cap.out
    from gaitsync.tools.logread import open_log
    part = open_log(cut)
    assert 0 < len(part.ticks) < len(dlog.ticks)
    # what was read is the log's beginning, unchanged
    n = len(part.ticks)
    assert (part.ticks["tick"] == dlog.ticks["tick"][:n]).all()
    assert part.ticks.dtype == dlog.ticks.dtype
    for name in dlog.ticks.dtype.names:      # bit for bit, NaN included
        a, b = part.ticks[name], dlog.ticks[name][:n]
        if a.dtype.kind == "f":
            a, b = a.view(np.uint64), np.ascontiguousarray(b).view(np.uint64)
        assert np.array_equal(a, b), name
    # and still replays bit-exact as far as it goes
    assert main(["log", "replay", str(cut), "--check"]) == 0


def test_outputs_never_overwrite_inputs(run_logs, capsys):
    before = run_logs["log"].stat().st_mtime_ns, run_logs["log"].stat().st_size
    for args in (["export", "--format", "csv"], ["export", "--format", "candump"], ["plot"]):
        assert main(["log", args[0], str(run_logs["log"]), *args[1:], "-o",
                     str(run_logs["log"])]) == 2
        _one_error(capsys, "refusing to write over an input file")
    assert (run_logs["log"].stat().st_mtime_ns, run_logs["log"].stat().st_size) == before


def test_bad_params_file(run_logs, tmp_path, capsys):
    p = tmp_path / "p.toml"
    p.write_text("[ao]\nnu_phi = 'fast'\n")
    assert main(["log", "replay", str(run_logs["log"]), "--params", str(p),
                 "-o", str(tmp_path / "o.mcap")]) == 2
    _one_error(capsys, "ao.nu_phi")
    assert not (tmp_path / "o.mcap").exists()
