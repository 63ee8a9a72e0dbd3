"""gaitsync soak for one minute (the suite's share of it; `gaitsync soak --minutes 60`
is the figure): the stop_and_go wearer, random faults at random moments, the operator's
script. Asserted here what must hold however loaded the machine is: every process
alive, nothing dropped by the RT loop's rings or the log writer, every detection
justified by the logged inputs, assistance never back without the operator, the
figures reported."""
from __future__ import annotations

import pytest

from gaitsync.reliability import soak as sk

pytestmark = [pytest.mark.slow, pytest.mark.timeout(300)]


def test_one_minute_soak(tmp_path):
    f = sk.soak(tmp_path / "soak", minutes=1.0, seed=3)
    assert all(f["processes_alive"].values()), f["processes_alive"]
    assert f["ring_dropped"] == {"ticks": 0, "frames": 0}
    assert not any(f["log_dropped"].values()), f["log_dropped"]
    # learning takes ~15 s, then a fault every INJECT_EVERY_S (6 s) on average once the
    # daemon assists, each watched for its length and a fade, then the relearning
    # a due fault waits for assistance (WAIT_ASSIST_S): the reactions are exercised (the
    # first 60-minute soak judged 0 of 257: each fault came before learning was over)
    assert f["judged"] >= 1, f["per_fault"]
    assert f["unjustified_detections"] == 0, [r["why"] for r in f["rows"]]
    assert f["assisted_by_itself"] == 0, [r["why"] for r in f["rows"]]
    assert f["log"]["mb"] > 0 and f["log"]["files"] == 1
    for name in ("hub", "emulator", "daemon"):
        assert f["memory"][name]["end_kb"] > 0
    assert f["missed_deadlines"]["ticks"] > 50_000          # the loop ran the minute at 1 kHz
    # what it left can be judged again (after a change of the judge): the same verdicts
    again = sk.rejudge(tmp_path / "soak")
    assert again["injections"] == f["injections"] and again["judged"] == f["judged"]
    assert [(r["fault"], r["result"], r["why"]) for r in again["rows"]] == \
        [(r["fault"], r["result"], r["why"]) for r in f["rows"]]


def test_rejudge_names_what_is_missing(tmp_path, capsys):
    from gaitsync.cli import main
    assert main(["soak", "--rejudge", str(tmp_path)]) == 2
    assert "no walk.json there" in capsys.readouterr().err


def test_a_rotated_life_is_read_in_order(tmp_path):
    """A long soak's log rotates (logging.max_file_mb): run.mcap, run.0001.mcap, ...,
    every file judged (the first 60-minute soak's second file was not read)."""
    for name in ("run.0002.mcap", "run.mcap", "run.0010.mcap", "run.0001.mcap"):
        (tmp_path / name).write_bytes(b"")
    assert [p.name for p in sk.life_logs(tmp_path)] == \
        ["run.mcap", "run.0001.mcap", "run.0002.mcap", "run.0010.mcap"]
