"""gaitsync durability, as the suite runs it: 10 SIGKILLs at random moments of the
daemon's lives (hub + emulator + daemon), a full disk (a 4 MB tmpfs mounted here) and
a disk that stalls (the log written through a FIFO whose reader is SIGSTOPped). The
figures come from gaitsync.reliability.durability, which judges them (``why``); these
tests add the assertions that say what each check is about."""
from __future__ import annotations

import pathlib

import pytest

from gaitsync.reliability import durability as du

pytestmark = [pytest.mark.slow, pytest.mark.timeout(240)]
KILLS = 10


def test_sigkill_at_random_moments(tmp_path):
    """10 here (the suite's time); `gaitsync durability kill --kills 50` for the figure."""
    r = du.kills(tmp_path / "kill", n=KILLS, seed=7, max_life_s=0.5)
    bad = [row for row in r["rows"] if not row["ok"]]
    assert not bad, [row["why"] for row in bad]
    assert len(r["rows"]) == KILLS
    for row in r["rows"]:
        assert row["lost_ms"] <= du.LOSS_BOUND_S * 1e3           # what the README says
        assert row["mcap_error"] is None and row["mcap_messages"] > 0
        for node in ("valve_l", "valve_r"):                      # vented on their own
            assert row["vent_ms"][node] is not None
            assert row["silent_ms"][node] <= r["watchdog_ms"] + du.VENT_SLACK_S * 1e3


def _check_degraded(r, state):
    assert r["ok"], r["why"]
    # ctl status said it while degraded; logging recovered (r["ok"] requires the final
    # state "ok"). Whether "ok" also flickers inside the degraded window is timing (a
    # write that fits the last page): the old check required it and failed a CI run
    assert state in r["states_seen"], r["states_seen"]
    assert r["recovered_after_s"] is not None
    assert r["dropped"]["ticks"] > 0 and r["dropped"]["frames"] > 0
    assert r["ticks"]["accounted"] == r["ticks"]["span"]        # every tick accounted for
    m = r["missed_deadlines"]
    assert m["degraded"] <= m["allowed"]                         # the loop did not wait
    # the loop ticked at its rate all along (1 kHz; the host's stalls are skipped ticks)
    assert r["ticks_per_s_degraded"] > 0.9 * 1000
    # ctl status answered within a few of the main loop's 10 ms periods while degraded
    assert r["ctl_reply_ms_max"] < 250


def test_disk_full_drops_counted_and_logging_resumes(tmp_path):
    from tests.envskip import root_or_skip
    root_or_skip("a full disk is a small tmpfs mounted by the test")
    r = du.disk_full(tmp_path / "full", full_s=1.5, baseline_s=1.0)
    _check_degraded(r, "failing")


def test_disk_stall_drops_counted_and_logging_resumes(tmp_path):
    r = du.disk_stall(tmp_path / "stall", stall_s=2.5, backlog_mb=0.15, baseline_s=1.0)
    _check_degraded(r, "stalled")
    assert r["rc"] == 0
    assert pathlib.Path(tmp_path / "stall" / "run.mcap").stat().st_size > 0
