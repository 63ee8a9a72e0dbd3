"""The loop bench's two checks that are not timing: cyclictest histogram parsing and
the skipped-tick accounting (no timed assertions here)."""
from __future__ import annotations

from gaitsync.bench.loop import check_ticks, cyclictest_cmd, daemon_figures, parse_cyclictest

CYCLICTEST = """# /dev/cpu_dma_latency set to 0us
000000 000000
000001 000050
000002 000930
000003 000019
000010 000001
# Total: 000001000
# Min Latencies: 00001
# Avg Latencies: 00002
# Max Latencies: 00010
# Histogram Overflows: 00000
"""


def test_parse_cyclictest_histogram():
    r = parse_cyclictest(CYCLICTEST)
    assert r == {"p50": 2.0, "p99": 3.0, "max": 10.0, "samples": 1000}


def _t(tick, skipped_now, dt):
    return {"tick": tick, "skipped_now": skipped_now, "dt_s": dt}


def test_every_skipped_tick_is_accounted_for():
    ok = [_t(0, 0, 0.001), _t(1, 0, 0.001), _t(4, 2, 0.003), _t(5, 0, 0.001)]
    r = check_ticks(ok, 0.001)
    assert r["accounted"] and r["bad_index_steps"] == 0 and r["bad_dt"] == 0 and r["skipped"] == 2
    lost = [_t(0, 0, 0.001), _t(3, 0, 0.001)]           # a silent gap
    assert check_ticks(lost, 0.001)["bad_index_steps"] == 1
    twice = [_t(0, 0, 0.001), _t(0, 0, 0.001)]          # a tick run twice
    assert not check_ticks(twice, 0.001)["accounted"] or check_ticks(twice, 0.001)["bad_index_steps"]
    wrong_dt = [_t(0, 0, 0.001), _t(3, 2, 0.001)]       # skipped but dt not stretched
    assert check_ticks(wrong_dt, 0.001)["bad_dt"] == 1


def test_cyclictest_runs_like_the_daemon():
    """Same priority, period, duration and CPU; its deadlines half a period after the
    daemon's whole-period grid; its main thread with the daemon's Python side."""
    cmd = cyclictest_cmd(10, 1000, 80, cpu=1, others={0})
    assert cmd[:9] == ["cyclictest", "-t1", "-p", "80", "-i", "1000", "-D", "10s", "-m"]
    assert cmd[cmd.index("--secaligned") + 1] == "500"
    assert cmd[cmd.index("-a") + 1] == "1" and "--mainaffinity=0" in cmd
    cmd = cyclictest_cmd(10, 1000, 80, phase_us=700)       # daemon at 700 us: cyclictest at 200
    assert cmd[cmd.index("--secaligned") + 1] == "200"
    assert "-a" not in cyclictest_cmd(10, 2000, 80)        # nothing pinned: neither is pinned


def test_daemon_figures_use_cyclictest_window_and_check_every_tick():
    import numpy as np
    dt = np.dtype([("tick", "u8"), ("skipped_now", "u4"), ("dt_s", "f8"), ("t_sched_ns", "u8"),
                   ("latency_ns", "i8"), ("compute_ns", "i8"), ("overruns", "u8")])
    n = 100
    t = np.zeros(n, dtype=dt)
    t["tick"] = np.arange(n) + np.where(np.arange(n) >= 50, 2, 0)   # 2 skipped before #50
    t["skipped_now"][50] = 2
    t["dt_s"] = 0.001 * (1 + t["skipped_now"])
    t["t_sched_ns"] = 10**9 + 250_000 + 10**6 * (t["tick"] - t["skipped_now"])
    t["latency_ns"] = 20_000
    t["latency_ns"][:10] = 900_000                          # start-up, outside the window
    t["latency_ns"][50] = 2_100_000
    t["compute_ns"] = 30_000
    f = daemon_figures(t, 10**6, 10**9 + 10 * 10**6, 10**9 + 200 * 10**6)
    assert f["samples"] == n - 10 and f["p50"] == 20.0 and f["max"] == 2100.0
    assert f["skipped_in_window"] == 2 and f["accounted"] and f["bad_dt"] == 0
    assert f["on_grid"] and f["phase_ns"] == 250_000 and f["compute_p99"] == 30.0


def test_rt_thread_counters_need_a_fifo_thread():
    import os

    from gaitsync.bench.loop import rt_thread_counters
    assert rt_thread_counters(os.getpid()) is None       # pytest has no SCHED_FIFO thread
